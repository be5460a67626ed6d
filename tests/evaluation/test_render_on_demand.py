"""The camera renders only where someone needs a picture: a trial that records nothing renders exactly the frames
the policy looks at; filming a trial changes no number; an eval episode's video reuses the observation's fresh
frames and its rollout data and video are the same pixels as with a separate render per video frame; the eval's
policy is handed only the frames it looks at, and acts exactly as when handed every frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.evaluation import SMALL_HEIGHT, SMALL_WIDTH, fake_policy_folder, hold_factory

SEED, BALLS = 8, 40


@pytest.fixture(scope="module")
def policy(tmp_path_factory) -> Path:
    from tests.policies import learned_policy_folder

    return learned_policy_folder(tmp_path_factory)


def test_a_trial_that_records_nothing_renders_only_the_policys_camera_steps(policy):
    from oneshot_lerobot.evaluation.evaluator import nominal_twin
    from oneshot_lerobot.evaluation.trials import TrialJob, run_trial
    from oneshot_lerobot.skills.runtime import PERCEIVE_STEPS

    job = TrialJob(str(policy), nominal_twin(policy), seed=SEED, n_balls=BALLS, stop_skill="retract", trace=True)
    quiet = run_trial(job)
    camera_steps = [s for s in quiet.trace if s["skill"] in ("perceive", "visual_servoing")]
    assert quiet.renders == quiet.frames_seen >= PERCEIVE_STEPS
    assert quiet.renders <= len(camera_steps) + 1 and quiet.steps > 10 * quiet.renders
    filmed = run_trial(TrialJob(**{**job.__dict__, "record": True}))
    assert filmed.video[4:8] == b"ftyp" and filmed.frames_seen == quiet.frames_seen
    assert filmed.renders == filmed.steps + 1  # one RGB frame per state, the policy's own frames reused
    assert filmed.masses == quiet.masses and filmed.skills == quiet.skills
    assert all(np.array_equal(a["action"], b["action"]) for a, b in zip(quiet.trace, filmed.trace))


def _episode(tmp_path: Path, name: str, **switches):
    from oneshot_lerobot.evaluation.metrics import EpisodePlan
    from oneshot_lerobot.evaluation.runner import EvalSetup, run_episode
    from oneshot_lerobot.evaluation.suite import EvalSuite
    from oneshot_lerobot.twin.config import TwinConfig
    from tests.conftest import small_config

    cfg = small_config()
    assert (cfg.camera.width, cfg.camera.height) == (SMALL_WIDTH, SMALL_HEIGHT) and isinstance(cfg, TwinConfig)
    suite = EvalSuite(name="tiny", episodes=1, seed=3, container_shift_m=0.02, ball_count=(30, 30),
                      max_episode_steps=12, camera_every=3).validate()
    setup = EvalSetup(cfg, suite, hold_factory, ("approach",), "local/x", "t", **switches)
    scratch = tmp_path / name
    scratch.mkdir()
    return run_episode(EpisodePlan(0, 3, 30, video=True), setup, scratch), scratch


def test_an_eval_episode_renders_once_per_state_and_writes_the_same_pixels(tmp_path):
    import av
    import pandas as pd

    fake_policy_folder(tmp_path / "policy")
    new, new_dir = _episode(tmp_path, "new", camera_rate_video=False)  # a video frame per step, as before
    old, old_dir = _episode(tmp_path, "old", reuse_frames=False, bed_cache=False, camera_rate_video=False)
    steps = new.frames
    assert steps == old.frames == 12
    assert old.renders == steps + 1 + (steps // 3 + 1)  # a video frame per state plus the policy's RGB-D frames
    assert new.renders == steps + 1  # the policy's frames serve the video too
    assert new.metrics.as_dict() | {"wall_s": 0} == old.metrics.as_dict() | {"wall_s": 0}

    def frames(folder):
        with av.open(str(folder / "eval_episode_0.mp4")) as container:
            return [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]

    a, b = frames(new_dir), frames(old_dir)
    assert len(a) == steps + 1 and all(np.array_equal(x, y) for x, y in zip(a, b))
    tables = [pd.read_parquet(next((d / "part" / "data").rglob("*.parquet"))) for d in (new_dir, old_dir)]
    for key in ("observation.state", "action", "next.reward"):
        assert np.array_equal(np.stack(tables[0][key].to_numpy()), np.stack(tables[1][key].to_numpy())), key
    assert [d["bytes"] for d in tables[0]["observation.depth.kinect"]] == \
        [d["bytes"] for d in tables[1]["observation.depth.kinect"]]
    videos = [sorted((d / "part" / "videos").rglob("*.mp4")) for d in (new_dir, old_dir)]
    assert [p.read_bytes() for p in videos[0]] == [p.read_bytes() for p in videos[1]]


def test_the_default_video_shows_the_camera_frames_at_the_camera_rate(tmp_path):
    """With the default switches the video costs no render of its own: its frames are the camera's fresh frames
    (the ones the rollout dataset records), at the camera's rate (30 Hz / camera_every)."""
    import av

    fake_policy_folder(tmp_path / "policy")
    outcome, folder = _episode(tmp_path, "camera")
    steps = outcome.frames
    assert outcome.renders == steps // 3 + 1  # the policy's RGB-D frames only
    with av.open(str(folder / "eval_episode_0.mp4")) as container:
        stream = container.streams.video[0]
        assert float(stream.average_rate) == 10.0
        video = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
    assert len(video) == steps // 3 + 1
    reference, _ = _episode(tmp_path, "reference", camera_rate_video=False)
    per_step = []
    with av.open(str(tmp_path / "reference" / "eval_episode_0.mp4")) as container:
        per_step = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
    fresh = per_step[::3]  # the camera renders at reset and every 3rd step
    assert len(fresh) == len(video)
    assert all(np.abs(a.astype(int) - b.astype(int)).mean() < 3.0 for a, b in zip(video, fresh))  # same frames (H.264)


def test_leaving_out_the_frames_the_policy_ignores_changes_no_action(policy):
    from oneshot_lerobot.evaluation.evaluator import nominal_twin
    from oneshot_lerobot.evaluation.runner import PolicyAdapter, load_oneshot_policy
    from oneshot_lerobot.twin.env import make_env

    lean, full = load_oneshot_policy(str(policy)), load_oneshot_policy(str(policy))
    full.looks_at_pixels = lambda: True  # this one converts every frame, as `lerobot-eval` passes them
    env = make_env(nominal_twin(policy).replace(n_balls=BALLS), obs_type="pixels_agent_pos", max_episode_steps=60,
                   camera_every=3)
    try:
        obs, _ = env.reset(seed=SEED)
        lean.reset(), full.reset()
        looked = []
        for _ in range(60):
            looked.append(lean.looks_at_pixels())
            action = lean.act(obs)
            assert np.array_equal(action, full.act(obs))
            obs, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
    finally:
        env.close()
    assert isinstance(lean, PolicyAdapter) and looked[0] and not all(looked)  # it looks first, then mostly not
