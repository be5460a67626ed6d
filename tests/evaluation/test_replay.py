"""`oneshot replay`: rollout episodes re-run on the twin from their dataset alone, exactly; a changed action is
found where it was changed; bad input is one line and exit 2."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import REPO_ROOT

ONESHOT = [sys.executable, "-m", "oneshot_lerobot.cli"]
NUDGED_FRAME = 12  # the action changed in the perturbed copy
NUDGE_M = 0.05  # 5 cm along x: far past every divergence bound


def _run(*args, timeout=600):
    env = {**os.environ, "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1"}
    return subprocess.run([*ONESHOT, *args], capture_output=True, text=True, timeout=timeout, cwd=REPO_ROOT, env=env)


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory) -> Path:
    """One smoke episode of the policy learned from a twin demo (its rollout dataset)."""
    from oneshot_lerobot.evaluation import evaluate
    from oneshot_lerobot.evaluation.suite import load_suite
    from oneshot_lerobot.resources import SUITES
    from tests.policies import learned_policy_folder

    policy = learned_policy_folder(tmp_path_factory)
    out = tmp_path_factory.mktemp("replay") / "eval"
    suite = load_suite(SUITES / "smoke.yaml").replace(episodes=1)
    evaluate(policy, out, suite=suite, workers=1, videos=0, progress=False)
    return out / "rollouts"


def test_an_eval_episode_replays_exactly_with_report_plot_and_video(evaluated, tmp_path):
    out = tmp_path / "replay"
    proc = _run("replay", "--dataset", str(evaluated), "--out", str(out), "--episode", "0", "--video", "--quiet")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "exactly zero" in proc.stdout and str(out / "replay_report.json") in proc.stdout
    report = json.loads((out / "replay_report.json").read_text())
    (ep,) = report["episodes"]
    assert report["kind"] == "eval" and report["all_exact"] and ep["exact"]
    assert ep["frames"] == ep["steps_replayed"] > 0 and ep["first_divergent_frame"] is None
    assert all(v == 0.0 for v in ep["max"].values())
    assert ep["reward"]["max_abs_difference_g"] == 0.0
    assert all(m["difference"] == 0.0 for m in ep["masses_g"].values()) and "transferred_g" in ep["masses_g"]
    assert (out / "replay.png").stat().st_size > 10_000
    import av

    with av.open(str(out / "replay_episode_0.mp4")) as c:
        stream = c.streams.video[0]
        frames = sum(1 for _ in c.decode(video=0))
        assert stream.width == 2 * 640 and frames == ep["frames"]  # recorded | replayed, one frame per step


def _nudged_copy(src: Path, dst: Path) -> Path:
    """The dataset with one action moved 5 cm: the replay must part from the recording right after it."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    shutil.copytree(src, dst)
    (path,) = sorted((dst / "data").rglob("*.parquet"))
    table = pq.read_table(path)
    actions = [list(a) for a in table.column("action").to_pylist()]
    actions[NUDGED_FRAME][0] += NUDGE_M
    column = pa.array(actions, type=table.schema.field("action").type)
    pq.write_table(table.set_column(table.schema.get_field_index("action"), "action", column), path)
    return dst


def test_a_changed_action_is_found_where_it_was_changed(evaluated, tmp_path):
    from oneshot_lerobot.evaluation.replay import replay

    nudged = _nudged_copy(evaluated, tmp_path / "nudged")
    result = replay(nudged, tmp_path / "out", episodes="0", progress=False)
    (ep,) = result.report["episodes"]
    assert not ep["exact"]
    first = ep["first_divergent_frame"]
    assert first is not None and NUDGED_FRAME < first <= NUDGED_FRAME + 3  # the state after the nudged step
    assert ep["max"]["tcp_pos_m"] > 1e-3
    vocab = json.loads((evaluated / "meta" / "eval.json").read_text())["skill_vocabulary"]
    assert ep["skill_at_divergence"] in vocab
    assert any("diverges from frame" in line for line in result.lines())


def _edit_meta(root: Path, edit) -> None:
    path = root / "meta" / "eval.json"
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))


