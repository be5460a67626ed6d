"""The pose of each object in one RGB-D frame, from its ArUco markers.

Per marker:
1. detection with `cv2.aruco.ArucoDetector` (the database's dictionary) and sub-pixel corner refinement (see
   `make_detector`); the detector's measured inward edge bias (EDGE_BIAS_PX) is undone by moving each edge out;
2. `cv2.solvePnPGeneric` with SOLVEPNP_IPPE_SQUARE on the four corners: both solutions of the planar ambiguity;
3. depth refinement: the depth pixels inside the (slightly shrunk) marker quad are back-projected and a plane is
   fitted to them (least squares, two rounds of outlier rejection). The marker's corners are then the intersections
   of their pixel rays with that plane, and the marker pose is the rigid fit (Kabsch) of the known square onto those
   four points: its normal and distance come from depth (what small-marker PnP gets worst), its in-plane rotation and
   bearing from the corners, and the IPPE ambiguity does not arise (the depth normal picks the side); the IPPE
   solution nearer the depth normal gives the `range_gap_mm` diagnostic. Without usable depth (too few valid
   pixels, a poor plane) the IPPE solution with the lower reprojection error is the pose, at lower confidence;
4. object pose = marker pose composed with the inverse of the marker's pose in the object frame (database), then
   camera -> world with the camera's extrinsics.

Confidence in [0, 1] is the product of factors that each fall where the estimate is known to get worse: the marker's
size in pixels (corner noise over a short baseline), the viewing angle (foreshortening), the corner reprojection
error of the final pose, and, when depth was used, the plane fit residual, the valid-depth coverage of the quad and
the agreement of depth with the image (the quad placed on the depth plane by the corner rays must have the marker's
known size: depth from another surface in front of or behind the marker breaks it); a PnP-only pose is scaled down by
PNP_ONLY_FACTOR. The factors are tuned so that a clear marker scores ~0.9 and the figures that measurably raise the
error on the twin (tests/perception, benchmarks/perception_accuracy.py) pull it down. When an
object shows several markers, the most confident observation is its pose for the frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..geometry import kabsch, pose_xyzw_from_matrix, transform
from .camera import CameraModel
from .objects import Marker, ObjectDatabase, ObjectSpec

CORNER_REFINEMENT = "CONTOUR"  # sub-pixel corners from line fits to the marker's edges (see make_detector)
PERSPECTIVE_PX_PER_CELL = 10  # bit sampling resolution (OpenCV default 4): reads steeper views
PERSPECTIVE_IGNORED_MARGIN = 0.3  # of each cell, ignored when reading its bit (default 0.13)
DEPTH_SHRINK = 0.8  # depth pixels are taken inside the quad shrunk by this factor about its centre
MIN_DEPTH_POINTS = 12
MAX_PLANE_RMS_MM = 4.0  # a plane fit worse than this is not the marker's face
PNP_ONLY_FACTOR = 0.35
# confidence factors, each 1 where the estimate is as good as it gets on the twin and falling where errors grow
SIZE_FULL_PX, SIZE_SCALE_PX = 5.0, 8.0  # c_size = 1 - exp(-((side - 5) / 8)^2): 0.32 at 10 px, 0.63 at 13, 0.95 at 19
MIN_MARKER_SIDE_PX = SIZE_FULL_PX + 1.0  # a quad smaller than this has confidence ~0: not counted as a detection
VIEW_FULL_DEG, VIEW_ZERO_DEG = 55.0, 80.0  # c_view falls linearly from 1 to 0 between these viewing angles
REPROJ_FREE_PX, REPROJ_SCALE_PX = 0.5, 1.0  # c_reproj = exp(-(max(err - 0.5, 0) / 1.0)^2)
PLANE_RMS_SCALE_MM = 2.0  # c_plane = exp(-(rms / 2 mm)^2)
EDGE_BIAS_PX = 0.35  # the detector puts each edge this far inside the printed square (measured on the twin's
# renders: the quads came out 2-4 % small, 0.35 px per edge at every size); corners are moved back out by it
SCALE_TOLERANCE = 0.08  # c_scale = exp(-((s - 1) / 0.08)^2), s = size of the depth-placed quad / the marker's size


@dataclass(frozen=True)
class MarkerDetection:
    marker_id: int
    corners: np.ndarray  # (4, 2) px, ArUco order


@dataclass(frozen=True)
class ObjectObservation:
    """One object's pose in one frame, with the figures its confidence came from."""

    object_id: str
    marker_id: int
    camera_from_object: np.ndarray  # 4x4
    pose: np.ndarray  # (7,) in the camera's parent (world) frame: x y z qx qy qz qw
    confidence: float
    side_px: float
    view_angle_deg: float
    reprojection_px: float
    depth_used: bool
    depth_points: int
    plane_rms_mm: float
    range_gap_mm: float  # |PnP range - depth range| of the marker centre (nan without depth)
    depth_scale: float  # size of the quad placed on the depth plane / the marker's size (nan without depth)


