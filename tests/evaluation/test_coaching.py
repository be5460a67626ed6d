"""`oneshot coach` on the policy learned from a twin demo, through the command line: the scripted coach's run writes
the coached policy, its bandit table, a LeRobot dataset of its trials and an answers file; the offline rebuild gives
the same values; branched and full trials give the same first trial; bad input is one line, exit 2, nothing written.
The interactive dialogue is driven in a pseudo-terminal as a person would type it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import REPO_ROOT, sigint_as_in_a_terminal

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
    assert proc.returncode == 0 and f"greedy arm {report['greedy_arm']} ({report['greedy_value']:+.2f} rad)" in proc.stdout
    not_coaching = _run("coach", "--offline", "--rollouts", str(coached / "qtables"))
    assert not_coaching.returncode == 2 and len(not_coaching.stderr.strip().splitlines()) == 1
    writes_nothing = _run("coach", "--offline", "--rollouts", str(coached / "coach" / "rollouts"), "--out",
                          str(coached.parent / "rebuilt"))  # it prints the values: an --out would stay empty
    assert writes_nothing.returncode == 2 and "drop --out" in writes_nothing.stderr
    assert not (coached.parent / "rebuilt").exists()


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
    (["--goal-g", "10", "--pour", "tipped"], "--pour: invalid choice: 'tipped'"),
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
    coached_pour = next(s for s in pf.read_skill_sequence(coached).skills if s.skill == "unscoop")
    assert report["pour"] == "metered" and coached_pour.tunables["pour_goal"] == 0.008  # it meters the goal it met
    derived = goal_policy(coached, 0.008, tmp_path / "at_8g")
    unscoop = next(s for s in pf.read_skill_sequence(derived).skills if s.skill == "unscoop")
    assert unscoop.coach_offsets() == {"pitch": report["greedy_value"]} and unscoop.tunables["pour_goal"] == 0.008
    from oneshot_lerobot.policies.oneshot.modeling_oneshot import OneShotPolicy

    loaded = OneShotPolicy.from_pretrained(str(derived))  # what `oneshot eval` and `lerobot-eval` load
    pour = next(s for s in loaded.skill_sequence["skills"] if s["skill"] == "unscoop")
    assert pour["tunables"]["coach_pitch"] == report["greedy_value"]
    proc = _run("eval", "--policy", str(coached), "--out", str(tmp_path / "eval"), "--goal-g", "50")
    assert proc.returncode == 2 and "outside the coached range 8-8 g" in proc.stderr, proc.stderr
    assert not (tmp_path / "eval").exists() and not (tmp_path / "eval-policy-50g").exists()
    negative = _run("eval", "--policy", str(coached), "--out", str(tmp_path / "eval"), "--goal-g", "-5")
    assert negative.returncode == 2 and "the goal must be more than 0 g" in negative.stderr, negative.stderr
    assert not (tmp_path / "eval").exists()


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
                            start_new_session=True, preexec_fn=sigint_as_in_a_terminal, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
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


def _report(deliveries: dict[int, float], goal_g: float = 25.0, reached: bool = False, *, n_arms: int = 13,
            skill: str = "unscoop", axis: str = "pitch", direction: str = "down") -> dict:
    trials = [{"arm": arm, "delivered_kg": g / 1000, "reached": reached} for arm, g in deliveries.items()]
    return {"per_trial": trials, "arms": [0.1 * k for k in range(n_arms)], "tolerance_g": 5.0,
            "input": {"goal_g": goal_g, "skill": skill, "axis": axis, "direction": direction}}


def test_an_unmet_goal_says_whether_the_input_fell_short_went_over_or_steps_over_it(coached):
    from oneshot_lerobot.evaluation.coaching import CoachResult, unmet_goal_advice
    from oneshot_lerobot.policies.oneshot import policy_folder as pf

    assert unmet_goal_advice(_report({0: 0.0, 1: 24.0}, reached=True)) is None
    short = unmet_goal_advice(_report({0: 0.0, 2: 12.0}))
    assert "fell short (the most: 12.0 g, arm 2), and the arms that would deliver more (arms 3-12)" in short
    assert "carries more" in unmet_goal_advice(_report({10: 0.0, 12: 12.0}))  # the last arm tried: another input
    # make demo's scoop on z up before the model knew up carries less: it stepped from 10.5 to 13 mm up, and the
    # arms nearer the demonstrated depth, which carry more, were never tried
    up = unmet_goal_advice(_report({20: 28.5, 25: 0.0}, 100.0, n_arms=40, skill="scoop", axis="z", direction="up"))
    assert "(arms 0-19) are untried: more --trials" in up and "--direction down" not in up
    one = unmet_goal_advice(_report({20: 28.5}, 100.0, n_arms=40, skill="scoop", axis="z", direction="up"))
    assert "(arms 0-19) are untried" in one  # one arm tried: the robot's prior says which side carries more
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


def test_a_coach_script_with_a_value_of_the_wrong_kind_is_one_line(policy, tmp_path, capsys):
    from oneshot_lerobot.cli import main

    for text, said in (("goal_g: ten\n", "goal_g: 'ten' is not a number"),
                       ("goal_g: 8\ntrials: abc\n", "trials: 'abc' is not a whole number"),
                       ("goal_g: 8\ntrials: true\n", "trials: True is not a whole number"),
                       ('goal_g: 8\nfull_trials: "false"\n', "full_trials: 'false' is not true or false")):
        script = tmp_path / "coach.yaml"
        script.write_text(text)
        assert main(["coach", "--policy", str(policy), "--out", str(tmp_path / "p2"), "--coach", str(script)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and said in err[0], err
        assert not (tmp_path / "p2").exists()


def test_the_dialogue_refuses_a_wrong_policy_before_asking_and_ends_on_end_of_input(policy, tmp_path):
    import pexpect

    def spawn(folder) -> pexpect.spawn:
        return pexpect.spawn(sys.executable, ["-m", "oneshot_lerobot.cli", "coach", "--policy", str(folder), "--out",
                                              str(tmp_path / "p2"), "--interactive"], cwd=str(REPO_ROOT),
                             env={**os.environ, "MUJOCO_GL": "egl"}, encoding="utf-8", timeout=120)

    child = spawn(tmp_path / "no_such_policy")
    assert child.expect(["no such policy folder", "how many grams"]) == 0
    child.expect(pexpect.EOF)
    child.close()
    assert child.exitstatus == 2
    child = spawn(policy)
    child.expect("how many grams")
    child.sendline("100000")  # more than the target container holds: asked again, with why
    child.expect("holds at most about")
    child.expect("how many grams")
    child.sendeof()
    child.expect("the input ended before the coach answered")
    child.expect(pexpect.EOF)
    child.close()
    assert child.exitstatus == 2 and not (tmp_path / "p2").exists()


def test_eval_at_a_goal_leaves_no_derived_policy_when_it_cannot_run(coached, tmp_path):
    taken = tmp_path / "eval"
    taken.mkdir()
    for extra in (["--episodes", "0"], []):
        out = tmp_path / ("eval0" if extra else "eval")
        proc = _run("eval", "--policy", str(coached), "--out", str(out), "--goal-g", "8", *extra)
        assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        assert not out.with_name(f"{out.name}-policy-8g").exists()


def test_inputs_coached_on_different_parameters_interpolate_the_one_coached_at_two_goals(tmp_path):
    from oneshot_lerobot.evaluation.coaching import CoachingError, apply_goal
    from oneshot_lerobot.policies.oneshot import policy_folder as pf

    def answers(*rows) -> Path:
        folder = tmp_path / f"p{len(list(tmp_path.iterdir()))}"
        folder.mkdir()
        entries = [{"goal_kg": g, "skill": skill, "skill_index": i, "parameter": par, "value": v, "method": "model",
                    "trials": 6} for g, skill, i, par, v in rows]
        (folder / pf.COACH_ANSWERS_FILE).write_text(json.dumps({"answers": entries}))
        return folder

    pitch_twice = answers((0.020, "unscoop", 4, "coach_pitch", 0.4), (0.030, "unscoop", 4, "coach_pitch", 0.6),
                          (0.030, "scoop", 1, "coach_z", 0.003))
    assert apply_goal(pitch_twice, 0.025) == {(4, "coach_pitch"): pytest.approx(0.5)}  # the scoop's z stays as set
    each_once = answers((0.020, "unscoop", 4, "coach_pitch", 0.4), (0.030, "scoop", 1, "coach_z", 0.003))
    assert apply_goal(each_once, 0.030) == {(1, "coach_z"): pytest.approx(0.003)}
    with pytest.raises(CoachingError, match="each coached input was coached at one goal"):
        apply_goal(each_once, 0.025)


def test_the_coach_changes_the_input_between_trials_in_the_dialogue(policy, suite, tmp_path):
    """Pitch down for one trial, then the coach says "z up" (a wrong answer first): the pitch run ends with its
    answer and a z run goes on from it for the trial left; --out is the z run's folder, holding both tables, both
    answers and the pitch run's trials under coach/earlier/; nothing is left beside it."""
    import pexpect
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from oneshot_lerobot.evaluation.coaching import EARLIER_DIR, ROLLOUTS_DIR, read_answers
    from oneshot_lerobot.policies.oneshot import policy_folder as pf

    out = tmp_path / "p2"
    child = pexpect.spawn(sys.executable, ["-m", "oneshot_lerobot.cli", "coach", "--policy", str(policy), "--out",
                                           str(out), "--interactive", "--trials", "2", "--suite", str(suite),
                                           "--quiet"],
                          cwd=str(REPO_ROOT), env={**os.environ, "MUJOCO_GL": "egl"}, encoding="utf-8", timeout=900)
    for prompt, answer in (("how many grams", "8"), ("which degree of motion", "pitch"), ("which direction", "down")):
        child.expect(prompt)
        child.sendline(answer)
    child.expect(r"trial 1: I delivered [\d.]+ g; the goal is 8 g")
    child.expect("1 trial\\(s\\) left")
    child.sendline("z sideways")
    child.expect("direction 'sideways' for z")
    child.sendline("z up")
    child.expect("now z up")
    child.expect(r"trial 1: I delivered [\d.]+ g; the goal is 8 g")
    child.expect("answer: z offset")
    child.expect(pexpect.EOF)
    child.close()
    assert child.exitstatus == 0
    report = json.loads((out / pf.COACH_REPORT_FILE).read_text())
    assert report["input"]["axis"] == "z" and report["trials"] == 1 and report["policy"] == str(policy)
    assert report["earlier"] == [{"goal_g": 8.0, "skill": "unscoop", "axis": "pitch", "direction": "down"}]
    tables = {t.name: t for t in pf.load_qtables(out)}
    assert set(tables) == {"coach_unscoop_pitch", "coach_unscoop_z"}
    assert tables["coach_unscoop_pitch"].rollout_dataset.root == str((out / EARLIER_DIR / "1_unscoop_pitch_down" /
                                                                      "rollouts").resolve())
    assert tables["coach_unscoop_z"].rollout_dataset.root == str((out / ROLLOUTS_DIR).resolve())
    assert {a["parameter"] for a in read_answers(out)} == {"coach_pitch", "coach_z"}
    earlier = out / EARLIER_DIR / "1_unscoop_pitch_down"
    first = json.loads((earlier / pf.COACH_REPORT_FILE).read_text())
    assert first["trials"] == 1 and first["changed_to"]["axis"] == "z"
    assert LeRobotDataset("local/oneshot_coach", root=earlier / "rollouts").meta.total_episodes == 1
    assert LeRobotDataset("local/oneshot_coach", root=out / ROLLOUTS_DIR).meta.total_episodes == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p2"]


