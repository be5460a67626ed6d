"""The skills' control laws on a small twin: a kinematic reach converges, a force skill holds a commanded contact
force, re-targeting moves the motion with the object, and goal conditions and timeouts say which ended a skill."""

from __future__ import annotations

import math

import numpy as np
import pytest

from oneshot_lerobot.skills.spec import SkillSpec
from tests.conftest import REPO_ROOT

OBJECTS = REPO_ROOT / "datasets" / "objects" / "twin_cell.yaml"


def camera_dict(sim) -> dict:
    """The twin camera as `camera.json` holds it (what `oneshot learn` writes from the dataset)."""
    cam = sim.cfg.camera
    pos, quat = sim.camera_pose()
    return {"name": "kinect", "width": cam.width, "height": cam.height, "K": cam.intrinsics().tolist(), "D": [],
            "frame_id": "kinect_rgb_optical_frame",
            "extrinsics": {"parent": "world", "pose_xyz_qxyzw": [*pos, quat[1], quat[2], quat[3], quat[0]]}}


def xyzw(pos, quat_wxyz) -> list[float]:
    return [*pos, quat_wxyz[1], quat_wxyz[2], quat_wxyz[3], quat_wxyz[0]]


@pytest.fixture
def arm_env():
    from oneshot_lerobot.twin.config import TwinConfig
    from oneshot_lerobot.twin.env import make_env

    env = make_env(TwinConfig(n_balls=10), obs_type="state", max_episode_steps=600)
    env.reset(seed=0)
    yield env
    env.close()


def context_for(env, gains=None):
    """A skill context whose world model has the containers where the env has them (no camera needed)."""
    from oneshot_lerobot.skills.library import SkillContext, SkillGains
    from oneshot_lerobot.skills.world import PayloadSensor, WorldModel

    sim = env.unwrapped.sim
    demo = {}
    for name in ("source", "target"):
        pos, quat = sim.body_pose(getattr(sim.index, f"{name}_body"))
        demo[name] = np.array([xyzw(pos, quat)] * 3)
    world = WorldModel.create(OBJECTS, camera_dict(sim), demo)
    payload = PayloadSensor(1 / 30)
    return SkillContext(world, payload, SkillGains.with_overrides(gains), 1 / 30)


def relative_path(ctx, reference: str, world_points: list[tuple[np.ndarray, np.ndarray]], n: int) -> list[list[float]]:
    """A min-jerk path through world poses, expressed in the reference object's frame (as a skill sequence stores X_i)."""
    from oneshot_lerobot.geometry import min_jerk, quat_conj, quat_mul, slerp

    origin, rot = ctx.world.frame(reference)
    ref_q = ctx.world.objects[reference].pose[3:]
    out = []
    for (p0, q0), (p1, q1) in zip(world_points[:-1], world_points[1:]):
        for k in range(n):
            s = min_jerk(k / (n - 1))
            p = p0 + s * (p1 - p0)
            q = slerp(q0, q1, s)
            out.append(xyzw(rot.T @ (p - origin), quat_mul(quat_conj(ref_q), q)))
    return out


def tare(env, ctx, steps: int = 5) -> np.ndarray:
    from oneshot_lerobot.skills.world import RobotState

    obs = None
    pos, quat = env.unwrapped.sim.tcp_pose()
    for _ in range(steps):
        obs, *_ = env.step(np.concatenate([pos, quat, np.zeros(6)]).astype(np.float32))
        ctx.payload.update(RobotState.from_vector(obs["agent_pos"]))
        ctx.payload.add_tare_sample()
    ctx.payload.finish_tare()
    return obs["agent_pos"]


def run_skill(env, ctx, skill, state_vec, max_steps: int = 400):
    from oneshot_lerobot.skills.world import RobotState

    state = RobotState.from_vector(state_vec)
    skill.start(ctx, state, 0.0)
    log = []
    for _ in range(max_steps):
        pos, quat, wrench = skill.step(ctx, state)
        obs, *_ = env.step(np.concatenate([pos, quat, wrench]).astype(np.float32))
        state = RobotState.from_vector(obs["agent_pos"])
        ctx.payload.update(state)
        log.append((state, wrench, ctx.payload.contact_force.copy()))
        if skill.outcome is not None:
            break
    return log