def make_detector(dictionary: str, corner_refinement: str = CORNER_REFINEMENT):
    """An ArUco detector with the settings measured best on the twin's 640x480 renders (per-frame scoop TCP error on
    one 20-ball demonstration, seed 0). Corner refinement CONTOUR (sub-pixel corners as intersections of lines fitted
    to each edge's contour) gave 1.1 mm / 0.6 deg RMSE where SUBPIX (cv2.cornerSubPix at the corner) gave
    3.5 mm / 2.0 deg and no refinement 1.6 mm / 0.8 deg: on markers whose sides are 13-25 px, the corner's own
    neighbourhood holds too few pixels and the edges hold many (APRILTAG: 1.2 mm / 0.5 deg, fewer detections).
    Sampling bits at 10 px per cell with a 0.3 margin reads markers seen up to ~70 deg off their normal
    (172 -> 188 of 252 scoop frames on that demonstration)."""
    import cv2

    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = getattr(cv2.aruco, f"CORNER_REFINE_{corner_refinement.upper()}")
    params.cornerRefinementWinSize = 3
    params.cornerRefinementMaxIterations = 50
    params.cornerRefinementMinAccuracy = 0.01
    params.perspectiveRemovePixelPerCell = PERSPECTIVE_PX_PER_CELL
    params.perspectiveRemoveIgnoredMarginPerCell = PERSPECTIVE_IGNORED_MARGIN
    return cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)), params)


