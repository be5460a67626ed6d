"""Perception: RGB-D -> poses of the tool and the objects, from ArUco markers refined with depth.

- `objects`: the object database (YAML; class, shape, mass, markers, states), `load_objects`, `parse_objects`
  (the twin's own database is written by `twin.object_database`: perception imports nothing from the twin);
- `camera`: `CameraModel` from a dataset's `meta/conversion.json` (K, D, extrinsics), pixel <-> ray, depth points;
- `estimator`: `MarkerPoseEstimator`, one frame's object poses;
- `tracker`: `track_episode` -> `TrackedEpisode` (poses, confidence, status per frame; save / load).

Importing this package is cheap: OpenCV, PyAV and pyarrow load where used.
"""

from .camera import CameraModel
from .errors import ObjectDatabaseError, PerceptionError
from .estimator import MarkerPoseEstimator, ObjectObservation
from .objects import Marker, ObjectDatabase, ObjectSpec, load_objects, parse_objects
from .tracker import (
    MAX_GAP,
    MAX_HOLD,
    STATUSES,
    ObjectTrack,
    TrackedEpisode,
    apply_track_rules,
    track_episode,
)

__all__ = [
    "CameraModel", "MarkerPoseEstimator", "ObjectObservation", "ObjectDatabaseError", "PerceptionError",
    "ObjectDatabase", "ObjectSpec", "Marker", "load_objects", "parse_objects", "MAX_GAP", "MAX_HOLD", "STATUSES",
    "ObjectTrack", "TrackedEpisode", "apply_track_rules", "track_episode",
]
