"""Camera model: conversion.json in, pixel <-> ray and depth back-projection consistent, clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from oneshot_lerobot.geometry import matrix_from_pose_xyzw, pose_xyzw_from_matrix
from oneshot_lerobot.perception.camera import CameraModel
from oneshot_lerobot.perception.errors import PerceptionError

INFO = {
    "width": 640, "height": 480,
    "K": [[525.0, 0.0, 319.5], [0.0, 525.0, 239.5], [0.0, 0.0, 1.0]],
    "D": [0.0, 0.0, 0.0, 0.0, 0.0], "distortion_model": "plumb_bob", "frame_id": "camera_rgb_optical_frame",
    "extrinsics": {"parent": "world", "child": "camera_rgb_optical_frame",
                   "pose_xyz_qxyzw": [0.0, -0.42, 0.78, 0.9720641601285219, 0.0, 0.0, -0.23471529262839155]},
}


def _write(tmp_path, cameras):
    (tmp_path / "meta").mkdir(parents=True, exist_ok=True)
    (tmp_path / "meta" / "conversion.json").write_text(json.dumps({"cameras": cameras}))
    return tmp_path


def test_from_conversion_and_round_trips(tmp_path):
    cam = CameraModel.from_conversion(_write(tmp_path, {"kinect": INFO}))
    assert cam.name == "kinect" and (cam.width, cam.height) == (640, 480) and cam.parent == "world"
    pose = pose_xyzw_from_matrix(cam.world_from_camera)
    expected = np.array(INFO["extrinsics"]["pose_xyz_qxyzw"])
    np.testing.assert_allclose(pose[:3], expected[:3], atol=1e-12)
    np.testing.assert_allclose(pose[3:], -expected[3:], atol=1e-12)  # the same rotation, written with w >= 0
    again = CameraModel.from_dict(cam.to_dict(), name="kinect")
    np.testing.assert_allclose(again.world_from_camera, cam.world_from_camera, atol=1e-12)
    np.testing.assert_allclose(again.K, cam.K)
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-0.3, 0.3, 50), rng.uniform(-0.2, 0.2, 50), rng.uniform(0.5, 2.0, 50)])
    uv = cam.project(pts)
    np.testing.assert_allclose(cam.backproject(uv, pts[:, 2]), pts, atol=1e-9)
    rays = cam.pixel_to_ray(uv)
    np.testing.assert_allclose(rays, pts / np.linalg.norm(pts, axis=1, keepdims=True), atol=1e-9)
    np.testing.assert_allclose(cam.world_to_camera(cam.camera_to_world(pts)), pts, atol=1e-12)
    # the principal point is the image centre of a 640x480 pinhole: its ray is the optical axis
    np.testing.assert_allclose(cam.pixel_to_ray([[319.5, 239.5]]), [[0.0, 0.0, 1.0]], atol=1e-12)


def test_distortion_round_trip():
    info = dict(INFO, D=[0.08, -0.12, 0.001, -0.0005, 0.02])
    cam = CameraModel.from_dict(info)
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-0.2, 0.2, 30), rng.uniform(-0.15, 0.15, 30), rng.uniform(0.6, 1.2, 30)])
    uv = cam.project(pts)
    assert np.abs(uv - CameraModel.from_dict(INFO).project(pts)).max() > 0.5  # the distortion does something
    np.testing.assert_allclose(cam.backproject(uv, pts[:, 2]), pts, atol=1e-6)


def test_depth_points():
    cam = CameraModel.from_dict(INFO)
    depth = np.zeros((480, 640), np.uint16)
    depth[100:110, 200:220] = 800  # a fronto-parallel patch 0.8 m away
    depth[105, 205] = 0  # a hole: no reading
    mask = np.zeros_like(depth, bool)
    mask[100:105, :] = True
    pts, uv = cam.depth_points(depth, mask)
    assert len(pts) == 5 * 20  # rows 100-104 of the patch; the hole is on row 105
    assert np.all(pts[:, 2] == pytest.approx(0.8))
    np.testing.assert_allclose(cam.project(pts), uv, atol=1e-9)
    all_pts, _ = cam.depth_points(depth)
    assert len(all_pts) == 10 * 20 - 1


def test_pose_matrix_round_trip():
    pose = np.array([0.1, -0.2, 0.3, 0.2, -0.3, 0.1, 0.9])
    pose[3:] /= np.linalg.norm(pose[3:])
    np.testing.assert_allclose(pose_xyzw_from_matrix(matrix_from_pose_xyzw(pose)), pose, atol=1e-12)


@pytest.mark.parametrize("cameras, needle", [
    ({}, "no camera intrinsics"),
    ({"kinect": {k: v for k, v in INFO.items() if k != "extrinsics"}}, "camera 'kinect' has no extrinsics"),
    ({"kinect": {k: v for k, v in INFO.items() if k != "K"}}, "camera 'kinect' has no 3x3 intrinsic matrix K"),
    ({"kinect": dict(INFO, K=[[0, 0, 0], [0, 0, 0], [0, 0, 1]])}, "is not calibrated"),
    ({"a": INFO, "b": INFO}, "several cameras (a, b): say which one"),
])
def test_conversion_errors(tmp_path, cameras, needle):
    with pytest.raises(PerceptionError) as info:
        CameraModel.from_conversion(_write(tmp_path, cameras))
    assert needle in str(info.value) and "\n" not in str(info.value)


def test_missing_conversion_file(tmp_path):
    with pytest.raises(PerceptionError, match="conversion.json: missing"):
        CameraModel.from_conversion(tmp_path)
    with pytest.raises(PerceptionError, match="no intrinsics for camera 'wrist'"):
        CameraModel.from_conversion(_write(tmp_path, {"kinect": INFO}), "wrist")