def test_a_branched_arm_tried_before_is_not_simulated_again(policy, suite, coached, tmp_path):
    """The twin is deterministic and a branched trial is a function of its branch and its arm (test_trials: a branch
    reproduces the unbranched run bit for bit), so an arm played again on the same branch reuses the first run's
    trial instead of simulating it again: the same record, the same episode in the dataset, no wall time."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from oneshot_lerobot.evaluation.coaching import CoachInput, coach
    from oneshot_lerobot.evaluation.suite import load_suite
    from oneshot_lerobot.learning.bandit import BanditSettings

    # the goal the model bandit's first arm (the middle one) delivered in the fixture's run, and no exploration: it
    # meets the goal at trial 0 and plays that arm again at trials 1 (branched: simulated) and 2 (the same again)
    first = json.loads((coached / "coach_report.json").read_text())["per_trial"][0]
    goal_kg = max(first["delivered_kg"], 0.001)
    greedy = BanditSettings(epsilon0=0.0, epsilon_min=0.0)
    result = coach(policy, tmp_path / "again", CoachInput(goal_kg, "unscoop", "pitch", "down"), trials=3,
                   method="model", settings=greedy, suite=load_suite(suite), progress=False)
    rows = result.report["per_trial"]
    assert [r["arm"] for r in rows] == [first["arm"]] * 3
    assert [r["branched"] for r in rows] == [False, True, True]
    assert rows[1]["same_as_trial"] is None and rows[1]["wall_s"] > 0  # the branch's first run of the arm
    assert rows[2]["same_as_trial"] == 1 and rows[2]["wall_s"] == 0.0
    for key in ("delivered_kg", "truth_delivered_kg", "truth_spilled_kg", "steps", "first_step"):
        assert rows[2][key] == rows[1][key], key
    assert rows[1]["delivered_kg"] == rows[0]["delivered_kg"]  # the branch's run is the capture trial's own
    ds = LeRobotDataset("local/oneshot_coach", root=tmp_path / "again" / "coach" / "rollouts")
    assert ds.meta.total_episodes == 3
    lengths = [ds.meta.episodes[i]["length"] for i in range(3)]
    assert lengths[2] == lengths[1]


def test_the_metered_pour_delivers_the_goal_and_keeps_the_rest(policy, tmp_path):
    """From the same saved state before the pour, the open pour tips out all the scoop carries, and the metered pour
    (`unscoop.pour_goal`, what coaching sets) flicks out the goal, weighing after each flick, and carries the rest
    back: the twin's masses say it delivered the goal within the coaching tolerance, nothing spilled, and the F/T's
    reading of what left agrees with them."""
    from oneshot_lerobot.evaluation.evaluator import nominal_twin
    from oneshot_lerobot.evaluation.trials import TrialJob, run_trial
    from oneshot_lerobot.learning.bandit import BanditSettings

    # a heaped scoop, as the self-evaluated policies carry: this small policy's scoop 4 mm deeper in a full bed
    # carries about 135 g (in a bed of 150 balls, 9 balls in one layer: flicks then send them all off at once)
    deeper, balls = {"scoop": {"coach_z": -0.004}}, 300
    job = TrialJob(str(policy), nominal_twin(policy), seed=0, n_balls=balls, container_shift_m=0.02, max_steps=900,
                   tunables=deeper, capture_at="unscoop")
    open_pour = run_trial(job)
    carried = open_pour.masses["target"] + open_pour.masses["scoop"]
    goal, ball, tolerance = 0.025, 0.00411, BanditSettings().tolerance_kg
    assert open_pour.masses["target"] > goal + 3 * ball, "the scoop must carry more than the goal for this test"
    metered = run_trial(replace(job, capture_at=None, branch=open_pour.captured, start_skill="unscoop",
                                tunables={**deeper, "unscoop": {"pour_goal": goal}}))
    assert abs(metered.masses["target"] - goal) <= tolerance, metered.masses
    assert metered.masses["spilled"] < ball and metered.masses["scoop"] > carried - goal - tolerance - ball
    assert abs(metered.ft_estimate["delivered_kg"] - metered.masses["target"]) < ball / 2
    (pour,) = [s for s in metered.skills if s["skill"] == "unscoop"]
    assert pour["outcome"] == "goal" and pour["reason"].startswith("metered 25 g in") and pour["flicks"]
    from oneshot_lerobot.evaluation.coaching import carried_kg

    # what a scoop coached ahead of a metered pour is rewarded on: the F/T's carried payload, against the twin's
    assert abs(carried_kg(metered) - carried) < ball


def test_a_skill_coached_ahead_of_a_metered_pour_is_rewarded_on_what_it_carries(policy):
    from oneshot_lerobot.evaluation.coaching import coached_quantity, coached_skill_index
    from oneshot_lerobot.policies.oneshot import policy_folder as pf

    sequence = pf.read_skill_sequence(policy)
    scoop, unscoop = coached_skill_index(sequence, "scoop"), coached_skill_index(sequence, "unscoop")
    assert coached_quantity(sequence, scoop, 0.100) == "carried"
    assert coached_quantity(sequence, unscoop, 0.100) == "delivered"  # the pour itself: what it delivered
    assert coached_quantity(sequence, scoop, None) == "delivered"  # an open pour delivers all the scoop carries
