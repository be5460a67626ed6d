"""OneShotPolicy as LeRobot sees it: folder round trip, bad folders, processors, a whole episode on the twin."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from tests.policies import learned_policy_folder

SKILL_FILES = ("skill_sequence.json", "objects.yaml", "camera.json", "tracked_poses.npz", "skill_classifier.joblib",
               "skill_classifier.txt", "learn_report.json", "timeline.png")
LEROBOT_FILES = ("config.json", "model.safetensors", "policy_preprocessor.json", "policy_postprocessor.json")
EPISODE_STEPS = 60  # 2 s: perception, then the first skill (the approach) to its end


@pytest.fixture(scope="session")
def learned(tmp_path_factory) -> Path:
    return learned_policy_folder(tmp_path_factory)


def _tree(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _copy(learned: Path, tmp_path: Path) -> Path:
    out = tmp_path / "copy"
    shutil.copytree(learned, out)
    return out


def test_learn_writes_a_lerobot_policy_folder(learned):
    for name in SKILL_FILES + LEROBOT_FILES:
        assert (learned / name).is_file(), name
    assert (learned / "tracking").is_dir()
    config = json.loads((learned / "config.json").read_text())
    assert config["type"] == "oneshot" and config["mode"] == "skills" and config["format_version"] == 1
    pre = json.loads((learned / "policy_preprocessor.json").read_text())
    names = [s.get("registry_name") for s in pre["steps"]]
    assert "device_processor" in names and "rename_observations_processor" in names  # what lerobot-eval overrides


def test_save_load_round_trip(learned, tmp_path):
    from oneshot_lerobot.policies.oneshot import OneShotPolicy

    first = OneShotPolicy.from_pretrained(learned)
    first.save_pretrained(tmp_path / "a")
    second = OneShotPolicy.from_pretrained(tmp_path / "a")
    second.save_pretrained(tmp_path / "b")
    source, a, b = _tree(learned), _tree(tmp_path / "a"), _tree(tmp_path / "b")
    assert set(source) == set(a) == set(b)
    for name in source:
        if name != "model.safetensors":  # the same tensor; the file's header may be ordered differently
            assert source[name] == a[name] == b[name], name
    assert second.skill_sequence == first.skill_sequence
    assert second.config == first.config
    assert json.loads((tmp_path / "b" / "config.json").read_text())["type"] == "oneshot"
    assert torch.equal(torch.nan_to_num(second.demo_tool_poses), torch.nan_to_num(first.demo_tool_poses))
    assert second.demo_tool_poses.shape[0] > 0 and list(second.get_optim_params()) == []


def _drop(folder: Path, name: str) -> None:
    (folder / name).unlink()


def _config_version(folder: Path, version: int) -> None:
    config = json.loads((folder / "config.json").read_text())
    config["format_version"] = version
    (folder / "config.json").write_text(json.dumps(config))


def _sequence_format(folder: Path, fmt: str) -> None:
    seq = json.loads((folder / "skill_sequence.json").read_text())
    seq["format"] = fmt
    (folder / "skill_sequence.json").write_text(json.dumps(seq))


@pytest.mark.parametrize("spoil, fragment", [
    (lambda f: _drop(f, "skill_sequence.json"), "skill_sequence.json"),
    (lambda f: _drop(f, "camera.json"), "camera.json"),
    (lambda f: _config_version(f, 2), "format_version 2"),
    (lambda f: _sequence_format(f, "oneshot-lerobot skill sequence v2"), "skill_sequence.json"),
])
def test_bad_folders_one_error(learned, tmp_path, spoil, fragment):
    from oneshot_lerobot.policies.oneshot import OneShotPolicy, PolicyFolderError

    folder = _copy(learned, tmp_path)
    spoil(folder)
    with pytest.raises(PolicyFolderError, match=fragment) as err:
        OneShotPolicy.from_pretrained(folder)
    message = str(err.value)
    assert str(folder) in message and "oneshot learn" in message and "\n" not in message


def test_not_a_folder(learned, tmp_path):
    from oneshot_lerobot.policies.oneshot import OneShotPolicy, PolicyFolderError

    with pytest.raises(PolicyFolderError, match="skill_sequence.json is not a folder"):
        OneShotPolicy.from_pretrained(learned / "skill_sequence.json")
    with pytest.raises(PolicyFolderError, match="no such local policy folder"):  # offline: not a hub repo either
        OneShotPolicy.from_pretrained("nobody/no_such_policy")
    with pytest.raises(PolicyFolderError, match="no such policy folder"):
        OneShotPolicy.from_pretrained(tmp_path / "missing" / "policy")


def test_config_checks():
    from oneshot_lerobot.policies.oneshot import OneShotConfig

    with pytest.raises(ValueError, match="mode='learned'"):
        OneShotConfig(mode="learned", device="cpu")
    cfg = OneShotConfig(mode="replay", device="cpu", skill_gains={"SPEED_SCALE": 0.8})
    cfg.validate_features()
    assert cfg.observation_delta_indices is None and cfg.action_delta_indices is None
    assert cfg.get_scheduler_preset() is None


def test_lerobot_finds_the_plugin(learned):
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    from oneshot_lerobot.policies.oneshot import OneShotPolicy

    assert get_policy_class("oneshot") is OneShotPolicy
    cfg = PreTrainedConfig.from_pretrained(learned)
    pre, post = make_pre_post_processors(cfg, pretrained_path=str(learned), preprocessor_overrides={
        "device_processor": {"device": "cpu"}, "rename_observations_processor": {"rename_map": {}}})
    fresh_pre, _ = make_pre_post_processors(cfg)  # from the config alone: the plugin's factory
    assert [type(s) for s in pre.steps] == [type(s) for s in fresh_pre.steps]
    assert post(torch.zeros(1, 13)).shape == (1, 13)


def test_packed_depth_survives_lerobot_eval_preprocessing(learned):
    """Depth packed into an RGB image goes through preprocess_observation and the saved preprocessor exactly."""
    from lerobot.envs.utils import preprocess_observation
    from lerobot.policies.factory import make_pre_post_processors

    from oneshot_lerobot.policies.oneshot import OneShotConfig
    from oneshot_lerobot.policies.oneshot.modeling_oneshot import depth_to_uint16_mm
    from oneshot_lerobot.policies.oneshot.processor_oneshot import pack_depth_rgb

    depth = np.random.default_rng(0).integers(0, 65536, (48, 64), dtype=np.uint16)
    rgb = np.zeros((48, 64, 3), np.uint8)
    obs = {"agent_pos": np.zeros(20, np.float32), "pixels": {"kinect": rgb, "kinect_depth": pack_depth_rgb(depth)}}
    pre, _ = make_pre_post_processors(OneShotConfig(device="cpu"), pretrained_path=str(learned))
    batch = pre(preprocess_observation(obs))
    assert "observation.images.kinect_depth" not in batch
    assert np.array_equal(depth_to_uint16_mm(batch["observation.depth.kinect"][0]), depth)


class _DepthSeen:
    """A stand-in runtime that looks at the camera now and keeps the depth it is given."""

    needs_image, active_skill = True, "perceive"

    def __init__(self) -> None:
        self.depth = None

    def act(self, state, rgb, depth):
        self.depth = depth
        return np.zeros(13, np.float32)


def test_packed_depth_of_a_dataset_batch_reaches_the_runtime_in_mm(learned):
    """A batch of dataset items (depth packed, float (B, 3, H, W), as LeRobotDataset returns it) and one item alone:
    the runtime gets the exact millimetres, values past int16 and 0 included."""
    from oneshot_lerobot.bags.depth import pack_depth
    from oneshot_lerobot.policies.oneshot import OneShotPolicy

    depth = np.random.default_rng(1).integers(0, 65536, (2, 48, 64), dtype=np.uint16)
    depth[:, 0, :2] = [0, 65535]
    packed = torch.stack([torch.from_numpy(pack_depth(d)).permute(2, 0, 1).float() / 255 for d in depth])
    policy = OneShotPolicy.from_pretrained(learned, config=None)
    runtimes = [_DepthSeen(), _DepthSeen()]
    policy._runtimes_for = lambda n: runtimes[:n]
    image = torch.zeros(2, 3, 48, 64)
    policy.select_action({"observation.state": torch.zeros(2, 20), "observation.images.kinect": image,
                          "observation.depth.kinect": packed})
    assert all(np.array_equal(r.depth, d) for r, d in zip(runtimes, depth))
    policy.select_action({"observation.state": torch.zeros(20), "observation.images.kinect": image[0],
                          "observation.depth.kinect": packed[1]})
    assert np.array_equal(runtimes[0].depth, depth[1])


def _quat_norms(action: np.ndarray) -> np.ndarray:
    return np.linalg.norm(action[:, 3:7], axis=1)


def test_select_action_drives_the_twin(learned):
    """A whole short episode fed as lerobot-eval feeds it; the TCP reaches where the first skill goes."""
    from lerobot.envs.utils import preprocess_observation
    from lerobot.policies.factory import make_pre_post_processors

    from oneshot_lerobot.policies.oneshot import OneShotPolicy
    from oneshot_lerobot.policies.oneshot.processor_oneshot import pack_depth_rgb
    from oneshot_lerobot.twin.config import TwinConfig
    from oneshot_lerobot.twin.env import make_env

    policy = OneShotPolicy.from_pretrained(learned)
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(learned))
    first_skill = policy.skill_sequence["skills"][0]["skill"]
    env = make_env(TwinConfig(n_balls=30), obs_type="pixels_agent_pos", max_episode_steps=EPISODE_STEPS)
    try:
        obs, _ = env.reset(seed=0)
        policy.reset()
        runtime = policy.runtimes[0]
        assert runtime.active_skill == "perceive" and runtime.needs_image
        distances, skills = [], []
        for _ in range(EPISODE_STEPS):
            raw = {**obs, "pixels": {**obs["pixels"], "kinect_depth": pack_depth_rgb(obs["depth"]["kinect"])}}
            action = post(policy.select_action(pre(preprocess_observation(raw))))
            assert action.shape == (1, 13) and action.dtype == torch.float32
            a = action.numpy()
            assert np.isfinite(a).all()
            assert np.allclose(_quat_norms(a), 1.0, atol=1e-5)
            skills.append(runtime.active_skill)
            if runtime.active_skill == first_skill:
                goal = runtime.skills[runtime.index].path_pos[-1]
                distances.append(float(np.linalg.norm(obs["agent_pos"][7:10] - goal)))
            obs, _, terminated, truncated, _ = env.step(a[0])
            if terminated or truncated:
                break
    finally:
        env.close()
    assert skills[0] == "perceive" and first_skill in skills
    assert len(distances) > 10
    assert min(distances) < 0.25 * distances[0] and min(distances) < 0.02  # m: it got where the skill was going
    report = policy.reports()[0]
    assert report["skills"][0]["skill"] == first_skill and report["skills"][0]["outcome"] in ("goal", "running")


def test_forward_measures_against_recorded_actions(learned):
    from oneshot_lerobot.policies.oneshot import OneShotPolicy

    policy = OneShotPolicy.from_pretrained(learned, config=None)
    state = torch.zeros(2, 20)
    state[:, 10] = 1.0  # a unit quaternion
    state[:, 7:10] = torch.tensor([0.1, 0.0, 0.3])
    image = torch.zeros(2, 3, 480, 640)
    with pytest.raises(KeyError, match="action"):
        policy.forward({"observation.state": state, "observation.images.kinect": image})
    policy.reset()
    loss, info = policy.forward({"observation.state": state, "observation.images.kinect": image,
                                 "action": torch.zeros(2, 13)})
    assert loss.ndim == 0 and torch.isfinite(loss) and not loss.requires_grad
    assert set(info) >= {"mse_position_m2", "mse_quaternion", "mse_wrench"} and len(policy.runtimes) == 2
    assert policy.predict_action_chunk({"observation.state": state, "observation.images.kinect": image}).shape == (2, 1, 13)
