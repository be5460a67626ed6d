"""Saved twin states: a settled bed restored from the per-process cache gives the same episode as one settled
afresh; a state saved mid-episode, restored as bytes into another env, continues bit for bit; the render policy
renders only on request and `render()` reuses a fresh observation frame."""

from __future__ import annotations

import numpy as np
import pytest

from oneshot_lerobot.twin.env import action_from_pose, make_env
from oneshot_lerobot.twin.state import TwinState, TwinStateError
from tests.conftest import small_config

STEPS = 12


def _script(env, seed: int, steps: int = STEPS, save_at: int | None = None):
    """Reset, then a scripted reach; every observation (state, RGB, depth), action and ground-truth mass."""
    obs, _ = env.reset(seed=seed)
    pos, quat = env.sim.tcp_pose()
    record = [(obs["agent_pos"].copy(), obs["pixels"]["kinect"].copy(), obs["depth"]["kinect"].copy())]
    saved = None
    for k in range(steps):
        if k == save_at:
            saved = env.unwrapped.get_state().to_bytes()
        action = action_from_pose(pos + [0.004 * k, 0.0, -0.003 * k], quat)
        obs, reward, *_, info = env.step(action)
        record.append((obs["agent_pos"].copy(), obs["pixels"]["kinect"].copy(), obs["depth"]["kinect"].copy(),
                       action, reward, info["ground_truth"]["mass"]))
    return record, saved


def _same(a, b) -> bool:
    return len(a) == len(b) and all(
        all(np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y for x, y in zip(ra, rb))
        for ra, rb in zip(a, b))


def test_a_restored_bed_gives_the_same_episode_as_a_fresh_one():
    cfg = small_config(n_balls=30)
    fresh = make_env(cfg, camera_every=2, container_shift=0.02, bed_cache=False)
    first = make_env(cfg, camera_every=2, container_shift=0.02)  # settles and fills the cache
    again = make_env(cfg, camera_every=2, container_shift=0.02)  # restores
    try:
        runs = [_script(env, seed=21)[0] for env in (fresh, first, again)]
        assert fresh.beds_settled == 1 and again.beds_settled == 0, "the second env settled the bed again"
        assert _same(runs[0], runs[1]) and _same(runs[0], runs[2])
        other, _ = _script(again, seed=22)  # another seed: another bed, settled (not a stale cache entry)
        assert again.beds_settled == 1 and not np.array_equal(other[0][0], runs[0][0][0])
    finally:
        for env in (fresh, first, again):
            env.close()


def test_a_saved_state_continues_bit_for_bit_in_another_env():
    cfg = small_config(n_balls=30)
    env = make_env(cfg, camera_every=3)
    other = make_env(cfg, camera_every=3)  # never reset: everything comes from the saved bytes
    try:
        full, blob = _script(env, seed=4, save_at=5)
        assert isinstance(blob, bytes)
        other.set_state(TwinState.from_bytes(blob))
        assert other._elapsed_steps == 5  # the step limit counts from the saved episode's start
        assert np.array_equal(other.unwrapped.current_observation()["agent_pos"], full[5][0])
        rest = []
        for k in range(5, STEPS):
            action = full[k + 1][3]
            obs, reward, *_, info = other.step(action)
            rest.append((obs["agent_pos"].copy(), obs["pixels"]["kinect"].copy(), obs["depth"]["kinect"].copy(),
                         action, reward, info["ground_truth"]["mass"]))
        assert _same(full[6:], rest)
    finally:
        env.close()
        other.close()


def test_a_state_of_another_scene_is_refused():
    env = make_env(small_config(n_balls=20), obs_type="state")
    other = make_env(small_config(n_balls=21), obs_type="state")
    try:
        env.reset(seed=0)
        with pytest.raises(TwinStateError, match="another scene"):
            other.unwrapped.set_state(env.unwrapped.get_state())
        with pytest.raises(TwinStateError, match="not a saved twin state"):
            TwinState.from_bytes(b"not a state")
    finally:
        env.close()
        other.close()


def test_render_on_request_renders_only_what_was_asked_for():
    env = make_env(small_config(n_balls=20), render_policy="on_request")
    try:
        sim = env.unwrapped.sim
        obs, info = env.reset(seed=1)
        assert sim.renders == 0 and not info["frame_fresh"] and not obs["pixels"]["kinect"].any()
        pos, quat = sim.tcp_pose()
        hold = action_from_pose(pos, quat)
        env.unwrapped.request_frame()
        obs, *_, info = env.step(hold)
        assert sim.renders == 1 and info["frame_fresh"] and obs["pixels"]["kinect"].any()
        seen = obs["pixels"]["kinect"].copy()
        assert np.array_equal(env.render(), seen) and sim.renders == 1  # the video reuses the fresh frame
        obs, *_, info = env.step(hold)
        assert sim.renders == 1 and not info["frame_fresh"] and np.array_equal(obs["pixels"]["kinect"], seen)
        frame = env.render()  # the state moved on: a render of its own, the pixels an RGB-D render would give
        assert sim.renders == 2 and np.array_equal(frame, sim.render_rgbd()[0])
    finally:
        env.close()
    with pytest.raises(ValueError, match="render_policy"):
        make_env(small_config(n_balls=5), render_policy="sometimes")


def test_the_default_render_policy_is_every_camera_every_steps():
    env = make_env(small_config(n_balls=20), camera_every=3)
    try:
        sim = env.unwrapped.sim
        env.reset(seed=1)
        pos, quat = sim.tcp_pose()
        fresh = [env.step(action_from_pose(pos, quat))[4]["frame_fresh"] for _ in range(6)]
        assert fresh == [False, False, True, False, False, True] and sim.renders == 3
    finally:
        env.close()
