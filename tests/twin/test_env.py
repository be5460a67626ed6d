"""The gymnasium env: spaces, named vectors, a commanded reach converging, determinism, gym registration."""

import numpy as np
import pytest

from oneshot_lerobot.twin.env import ACTION_NAMES, GYM_ID, STATE_NAMES, action_from_pose, make_env, register_gym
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