def test_kinematic_reach_converges(arm_env):
    from oneshot_lerobot.geometry import quat_mul, rotation_error, yaw_quat
    from oneshot_lerobot.skills.library import GOAL, Approach

    env, ctx = arm_env, context_for(arm_env)
    state = tare(env, ctx)
    p0, q0 = state[7:10].astype(float), state[10:14].astype(float)
    p1 = p0 + np.array([0.08, -0.05, -0.04])
    pitch = np.array([math.cos(0.2), 0.0, math.sin(0.2), 0.0])  # 0.4 rad nose down about y
    q1 = quat_mul(quat_mul(yaw_quat(0.1), pitch), q0)
    spec = {"skill": "approach", "reference_object": "source",
            "relative_trajectory": {"values": relative_path(ctx, "source", [(p0, q0), (p1, q1)], 40)}}
    skill = Approach(SkillSpec.from_json(spec), 30.0)
    log = run_skill(env, ctx, skill, state)
    final = log[-1][0]
    assert skill.outcome == GOAL, skill.reason
    assert np.linalg.norm(final.pos - p1) < ctx.gains.POSITION_TOLERANCE
    assert np.linalg.norm(rotation_error(q1, final.quat)) < ctx.gains.ROTATION_TOLERANCE
    # it got there on the demonstrated schedule, not at the timeout
    assert len(log) / 30.0 < skill.duration + ctx.gains.SETTLE_TIMEOUT


def test_reach_to_an_unreachable_pose_times_out_and_says_so(arm_env):
    from oneshot_lerobot.skills.library import TIMEOUT, Approach

    env, ctx = arm_env, context_for(arm_env, {"SETTLE_TIMEOUT": 0.5, "MAX_POSITION_OFFSET": 0.0})
    state = tare(env, ctx)
    p0, q0 = state[7:10].astype(float), state[10:14].astype(float)
    below_table = p0 + np.array([0.0, 0.0, -p0[2] - 0.05])  # the scoop cannot go 5 cm into the table
    below_table[:2] = [0.02, 0.0]
    spec = {"skill": "approach", "reference_object": "source",
            "relative_trajectory": {"values": relative_path(ctx, "source", [(p0, q0), (below_table, q0)], 30)}}
    skill = Approach(SkillSpec.from_json(spec), 30.0)
    run_skill(env, ctx, skill, state)
    assert skill.outcome == TIMEOUT
    assert "not reached" in skill.reason and "mm" in skill.reason


def test_impedance_skill_holds_a_commanded_contact_force(arm_env):
    """Move to contact on the bare table between the containers with F_d = 8 N down, then slide along it with the
    same F_d: the wrist F/T must feel the commanded force back (eq. 3's J^T F_d at work), within 2.5 N."""
    from oneshot_lerobot.geometry import yaw_quat
    from oneshot_lerobot.skills.library import GOAL, MoveToContact, MoveWithContact

    env, ctx = arm_env, context_for(arm_env)
    sim = env.unwrapped.sim
    state = tare(env, ctx)
    q_level = yaw_quat(0.0)
    wall = sim.cfg.scoop.wall
    above = np.array([0.02, 0.0, 0.05])
    on_table = np.array([0.02, 0.0, wall])  # the scoop's floor on the table top (z = 0)
    p0, q0 = state[7:10].astype(float), state[10:14].astype(float)
    from oneshot_lerobot.skills.library import Approach

    go = Approach(SkillSpec.from_json({"skill": "approach", "reference_object": "source", "relative_trajectory": {
        "values": relative_path(ctx, "source", [(p0, q0), (above, q_level)], 45)}}), 30.0)
    log = run_skill(env, ctx, go, state)
    assert go.outcome == GOAL, go.reason
    touch = MoveToContact(SkillSpec.from_json({"skill": "move_to_contact", "reference_object": "source",
                                               "relative_trajectory": {"values": relative_path(
                               ctx, "source", [(above, q_level), (on_table + [0, 0, 0.01], q_level)], 30)}}), 30.0)
    log = run_skill(env, ctx, touch, _vec(log[-1][0]))
    assert touch.outcome == GOAL, touch.reason
    slide = MoveWithContact(SkillSpec.from_json({"skill": "move_with_contact", "reference_object": "source",
                                                 "relative_trajectory": {"values": relative_path(
                                 ctx, "source", [(on_table, q_level), (on_table + [0.03, 0, 0], q_level)], 45)}}), 30.0)
    log = run_skill(env, ctx, slide, _vec(log[-1][0]), max_steps=60)
    normal = np.array([f[2] for _, _, f in log[15:]])  # after the first half second
    assert np.all(np.array([w[2] for _, w, _ in log]) == pytest.approx(-ctx.gains.CONTACT_FORCE))
    assert abs(float(np.median(normal)) - ctx.gains.CONTACT_FORCE) < 2.5, np.round(normal, 1)


