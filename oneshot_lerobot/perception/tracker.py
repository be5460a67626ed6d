"""Track every object of an object database through one episode of an RGB-D LeRobot dataset.

`track_episode(root, objects, episode)` runs the per-frame marker estimator (`perception.estimator`) on each frame,
then applies, per object, the rules below. The result (`TrackedEpisode`) holds per object a world pose per frame
[x, y, z, qx, qy, qz, qw], a confidence in [0, 1] and a status; it saves to / loads from a folder (`tracks.npz` +
`tracks.json`). Ground truth (`ground_truth.*`) is never read.

Status rules (frame i of an object; a *detection* is a frame where the estimator saw the object and the pose passed
the consistency check):

- "seen": a detection at i. Its pose is the estimate smoothed over the detections within SMOOTH_HALF_WINDOW frames
  on either side (weighted local-quadratic fit in time of the position and of the rotation, in the tangent space at
  frame i; weights = confidence x tricube kernel), gated: where the fit leaves residuals above what corner noise
  explains (SMOOTH_GATE_MM, SMOOTH_GATE_DEG: the object moves faster or less regularly than the window can follow),
  or where fewer than 2 detections lie on either side within the window (a one-sided fit would extrapolate), the
  frame keeps its own estimate. So a static container is averaged and a swung scoop is never dragged towards
  its neighbours. Confidence: the estimator's.
- "interpolated": no detection at i, but detections at a < i < b with b - a - 1 <= MAX_GAP (the gap is at most MAX_GAP
  frames long): position linear and rotation slerp between the (smoothed) poses at a and b. Confidence:
  min(c_a, c_b) x (1 - k / (MAX_GAP + 1)) x m, k the distance in frames to the nearer detection and m = exp(-(d /
  GOAL_MM)^2 - (r / GOAL_DEG)^2), where d and r are the largest deviation from the straight line that the velocities
  measured just before a and just after b predict (how far a curved path can stray from the chord).
- "held": otherwise, if the latest detection a before i is at most MAX_HOLD frames back (the gap is longer than
  MAX_GAP, or no detection follows): the pose at a, unchanged. Confidence: c_a x (1 - (i - a) / (MAX_HOLD + 1)) x m,
  m as above with d and r the drift that the velocity measured at a predicts after i - a frames.
- "lost": everything else (before the first detection, or more than MAX_HOLD frames after the latest one with no
  detection within MAX_GAP): pose NaN, confidence 0. No pose is extrapolated or invented beyond these rules.

Consistency check: a detection whose position is more than OUTLIER_POSITION_M, or whose rotation more than
OUTLIER_ANGLE_DEG, away from the local prediction of the detections around it (at least 2 within
OUTLIER_HALF_WINDOW frames on each side) is dropped before smoothing (a mis-read marker or depth from another surface);
its frame then follows the rules above like any frame without a detection.

Repeated frames: a frame whose depth image is identical to the previous frame's is a repeat of the same camera image
(the dataset's fixed-rate grid held it; the twin's converted demos repeat every third frame and skip the next camera
image). It takes the previous frame's estimate, is not counted twice by the smoother, and is flagged in
`TrackedEpisode.repeated`. Velocities are measured over 3 frames so that such repeats do not halve or double them.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..constants import POSE_XYZW_NAMES
from ..geometry import rotation_angle, slerp, wxyz_to_xyzw, xyzw_to_wxyz
from ..outputs import atomic_output
from .camera import CameraModel
from .errors import PerceptionError
from .objects import ObjectDatabase, load_objects

MAX_GAP = 10  # frames (1/3 s at 30 fps) a gap between two detections may last and still be interpolated
MAX_HOLD = 5  # frames the last detection's pose is held when no detection follows within MAX_GAP
SMOOTH_HALF_WINDOW = 3  # frames on each side of a detection that its smoothing may use
SMOOTH_GATE_MM = 1.0  # weighted rms residual of the window's positions above which a frame keeps its own estimate
SMOOTH_GATE_DEG = 0.6  # the same for rotations
GOAL_MM = 10.0  # error scales of the interpolation / hold confidence (the tracking goals)
GOAL_DEG = 5.0
VELOCITY_SPAN = 3  # frames over which a velocity is measured
OUTLIER_HALF_WINDOW = 4
OUTLIER_POSITION_M = 0.025
OUTLIER_ANGLE_DEG = 20.0
STATUSES = ("seen", "interpolated", "held", "lost")
TRACKS_NPZ = "tracks.npz"
TRACKS_JSON = "tracks.json"
FORMAT_VERSION = 1


# ------------------------------------------------------------------------------------------------ results
@dataclass
class ObjectTrack:
    """One object through an episode: (N, 7) world poses, (N,) confidence, (N,) status, and the unsmoothed per-frame
    estimates of the detections (NaN elsewhere) with the marker they came from (-1 elsewhere)."""

    object_id: str
    poses: np.ndarray
    confidence: np.ndarray
    status: np.ndarray
    raw_poses: np.ndarray
    raw_confidence: np.ndarray
    marker_ids: np.ndarray

    def fraction(self, status: str) -> float:
        return float(np.mean(self.status == status)) if len(self.status) else 0.0

    def fractions(self) -> dict[str, float]:
        return {s: self.fraction(s) for s in STATUSES}

    def valid(self) -> np.ndarray:
        """Frames with a pose (seen, interpolated or held)."""
        return self.status != "lost"


@dataclass
class TrackedEpisode:
    """Per-object tracks of one episode, with what produced them."""

    fps: float
    n_frames: int
    tracks: dict[str, ObjectTrack]
    camera: CameraModel
    repeated: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))  # (N,) frame i repeats frame i - 1
    dataset_root: str = ""
    episode: int = 0
    objects_source: str = ""
    seconds: float = 0.0  # tracking wall time
    rules: dict[str, Any] = field(default_factory=lambda: current_rules())

    @property
    def frames_per_second(self) -> float:
        return self.n_frames / self.seconds if self.seconds > 0 else float("nan")

    def __getitem__(self, object_id: str) -> ObjectTrack:
        return self.tracks[object_id]

    def summary(self) -> dict[str, Any]:
        return {oid: {"fractions": t.fractions(), "mean_confidence": float(t.confidence.mean()) if len(t.confidence) else 0.0,
                      "markers_seen": sorted({int(m) for m in t.marker_ids if m >= 0})} for oid, t in self.tracks.items()}

    def save(self, path: str | Path) -> Path:
        """Write `path/tracks.npz` (arrays) and `path/tracks.json` (metadata); atomic (temporary folder, rename)."""
        path = Path(path)
        with atomic_output(path, overwrite=True, what="tracks") as tmp:
            tmp.mkdir()
            arrays: dict[str, np.ndarray] = {}
            for oid, t in self.tracks.items():
                for name in ("poses", "confidence", "raw_poses", "raw_confidence", "marker_ids"):
                    arrays[f"{oid}/{name}"] = getattr(t, name)
                arrays[f"{oid}/status"] = np.array([STATUSES.index(s) for s in t.status], dtype=np.int8)
            arrays["repeated"] = np.asarray(self.repeated, dtype=bool)
            np.savez_compressed(tmp / TRACKS_NPZ, **arrays)
            meta = {"format_version": FORMAT_VERSION, "fps": self.fps, "n_frames": self.n_frames,
                    "objects": list(self.tracks), "pose_names": list(POSE_XYZW_NAMES),
                    "pose_frame": self.camera.parent, "statuses": list(STATUSES), "camera": self.camera.to_dict(),
                    "dataset_root": self.dataset_root, "episode": self.episode, "objects_source": self.objects_source,
                    "seconds": self.seconds, "rules": self.rules, "summary": self.summary()}
            (tmp / TRACKS_JSON).write_text(json.dumps(meta, indent=1))
        return path

    @classmethod
    def load(cls, path: str | Path) -> TrackedEpisode:
        path = Path(path)
        if not (path / TRACKS_JSON).is_file() or not (path / TRACKS_NPZ).is_file():
            raise PerceptionError(f"{path}: not a saved TrackedEpisode (needs {TRACKS_JSON} and {TRACKS_NPZ})")
        meta = json.loads((path / TRACKS_JSON).read_text())
        if meta.get("format_version") != FORMAT_VERSION:
            raise PerceptionError(f"{path}: tracks format version {meta.get('format_version')!r}, this reader knows "
                                  f"{FORMAT_VERSION}")
        tracks: dict[str, ObjectTrack] = {}
        with np.load(path / TRACKS_NPZ) as z:
            repeated = z["repeated"] if "repeated" in z else np.zeros(int(meta["n_frames"]), bool)
            for oid in meta["objects"]:
                status = np.array([STATUSES[int(s)] for s in z[f"{oid}/status"]], dtype=object)
                tracks[oid] = ObjectTrack(oid, z[f"{oid}/poses"], z[f"{oid}/confidence"], status, z[f"{oid}/raw_poses"],
                                          z[f"{oid}/raw_confidence"], z[f"{oid}/marker_ids"])
        return cls(fps=float(meta["fps"]), n_frames=int(meta["n_frames"]), tracks=tracks,
                   camera=CameraModel.from_dict(meta["camera"], name=meta["camera"].get("name", ""), source=str(path)),
                   repeated=repeated,
                   dataset_root=meta.get("dataset_root", ""), episode=int(meta.get("episode", 0)),
                   objects_source=meta.get("objects_source", ""), seconds=float(meta.get("seconds", 0.0)),
                   rules=meta.get("rules", {}))


def current_rules() -> dict[str, Any]:
    return {"max_gap": MAX_GAP, "max_hold": MAX_HOLD, "smooth_half_window": SMOOTH_HALF_WINDOW,
            "smooth_gate_mm": SMOOTH_GATE_MM, "smooth_gate_deg": SMOOTH_GATE_DEG,
            "outlier_half_window": OUTLIER_HALF_WINDOW, "outlier_position_m": OUTLIER_POSITION_M,
            "outlier_angle_deg": OUTLIER_ANGLE_DEG}


# ------------------------------------------------------------------------------------------------ tracking
def track_episode(dataset_root: str | Path, objects: ObjectDatabase | str | Path, episode: int = 0, *,
                  repo_id: str = "local/x", camera: str | None = None, use_depth: bool = True,
                  smooth: bool = True, required: tuple[str, ...] | list[str] | None = None,
                  max_gap: int = MAX_GAP, max_hold: int = MAX_HOLD) -> TrackedEpisode:
    """Track the database's objects through `episode` of the dataset at `dataset_root`.

    `max_gap` / `max_hold` override the rules' MAX_GAP / MAX_HOLD (frames); `smooth=False` keeps every detection's
    own estimate; `use_depth=False` runs PnP alone (lower confidence). `repo_id` names the dataset in messages only
    (the root is read directly, as LeRobot lays it out). Raises `PerceptionError` for a dataset without RGB or depth,
    a camera without intrinsics or extrinsics, or a database none of whose markers appears in the episode (or, with
    `required`, one of those objects never seen); an object that is never seen otherwise gets an all-"lost" track."""
    from .estimator import MarkerPoseEstimator
    from .frames import episode_source, iter_rgbd

    db = objects if isinstance(objects, ObjectDatabase) else load_objects(objects)
    root = Path(dataset_root)
    src = episode_source(root, episode, camera)
    cam = CameraModel.from_conversion(root, src.camera)
    estimator = MarkerPoseEstimator(db, cam, use_depth=use_depth)
    n = src.length
    raw = {o.id: np.full((n, 7), np.nan) for o in db}
    conf = {o.id: np.zeros(n) for o in db}
    mids = {o.id: np.full(n, -1, dtype=np.int32) for o in db}
    seen_ids: set[int] = set()
    repeated = np.zeros(n, bool)
    prev_depth = None
    t0 = time.perf_counter()
    for i, rgb, depth in iter_rgbd(src):
        if i == 0 and cam.width and (rgb.shape[1], rgb.shape[0]) != (cam.width, cam.height):
            raise PerceptionError(f"{root}: images are {rgb.shape[1]}x{rgb.shape[0]} but the intrinsics are for "
                                  f"{cam.width}x{cam.height}")
        if prev_depth is not None and np.array_equal(depth, prev_depth):
            repeated[i] = True
            for o in db:
                raw[o.id][i], conf[o.id][i], mids[o.id][i] = raw[o.id][i - 1], conf[o.id][i - 1], mids[o.id][i - 1]
            continue
        prev_depth = depth
        detections = estimator.detect(rgb)
        seen_ids.update(d.marker_id for d in detections)
        for oid, obs in estimator.estimate(rgb, depth, detections).items():
            raw[oid][i] = obs.pose
            conf[oid][i] = obs.confidence
            mids[oid][i] = obs.marker_id
    tracks = {}
    for o in db:
        poses, c, status = apply_track_rules(raw[o.id], conf[o.id], smooth=smooth, repeated=repeated,
                                             max_gap=max_gap, max_hold=max_hold)
        keep = status == "seen"
        tracks[o.id] = ObjectTrack(o.id, poses, c, status, np.where(keep[:, None], raw[o.id], np.nan),
                                   np.where(keep, conf[o.id], 0.0), np.where(keep, mids[o.id], -1))
    seconds = time.perf_counter() - t0
    never = [o for o in db if not np.any(tracks[o.id].status == "seen")]
    missing = never if len(never) == len(db) else [o for o in never if required and o.id in required]
    if missing:
        wanted = ", ".join(f"{o.id} (marker{'s' if len(o.markers) != 1 else ''} "
                           f"{', '.join(str(m.marker_id) for m in o.markers) or 'none'})" for o in missing)
        got = ", ".join(map(str, sorted(seen_ids))) or "none"
        source = f" {db.source}" if db.source else ""
        which = f"no object of the database{source} was seen" if len(never) == len(db) else \
            f"required objects of the database{source} never seen"
        raise PerceptionError(f"{repo_id} ({root}) episode {episode}: {which}: {wanted}; marker ids seen in the "
                              f"episode ({db.aruco_dictionary}): {got}")
    rules = current_rules()
    rules.update(max_gap=max_gap, max_hold=max_hold, smooth=smooth, use_depth=use_depth)
    return TrackedEpisode(fps=src.fps, n_frames=n, tracks=tracks, camera=cam, repeated=repeated,
                          dataset_root=str(root), episode=episode, objects_source=db.source, seconds=seconds,
                          rules=rules)


# ------------------------------------------------------------------------------------------------ rules
def apply_track_rules(raw_poses: np.ndarray, raw_confidence: np.ndarray, *, max_gap: int = MAX_GAP,
                      max_hold: int = MAX_HOLD, smooth: bool = True, half_window: int = SMOOTH_HALF_WINDOW,
                      repeated: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(poses (N, 7), confidence (N,), status (N,) of str) from per-frame estimates: `raw_poses` (N, 7) NaN where
    the object was not detected, `raw_confidence` (N,); `repeated` (N,) marks frames that repeat the previous one.
    The module docstring states the rules."""
    raw_poses = np.asarray(raw_poses, dtype=float)
    raw_confidence = np.asarray(raw_confidence, dtype=float)
    n = len(raw_poses)
    repeated = np.zeros(n, bool) if repeated is None else np.asarray(repeated, bool)
    detected = np.all(np.isfinite(raw_poses), axis=1) & (raw_confidence > 0)
    detected &= ~_outliers(raw_poses, detected & ~repeated)
    for i in range(1, n):  # a repeat shares its original's fate
        if repeated[i]:
            detected[i] = detected[i - 1]
    poses = np.full((n, 7), np.nan)
    conf = np.zeros(n)
    status = np.full(n, "lost", dtype=object)
    idx = np.flatnonzero(detected)
    if len(idx) == 0:
        return poses, conf, status
    quats = _continuous(raw_poses[:, 3:], detected)
    w = raw_confidence * (detected & ~repeated)
    for i in idx:
        if repeated[i] and i > 0 and detected[i - 1]:
            poses[i] = poses[i - 1]
        else:
            poses[i] = _smoothed(raw_poses, quats, w, i, half_window if smooth else 0)
        conf[i] = raw_confidence[i]
        status[i] = "seen"
    unique = detected & ~repeated
    for gap_start, gap_end in _gaps(detected):  # frames [gap_start, gap_end) without detection
        a = gap_start - 1 if gap_start > 0 else None
        b = gap_end if gap_end < n else None
        length = gap_end - gap_start
        if a is not None and b is not None and length <= max_gap:
            va, wa = _velocity(poses, unique, a, -1)
            vb, wb = _velocity(poses, unique, b, +1)
            span = b - a
            chord_v = (poses[b, :3] - poses[a, :3]) / span
            chord_w = _angle_between(poses[a, 3:], poses[b, 3:]) / span
            dev_mm = max(np.linalg.norm(va - chord_v), np.linalg.norm(vb - chord_v)) * span / 4.0 * 1000.0
            dev_deg = max(abs(wa - chord_w), abs(wb - chord_w)) * span / 4.0
            m = _motion_factor(dev_mm, dev_deg)
            for i in range(gap_start, gap_end):
                s = (i - a) / span
                poses[i, :3] = (1 - s) * poses[a, :3] + s * poses[b, :3]
                poses[i, 3:] = _slerp(poses[a, 3:], poses[b, 3:], s)
                k = min(i - a, b - i)
                conf[i] = min(conf[a], conf[b]) * (1.0 - k / (max_gap + 1)) * m
                status[i] = "interpolated"
        elif a is not None:
            va, wa = _velocity(poses, unique, a, -1)
            for i in range(gap_start, min(gap_end, a + max_hold + 1)):
                k = i - a
                poses[i] = poses[a]
                conf[i] = conf[a] * (1.0 - k / (max_hold + 1)) * _motion_factor(np.linalg.norm(va) * k * 1000.0,
                                                                               abs(wa) * k)
                status[i] = "held"
    return poses, conf, status


