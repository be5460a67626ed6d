"""`oneshot eval`: suites and their validation, rollouts on the real twin, the files it writes, bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import REPO_ROOT, sigint_as_in_a_terminal
from tests.evaluation import (
    NOMINAL_SOURCE,
    NOMINAL_TARGET,
    SMALL_HEIGHT,
    SMALL_WIDTH,
    fake_policy_folder,
    hold_factory,
)

ONESHOT = [sys.executable, "-m", "oneshot_lerobot.cli"]
SCRIPTED_STEPS = 20
SCRIPTED_EPISODES = 2


def _run(*args, timeout=600):
    env = {**os.environ, "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1", "SVT_LOG": "1"}
    return subprocess.run([*ONESHOT, *args], capture_output=True, text=True, timeout=timeout, cwd=REPO_ROOT, env=env)


# ------------------------------------------------------------------------------------------------ suites
def test_shipped_suites_parse():
    from oneshot_lerobot.constants import EPISODE_STEPS
    from oneshot_lerobot.evaluation.suite import DEFAULT_SUITE, load_suite

    default = load_suite(DEFAULT_SUITE)
    assert default.container_shift_m == 0.05 and default.ball_count == (270, 330) and default.episodes == 20
    # the shipped YAML writes the step limit out again: it must stay the one the env and the trials default to
    assert default.max_episode_steps == EPISODE_STEPS
    smoke = load_suite(REPO_ROOT / "eval" / "smoke.yaml")
    assert smoke.name == "smoke" and smoke.ball_count[1] <= 60 and smoke.max_episode_steps <= 60
    assert default.replace(episodes=3, seed=None).episodes == 3


@pytest.mark.parametrize("text, fragment", [
    ("episodes: [1\n", "is not valid YAML at line 2"),
    ("- 1\n- 2\n", "expected a mapping"),
    ("episodez: 3\n", "unknown field(s) episodez"),
    ("episodes: 0\n", "episodes=0 is out of range"),
    ("episodes: 2.5\n", "episodes must be a whole number"),
    ("episodes: true\n", "episodes must be a whole number"),
    ("seed: -1\n", "seed=-1 is out of range"),
    ("container_shift_m: 0.2\n", "container_shift_m=0.2 is out of range"),
    ("container_shift_m: -0.01\n", "container_shift_m=-0.01 is out of range"),
    ("container_shift_m: five\n", "container_shift_m must be a number"),
    ("ball_count: [330, 270]\n", "the low end exceeds the high end"),
    ("ball_count: [0, 10]\n", "ball_count (low)=0 is out of range"),
    ("ball_count: [1, 2, 3]\n", "ball_count must be [low, high]"),
    ("max_episode_steps: 0\n", "max_episode_steps=0 is out of range"),
    ("camera_every: 31\n", "camera_every=31 is out of range"),
    ("name: 3\n", "name must be a string"),
])
def test_bad_suite_one_line(tmp_path, text, fragment):
    from oneshot_lerobot.evaluation.suite import EvalSuiteError, load_suite

    path = tmp_path / "suite.yaml"
    path.write_text(text)
    with pytest.raises(EvalSuiteError) as err:
        load_suite(path)
    message = str(err.value)
    assert fragment in message and str(path) in message and "\n" not in message


def test_episode_plans_are_a_function_of_the_seed():
    from oneshot_lerobot.evaluation.runner import plan_episodes
    from oneshot_lerobot.evaluation.suite import EvalSuite

    suite = EvalSuite(episodes=50, seed=11).validate()
    plans = plan_episodes(suite, videos=3)
    assert [p.seed for p in plans] == list(range(11, 61))
    assert all(270 <= p.n_balls <= 330 for p in plans) and len({p.n_balls for p in plans}) > 10
    assert [p.video for p in plans[:4]] == [True, True, True, False]
    later = plan_episodes(suite.replace(seed=20, episodes=5), videos=0)  # episode seed 20 is the same episode
    assert later[0].n_balls == plans[9].n_balls


# ------------------------------------------------------------------------------------------------ scripted rollouts
@pytest.fixture(scope="module")
def scripted_runs(tmp_path_factory):
    """The same two tiny episodes evaluated with 1 and with 2 worker processes and on a local Ray instance of 2 CPUs
    (a scripted policy: hold still)."""
    from oneshot_lerobot.evaluation import evaluate
    from oneshot_lerobot.evaluation.suite import EvalSuite

    root = tmp_path_factory.mktemp("eval")
    policy = fake_policy_folder(root / "policy")
    suite = EvalSuite(name="tiny", episodes=SCRIPTED_EPISODES, seed=3, container_shift_m=0.02, ball_count=(25, 35),
                      max_episode_steps=SCRIPTED_STEPS, camera_every=2).validate()
    runs = {}
    for key, workers, backend in ((1, 1, "process"), (2, 2, "process"), ("ray", 2, "ray")):
        out = root / f"run_{key}"
        runs[key] = evaluate(policy, out, suite=suite, workers=workers, backend=backend, videos=1, progress=False,
                             policy_factory=hold_factory)
    return runs


def test_eval_info_has_lerobot_keys_and_task_metrics(scripted_runs):
    result = scripted_runs[2]
    info = json.loads((result.out / "eval_info.json").read_text())
    assert {"per_episode", "aggregated", "per_task", "per_group", "overall", "video_paths"} <= set(info)
    assert info["aggregated"]["pc_success"] == 0.0 and info["overall"]["pc_success"] == 0.0
    assert info["overall"]["n_episodes"] == SCRIPTED_EPISODES
    assert info["per_task"][0]["metrics"]["successes"] == [False] * SCRIPTED_EPISODES
    for i, ep in enumerate(info["per_episode"]):
        assert {"episode_ix", "sum_reward", "max_reward", "success", "seed"} <= set(ep)
        assert ep["episode_ix"] == i and ep["seed"] == 3 + i and 25 <= ep["n_balls"] <= 35
        assert ep["steps"] == SCRIPTED_STEPS and ep["truncated"] and not ep["terminated"]
        assert ep["initial_source_g"] > 50 and ep["transferred_g"] == 0.0 and ep["spilled_g"] == 0.0
        assert ep["effort_j"] is not None and ep["effort_j"] >= 0 and ep["duration_s"] > 0.5
        assert ep["skills"] == [] and ep["skill_timed_out"] is False
        for name, nominal in (("source", NOMINAL_SOURCE), ("target", NOMINAL_TARGET)):
            shift = np.array(ep["container_shift_m"][name])
            assert np.all(np.abs(shift) <= 0.02 + 1e-9) and np.abs(shift).max() > 0
            assert np.allclose(np.array(ep[f"{name}_xy_m"]) - nominal, shift)
    assert info["oneshot"]["nominal_source_xy_m"] == list(NOMINAL_SOURCE)
    assert "40 g" in info["oneshot"]["success_definition"] and "10 g" in info["oneshot"]["success_definition"]
    assert any("success rate 0.0%" in line for line in result.lines())


def test_result_does_not_depend_on_the_worker_count_or_backend(scripted_runs):
    """Same jobs, same results: 1 and 2 processes and Ray give identical per-episode numbers and rollout data."""
    import pandas as pd

    def episodes(result):
        return [{k: v for k, v in ep.items() if k not in ("video_path", "wall_s")} for ep in result.info["per_episode"]]

    runs = [scripted_runs[1], scripted_runs[2], scripted_runs["ray"]]
    assert "ray" in runs[2].info["oneshot"]["backend"]
    assert episodes(runs[0]) == episodes(runs[1]) == episodes(runs[2])
    tables = [pd.read_parquet(r.out / "rollouts" / "data" / "chunk-000" / "file-000.parquet") for r in runs]
    for key in ("observation.state", "action", "next.reward", "episode_index", "observation.depth.kinect"):
        first = tables[0][key].to_numpy()
        for other in tables[1:]:
            if key == "observation.depth.kinect":  # PNG bytes of the lossless depth
                assert [d["bytes"] for d in first] == [d["bytes"] for d in other[key].to_numpy()], key
            else:
                assert np.array_equal(np.stack(first), np.stack(other[key].to_numpy())), key
    videos = [sorted((r.out / "videos").glob("*.mp4")) for r in runs]
    assert all(len(v) == 1 for v in videos)


def test_rollout_dataset_loads_with_the_declared_features(scripted_runs):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from oneshot_lerobot.bags.depth import depth_to_mm
    from oneshot_lerobot.twin.env import ACTION_NAMES, STATE_NAMES

    result = scripted_runs[2]
    roll = result.info["oneshot"]["rollouts"]
    ds = LeRobotDataset(roll["repo_id"], root=result.out / roll["root"], video_backend="pyav")
    assert ds.num_episodes == SCRIPTED_EPISODES and ds.num_frames == SCRIPTED_EPISODES * SCRIPTED_STEPS
    f = ds.meta.features
    assert f["observation.state"]["names"] == list(STATE_NAMES) and f["action"]["names"] == list(ACTION_NAMES)
    assert f["observation.images.kinect"]["dtype"] == "video"
    assert f["observation.depth.kinect"]["dtype"] == "image" and f["observation.depth.kinect"]["info"]["unit"] == "mm"
    assert {"next.reward", "next.done", "next.success", "skill.index"} <= set(f)
    last = ds[SCRIPTED_STEPS - 1]
    assert bool(last["next.done"]) and not bool(ds[0]["next.done"]) and int(last["episode_index"]) == 0
    assert int(ds[SCRIPTED_STEPS]["episode_index"]) == 1
    assert tuple(last["observation.images.kinect"].shape) == (3, SMALL_HEIGHT, SMALL_WIDTH)
    depth = depth_to_mm(last["observation.depth.kinect"])
    assert depth.shape == (SMALL_HEIGHT, SMALL_WIDTH) and depth.max() > 400  # mm: the table is ~0.8 m away
    assert int(last["skill.index"]) == -1  # the scripted policy has no skill runtime
    meta = json.loads((result.out / roll["root"] / "meta" / "eval.json").read_text())
    assert meta["skill_vocabulary"][:1] == ["approach"] and "pour_custom" in meta["skill_vocabulary"]
    assert [e["trial"] for e in meta["episodes"]] == list(range(SCRIPTED_EPISODES))
    assert {"seed", "container_shift_m", "n_balls", "policy", "mode", "transferred_g", "spilled_g",
            "effort_j"} <= set(meta["episodes"][0])
    stats = json.loads((result.out / roll["root"] / "meta" / "stats.json").read_text())
    assert np.array(stats["observation.depth.kinect"]["mean"]).shape == (3, 1, 1)  # the packed image, as LeRobot's
    stats_mm = f["observation.depth.kinect"]["info"]["stats_mm"]  # exact mm statistics of every episode
    assert stats_mm["count"] == ds.num_frames and stats_mm["max"] > 400 and stats_mm["min"] <= stats_mm["q50"]
    frames = np.stack([ds[i]["observation.images.kinect"].numpy() for i in range(0, ds.num_frames, 7)])
    std = np.array(stats["observation.images.kinect"]["std"]).ravel()
    assert np.all(std > 0.02)  # LeRobot 0.4.4's streaming stats say ~0 (uint8 overflow)
    assert np.allclose(std, frames.astype(np.float64).std(axis=(0, 2, 3)), atol=0.01)
    card = (result.out / roll["root"] / "README.md").read_text()
    assert "Provenance" in card and "seed 3" in card and "LeRobot" in card


def test_video_and_plot(scripted_runs):
    import av

    result = scripted_runs[2]
    videos = sorted((result.out / "videos").iterdir())
    assert [v.name for v in videos] == ["eval_episode_0.mp4"]
    assert result.info["video_paths"] == [str(videos[0].resolve())]
    with av.open(str(videos[0])) as container:
        frames = [f for f in container.decode(video=0)]
        assert container.streams.video[0].average_rate == 30 / 2  # the camera's rate: camera_every 2 of 30 Hz
    assert len(frames) == SCRIPTED_STEPS // 2 + 1 and frames[0].width == SMALL_WIDTH  # a frame per camera frame
    png = (result.out / "metrics.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert not [p for p in result.out.parent.iterdir() if p.name.startswith(".")]  # no staging left


# ------------------------------------------------------------------------------------------------ CLI, bad input
@pytest.mark.parametrize("extra, fragment", [
    (["--episodes", "0"], "--episodes 0: run at least 1 episode"),
    (["--suite", "SUITE_BAD_YAML"], "is not valid YAML at line"),
    (["--suite", "SUITE_OUT_OF_RANGE"], "container_shift_m=0.5 is out of range"),
    (["--suite", "eval/nope.yaml"], "does not exist"),
    (["--policy", "NOT_A_POLICY"], "is not a policy folder"),
    (["--policy", "MISSING"], "does not exist"),
])
def test_bad_input_one_line_exit_2(tmp_path, extra, fragment):
    (tmp_path / "bad.yaml").write_text("episodes: [2\n")
    (tmp_path / "range.yaml").write_text("container_shift_m: 0.5\n")
    (tmp_path / "notpolicy").mkdir()
    (tmp_path / "notpolicy" / "readme.txt").write_text("hello")
    subst = {"SUITE_BAD_YAML": str(tmp_path / "bad.yaml"), "SUITE_OUT_OF_RANGE": str(tmp_path / "range.yaml"),
             "NOT_A_POLICY": str(tmp_path / "notpolicy"), "MISSING": str(tmp_path / "missing")}
    args = {"--policy": str(tmp_path / "notpolicy"), "--out": str(tmp_path / "out")}
    extra = [subst.get(a, a) for a in extra]
    for key in list(args):
        if key in extra:
            args.pop(key)
    argv = [a for kv in args.items() for a in kv] + extra
    proc = _run("eval", *argv, "--quiet", timeout=120)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0] and "Traceback" not in proc.stderr
    assert not (tmp_path / "out").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_existing_out_refused(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    proc = _run("eval", "--policy", str(tmp_path), "--out", str(out), "--quiet", timeout=120)
    assert proc.returncode == 2 and "--overwrite" in proc.stderr and "Traceback" not in proc.stderr
    assert (out / "keep.txt").read_text() == "mine"


# ------------------------------------------------------------------------------------------------ the learned policy
@pytest.fixture(scope="session")
def learned(tmp_path_factory) -> Path:
    from tests.policies import learned_policy_folder

    return learned_policy_folder(tmp_path_factory)


def test_cli_eval_of_the_learned_policy(learned, tmp_path):
    """`oneshot eval` end to end on one tiny episode of the policy learned from a twin demo (the smoke suite)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    out = tmp_path / "run"
    proc = _run("eval", "--policy", str(learned), "--suite", "eval/smoke.yaml", "--episodes", "1", "--videos", "1",
                "--workers", "1", "--out", str(out), "--quiet")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "success rate" in proc.stdout and "eval_info.json" in proc.stdout
    info = json.loads((out / "eval_info.json").read_text())
    assert info["aggregated"]["pc_success"] in (0.0, 100.0) and info["oneshot"]["mode"] == "skills"
    ep = info["per_episode"][0]
    assert ep["skills"] and {"skill", "outcome"} <= set(ep["skills"][0])
    assert (out / "videos" / "eval_episode_0.mp4").is_file() and (out / "metrics.png").is_file()
    ds = LeRobotDataset("local/run-rollouts", root=out / "rollouts", video_backend="pyav")
    assert ds.num_episodes == 1
    vocab = json.loads((out / "rollouts" / "meta" / "eval.json").read_text())["skill_vocabulary"]
    skills = {vocab[int(ds[i]["skill.index"])] for i in range(0, ds.num_frames, 5) if int(ds[i]["skill.index"]) >= 0}
    assert "perceive" in skills


