"""ArUco fiducials for the twin: textures made with OpenCV, and the table of which marker sits where.

Perception on the real cell finds the scoop and the containers by their markers; the twin carries the same
kind of markers so that inference runs from pixels in both. The marker table (id, object, size, pose on the
object) is the ground truth an object database is written from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ARUCO_DICTIONARY = "DICT_4X4_50"
MARKER_TEXTURE_PX = 96  # texture side in pixels, black square plus the white quiet zone
QUIET_ZONE_FRACTION = 0.2  # white border on each side, as a fraction of the black square's side

SCOOP_MARKER_ID = 0
SOURCE_MARKER_ID = 1
TARGET_MARKER_ID = 2
SCOOP_BACK_MARKER_ID = 3  # on a flag behind the bowl: faces the camera while the scoop pours


@dataclass(frozen=True)
class MarkerPlacement:
    """A marker on an object: `size` is the black square's side in m; pose is of its centre in the object frame
    (quaternion w, x, y, z), marker z out of the printed face, marker x to the right of the printed image."""

    marker_id: int
    object_name: str
    size: float
    position: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]

    @property
    def plate_size(self) -> float:
        """Side of the printed plate including the white quiet zone."""
        return self.size * (1.0 + 2.0 * QUIET_ZONE_FRACTION)


def marker_texture_rgb(marker_id: int, px: int = MARKER_TEXTURE_PX) -> np.ndarray:
    """RGB uint8 image (px, px, 3) of ArUco `marker_id` with a white quiet zone, ready to be a MuJoCo texture."""
    import cv2

    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, ARUCO_DICTIONARY))
    inner = int(round(px / (1.0 + 2.0 * QUIET_ZONE_FRACTION)))
    marker = cv2.aruco.generateImageMarker(dictionary, marker_id, inner, borderBits=1)
    pad = px - inner
    marker = cv2.copyMakeBorder(marker, pad // 2, pad - pad // 2, pad // 2, pad - pad // 2,
                                cv2.BORDER_CONSTANT, value=255)
    return np.ascontiguousarray(np.repeat(marker[:, :, None], 3, axis=2))