def _motion_factor(dev_mm: float, dev_deg: float) -> float:
    return float(np.exp(-((dev_mm / GOAL_MM) ** 2) - ((dev_deg / GOAL_DEG) ** 2)))


def _velocity(poses: np.ndarray, unique: np.ndarray, i: int, direction: int) -> tuple[np.ndarray, float]:
    """(m/frame, deg/frame) at detection i, measured towards `direction` (-1: the detections before i, +1: after)
    over up to VELOCITY_SPAN frames; zero when there is none to measure with."""
    best = None
    for k in range(VELOCITY_SPAN, 0, -1):
        j = i + direction * k
        if 0 <= j < len(poses) and unique[j] and np.all(np.isfinite(poses[j])):
            best = j
            break
    if best is None:
        return np.zeros(3), 0.0
    dt = float(i - best)
    return (poses[i, :3] - poses[best, :3]) / dt, _angle_between(poses[best, 3:], poses[i, 3:]) / abs(dt)


def _angle_between(q0: np.ndarray, q1: np.ndarray) -> float:
    """deg between two quaternions of the same order (here the poses' stored x y z w)."""
    return float(np.degrees(rotation_angle(q0, q1)))


def _gaps(detected: np.ndarray) -> list[tuple[int, int]]:
    out = []
    n = len(detected)
    i = 0
    while i < n:
        if detected[i]:
            i += 1
            continue
        j = i
        while j < n and not detected[j]:
            j += 1
        out.append((i, j))
        i = j
    return out