def _vec(state) -> np.ndarray:
    out = np.zeros(20)
    out[0:7], out[7:10], out[10:14], out[14:20] = state.q, state.pos, state.quat, state.wrench
    return out


def test_retargeting_moves_and_turns_the_motion_with_its_object(arm_env):
    from oneshot_lerobot.geometry import quat_mul, yaw_quat
    from oneshot_lerobot.skills.library import Approach

    ctx = context_for(arm_env)
    est = ctx.world.objects["source"]
    rel = [[0.05, 0.0, 0.1, 0, 0, 0, 1], [0.05, 0.0, 0.05, 0, 0, 0, 1]]
    skill = Approach(SkillSpec(skill="approach", reference_object="source", relative_trajectory=np.array(rel)), 30.0)
    before, _ = skill.world_path(ctx)
    est.pose = est.demo_pose.copy()
    est.pose[:2] += [0.03, -0.02]
    est.pose[3:] = quat_mul(yaw_quat(math.pi / 2), est.demo_pose[3:])
    after, quats = skill.world_path(ctx)
    centre = est.pose[:3]
    # the point 5 cm ahead of the container's centre is now 5 cm to its side (turned by 90 deg), moved with it
    assert after[0] == pytest.approx(centre + [-(before[0] - est.demo_pose[:3])[1], (before[0] - est.demo_pose[:3])[0],
                                               before[0][2] - est.demo_pose[2]], abs=1e-6)
    assert quats[0] == pytest.approx(quat_mul(yaw_quat(math.pi / 2), est.demo_pose[3:]), abs=1e-6)


def test_gains_are_named_and_unknown_ones_refused():
    from oneshot_lerobot.skills.library import SkillGains

    assert SkillGains.with_overrides({"UNSCOOP_TIME_SCALE": 2}).UNSCOOP_TIME_SCALE == 2.0
    with pytest.raises(ValueError, match="unknown skill gain 'UNSCOOP_SPEED'"):
        SkillGains.with_overrides({"UNSCOOP_SPEED": 2})


def test_every_a_priori_skill_has_a_control_law():
    from oneshot_lerobot.pik.classifier import SKILLS
    from oneshot_lerobot.skills.library import FORCE, KINEMATIC, SKILL_CLASSES

    assert set(SKILL_CLASSES) == set(SKILLS)
    assert {SKILL_CLASSES[s].kind for s in ("scoop", "unscoop", "move_to_contact", "move_with_contact")} == {FORCE}
    assert {SKILL_CLASSES[s].kind for s in ("approach", "transport", "retract", "grasp")} == {KINEMATIC}


def _debug_contact(arm_env):
    pass


@pytest.mark.parametrize("use_depth", [True, False])
def test_containers_are_found_from_rgbd_and_from_rgb_alone(use_depth):
    """Re-targeting needs the containers within a few mm: with depth (the estimator's RGB-D poses) and without
    (`lerobot-eval` passes images only: markers are cut with their known horizontal plane)."""
    from oneshot_lerobot.twin.config import TwinConfig
    from oneshot_lerobot.twin.env import make_env

    env = make_env(TwinConfig(n_balls=10), obs_type="pixels_agent_pos", container_shift=0.05)
    try:
        cfg = env.unwrapped.base_cfg
        env.reset(seed=0, options={"source_xy": cfg.source.position, "target_xy": cfg.target.position})
        base = context_for(env)  # demo poses = the containers where the config puts them, before any shift
        for seed in (0, 1):
            obs, _ = env.reset(seed=seed)
            world = base.world
            world.reset()
            world.observe(obs["pixels"]["kinect"], obs["depth"]["kinect"] if use_depth else None)
            world.commit()
            for name in ("source", "target"):
                truth = np.array(getattr(env.unwrapped.sim.cfg, name).position)
                assert world.objects[name].source == "camera"
                assert np.linalg.norm(world.objects[name].pose[:2] - truth) < 0.002, (name, seed)
    finally:
        env.close()