class MarkerPoseEstimator:
    """Per-frame object poses for the objects of `objects` seen by `camera`."""

    def __init__(self, objects: ObjectDatabase, camera: CameraModel, *, use_depth: bool = True,
                 corner_refinement: str = CORNER_REFINEMENT) -> None:
        self.objects = objects
        self.camera = camera
        self.use_depth = use_depth
        self.detector = make_detector(objects.aruco_dictionary, corner_refinement)
        self.table = objects.marker_table()
        self._marker_from_object = {mid: np.linalg.inv(m.object_from_marker()) for mid, (_, m) in self.table.items()}

    def detect(self, rgb: np.ndarray) -> list[MarkerDetection]:
        """Every marker of the dictionary in an RGB (H, W, 3) uint8 image (or a grey (H, W) one)."""
        import cv2

        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY) if rgb.ndim == 3 else rgb
        try:
            corners, ids, _ = self.detector.detectMarkers(gray)
        except cv2.error:
            # OpenCV's CONTOUR refinement asserts on a degenerate candidate a few pixels wide instead of skipping it;
            # markers that small give no usable pose anyway, so the frame counts as one with no marker read
            return []
        if ids is None:
            return []
        out = []
        for i, c in zip(ids.ravel(), corners):
            quad = c.reshape(4, 2).astype(float)
            if float(np.mean(np.linalg.norm(quad - np.roll(quad, 1, axis=0), axis=1))) >= MIN_MARKER_SIDE_PX:
                out.append(MarkerDetection(int(i), quad))
        return out

    def estimate(self, rgb: np.ndarray, depth_mm: np.ndarray | None = None,
                 detections: list[MarkerDetection] | None = None) -> dict[str, ObjectObservation]:
        """object id -> its observation in this frame (objects not seen are absent)."""
        detections = self.detect(rgb) if detections is None else detections
        best: dict[str, ObjectObservation] = {}
        for det in detections:
            entry = self.table.get(det.marker_id)
            if entry is None:
                continue
            obj, marker = entry
            obs = self.observe(obj, marker, det, depth_mm if self.use_depth else None)
            if obs is not None and (obj.id not in best or obs.confidence > best[obj.id].confidence):
                best[obj.id] = obs
        return best

    # ------------------------------------------------------------------ one marker
    def observe(self, obj: ObjectSpec, marker: Marker, det: MarkerDetection,
                depth_mm: np.ndarray | None) -> ObjectObservation | None:
        import cv2

        cam = self.camera
        model = marker.corners()
        corners = outset_corners(det.corners, EDGE_BIAS_PX)
        ok, rvecs, tvecs, errs = cv2.solvePnPGeneric(model, corners, cam.K, cam.dist_coeffs,
                                                     flags=cv2.SOLVEPNP_IPPE_SQUARE)
        if not ok or len(rvecs) == 0:
            return None
        candidates = [transform(cv2.Rodrigues(r)[0], t.reshape(3)) for r, t in zip(rvecs, tvecs)]
        errors = [float(e) for e in np.asarray(errs).reshape(-1)]
        plane = _fit_plane(cam, depth_mm, corners) if depth_mm is not None else None
        T_cm = None
        range_gap = scale = math.nan
        if plane is not None:
            normal, point, rms_mm, n_pts, coverage = plane
            rays = cam.pixel_to_ray(corners)
            denom = rays @ normal
            if np.all(np.abs(denom) > 0.05):
                measured = rays * ((point @ normal) / denom)[:, None]
                R, t = kabsch(model, measured)
                scale = float(np.mean(np.linalg.norm(measured - measured.mean(axis=0), axis=1))
                              / (marker.size / math.sqrt(2.0)))
                T_cm = transform(R, t)
                # keep the IPPE solution nearer the depth normal (diagnostics: the range PnP alone would give)
                k = int(np.argmax([c[:3, 2] @ R[:, 2] for c in candidates]))
                range_gap = abs(float(np.linalg.norm(candidates[k][:3, 3]) - np.linalg.norm(t))) * 1000.0
        if T_cm is None:
            T_cm = candidates[int(np.argmin(errors))]
            plane = None
        # figures for the confidence
        proj = cam.project(model @ T_cm[:3, :3].T + T_cm[:3, 3])
        reproj = float(np.sqrt(np.mean(np.sum((proj - corners) ** 2, axis=1))))
        sides = np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1)
        side_px = float(sides.min())
        to_cam = -T_cm[:3, 3] / np.linalg.norm(T_cm[:3, 3])
        view = float(np.degrees(np.arccos(np.clip(T_cm[:3, 2] @ to_cam, -1.0, 1.0))))
        c = 1.0 - math.exp(-(max(side_px - SIZE_FULL_PX, 0.0) / SIZE_SCALE_PX) ** 2)
        c *= float(np.clip((VIEW_ZERO_DEG - view) / (VIEW_ZERO_DEG - VIEW_FULL_DEG), 0.0, 1.0))
        c *= math.exp(-(max(reproj - REPROJ_FREE_PX, 0.0) / REPROJ_SCALE_PX) ** 2)
        if plane is not None:
            _, _, rms_mm, n_pts, coverage = plane
            c *= math.exp(-(rms_mm / PLANE_RMS_SCALE_MM) ** 2) * min(1.0, coverage / 0.5)
            c *= math.exp(-((scale - 1.0) / SCALE_TOLERANCE) ** 2)
        else:
            rms_mm, n_pts = math.nan, 0
            c *= PNP_ONLY_FACTOR
        T_co = T_cm @ self._marker_from_object[marker.marker_id]
        T_wo = cam.world_from_camera @ T_co
        return ObjectObservation(object_id=obj.id, marker_id=marker.marker_id, camera_from_object=T_co,
                                 pose=pose_xyzw_from_matrix(T_wo), confidence=float(np.clip(c, 0.0, 1.0)), side_px=side_px,
                                 view_angle_deg=view, reprojection_px=reproj, depth_used=plane is not None,
                                 depth_points=int(n_pts), plane_rms_mm=float(rms_mm), range_gap_mm=float(range_gap),
                                 depth_scale=float(scale))