@pytest.mark.parametrize("case, fragment", [
    ("not_a_dataset", "no such dataset folder"),
    ("empty_folder", "not a LeRobot dataset"),
    ("episode_out_of_range", "no episode 7"),
    ("no_replay_meta", "no 'replay' entry"),
    ("no_seed", "has no 'seed'"),
    ("foreign_dataset", "not one this project wrote"),
    ("another_robot", "from another robot"),
])
def test_bad_input_is_one_line_and_exit_2(evaluated, tmp_path, case, fragment):
    dataset = tmp_path / "ds"
    args = []
    if case == "empty_folder":
        dataset.mkdir()
        (dataset / "notes.txt").write_text("hello")
    elif case != "not_a_dataset":
        shutil.copytree(evaluated, dataset)
    if case == "episode_out_of_range":
        args = ["--episode", "7"]
    elif case == "no_replay_meta":
        _edit_meta(dataset, lambda d: d.pop("replay"))
    elif case == "no_seed":
        _edit_meta(dataset, lambda d: d["episodes"][0].pop("seed"))
    elif case == "foreign_dataset":
        (dataset / "meta" / "eval.json").unlink()
    elif case == "another_robot":
        info = dataset / "meta" / "info.json"
        data = json.loads(info.read_text())
        data["features"]["action"]["shape"] = [14]
        info.write_text(json.dumps(data))
    proc = _run("replay", "--dataset", str(dataset), "--out", str(tmp_path / "out"), *args, "--quiet")
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], proc.stderr
    assert not (tmp_path / "out").exists()


def test_an_existing_out_is_refused(evaluated, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "mine.txt").write_text("mine")
    proc = _run("replay", "--dataset", str(evaluated), "--out", str(out), "--quiet")
    assert proc.returncode == 2 and "--overwrite" in proc.stderr
    assert (out / "mine.txt").read_text() == "mine"


def test_divergence_measures(tmp_path):
    """The figures themselves: a turn of 0.1 rad about z reads 0.1 rad, q and -q are no turn, a lost frame is inf."""
    from oneshot_lerobot.evaluation.replay import divergence, first_divergence

    rec = np.zeros((3, 20), np.float32)
    rec[:, 10] = 1.0  # identity quaternion, w first
    rep = rec.copy()
    rep[1, 10:14] = [np.cos(0.05), 0, 0, np.sin(0.05)]
    rep[2, 10:14] = -rec[2, 10:14]
    curves = divergence(rec, rep)
    assert curves["tcp_angle_rad"][0] == 0.0 and curves["tcp_angle_rad"][1] == pytest.approx(0.1, abs=1e-6)
    assert curves["tcp_angle_rad"][2] == pytest.approx(0.0, abs=1e-6)
    assert first_divergence(curves) == 1
    rep[2] = np.nan
    assert np.isinf(divergence(rec, rep)["joint_rad"][2])


def test_a_demonstration_replays_as_the_robot_following_the_tracked_tool(tmp_path_factory, tmp_path):
    """A demo dataset has no action: the arm sends the tracked tool trajectory, and the report says how well it
    followed, where it first could not, and what it moved beside what the person moved."""
    from tests.policies import learned_policy_folder

    dataset = learned_policy_folder(tmp_path_factory).parent / "dataset"
    out = tmp_path / "demo"
    proc = _run("replay", "--dataset", str(dataset), "--out", str(out), "--quiet")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "commanded vs achieved TCP" in proc.stdout and "the person" in proc.stdout
    report = json.loads((out / "replay_report.json").read_text())
    (ep,) = report["episodes"]
    info = json.loads((dataset / "meta" / "info.json").read_text())
    assert report["kind"] == "demo" and ep["frames"] == info["total_frames"]
    follow = ep["following"]
    assert 0.0 < follow["median_pos_m"] < 0.02  # the arm follows a reachable, person-speed path within 2 cm
    assert follow["max_pos_m"] >= follow["median_pos_m"]
    assert ep["twin"]["n_balls"] == 40 and ep["twin"]["n_balls_from"] == "ground truth"
    assert {"transferred_g", "spilled_g"} <= set(ep["masses_g"])
    import pandas as pd

    (data,) = sorted((dataset / "data").rglob("*.parquet"))
    masses = pd.read_parquet(data, columns=["ground_truth.masses"])["ground_truth.masses"]
    names = info["features"]["ground_truth.masses"]["names"]
    person_g = 1000 * float(masses.iloc[-1][names.index("target")])
    assert ep["masses_g"]["transferred_g"]["person"] == pytest.approx(person_g, abs=1e-3)
    assert ep["vs_person"] is not None and ep["vs_person"]["median_pos_m"] < 0.03
    assert (out / "replay.png").stat().st_size > 10_000