def test_ctrl_c_stops_the_workers_and_leaves_nothing(tmp_path):
    """Ctrl-C (SIGINT to the process group, as a terminal sends it) during parallel rollouts: the workers stop at
    once, the staging folder goes, nothing is left at --out."""
    import signal
    import time

    policy = fake_policy_folder(tmp_path / "policy")
    code = (
        "import sys\n"
        "from pathlib import Path\n"
        "from oneshot_lerobot.evaluation import evaluate\n"
        "from oneshot_lerobot.evaluation.suite import EvalSuite\n"
        "from tests.evaluation import hold_factory\n"
        "suite = EvalSuite(episodes=6, seed=1, ball_count=(20, 20), max_episode_steps=2000).validate()\n"
        "try:\n"
        f"    evaluate(Path({str(policy)!r}), Path({str(tmp_path / 'out')!r}), suite=suite, workers=2, videos=0,\n"
        "             progress=False, policy_factory=hold_factory)\n"
        "except KeyboardInterrupt:\n"
        "    import os\n"
        "    os._exit(130)  # as oneshot_lerobot.cli.run: CPython's own exit may turn a caught Ctrl-C into a SIGINT\n"
    )
    scratch = tmp_path / "scratch"  # the workers' own temporary folders (TMPDIR) where their episodes are written
    scratch.mkdir()
    env = {**os.environ, "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1", "SVT_LOG": "1", "TMPDIR": str(scratch)}
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=REPO_ROOT, env=env, start_new_session=True,
                            preexec_fn=sigint_as_in_a_terminal, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    deadline = time.time() + 120
    while time.time() < deadline and len(list(scratch.glob("oneshot-episode-*/part"))) < 2:
        time.sleep(0.2)
    assert len(list(scratch.glob("oneshot-episode-*/part"))) == 2, "the two workers never started their episodes"
    time.sleep(1.0)
    t0 = time.time()
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err[-2000:]
    assert time.time() - t0 < 20  # s: the workers were stopped, not waited for
    assert sorted(p.name for p in tmp_path.iterdir()) == ["policy", "scratch"]
    assert not list(scratch.glob("oneshot-episode-*")), "a stopped worker left its episode behind"