def outset_corners(corners: np.ndarray, distance_px: float) -> np.ndarray:
    """The quad (4, 2) with each edge moved `distance_px` outwards (its corners where the moved edges meet)."""
    if distance_px == 0:
        return corners
    c = np.asarray(corners, dtype=float)
    centre = c.mean(axis=0)
    out = np.empty_like(c)
    for k in range(4):
        normals = []
        for a, b in ((c[k - 1], c[k]), (c[k], c[(k + 1) % 4])):  # the two edges meeting at corner k
            d = (b - a) / np.linalg.norm(b - a)
            n = np.array([d[1], -d[0]])
            if n @ (a - centre) < 0:
                n = -n
            normals.append(n)
        A = np.array(normals)
        if abs(np.linalg.det(A)) < 1e-6:
            out[k] = c[k]
        else:
            out[k] = c[k] + np.linalg.solve(A, [distance_px, distance_px])
    return out


def _fit_plane(cam: CameraModel, depth_mm: np.ndarray, corners: np.ndarray):
    """(unit normal towards the camera, a point on the plane (m), rms residual mm, points used, valid coverage) of
    the depth inside the shrunk marker quad, or None when there is too little depth or no plane."""
    import cv2

    h, w = depth_mm.shape[:2]
    centre = corners.mean(axis=0)
    quad = centre + DEPTH_SHRINK * (corners - centre)
    x0, y0 = np.floor(quad.min(axis=0)).astype(int)
    x1, y1 = np.ceil(quad.max(axis=0)).astype(int)
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w - 1), min(y1, h - 1)
    if x1 <= x0 or y1 <= y0:
        return None
    mask = np.zeros((y1 - y0 + 1, x1 - x0 + 1), np.uint8)
    cv2.fillConvexPoly(mask, np.round((quad - [x0, y0]) * 16).astype(np.int32), 1, lineType=cv2.LINE_8, shift=4)
    inside = mask.astype(bool)
    patch = depth_mm[y0:y1 + 1, x0:x1 + 1]
    valid = inside & (patch > 0)
    n_inside = int(inside.sum())
    if n_inside == 0 or int(valid.sum()) < MIN_DEPTH_POINTS:
        return None
    v, u = np.nonzero(valid)
    uv = np.column_stack([u + x0, v + y0]).astype(float)
    pts = cam.backproject(uv, patch[v, u] / 1000.0)
    keep = np.ones(len(pts), bool)
    for rnd in range(3):  # fit, reject outliers, refit (twice)
        if keep.sum() < MIN_DEPTH_POINTS:
            return None
        p = pts[keep]
        c = p.mean(axis=0)
        n = np.linalg.svd(p - c, full_matrices=False)[2][2]
        if rnd == 2:
            break
        res = (pts - c) @ n
        mad = float(np.median(np.abs(res[keep] - np.median(res[keep]))))
        keep = np.abs(res) <= max(3.0 * 1.4826 * mad, 0.0015)
    rms_mm = float(np.sqrt(np.mean(((p - c) @ n) ** 2))) * 1000.0
    if rms_mm > MAX_PLANE_RMS_MM:
        return None
    if n @ c > 0:  # face the camera
        n = -n
    return n, c, rms_mm, len(p), len(p) / n_inside