def _continuous(quats: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Quaternions sign-aligned along the detections so that neighbours are in the same hemisphere."""
    q = np.array(quats, dtype=float)
    prev = None
    for i in np.flatnonzero(mask):
        q[i] /= np.linalg.norm(q[i])
        if prev is not None and np.dot(q[i], prev) < 0:
            q[i] = -q[i]
        prev = q[i]
    return q


def _local_fit(t: np.ndarray, y: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted local-polynomial fit of samples y (k, d) at times t (k,): (value at t = 0, residuals (k, d)).
    Quadratic with >= 2 samples on each side, linear with one on each side and >= 3 in all, else the weighted mean."""
    before, after = int(np.sum(t < 0)), int(np.sum(t > 0))
    degree = 2 if before >= 2 and after >= 2 else 1 if before >= 1 and after >= 1 and len(t) >= 3 else 0
    A = np.vander(t, degree + 1, increasing=True)
    sw = np.sqrt(w)[:, None]
    coef, *_ = np.linalg.lstsq(A * sw, y * sw, rcond=None)
    return coef[0], y - A @ coef


def _smoothed(raw: np.ndarray, quats: np.ndarray, w: np.ndarray, i: int, h: int) -> np.ndarray:
    """The pose at detection i smoothed over the unique detections within h frames (gated; module docstring)."""
    from scipy.spatial.transform import Rotation

    own = np.concatenate([raw[i, :3], _canon(quats[i])])
    if h <= 0:
        return own
    lo, hi = max(0, i - h), min(len(raw), i + h + 1)
    js = np.array([j for j in range(lo, hi) if w[j] > 0 or j == i])
    t = (js - i).astype(float)
    if np.sum(t < 0) < 2 or np.sum(t > 0) < 2:  # not centred: a one-sided fit would extrapolate
        return own
    kernel = (1.0 - (np.abs(t) / (h + 1)) ** 3) ** 3
    ww = np.maximum(w[js], 1e-3) * kernel
    out = own.copy()
    pos, res = _local_fit(t, raw[js, :3], ww)
    if np.sqrt(np.sum(ww * np.sum(res**2, axis=1)) / ww.sum()) * 1000.0 <= SMOOTH_GATE_MM:
        out[:3] = pos
    r_i = Rotation.from_quat(quats[i])
    rel = (r_i.inv() * Rotation.from_quat(quats[js])).as_rotvec()
    dr, res = _local_fit(t, rel, ww)
    if np.degrees(np.sqrt(np.sum(ww * np.sum(res**2, axis=1)) / ww.sum())) <= SMOOTH_GATE_DEG:
        out[3:] = _canon((r_i * Rotation.from_rotvec(dr)).as_quat())
    return out


def _outliers(raw: np.ndarray, detected: np.ndarray, h: int = OUTLIER_HALF_WINDOW) -> np.ndarray:
    """Detections inconsistent with the local prediction from their neighbours (module docstring)."""
    from scipy.spatial.transform import Rotation

    n = len(raw)
    out = np.zeros(n, bool)
    idx = np.flatnonzero(detected)
    if len(idx) < 5:
        return out
    quats = _continuous(raw[:, 3:], detected)
    for i in idx:
        before = [j for j in idx if i - h <= j < i]
        after = [j for j in idx if i < j <= i + h]
        if len(before) < 2 or len(after) < 2:
            continue
        js = np.array(before + after)
        t = (js - i).astype(float)
        pos, _ = _local_fit(t, raw[js, :3], np.ones(len(js)))
        r_ref = Rotation.from_quat(quats[before[-1]])
        rel = (r_ref.inv() * Rotation.from_quat(quats[js])).as_rotvec()
        q_pred = (r_ref * Rotation.from_rotvec(_local_fit(t, rel, np.ones(len(js)))[0])).as_quat()
        if (np.linalg.norm(raw[i, :3] - pos) > OUTLIER_POSITION_M
                or _angle_between(raw[i, 3:], q_pred) > OUTLIER_ANGLE_DEG):
            out[i] = True
    return out


def _slerp(q0_xyzw: np.ndarray, q1_xyzw: np.ndarray, s: float) -> np.ndarray:
    """geometry.slerp on the stored x y z w quaternions, back in that order with qw >= 0."""
    q0 = xyzw_to_wxyz(q0_xyzw / np.linalg.norm(q0_xyzw))
    q1 = xyzw_to_wxyz(q1_xyzw / np.linalg.norm(q1_xyzw))
    return _canon(wxyz_to_xyzw(slerp(q0, q1, s)))


def _canon(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q)
    return -q if q[3] < 0 else q
