"""Pinhole camera models read from a dataset's `meta/conversion.json`: intrinsics (K, D) from CameraInfo and the
extrinsics (the optical frame's pose in the world, from /tf_static) that conversion stored beside them.

Frames: the optical frame follows ROS (z forward, x right, y down); pixel (u, v) integer values are pixel centres
(OpenCV's convention, which is what CameraInfo's K means). Depth images are registered to the RGB image and hold the
z coordinate in the optical frame in mm (Kinect style; 0 = no reading), not the range along the ray.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..constants import CONVERSION_FILE
from ..dataset_io.reading import read_meta_json
from ..geometry import matrix_from_pose_xyzw, pose_xyzw_from_matrix, quat_normalize
from .errors import PerceptionError

MM_PER_M = 1000.0


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics K (3x3), distortion D (OpenCV order), image size, and `world_from_camera` (4x4, the optical
    frame's pose in `parent`)."""

    K: np.ndarray
    D: np.ndarray
    width: int
    height: int
    world_from_camera: np.ndarray
    frame_id: str = ""
    parent: str = "world"
    name: str = ""
    distortion_model: str = "plumb_bob"
    _has_distortion: bool = field(default=False, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "K", np.asarray(self.K, dtype=float).reshape(3, 3))
        object.__setattr__(self, "D", np.asarray(self.D, dtype=float).reshape(-1))
        object.__setattr__(self, "world_from_camera", np.asarray(self.world_from_camera, dtype=float).reshape(4, 4))
        object.__setattr__(self, "_has_distortion", bool(self.D.size and np.any(self.D != 0)))

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_conversion(cls, dataset_root: str | Path, camera: str | None = None) -> CameraModel:
        """The camera `camera` (default: the only one) of a converted dataset, from its `meta/conversion.json`."""
        path = Path(dataset_root) / CONVERSION_FILE
        conversion = read_meta_json(dataset_root, CONVERSION_FILE, required=False)
        if conversion is None:
            raise PerceptionError(f"{path}: missing, so the camera has no intrinsics or extrinsics: convert the bag "
                                  "with `oneshot convert` (it writes them from CameraInfo and /tf_static)")
        cameras = conversion.get("cameras") or {}
        if not cameras:
            raise PerceptionError(f"{path}: no camera intrinsics (no 'cameras' entry): the recipe needs a camera "
                                  "with an `info:` CameraInfo topic")
        if camera is None:
            if len(cameras) > 1:
                raise PerceptionError(f"{path}: several cameras ({', '.join(sorted(cameras))}): say which one")
            camera = next(iter(cameras))
        if camera not in cameras:
            raise PerceptionError(f"{path}: no intrinsics for camera {camera!r} (it has: {', '.join(sorted(cameras))})")
        return cls.from_dict(cameras[camera], name=camera, source=str(path))

    @classmethod
    def from_dict(cls, info: dict[str, Any], *, name: str = "", source: str = "camera") -> CameraModel:
        """From a conversion.json camera entry: K, D, width, height, frame_id and extrinsics."""
        K = info.get("K")
        if K is None or np.asarray(K, dtype=float).size != 9:
            raise PerceptionError(f"{source}: camera {name!r} has no 3x3 intrinsic matrix K")
        K = np.asarray(K, dtype=float).reshape(3, 3)
        if not (K[0, 0] > 0 and K[1, 1] > 0):
            raise PerceptionError(f"{source}: camera {name!r} has focal lengths {K[0, 0]}, {K[1, 1]}: the CameraInfo "
                                  "is not calibrated")
        ext = info.get("extrinsics")
        if not ext or "pose_xyz_qxyzw" not in ext:
            raise PerceptionError(f"{source}: camera {name!r} has no extrinsics (its optical frame "
                                  f"{info.get('frame_id', '?')!r} was not in /tf_static under a world frame): record "
                                  "the camera's calibrated pose as a static transform")
        pose = np.asarray(ext["pose_xyz_qxyzw"], dtype=float).reshape(-1)
        quat = quat_normalize(pose[3:7]) if pose.size == 7 and np.all(np.isfinite(pose)) else None
        if quat is None:
            raise PerceptionError(f"{source}: camera {name!r} extrinsics pose_xyz_qxyzw {pose.tolist()} is not "
                                  "[x, y, z, qx, qy, qz, qw] with a rotation quaternion")
        world_from_camera = matrix_from_pose_xyzw(np.concatenate([pose[:3], quat]))
        return cls(K=K, D=np.asarray(info.get("D") or [], dtype=float), width=int(info.get("width", 0)),
                   height=int(info.get("height", 0)), world_from_camera=world_from_camera,
                   frame_id=str(info.get("frame_id", "")), parent=str(ext.get("parent", "world")), name=name,
                   distortion_model=str(info.get("distortion_model", "plumb_bob")))

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "width": self.width, "height": self.height, "K": self.K.tolist(),
                "D": self.D.tolist(), "distortion_model": self.distortion_model, "frame_id": self.frame_id,
                "extrinsics": {"parent": self.parent, "child": self.frame_id,
                               "pose_xyz_qxyzw": pose_xyzw_from_matrix(self.world_from_camera).tolist()}}

    # ------------------------------------------------------------------ geometry
    @property
    def dist_coeffs(self) -> np.ndarray:
        """D as OpenCV wants it (zeros when the camera has none)."""
        return self.D if self.D.size else np.zeros(5)

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """(N, 2) pixels of (N, 3) points in the optical frame (distortion applied)."""
        import cv2

        pts = np.asarray(points_cam, dtype=float).reshape(-1, 3)
        if not self._has_distortion:
            uvw = pts @ self.K.T
            return uvw[:, :2] / uvw[:, 2:3]
        uv, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), self.K, self.dist_coeffs)
        return uv.reshape(-1, 2)

    def undistort(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) normalized image coordinates (x/z, y/z) of (N, 2) pixels."""
        import cv2

        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        if not self._has_distortion:
            h = np.column_stack([uv, np.ones(len(uv))]) @ np.linalg.inv(self.K).T
            return h[:, :2] / h[:, 2:3]
        return cv2.undistortPoints(uv.reshape(-1, 1, 2), self.K, self.dist_coeffs).reshape(-1, 2)

    def pixel_to_ray(self, uv: np.ndarray) -> np.ndarray:
        """(N, 3) unit rays in the optical frame through (N, 2) pixels."""
        xy = self.undistort(uv)
        rays = np.column_stack([xy, np.ones(len(xy))])
        return rays / np.linalg.norm(rays, axis=1, keepdims=True)

    def backproject(self, uv: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        """(N, 3) points in the optical frame of (N, 2) pixels at z-depths `depth_m` (N,) in m."""
        xy = self.undistort(uv)
        z = np.asarray(depth_m, dtype=float).reshape(-1)
        return np.column_stack([xy * z[:, None], z])

    def depth_points(self, depth_mm: np.ndarray, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Back-project a depth image (H, W) in mm: ((N, 3) points in the optical frame in m, (N, 2) pixels) of
        the valid (non-zero) pixels, optionally only where `mask` is true."""
        depth_mm = np.asarray(depth_mm)
        valid = depth_mm > 0
        if mask is not None:
            valid &= mask
        v, u = np.nonzero(valid)
        uv = np.column_stack([u, v]).astype(float)
        return self.backproject(uv, depth_mm[v, u] / MM_PER_M), uv

    def camera_to_world(self, points_cam: np.ndarray) -> np.ndarray:
        pts = np.asarray(points_cam, dtype=float).reshape(-1, 3)
        return pts @ self.world_from_camera[:3, :3].T + self.world_from_camera[:3, 3]

    def world_to_camera(self, points_world: np.ndarray) -> np.ndarray:
        pts = np.asarray(points_world, dtype=float).reshape(-1, 3)
        return (pts - self.world_from_camera[:3, 3]) @ self.world_from_camera[:3, :3]