def test_the_ft_estimate_in_grams_keeps_its_flags_as_flags():
    """The runtime's `delivered_provisional` flag once came out as `delivered_provisional_g: 1000.0`."""
    from oneshot_lerobot.evaluation.report import _ft_grams

    ft = {"scooped_kg": 0.05, "delivered_kg": None, "lost_kg": 0.0011, "delivered_provisional": True}
    assert _ft_grams(ft) == {"scooped_g": 50.0, "delivered_g": None, "lost_g": 1.1, "delivered_provisional": True}
    assert _ft_grams({}) is None


def test_an_eval_of_a_metered_policy_scores_each_episode_against_its_goal():
    """A policy whose pour is metered to a goal (coached, or `--goal-g`) is scored against it as well: |transferred
    - goal| within +-5 g and at most 10 g spilled, counted, and printed beside the success rate."""
    from oneshot_lerobot.evaluation.metrics import EpisodeMetrics
    from oneshot_lerobot.evaluation.report import eval_info, summary_lines

    def episode(i: int, transferred_g: float, spilled_g: float) -> EpisodeMetrics:
        return EpisodeMetrics(index=i, seed=i, n_balls=300, source_xy=(0.0, 0.0), target_xy=(0.0, 0.0),
                              source_shift_m=(0.0, 0.0), target_shift_m=(0.0, 0.0), steps=10, duration_s=1.0,
                              terminated=True, truncated=False, success=transferred_g >= 40, sum_reward=0.0,
                              max_reward=0.0, initial_source_kg=1.2, scooped_kg=0.08,
                              transferred_kg=transferred_g / 1000, spilled_kg=spilled_g / 1000, in_flight_kg=0.0,
                              left_in_scoop_kg=0.05, effort_j=1.0)

    runs = [episode(0, 24.7, 0.0), episode(1, 29.9, 0.0), episode(2, 30.2, 0.0), episode(3, 25.0, 12.0),
            episode(4, 19.5, 0.0)]
    info = eval_info(runs, [], 5.0, {"goal_kg": 0.025})
    agg = info["aggregated"]
    assert (agg["goal_g"], agg["n_within_goal"], agg["pc_within_goal"]) == (25.0, 2, 40.0)
    assert "goal 25 g (the policy's metered pour): within +-5 g with at most 10 g spilled in 40.0% (2/5)" in \
        "\n".join(summary_lines(info))
    open_pour = eval_info(runs, [], 5.0, {"goal_kg": None})
    assert "goal_g" not in open_pour["aggregated"] and "metered pour" not in "\n".join(summary_lines(open_pour))
