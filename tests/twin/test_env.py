"""The gymnasium env: spaces, named vectors, a commanded reach converging, determinism, gym registration, truncation
by gymnasium's TimeLimit (final_info as lerobot-eval reads it), and no environment variable set on import."""

import numpy as np
import pytest

from oneshot_lerobot.twin.env import (
    ACTION_NAMES,
    GYM_ID,
    STATE_NAMES,
    action_from_pose,
    make_env,
    register_gym,
)
from tests.conftest import small_config


@pytest.fixture
def env():
    e = make_env(small_config(n_balls=20), obs_type="pixels_agent_pos", max_episode_steps=40)
    yield e
    e.close()


def test_spaces_and_observation(env):
    obs, info = env.reset(seed=0)
    assert env.action_space.shape == (len(ACTION_NAMES),) == (13,)
    assert obs["agent_pos"].shape == (len(STATE_NAMES),) and obs["agent_pos"].dtype == np.float32
    assert obs["pixels"]["kinect"].shape == (120, 160, 3)
    assert obs["depth"]["kinect"].dtype == np.uint16
    assert env.observation_space.contains(obs)
    gt = info["ground_truth"]
    assert set(gt["mass"]) == {"source", "target", "scoop", "spilled", "in_flight"}
    assert "ground_truth" not in obs  # never an input


def test_kinematic_reach_converges(env):
    obs, _ = env.reset(seed=1)
    pos, quat = env.sim.tcp_pose()
    goal = pos + np.array([0.06, -0.04, -0.03])
    for _ in range(30):  # 1 s
        obs, *_ = env.step(action_from_pose(goal, quat))
    reached, _ = env.sim.tcp_pose()
    assert np.linalg.norm(reached - goal) < 0.004
    assert np.allclose(obs["agent_pos"][7:10], reached, atol=1e-6)


def test_truncation_reports_final_info(env):
    env.reset(seed=2)
    pos, quat = env.sim.tcp_pose()
    for i in range(40):
        _, _, terminated, truncated, info = env.step(action_from_pose(pos, quat))
    assert truncated and not terminated
    assert info["final_info"]["is_success"] is False  # nothing was transferred


def test_same_seed_same_episode():
    runs = []
    for _ in range(2):
        e = make_env(small_config(n_balls=20), obs_type="state", container_shift=0.03)
        e.reset(seed=4)
        pos, quat = e.sim.tcp_pose()
        for _ in range(10):
            obs, *_ = e.step(action_from_pose(pos + [0.03, 0, -0.02], quat))
        runs.append((obs["agent_pos"].copy(), e.sim.cfg.source.position))
    assert np.array_equal(runs[0][0], runs[1][0]) and runs[0][1] == runs[1][1]


def test_registered_with_gymnasium():
    import gymnasium as gym

    register_gym()
    e = gym.make(GYM_ID, cfg=small_config(n_balls=10), obs_type="state")
    obs, _ = e.reset(seed=0)
    assert obs["agent_pos"].shape == (20,)
    e.close()


def test_out_of_range_settings_refused():
    with pytest.raises(ValueError, match="container_shift"):
        make_env(small_config(n_balls=10), container_shift=0.5)
    with pytest.raises(ValueError, match="obs_type"):
        make_env(small_config(n_balls=10), obs_type="video")


def test_env_is_a_plain_class_registered_by_entry_point():
    import gymnasium as gym

    from oneshot_lerobot.twin import env as env_module

    register_gym()
    assert env_module.ScoopingEnv.__module__ == "oneshot_lerobot.twin.env"
    assert issubclass(env_module.ScoopingEnv, gym.Env)
    spec = gym.spec(GYM_ID)
    assert spec.entry_point == "oneshot_lerobot.twin.env:ScoopingEnv" and spec.max_episode_steps >= 1


def test_the_env_itself_never_truncates():
    """Truncation is gymnasium's TimeLimit's: the bare env runs past any limit."""
    from oneshot_lerobot.twin.env import ScoopingEnv

    e = ScoopingEnv(small_config(n_balls=10), obs_type="state")
    try:
        e.reset(seed=0)
        pos, quat = e.sim.tcp_pose()
        flags = [e.step(action_from_pose(pos, quat))[2:4] for _ in range(4)]
        assert flags == [(False, False)] * 4
    finally:
        e.close()


def test_vector_env_reports_final_info_at_the_time_limit():
    """What lerobot-eval runs: gym.make's TimeLimit in a SyncVectorEnv with same-step autoreset; success arrives in
    info["final_info"]["is_success"] at the truncated step."""
    import gymnasium as gym

    register_gym()
    vec = gym.vector.SyncVectorEnv(
        [lambda: gym.make(GYM_ID, cfg=small_config(n_balls=10), obs_type="state", max_episode_steps=3)],
        autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    try:
        assert vec.call("_max_episode_steps")[0] == 3
        vec.reset(seed=0)
        pos, quat = vec.envs[0].unwrapped.sim.tcp_pose()
        action = action_from_pose(pos, quat)[None]
        for step in range(3):
            _, _, terminated, truncated, info = vec.step(action)
            assert ("final_info" in info) == (step == 2)
        assert truncated[0] and not terminated[0]
        assert info["final_info"]["is_success"].tolist() == [False]
    finally:
        vec.close()


def test_make_env_passes_attributes_through(env):
    assert env.sim is env.unwrapped.sim and env.camera_every == 1
    assert env.get_wrapper_attr("_max_episode_steps") == 40


def test_importing_the_twin_sets_no_environment_variable():
    import os
    import subprocess
    import sys

    from tests.conftest import REPO_ROOT

    code = ("import os; before = dict(os.environ); import oneshot_lerobot.twin.env, oneshot_lerobot.twin.recorder, "
            "oneshot_lerobot.twin.sim, oneshot_lerobot.twin.object_database; "
            "print(sorted(set(os.environ.items()) ^ set(before.items())))")
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO_ROOT, env=env,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip().splitlines()[-1] == "[]"


def test_rendering_without_a_backend_says_what_to_set():
    """No MUJOCO_GL and no display: one line that says to set MUJOCO_GL before mujoco is imported."""
    import os
    import subprocess
    import sys

    from tests.conftest import REPO_ROOT

    code = ("from oneshot_lerobot.twin.config import TwinConfig\n"  # not tests.conftest: it sets MUJOCO_GL
            "from oneshot_lerobot.twin.rendering import RenderingUnavailable\n"
            "from oneshot_lerobot.twin.sim import TwinSim\n"
            "sim = TwinSim(TwinConfig(n_balls=1))\n"
            "try:\n    sim.render_rgb()\nexcept RenderingUnavailable as exc:\n    print('REFUSED', exc)\n")
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY")}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO_ROOT, env=env,
                          timeout=300)
    line = proc.stdout.strip().splitlines()[-1]
    assert line.startswith("REFUSED MUJOCO_GL is unset") and "MUJOCO_GL=egl" in line and "before" in line, proc.stderr
