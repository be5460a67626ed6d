"""`oneshot coach` on the policy learned from a twin demo, through the command line: the scripted coach's run writes
the coached policy, its bandit table, a LeRobot dataset of its trials and an answers file; the offline rebuild gives
the same values; branched and full trials give the same first trial; bad input is one line, exit 2, nothing written.
The interactive dialogue is driven in a pseudo-terminal as a person would type it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import REPO_ROOT
from tests.evaluation.test_eval import HAVE_POLICY

pytestmark = pytest.mark.skipif(not HAVE_POLICY, reason="OneShotPolicy is not there yet")

ONESHOT = [sys.executable, "-m", "oneshot_lerobot.cli"]
TRIALS = 3
BALLS = 150  # enough for this small policy's scoop to bring some balls up (40 is not)


def _run(*args, timeout=900, **kw):
    env = {**os.environ, "MUJOCO_GL": "egl"}
    return subprocess.run([*ONESHOT, *args], capture_output=True, text=True, timeout=timeout, cwd=REPO_ROOT, env=env,
                          **kw)


@pytest.fixture(scope="module")
def policy(tmp_path_factory) -> Path:
    from tests.policies import learned_policy_folder

    return learned_policy_folder(tmp_path_factory)


@pytest.fixture(scope="module")
def suite(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("coach_suite") / "coach.yaml"
    path.write_text(f"name: coach-test\nepisodes: 1\nseed: 0\ncontainer_shift_m: 0.02\nball_count: [{BALLS}, {BALLS}]\n"
                    "max_episode_steps: 600\ncamera_every: 3\n")
    return path


@pytest.fixture(scope="module")
def coached(policy, suite, tmp_path_factory) -> Path:
    script = tmp_path_factory.mktemp("coach_script") / "coach.yaml"
    script.write_text(f"goal_g: 8\nskill: unscoop\naxis: pitch\ndirection: down\ntrials: {TRIALS}\nmethod: model\n")
    out = tmp_path_factory.getbasetemp() / "coached"
    proc = _run("coach", "--policy", str(policy), "--out", str(out), "--coach", str(script), "--suite", str(suite),
                "--quiet")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "answer: pitch offset" in proc.stdout and str(out) in proc.stdout
    return out


def test_the_coached_policy_holds_the_answer_the_table_and_the_trials(coached):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from oneshot_lerobot.policies.oneshot import policy_folder as pf

    report = json.loads((coached / pf.COACH_REPORT_FILE).read_text())
    assert report["trials"] == TRIALS and len(report["per_trial"]) == TRIALS and not report["full_trials"]
    assert [r["branched"] for r in report["per_trial"]] == [False] + [True] * (TRIALS - 1)
    sequence = pf.read_skill_sequence(coached)
    unscoop = next(s for s in sequence.skills if s.skill == "unscoop")
    assert unscoop.coach_offsets() == {"pitch": report["greedy_value"]}
    (table,) = [t for t in pf.load_qtables(coached, sequence) if t.name == "coach_unscoop_pitch"]
    assert np.array_equal(table.table, report["values"]) and table.actions[0].values == tuple(report["arms"])
    for row in report["per_trial"]:  # the F/T's delivered quantity against the twin's: within a ball
        assert abs(row["delivered_kg"] - row["truth_delivered_kg"]) < 0.0041
    ds = LeRobotDataset("local/oneshot_coach", root=coached / "coach" / "rollouts")
    assert ds.meta.total_episodes == TRIALS
    answers = json.loads((coached / pf.COACH_ANSWERS_FILE).read_text())["answers"]
    assert [a["goal_kg"] for a in answers] == [0.008] and answers[0]["value"] == report["greedy_value"]
    assert (coached / "coach" / "rewards.png").stat().st_size > 0 and (coached / "coach" / "delivered.png").is_file()


def test_the_offline_rebuild_gives_the_online_values(coached):
    from oneshot_lerobot.evaluation.coaching import rebuild_offline

    report = json.loads((coached / "coach_report.json").read_text())
    bandit = rebuild_offline(coached / "coach" / "rollouts")
    assert np.array_equal(bandit.values, np.array(report["values"])) and bandit.greedy() == report["greedy_arm"]
    proc = _run("coach", "--offline", "--rollouts", str(coached / "coach" / "rollouts"))
    assert proc.returncode == 0 and f"greedy arm {report['greedy_arm']}" in proc.stdout
    not_coaching = _run("coach", "--offline", "--rollouts", str(coached / "qtables"))
    assert not_coaching.returncode == 2 and len(not_coaching.stderr.strip().splitlines()) == 1


def test_a_full_trial_is_the_branched_run_s_first_trial(policy, suite, coached, tmp_path):
    out = tmp_path / "full"
    proc = _run("coach", "--policy", str(policy), "--out", str(out), "--goal-g", "8", "--trials", "1", "--method",
                "model", "--full-trials", "--suite", str(suite), "--quiet")
    assert proc.returncode == 0, proc.stderr[-2000:]
    full = json.loads((out / "coach_report.json").read_text())["per_trial"][0]
    branched = json.loads((coached / "coach_report.json").read_text())["per_trial"][0]
    for key in ("arm", "delivered_kg", "truth_delivered_kg", "seed", "steps"):
        assert full[key] == branched[key], key


@pytest.mark.parametrize("args, message", [
    (["--goal-g", "0"], "the goal must be more than 0 g"),
    (["--goal-g", "100000"], "the target container holds at most"),
    (["--goal-g", "10", "--skill", "juggle"], "--skill 'juggle'"),
    (["--goal-g", "10", "--direction", "sideways"], "direction 'sideways' for pitch"),
    (["--goal-g", "10", "--trials", "0"], "--trials 0"),
    (["--interactive"], "--interactive needs a terminal"),
])
def test_bad_input_is_one_line_exit_2_and_nothing_written(policy, tmp_path, args, message):
    out = tmp_path / "coached"
    proc = _run("coach", "--policy", str(policy), "--out", str(out), *args, stdin=subprocess.DEVNULL)
    assert proc.returncode == 2 and message in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not out.exists()


def test_the_dialogue_asks_again_on_a_wrong_axis(policy, tmp_path):
    """In a pseudo-terminal: a goal, a wrong axis (asked again with the allowed values), the right one, a direction;
    the run itself is cut short here by --trials 0 being refused after the dialogue, so no twin runs."""
    import pexpect

    child = pexpect.spawn(sys.executable, ["-m", "oneshot_lerobot.cli", "coach", "--policy", str(policy), "--out",
                                           str(tmp_path / "p2"), "--interactive", "--trials", "0"],
                          cwd=str(REPO_ROOT), env={**os.environ, "MUJOCO_GL": "egl"}, encoding="utf-8", timeout=120)
    child.expect("how many grams")
    child.sendline("25")
    child.expect("which degree of motion")
    child.sendline("wobble")
    child.expect("'wobble' is not one of x, y, z, roll, pitch, yaw")
    child.sendline("pitch")
    child.expect(r"which direction \(down, up\)")
    child.sendline("down")
    child.expect("--trials 0")
    child.expect(pexpect.EOF)
    child.close()
    assert child.exitstatus == 2 and not (tmp_path / "p2").exists()


def test_eval_at_a_goal_uses_the_coached_answer_and_refuses_goals_outside_the_coached_range(coached, tmp_path):
    from oneshot_lerobot.evaluation.coaching import goal_policy
    from oneshot_lerobot.policies.oneshot import policy_folder as pf

    report = json.loads((coached / pf.COACH_REPORT_FILE).read_text())
    derived = goal_policy(coached, 0.008, tmp_path / "at_8g")
    unscoop = next(s for s in pf.read_skill_sequence(derived).skills if s.skill == "unscoop")
    assert unscoop.coach_offsets() == {"pitch": report["greedy_value"]}
    from oneshot_lerobot.policies.oneshot.modeling_oneshot import OneShotPolicy

    loaded = OneShotPolicy.from_pretrained(str(derived))  # what `oneshot eval` and `lerobot-eval` load
    pour = next(s for s in loaded.skill_sequence["skills"] if s["skill"] == "unscoop")
    assert pour["tunables"]["coach_pitch"] == report["greedy_value"]
    proc = _run("eval", "--policy", str(coached), "--out", str(tmp_path / "eval"), "--goal-g", "50")
    assert proc.returncode == 2 and "outside the coached range 8-8 g" in proc.stderr, proc.stderr
    assert not (tmp_path / "eval").exists() and not (tmp_path / "eval-policy-50g").exists()


def test_ctrl_c_during_coaching_leaves_the_policy_untouched_and_nothing_at_out(policy, suite, tmp_path):
    """SIGINT to the process group (what a terminal's Ctrl-C sends) while the trials run: exit 130, the input policy
    byte for byte as it was, nothing at --out."""
    import hashlib
    import signal
    import time

    def digest(folder: Path) -> dict[str, str]:
        return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
                for p in sorted(folder.rglob("*")) if p.is_file()}

    before = digest(policy)
    out = tmp_path / "p2"
    env = {**os.environ, "MUJOCO_GL": "egl"}
    proc = subprocess.Popen([*ONESHOT, "coach", "--policy", str(policy), "--out", str(out), "--goal-g", "8",
                             "--trials", "6", "--suite", str(suite)], cwd=REPO_ROOT, env=env,
                            start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.time() + 300
    seen = b""
    while time.time() < deadline and b"coach:" not in seen:  # the progress bar is up: the trials have begun
        chunk = os.read(proc.stderr.fileno(), 4096)  # tqdm redraws with \r: read what is there, not lines
        if not chunk:
            break
        seen += chunk
    assert b"coach:" in seen, seen[-2000:]
    time.sleep(2.0)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-2000:]
    assert not out.exists()
    assert digest(policy) == before


def test_a_branched_trial_replays_exactly_from_the_run_s_first_trial(coached, tmp_path):
    """`oneshot replay` rebuilds a branched trial's start from the first trial's actions up to the branch step."""
    from oneshot_lerobot.evaluation.replay import replay

    result = replay(coached / "coach" / "rollouts", tmp_path / "replay", episodes="0,1", progress=False)
    first, branched = result.report["episodes"]
    assert first["prefix_steps"] == 0 and branched["prefix_steps"] > 0
    assert first["exact"] and branched["exact"] and result.report["all_exact"]
    assert branched["masses_g"]["transferred_g"]["difference"] == 0.0


def _report(deliveries: dict[int, float], goal_g: float = 25.0, reached: bool = False) -> dict:
    trials = [{"arm": arm, "delivered_kg": g / 1000, "reached": reached} for arm, g in deliveries.items()]
    return {"per_trial": trials, "input": {"goal_g": goal_g, "axis": "pitch"}, "tolerance_g": 5.0}


def test_an_unmet_goal_says_whether_the_input_fell_short_went_over_or_steps_over_it(coached):
    from oneshot_lerobot.evaluation.coaching import CoachResult, unmet_goal_advice
    from oneshot_lerobot.policies.oneshot import policy_folder as pf

    assert unmet_goal_advice(_report({0: 0.0, 1: 24.0}, reached=True)) is None
    assert "fell short (the most: 12.0 g, arm 2)" in unmet_goal_advice(_report({0: 0.0, 2: 12.0}))
    assert "every tried arm delivered more (the least: 60.0 g, arm 0)" in unmet_goal_advice(_report({0: 60.0, 3: 90.0}))
    steps_over = unmet_goal_advice(_report({0: 0.0, 1: 4.0, 2: 111.0}))  # the twin's pour: nothing, then all
    assert "neighbouring arms step over it (4.0 g at arm 1, 111.0 g at arm 2)" in steps_over
    assert "untried: more --trials" in unmet_goal_advice(_report({0: 0.0, 3: 111.0}))
    same = unmet_goal_advice(_report({0: 57.2, 3: 57.2, 6: 57.2}))  # the whole scoop at every tilt tried
    assert "the 3 tried arms made no difference (57.2-57.2 g)" in same and "--direction up to carry less" in same
    report = json.loads((coached / pf.COACH_REPORT_FILE).read_text())
    lines = CoachResult(coached, report).lines()
    assert any(line.startswith("warning: no trial delivered") for line in lines) is (
        not any(t["reached"] for t in report["per_trial"]))
    assert any(line.startswith(("converged", "not converged within")) for line in lines)
