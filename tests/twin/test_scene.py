"""The scene builds for several configs, has what the rest of the twin relies on, and shows its markers."""

import numpy as np
import pytest

from oneshot_lerobot.twin.markers import SCOOP_MARKER_ID, SOURCE_MARKER_ID, TARGET_MARKER_ID
from oneshot_lerobot.twin.scene import build_model
from tests.conftest import small_config


@pytest.mark.parametrize(
    "changes",
    [
        {},
        {"operator": "robot"},
        {"n_balls": 10, "ball_radius": 0.004},
        {"n_balls": 60, "ball_radius": 0.006},
        {"markers": False, "render_quality": "fine"},
    ],
)
def test_scene_builds(changes):
    import mujoco

    cfg = small_config(**changes)
    model, index = build_model(cfg)
    assert index.n_balls == cfg.n_balls
    assert model.opt.timestep == pytest.approx(cfg.physics.timestep)
    assert model.opt.solver == mujoco.mjtSolver.mjSOL_CG
    assert model.vis.quality.shadowsize == 0
    # every ball is a steel sphere of the configured size
    radii = model.geom_size[index.ball_geoms, 0]
    np.testing.assert_allclose(radii, cfg.ball_radius)
    ball_masses = model.body_mass[index.ball_body0 : index.ball_body0 + cfg.n_balls]
    np.testing.assert_allclose(ball_masses, cfg.ball_mass, rtol=1e-9)
    # the scoop weighs what the config says, wherever it hangs
    assert model.body_subtreemass[index.scoop_body] == pytest.approx(cfg.scoop.mass, rel=0.05)
    if cfg.operator == "robot":
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(7)]
        assert names == ["s0", "s1", "e0", "e1", "w0", "w1", "w2"]
        # Baxter's published limits, in radians, and its effort limits on the motors
        assert model.jnt_range[1].tolist() == pytest.approx([-2.147, 1.047])
        assert model.actuator_ctrlrange[index.arm_actuators][:, 1].tolist() == [50, 100, 50, 50, 15, 15, 15]
    else:
        assert len(index.hand_actuators) == 6


def test_camera_sees_every_marker():
    """Perception will find the scoop and both containers by their ArUco markers: they must be detectable."""
    import cv2

    from oneshot_lerobot.twin.config import CameraConfig
    from oneshot_lerobot.twin.sim import TwinSim

    sim = TwinSim(small_config(n_balls=10).replace(camera=CameraConfig()))  # full 640x480 Kinect resolution
    sim.data.qpos[sim.index.hand_qpos] = [0.0, 0.0, 0.2, 0.0, 0.0, 0.0]
    import mujoco

    mujoco.mj_forward(sim.model, sim.data)
    rgb, depth = sim.render_rgbd()
    assert rgb.shape == (480, 640, 3) and rgb.dtype == np.uint8
    assert depth.shape == (480, 640) and depth.dtype == np.uint16
    detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50))
    _, ids, _ = detector.detectMarkers(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))
    assert ids is not None
    assert {SCOOP_MARKER_ID, SOURCE_MARKER_ID, TARGET_MARKER_ID} <= set(ids.ravel().tolist())
    # depth is in mm and the table is roughly camera-height away
    centre = depth[240, 320]
    assert 500 < centre < 1200
    sim.close()


def test_depth_matches_geometry(small_cfg):
    """A pixel that looks at the bare table reads the camera's z-distance to the table plane in mm."""
    from oneshot_lerobot.twin.sim import TwinSim

    sim = TwinSim(small_cfg)
    import mujoco

    sim.data.qpos[sim.index.hand_qpos] = [0.3, 0.4, 0.4, 0.0, 0.0, 0.0]  # hand out of the way
    mujoco.mj_forward(sim.model, sim.data)
    _, depth = sim.render_rgbd()
    cam = small_cfg.camera
    pos, quat = sim.camera_pose()
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, quat)
    rot = rot.reshape(3, 3)
    # pixel in the bottom middle sees the table in front of both containers
    u, v = cam.width // 2, cam.height - 5
    ray_cam = np.array([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, 1.0])
    ray_world = rot @ ray_cam
    z_depth = -pos[2] / ray_world[2]  # camera-frame z at which the ray meets the table top (z = 0)
    assert abs(int(depth[v, u]) - z_depth * 1000.0) <= 3
    sim.close()


def test_another_arm_can_be_swapped_in():
    """A user's MJCF arm (joints s0..w2 with torque motors, unnamed) holds the scoop at its end-effector site, and
    the impedance loop drives it with the limits its file declares."""
    import mujoco

    from oneshot_lerobot.twin.robot import ArmDriver
    from oneshot_lerobot.twin.sim import TwinSim
    from tests.conftest import REPO_ROOT

    arm_xml = REPO_ROOT / "tests" / "twin" / "assets" / "user_arm.xml"
    cfg = small_config(operator="robot", n_balls=5, arm_mjcf=str(arm_xml), arm_ee_site="tool_flange")
    sim = TwinSim(cfg)
    ix = sim.index
    assert sim.model.body_parentid[ix.scoop_body] == mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_BODY, "l7")
    arm = ArmDriver(sim)
    assert arm.effort.tolist() == [50, 100, 50, 50, 15, 15, 15]
    assert arm.upper[1] == 2.0  # the user's range, not Baxter's
    sim.data.qpos[ix.arm_qpos] = [0.2, 0.6, 0.0, 0.9, 0.0, 0.3, 0.0]
    mujoco.mj_forward(sim.model, sim.data)
    pos, quat = sim.tcp_pose()
    arm.plan_start(pos, quat)
    arm.command(pos + [0.0, 0.03, -0.02], quat)
    for _ in range(750):  # 1.5 s
        arm.physics_step()
        mujoco.mj_step(sim.model, sim.data)
    reached, _ = sim.tcp_pose()
    assert np.linalg.norm(reached - (pos + [0.0, 0.03, -0.02])) < 0.005


def test_arm_without_the_named_joints_is_refused(tmp_path):
    from oneshot_lerobot.twin.scene import build_model
    from tests.conftest import REPO_ROOT

    text = (REPO_ROOT / "tests" / "twin" / "assets" / "user_arm.xml").read_text().replace('"w2"', '"wrist_roll"')
    bad = tmp_path / "arm.xml"
    bad.write_text(text)
    with pytest.raises(ValueError, match="no joints named"):
        build_model(small_config(operator="robot", n_balls=5, arm_mjcf=str(bad), arm_ee_site="tool_flange"))
