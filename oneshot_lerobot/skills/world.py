"""What the skills know about the cell at run time: where the reference objects are now, and the scoop's payload.

- Object poses come from the camera, with the same ArUco perception and the same camera model as the
  demonstration was learned with (`camera.json`, `objects.yaml` in the policy folder). The RGB image is enough
  (PnP on the marker corners); depth, where the caller passes it, refines the marker planes. Objects on the table
  are re-targeted in the plane: their x, y and heading are measured, height and tilt stay the demonstration's.
- The payload comes from the wrist F/T sensor. At rest the sensor reads, in the world frame, the weight of what
  hangs on it; the empty scoop's reading is taken once at the start (a tare, as on the real cell), so
  payload = (R F - F_tare) . z / g whatever the scoop's orientation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..geometry import (
    kabsch,
    pose_from_xyzw,
    pose_to_xyzw,
    pose_xyzw_from_matrix,
    quat_mul,
    quat_to_matrix,
    yaw_of,
    yaw_quat,
)

GRAVITY = 9.81  # m/s^2
FT_FILTER_TIME = 0.1  # s, first-order low-pass on the F/T force before the payload is read from it
MIN_CONFIDENCE = 0.05  # a marker observation below this confidence is not used for re-targeting
STILL_SPEED = 0.02  # m/s: below this TCP speed (and STILL_ANGULAR_SPEED) the F/T reads weight, not inertia
STILL_ANGULAR_SPEED = 0.2  # rad/s
SETTLE_TIME = 0.15  # s the tool must be still before its payload reading counts
HORIZONTAL_MARKER_COS = 0.99  # a marker whose normal is within ~8 deg of its object's z lies flat
SOURCE_ROLE = "source"  # the object database's id of the container the medium is scooped from
MIN_BED_SURFACE = 0.01  # m over the floor: below this (about one grain layer) the floor shows through the bed and
# its median height is no surface to keep a depth to


@dataclass
class RobotState:
    """The twin's `agent_pos` / the dataset's `observation.state` (20): joints, TCP pose, wrist wrench."""

    q: np.ndarray
    pos: np.ndarray
    quat: np.ndarray  # w x y z
    wrench: np.ndarray  # sensor frame; the F/T site has the TCP's orientation

    @classmethod
    def from_vector(cls, v: np.ndarray) -> RobotState:
        v = np.asarray(v, dtype=float)
        quat = v[10:14]
        n = np.linalg.norm(quat)
        return cls(v[0:7], v[7:10], quat / n if n > 0 else np.array([1.0, 0, 0, 0]), v[14:20])


class PayloadSensor:
    """Payload mass (kg) from the wrist F/T, tared on the empty scoop."""

    def __init__(self, control_period: float) -> None:
        self.dt = control_period
        self.alpha = control_period / (FT_FILTER_TIME + control_period)
        self.reset()

    def reset(self) -> None:
        self._tare_samples: list[np.ndarray] = []
        self.tare: np.ndarray | None = None
        self.force_world = np.zeros(3)
        self._started = False
        self._last_pose: tuple[np.ndarray, np.ndarray] | None = None
        self.still_for = 0.0

    def update(self, state: RobotState) -> None:
        f = quat_to_matrix(state.quat) @ state.wrench[:3]
        if self._started:
            self.force_world += self.alpha * (f - self.force_world)
        else:
            self.force_world, self._started = f, True
        if self._last_pose is not None:
            speed = float(np.linalg.norm(state.pos - self._last_pose[0])) / self.dt
            turn = 2.0 * math.acos(min(abs(float(state.quat @ self._last_pose[1])), 1.0)) / self.dt
            still = speed < STILL_SPEED and turn < STILL_ANGULAR_SPEED
            self.still_for = self.still_for + self.dt if still else 0.0
        self._last_pose = (state.pos.copy(), state.quat.copy())

    @property
    def settled(self) -> bool:
        """The tool has been still long enough for the reading to be its weight."""
        return self.still_for >= SETTLE_TIME

    def add_tare_sample(self) -> None:
        self._tare_samples.append(self.force_world.copy())

    def finish_tare(self) -> None:
        if self._tare_samples:
            self.tare = np.median(np.stack(self._tare_samples), axis=0)

    @property
    def mass(self) -> float:
        if self.tare is None:
            return 0.0
        return max(float(self.force_world[2] - self.tare[2]) / GRAVITY, 0.0)

    @property
    def contact_force(self) -> np.ndarray:
        """The external force (world, N) on the tool beyond its tared weight: what pushes back at it. The sensor
        reads the support the wrist gives, so a surface pushing the tool up by N lowers the reading by N."""
        return np.zeros(3) if self.tare is None else self.tare - self.force_world


@dataclass
class ObjectEstimate:
    """Where a reference object is now: its planar pose (re-targeting) and how it was found."""

    object_id: str
    demo_pose: np.ndarray  # (7,) x y z qw qx qy qz, median over the demonstration
    pose: np.ndarray  # (7,) x y z qw qx qy qz now
    seen_frames: int = 0
    source: str = "demonstration"  # "camera" once seen

    @property
    def shift(self) -> np.ndarray:
        return self.pose[:3] - self.demo_pose[:3]

    def as_dict(self) -> dict:
        return {"object": self.object_id, "source": self.source, "seen_frames": self.seen_frames,
                "position_m": np.round(self.pose[:3], 4).tolist(),
                "shift_from_demo_m": np.round(self.shift, 4).tolist(),
                "yaw_change_deg": round(math.degrees(yaw_of(self.pose[3:]) - yaw_of(self.demo_pose[3:])), 2)}


def _matrix(pose_wxyz: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = quat_to_matrix(pose_wxyz[3:]), pose_wxyz[:3]
    return T


@dataclass
class WorldModel:
    """Reference objects' poses, from the camera, falling back to the demonstration's where an object is unseen."""

    estimator: object  # perception.estimator.MarkerPoseEstimator
    objects: dict[str, ObjectEstimate]
    _samples: dict[str, list[np.ndarray]] = field(default_factory=dict)
    demo_bed_surface_m: float | None = None  # the bed's surface over the source's floor as demonstrated
    bed_surface_m: float | None = None  # ... as the camera measured it this episode (None: no depth seen)
    _surface_depths: list[np.ndarray] = field(default_factory=list)
    _surface_measured: bool = False  # tried once an episode, from the frames before the first skill

    @classmethod
    def create(cls, objects_yaml, camera_dict: dict, demo_object_poses: dict[str, np.ndarray], *,
               demo_bed_surface_m: float | None = None) -> WorldModel:
        """`demo_object_poses`: object id -> (n, 7) x y z qx qy qz qw over the demonstration;
        `demo_bed_surface_m`: the demonstration's bed surface (demo_goal.json), what the scoop's depth is kept to."""
        from ..perception.camera import CameraModel
        from ..perception.estimator import MarkerPoseEstimator
        from ..perception.objects import load_objects

        db = load_objects(objects_yaml)
        camera = CameraModel.from_dict(camera_dict, name=camera_dict.get("name", ""), source="camera.json")
        estimator = MarkerPoseEstimator(db, camera)
        objects = {}
        for oid, poses in demo_object_poses.items():
            pos, quats = pose_from_xyzw(poses[np.all(np.isfinite(poses), axis=1)])
            demo = np.concatenate([np.median(pos, axis=0), quats[len(quats) // 2]])
            objects[oid] = ObjectEstimate(oid, demo, demo.copy())
        return cls(estimator, objects, demo_bed_surface_m=demo_bed_surface_m)

    def get_state(self) -> dict:
        """What the next steps depend on (the runtime's saved state): the re-targeted objects, pending samples and
        the measured surface."""
        return {"objects": self.objects, "samples": self._samples, "bed_surface_m": self.bed_surface_m,
                "surface_measured": self._surface_measured}

    def set_state(self, state: dict) -> None:
        self.objects, self._samples = state["objects"], state["samples"]
        self.bed_surface_m, self._surface_measured = state["bed_surface_m"], state["surface_measured"]
        self._surface_depths = []

    def reset(self) -> None:
        self._samples = {}
        self.bed_surface_m = None
        self._surface_depths = []
        self._surface_measured = False
        for est in self.objects.values():
            est.pose = est.demo_pose.copy()
            est.seen_frames = 0
            est.source = "demonstration"

    def observe(self, rgb: np.ndarray, depth_mm: np.ndarray | None = None) -> None:
        """Add one camera frame's observations of the reference objects.

        With depth, the estimator's RGB-D poses. Without (e.g. under `lerobot-eval`, which passes images only),
        PnP on a marker 15-25 px wide is off by 4-6 mm and sometimes flips to its planar-ambiguity twin (45 mm off,
        measured on the twin), so table-top objects are found on their known plane instead: each marker corner's
        pixel ray is cut with the horizontal plane the marker lies in (its height as demonstrated), and the known
        square is fitted to the four points."""
        if depth_mm is None:
            self._observe_on_plane(rgb)
            return
        if not self._surface_measured:
            self._surface_depths.append(np.asarray(depth_mm))
        found = self.estimator.estimate(rgb, depth_mm)
        for oid, obs in found.items():
            if oid in self.objects and obs.confidence >= MIN_CONFIDENCE:
                self._samples.setdefault(oid, []).append(np.asarray(obs.pose, dtype=float))

    def _observe_on_plane(self, rgb: np.ndarray) -> None:
        from ..perception.estimator import EDGE_BIAS_PX, outset_corners

        camera = self.estimator.camera
        r_wc, o_w = camera.world_from_camera[:3, :3], camera.world_from_camera[:3, 3]
        for det in self.estimator.detect(rgb):
            entry = self.estimator.table.get(det.marker_id)
            if entry is None or entry[0].id not in self.objects:
                continue
            obj, marker = entry
            object_from_marker = marker.object_from_marker()
            if abs(object_from_marker[2, 2]) < HORIZONTAL_MARKER_COS:
                continue  # only markers lying flat define a plane of known height
            est = self.objects[obj.id]
            world_from_object_demo = _matrix(est.demo_pose)
            plane_z = float((world_from_object_demo @ object_from_marker)[2, 3])
            rays = camera.pixel_to_ray(outset_corners(det.corners, EDGE_BIAS_PX)) @ r_wc.T
            if np.any(np.abs(rays[:, 2]) < 1e-6):
                continue
            points = o_w + rays * ((plane_z - o_w[2]) / rays[:, 2])[:, None]
            rot, t = kabsch(marker.corners(), points)
            world_from_marker = np.eye(4)
            world_from_marker[:3, :3], world_from_marker[:3, 3] = rot, t
            pose = pose_xyzw_from_matrix(world_from_marker @ np.linalg.inv(object_from_marker))
            self._samples.setdefault(obj.id, []).append(pose)

    def surface_shift(self, limit: float) -> float:
        """How much higher (m) the bed's surface is now than when demonstrated, within +-limit (0 where either is
        unmeasured or too thin a bed to have a surface)."""
        if self.bed_surface_m is None or self.demo_bed_surface_m is None:
            return 0.0
        if min(self.bed_surface_m, self.demo_bed_surface_m) < MIN_BED_SURFACE:
            return 0.0
        return float(np.clip(self.bed_surface_m - self.demo_bed_surface_m, -limit, limit))

    def _measure_surface(self) -> None:
        """The bed's surface over the source container (re-targeted) from the depth frames seen before the first
        skill, measured as `oneshot learn` measured the demonstration's (`perception.quantity`)."""
        from ..perception.quantity import QuantityError, bed_surface_height

        frames, self._surface_depths = self._surface_depths, []
        self._surface_measured = True
        source = self.objects.get(SOURCE_ROLE)
        db = self.estimator.objects
        if not frames or source is None or SOURCE_ROLE not in db:
            return
        xyzw = pose_to_xyzw(source.pose[:3], source.pose[3:])[None, :]
        try:
            self.bed_surface_m = bed_surface_height(frames, self.estimator.camera, xyzw, db[SOURCE_ROLE].dimensions)
        except QuantityError:
            self.bed_surface_m = None

    def commit(self) -> None:
        """Re-target every seen object to the median of its observations (x, y, heading; z and tilt as demonstrated),
        then measure the bed's surface in the re-targeted source container (once an episode)."""
        self._commit_poses()
        if not self._surface_measured and self._surface_depths:
            self._measure_surface()

    def _commit_poses(self) -> None:
        for oid, samples in self._samples.items():
            est = self.objects[oid]
            pos, quats = pose_from_xyzw(np.stack(samples))
            xy = np.median(pos[:, :2], axis=0)
            yaws = np.array([yaw_of(q) for q in quats])
            dyaw = math.atan2(np.median(np.sin(yaws)), np.median(np.cos(yaws))) - yaw_of(est.demo_pose[3:])
            quat = quat_mul(yaw_quat(dyaw), est.demo_pose[3:])
            est.pose = np.concatenate([[xy[0], xy[1], est.demo_pose[2]], quat])
            est.seen_frames = len(samples)
            est.source = "camera"
        self._samples = {}

    def frame(self, object_id: str) -> tuple[np.ndarray, np.ndarray]:
        """(position, rotation matrix) of the object's frame now."""
        est = self.objects[object_id]
        return est.pose[:3], quat_to_matrix(est.pose[3:])
