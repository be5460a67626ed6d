"""The twin's EnvConfig, and `lerobot-eval` running a learned policy folder on it (the real command, a subprocess)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import REPO_ROOT
from tests.policies import learned_policy_folder

LEROBOT_EVAL = Path(sys.executable).with_name("lerobot-eval")
EVAL_STEPS = 30  # 1 s of the twin: perception and the start of the approach
EVAL_BALLS = 20


@pytest.fixture(scope="session")
def learned(tmp_path_factory) -> Path:
    return learned_policy_folder(tmp_path_factory)


def _lerobot_eval(policy: Path, out: Path, *extra: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1"}
    cmd = [str(LEROBOT_EVAL), f"--policy.path={policy}", "--env.type=oneshot_scooping",
           "--env.discover_packages_path=oneshot_lerobot", f"--env.episode_length={EVAL_STEPS}",
           f"--env.n_balls={EVAL_BALLS}", "--eval.n_episodes=1", "--eval.batch_size=1", "--policy.device=cpu",
           f"--output_dir={out}", *extra]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=REPO_ROOT, env=env, timeout=300)


@pytest.mark.parametrize("changes, fragment", [
    ({"container_shift": 0.2}, "container_shift"),
    ({"container_shift": -0.01}, "container_shift"),
    ({"episode_length": 0}, "episode_length"),
    ({"episode_length": 1801}, "episode_length"),
    ({"camera_every": 0}, "camera_every"),
    ({"camera_every": 31}, "camera_every"),
    ({"obs_type": "video"}, "obs_type"),
    ({"n_balls": 0}, "n_balls"),
    ({"source_xy": [0.03]}, "source_xy"),
    ({"target_xy": [0.0, 0.9]}, "target_xy"),
])
def test_out_of_range_settings_refused(changes, fragment):
    from oneshot_lerobot.envs import OneShotScoopingEnv

    with pytest.raises(ValueError, match=fragment):
        OneShotScoopingEnv(**changes)


def test_config_maps_the_twin_to_lerobot_features():
    from lerobot.envs.configs import EnvConfig
    from lerobot.envs.utils import env_to_policy_features

    from oneshot_lerobot.envs import OneShotScoopingEnv
    from oneshot_lerobot.twin.env import GYM_ID

    cfg = OneShotScoopingEnv()
    assert EnvConfig.get_choice_class("oneshot_scooping") is OneShotScoopingEnv
    assert cfg.type == "oneshot_scooping" and cfg.gym_id == GYM_ID and cfg.fps == 30
    shapes = {k: tuple(v.shape) for k, v in env_to_policy_features(cfg).items()}
    assert shapes == {"action": (13,), "observation.state": (20,), "observation.images.kinect": (3, 480, 640)}
    assert set(env_to_policy_features(OneShotScoopingEnv(obs_type="state"))) == {"action", "observation.state"}


def test_lerobot_make_env_passes_the_settings():
    """lerobot's make_env -> gym.make(gym_id, **gym_kwargs): every setting reaches the twin."""
    from lerobot.envs.factory import make_env

    from oneshot_lerobot.envs import OneShotScoopingEnv

    cfg = OneShotScoopingEnv(obs_type="state", episode_length=5, container_shift=0.03, camera_every=2, n_balls=10,
                             source_xy=[0.04, 0.11], target_xy=[0.0, -0.16])
    envs = make_env(cfg, n_envs=1)
    vec = envs["oneshot_scooping"][0]
    try:
        assert vec.call("_max_episode_steps")[0] == 5  # what lerobot-eval's rollout loop reads
        twin = vec.envs[0].unwrapped
        assert twin.container_shift == 0.03 and twin.base_cfg.n_balls == 10 and twin.obs_type == "state"
        assert twin.camera_every == 2
        assert twin.base_cfg.source.position == (0.04, 0.11) and twin.base_cfg.target.position == (0.0, -0.16)
        obs, _ = vec.reset(seed=0)
        assert obs["agent_pos"].shape == (1, 20)
    finally:
        vec.close()


def test_lerobot_eval_runs_the_policy(learned, tmp_path):
    out = tmp_path / "eval"
    proc = _lerobot_eval(learned, out)
    assert proc.returncode == 0, proc.stderr[-3000:]
    info = json.loads((out / "eval_info.json").read_text())
    assert isinstance(info["overall"]["pc_success"], float)
    assert info["overall"]["n_episodes"] == 1


def test_lerobot_eval_refuses_an_incomplete_folder(learned, tmp_path):
    folder = tmp_path / "policy"
    shutil.copytree(learned, folder)
    (folder / "camera.json").unlink()
    proc = _lerobot_eval(folder, tmp_path / "eval")
    assert proc.returncode != 0
    assert "PolicyFolderError" in proc.stderr and "camera.json" in proc.stderr
    assert not (tmp_path / "eval" / "eval_info.json").exists()
