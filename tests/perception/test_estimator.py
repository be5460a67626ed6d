"""Per-frame marker poses on rendered twin frames with known poses: the scoop TCP and the containers within 1 cm and
5 deg (much closer with depth), and the texture convention the database assumes is what the renderer shows."""

from __future__ import annotations

import numpy as np
import pytest

from oneshot_lerobot.geometry import matrix_from_pose_xyzw, rotation_angle
from oneshot_lerobot.perception.camera import CameraModel
from oneshot_lerobot.perception.estimator import MarkerPoseEstimator
from oneshot_lerobot.twin.object_database import twin_objects
from tests.perception.conftest import full_camera_config


def _angle_deg(q_a, q_b):
    """deg between quaternions of the same order (the poses' x y z w)."""
    return np.degrees(rotation_angle(q_a, q_b))

# hand qpos: TCP x y z (m), yaw pitch roll (rad): carrying, tilted, turned, nose-down, turned 90 deg, pouring (the
# handle's marker 0 turns away, the flag's marker 3 behind the bowl faces the camera), and out of the picture
HAND_POSES = [
    (-0.05, 0.00, 0.20, 0.0, 0.0, 0.0),
    (0.00, 0.05, 0.18, 0.6, -0.2, 0.0),
    (0.05, -0.05, 0.20, -0.8, 0.3, 0.2),
    (0.02, 0.10, 0.15, 0.0, 0.45, 0.0),
    (0.00, -0.02, 0.22, 1.57, 0.0, 0.0),
    (0.00, 0.00, 0.20, 0.0, 1.0, 0.0),
]
OUT_OF_VIEW = (-0.9, 0.0, 0.2, 0.0, 0.0, 0.0)


def _xyzw(q_wxyz):
    return np.array([q_wxyz[1], q_wxyz[2], q_wxyz[3], q_wxyz[0]])


@pytest.fixture(scope="module")
def rendered():
    """[(hand pose, rgb, depth, {object: true world pose [x y z qx qy qz qw]})], the camera model, the database."""
    import mujoco

    from oneshot_lerobot.twin.sim import TwinSim

    cfg = full_camera_config()
    sim = TwinSim(cfg)
    try:
        sim.reset(0)
        ix = sim.index
        cam_pos, cam_quat = sim.camera_pose()
        camera = CameraModel(K=cfg.camera.intrinsics(), D=np.zeros(5), width=cfg.camera.width,
                             height=cfg.camera.height,
                             world_from_camera=matrix_from_pose_xyzw(np.concatenate([cam_pos, _xyzw(cam_quat)])))
        frames = []
        for hand in HAND_POSES + [OUT_OF_VIEW]:
            sim.data.qpos[ix.hand_qpos] = hand
            mujoco.mj_forward(sim.model, sim.data)
            rgb, depth = sim.render_rgbd()
            truth = {}
            p, q = sim.tcp_pose()
            truth["scoop"] = np.concatenate([p, _xyzw(q)])
            for name, body in (("source", ix.source_body), ("target", ix.target_body)):
                p, q = sim.body_pose(body)
                truth[name] = np.concatenate([p, _xyzw(q)])
            frames.append((hand, rgb, depth, truth))
    finally:
        sim.close()
    return frames, camera, twin_objects(cfg)


def _errors(obs, truth):
    return (float(np.linalg.norm(obs.pose[:3] - truth[:3])) * 1000.0,
            float(_angle_deg(obs.pose[3:], truth[3:])))


def test_poses_from_rgbd(rendered):
    frames, camera, db = rendered
    est = MarkerPoseEstimator(db, camera)
    for hand, rgb, depth, truth in frames[:-1]:
        seen = est.estimate(rgb, depth)
        assert set(seen) == {"scoop", "source", "target"}, f"hand at {hand}: saw only {sorted(seen)}"
        for oid, obs in seen.items():
            pos_mm, rot_deg = _errors(obs, truth[oid])
            assert pos_mm < 10.0 and rot_deg < 5.0, f"{oid}, hand at {hand}: {pos_mm:.1f} mm, {rot_deg:.1f} deg"
            # depth refinement does much better than the goal
            assert pos_mm < 4.0 and rot_deg < 2.0, f"{oid}, hand at {hand}: {pos_mm:.1f} mm, {rot_deg:.1f} deg"
            assert obs.depth_used and obs.depth_points > 50
            assert 0.3 < obs.confidence <= 1.0
            assert obs.reprojection_px < 1.5


def test_pnp_without_depth(rendered):
    frames, camera, db = rendered
    with_depth = MarkerPoseEstimator(db, camera)
    pnp = MarkerPoseEstimator(db, camera, use_depth=False)
    pnp_err, depth_err = [], []
    for hand, rgb, depth, truth in frames[:-1]:
        seen = pnp.estimate(rgb)
        full = with_depth.estimate(rgb, depth)
        for oid, obs in seen.items():
            pos_mm, rot_deg = _errors(obs, truth[oid])
            assert not obs.depth_used
            assert obs.confidence < full[oid].confidence  # less sure without depth, and says so
            # a 13-30 px marker's range and tilt are what PnP alone gets worst; a TCP 11 cm away amplifies the tilt
            limit = (80.0, 10.0) if oid == "scoop" else (20.0, 5.0)
            assert pos_mm < limit[0] and rot_deg < limit[1], f"{oid}, hand at {hand}: {pos_mm:.1f} mm, {rot_deg:.1f} deg"
            pnp_err.append(pos_mm)
            depth_err.append(_errors(full[oid], truth[oid])[0])
    assert np.median(depth_err) < 0.5 * np.median(pnp_err)


def test_object_out_of_view_is_absent(rendered):
    frames, camera, db = rendered
    _, rgb, depth, truth = frames[-1]
    seen = MarkerPoseEstimator(db, camera).estimate(rgb, depth)
    assert "scoop" not in seen and {"source", "target"} <= set(seen)


def test_texture_convention(rendered):
    """The renderer prints each marker with its image x along the plate's x and its top towards +y: detected corner
    k (ArUco order: top left, top right, bottom right, bottom left) is the database's corner k."""
    frames, camera, db = rendered
    est = MarkerPoseEstimator(db, camera)
    table = db.marker_table()
    checked, count = set(), 0
    for hand, rgb, _, truth in frames[:-1]:
        for det in est.detect(rgb):
            obj, marker = table[det.marker_id]
            T = matrix_from_pose_xyzw(truth[obj.id]) @ marker.object_from_marker()
            corners_world = marker.corners() @ T[:3, :3].T + T[:3, 3]
            expected = camera.project(camera.world_to_camera(corners_world))
            gap = np.linalg.norm(det.corners - expected, axis=1)
            assert gap.max() < 2.0, f"marker {det.marker_id}, hand at {hand}: corners off by {gap.round(2)} px"
            # any other corner order (a rotated or mirrored print) would be off by about a side length
            for shift in (1, 2, 3):
                assert np.linalg.norm(np.roll(det.corners, shift, axis=0) - expected, axis=1).max() > 5.0
            checked.add(det.marker_id)
            count += 1
    assert count >= 3 * len(HAND_POSES) and checked == set(table)


def test_unknown_markers_are_ignored(rendered):
    frames, camera, db = rendered
    only_target = db.select(["target"])
    _, rgb, depth, _ = frames[0]
    est = MarkerPoseEstimator(only_target, camera)
    assert {0, 1, 2} <= {d.marker_id for d in est.detect(rgb)}
    assert set(est.estimate(rgb, depth)) == {"target"}
