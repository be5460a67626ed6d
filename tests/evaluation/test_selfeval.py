"""`oneshot self-eval` end to end on the policy learned from a small twin demo: a tuned policy folder that LeRobot
loads, a hash-checked Q-table that fits it, one LeRobot episode per trial, an offline rebuild with the same table,
and bad input refused with one line and nothing written."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

TRIALS = 2


@pytest.fixture(scope="module")
def policy(tmp_path_factory) -> Path:
    from tests.policies import learned_policy_folder

    return learned_policy_folder(tmp_path_factory)


@pytest.fixture(scope="module")
def tuned(policy, tmp_path_factory):
    from oneshot_lerobot.evaluation.selfeval import self_evaluate
    from oneshot_lerobot.parallel import RunnerConfig

    out = tmp_path_factory.mktemp("selfeval") / "P2"
    return self_evaluate(policy, out, trials=TRIALS, bootstrap="rft", seed=1, runner=RunnerConfig(workers=1),
                         progress=False)


def test_the_tuned_policy_scoops_with_the_greedy_profile_and_loads_in_lerobot(tuned):
    from oneshot_lerobot.policies.oneshot import policy_folder as pf
    from oneshot_lerobot.policies.oneshot.modeling_oneshot import OneShotPolicy

    seq = pf.read_skill_sequence(tuned.out)
    scoop = next(s for s in seq.skills if s.skill == "scoop")
    assert tuple(scoop.tunables["orientation_offsets"]) == pytest.approx(tuple(tuned.report["greedy_offsets"]))
    assert scoop.tunables.get("depth_offset", 0.0) == pytest.approx(tuned.report["greedy_depth_offset_m"])
    loaded = OneShotPolicy.from_pretrained(str(tuned.out))
    loaded_scoop = next(s for s in loaded.skill_sequence["skills"] if s["skill"] == "scoop")
    assert loaded_scoop["tunables"]["orientation_offsets"] == pytest.approx(tuned.report["greedy_offsets"])
    tables = pf.load_qtables(tuned.out)
    assert [t.name for t in tables] == ["scoop_container", "scoop_container_depth"]
    assert tables[0].table.shape == (5, 5) and tables[1].table.shape == (1, 5)
    assert [t.parameter for t in tables] == ["orientation_offsets", "depth_offset"]
    assert all(t.episodes == TRIALS and np.any(t.table != 0) for t in tables)
    report = json.loads((tuned.out / pf.SELFEVAL_REPORT_FILE).read_text())
    assert len(report["per_trial"]) == TRIALS and report["goal_kg"] == report["goal"]["perceived_kg"] >= 0
    goal = report["goal"]
    assert goal["filled_at_kg"] < goal["s_star_kg"] and goal["s_star_kg"] >= goal["perceived_kg"]
    assert all(len(t["waypoint_work_j"]) == 5 and t["weighed_kg"] >= 0 for t in report["per_trial"])
    for plot in ("learning.png", "pitch_profiles.png"):
        assert (tuned.out / pf.SELFEVAL_DIR / plot).stat().st_size > 1000


def test_a_run_where_no_trial_reached_s_star_says_so_and_one_that_did_does_not(tuned):
    from oneshot_lerobot.evaluation.selfeval import SelfEvalResult, unreached_warning

    missed = [{"reached": False, "weighed_kg": w} for w in (0.004, 0.066, 0.0)]
    warning = unreached_warning(missed)
    assert warning is not None and "no trial of 3 reached s*" in warning and "66 g" in warning
    assert unreached_warning([*missed, {"reached": True, "weighed_kg": 0.1}]) is None
    assert unreached_warning([]) is None
    reached = any(t["reached"] for t in tuned.report["per_trial"])
    report = {**tuned.report, "per_trial": missed}
    assert any("no trial of 3 reached" in line for line in SelfEvalResult(tuned.out, report).lines())
    assert any(line.startswith("warning:") for line in tuned.lines()) is (not reached)


def test_the_convergence_line_says_a_run_that_converged_only_at_its_last_trial_did_not(tuned):
    from oneshot_lerobot.evaluation.selfeval import convergence_line

    halves = {"greedy_settled_trial": 3, "effort_settled_trial": 5}
    assert convergence_line({"trials": 8, "converged_trial": 5, **halves}).startswith("converged after 5 of 8")
    line = convergence_line({"trials": 5, "converged_trial": 5, **halves})
    assert line.startswith("not converged within 5 trials") and "unchanged from trial 3" in line
    r = tuned.report
    assert r["converged_trial"] == max(r["greedy_settled_trial"], r["effort_settled_trial"])
    assert r["converged"] == (r["converged_trial"] < r["trials"])  # what the line says, for a script
    assert r["converged"] != convergence_line(r).startswith("not converged")
    assert any(convergence_line(r) in line for line in tuned.lines())


def test_the_trial_dataset_is_a_lerobot_dataset_with_one_episode_per_trial(tuned):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from oneshot_lerobot.constants import CONTROL_RATE
    from oneshot_lerobot.evaluation.selfeval import ROLLOUTS_DIR, WEIGH_S, read_selfeval_meta

    root = tuned.out / ROLLOUTS_DIR
    ds = LeRobotDataset("local/oneshot_selfeval", root=root)
    assert ds.meta.total_episodes == TRIALS
    steps = [t["steps"] for t in read_selfeval_meta(root)["trials"]]
    weighing = int(round(WEIGH_S * CONTROL_RATE))  # the steps held still to weigh are frames too (skill "weigh")
    assert ds.meta.total_frames == sum(steps) > TRIALS * weighing
    vocab = read_selfeval_meta(root)["skill_vocabulary"]
    skills = [int(ds[i]["skill.index"]) for i in range(steps[0])]
    assert sum(1 for k in skills if vocab[k] == "weigh") == weighing and vocab[skills[-1]] == "weigh"
    assert ds[0]["action"].shape[-1] == 13


def test_offline_rebuild_gets_the_same_table_without_the_simulator(tuned, tmp_path):
    from oneshot_lerobot.cli import main
    from oneshot_lerobot.evaluation.selfeval import ROLLOUTS_DIR
    from oneshot_lerobot.policies.oneshot import policy_folder as pf

    out = tmp_path / "P3"
    assert main(["self-eval", "--offline", "--rollouts", str(tuned.out / ROLLOUTS_DIR), "--out", str(out)]) == 0
    online, offline = pf.load_qtables(tuned.out), pf.load_qtables(out)
    assert len(online) == len(offline) == 2
    assert all(np.array_equal(a.table, b.table) for a, b in zip(online, offline))
    assert pf.read_skill_sequence(out).to_json()["skills"] == pf.read_skill_sequence(tuned.out).to_json()["skills"]


def test_bad_input_gets_one_line_exit_2_and_nothing_written(policy, tuned, tmp_path, capsys):
    from oneshot_lerobot.cli import main

    out = tmp_path / "never"
    cases = [
        ["self-eval", "--policy", str(policy), "--out", str(out), "--trials", "0"],
        ["self-eval", "--offline", "--rollouts", str(policy.parent / "dataset"), "--out", str(out)],
        ["self-eval", "--offline", "--rollouts", str(tmp_path), "--out", str(out)],
        ["self-eval", "--policy", str(tuned.out), "--out", str(tuned.out)],
    ]
    for argv in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("oneshot self-eval: error:"), err
        assert not out.exists()


def test_a_policy_without_a_scoop_and_a_foreign_q_table_are_refused(policy, tuned, tmp_path):
    import shutil

    from oneshot_lerobot.evaluation.selfeval import SelfEvalError, self_evaluate
    from oneshot_lerobot.policies.oneshot import policy_folder as pf

    no_scoop = tmp_path / "no_scoop"
    shutil.copytree(policy, no_scoop)
    data = json.loads((no_scoop / pf.SKILL_SEQUENCE_FILE).read_text())
    data["skills"] = [s for s in data["skills"] if s["skill"] != "scoop"]
    (no_scoop / pf.SKILL_SEQUENCE_FILE).write_text(json.dumps(data))
    with pytest.raises(SelfEvalError, match="no scoop skill"):
        self_evaluate(no_scoop, tmp_path / "out1", trials=1, progress=False)
    foreign = tmp_path / "foreign"
    shutil.copytree(policy, foreign)
    table = pf.load_qtables(tuned.out)[0]
    table.with_table(np.zeros((4, 5)), states=(pf.QTableVariable("waypoint", "index", 0, 3, values=(0, 1, 2, 3)),)
                     ).save(foreign)
    with pytest.raises(pf.QTableMismatchError):
        self_evaluate(foreign, tmp_path / "out2", trials=1, progress=False)
    assert not (tmp_path / "out1").exists() and not (tmp_path / "out2").exists()


def test_rft_calibrate_fits_drags_into_the_policy_folder_and_self_eval_bootstraps_from_it(policy, tmp_path, capsys):
    import shutil

    from oneshot_lerobot.cli import main
    from oneshot_lerobot.evaluation.selfeval import rft_calibration
    from oneshot_lerobot.policies.oneshot import policy_folder as pf
    from oneshot_lerobot.rft.calibration import RFTCalibration

    folder = tmp_path / "P"
    shutil.copytree(policy, folder)
    assert rft_calibration(folder)[1].startswith("shipped default")
    argv = ["rft-calibrate", "--policy", str(folder), "--balls", "150", "--pitches", "0.0", "0.35", "0.7",
            "--depths", "0.004", "0.008", "--quiet"]
    assert main(argv) == 0
    cal = RFTCalibration.load(folder / pf.RFT_CALIBRATION_FILE)
    assert len(cal.runs) == 6 and cal.preferred in cal.laws
    assert all(np.isfinite(fit["quality"]["r2"]) for fit in cal.laws.values())
    deeper = [r.mean_drag for r in cal.runs if r.depth == 0.008]
    shallower = [r.mean_drag for r in cal.runs if r.depth == 0.004]
    assert np.median(deeper) > np.median(shallower)  # resistance grows with depth, as RFT says
    loaded, source = rft_calibration(folder)
    assert source == str(folder / pf.RFT_CALIBRATION_FILE) and loaded.preferred == cal.preferred
    capsys.readouterr()
    for bad in (argv, ["rft-calibrate", "--policy", str(folder), "--pitches", "0.1", "--depths", "0.004",
                       "--overwrite"]):
        before = (folder / pf.RFT_CALIBRATION_FILE).read_bytes()
        assert main(bad) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("oneshot rft-calibrate: error:"), err
        assert (folder / pf.RFT_CALIBRATION_FILE).read_bytes() == before


def test_a_trial_replays_exactly_with_its_weighing_hold(tuned, tmp_path):
    """Every action of a self-evaluation trial is a frame of its episode, the still hold it was weighed in too, so
    the replay ends with the same scoop load."""
    import json

    from oneshot_lerobot.evaluation.replay import load_recorded, replay

    rollouts = tuned.out / "selfeval" / "rollouts"
    result = replay(rollouts, tmp_path / "replay", episodes=None, progress=False)
    assert result.report["kind"] == "selfeval" and result.report["all_exact"]
    assert all(ep["masses_g"]["scoop_g"]["difference"] == 0.0 for ep in result.report["episodes"])
    vocab = json.loads((rollouts / "meta" / "selfeval.json").read_text())["skill_vocabulary"]
    assert vocab[int(load_recorded(rollouts, 0).skills[-1])] == "weigh"


def test_a_profile_sets_the_depth_too_so_an_inherited_depth_does_not_survive_depth_zero(policy):
    """Self-evaluating a policy that already carries a depth (a self-evaluated one): the trials' depth action 0
    runs at the demonstrated depth, as the report says, and the new policy keeps the learned depth, not the old."""
    from oneshot_lerobot.evaluation.selfeval import scoop_index, scoop_tunables, tuned_scoop
    from oneshot_lerobot.policies.oneshot import policy_folder as pf

    sequence = pf.read_skill_sequence(policy)
    inherited = sequence.skills[scoop_index(sequence)].with_tunable("depth_offset", -0.006)
    assert tuned_scoop(inherited, (0.1,) * 5, 0.0).tunables["depth_offset"] == 0.0
    assert tuned_scoop(inherited, (0.1,) * 5, -0.002).tunables["depth_offset"] == -0.002
    assert scoop_tunables((0.1,) * 5) == {"orientation_offsets": [0.1] * 5, "depth_offset": 0.0}


def test_an_offline_rebuild_of_a_changed_dataset_or_into_its_own_folder_is_one_line(tuned, tmp_path, capsys):
    import shutil

    from oneshot_lerobot.cli import main
    from oneshot_lerobot.evaluation.selfeval import ROLLOUTS_DIR

    def fails(rollouts: Path, out: Path, *extra: str) -> str:
        assert main(["self-eval", "--offline", "--rollouts", str(rollouts), "--out", str(out), *extra]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("oneshot self-eval: error:"), err
        return err[0]

    changed = tmp_path / "rollouts"
    shutil.copytree(tuned.out / ROLLOUTS_DIR, changed)
    meta_file = changed / "meta" / "selfeval.json"
    meta = json.loads(meta_file.read_text())
    meta_file.write_text(json.dumps({k: v for k, v in meta.items() if k != "settings"}))
    assert "lacks 'settings'" in fails(changed, tmp_path / "P3")
    meta_file.write_text(json.dumps({**meta, "settings": {**meta["settings"], "c1": 5.0}}))
    assert "c2 > c1 > 0" in fails(changed, tmp_path / "P3")
    assert not (tmp_path / "P3").exists()
    before = sorted(p.relative_to(tuned.out) for p in tuned.out.rglob("*"))
    assert "holds the trial dataset" in fails(tuned.out / ROLLOUTS_DIR, tuned.out, "--overwrite")
    assert sorted(p.relative_to(tuned.out) for p in tuned.out.rglob("*")) == before


def test_every_scoop_of_the_sequence_gets_the_profile_its_trials_ran(policy):
    """Trials set the tunables by skill name, so a sequence with two scoops ran both with the profile: the tuned
    policy sets both."""
    from oneshot_lerobot.evaluation.selfeval import scoop_index, tuned_sequence
    from oneshot_lerobot.policies.oneshot import policy_folder as pf

    sequence = pf.read_skill_sequence(policy)
    i = scoop_index(sequence)
    doubled = sequence.replace_skill(len(sequence) - 1, sequence.skills[i])  # a second scoop at the end
    tuned = tuned_sequence(doubled, (0.1,) * 5, -0.004)
    scoops = [s for s in tuned.skills if s.skill == "scoop"]
    assert len(scoops) == 2
    for scoop in scoops:
        assert tuple(scoop.tunables["orientation_offsets"]) == pytest.approx((0.1,) * 5)
        assert scoop.tunables["depth_offset"] == pytest.approx(-0.004)
    assert [s.skill for s in tuned.skills if s.skill != "scoop"] == [s.skill for s in doubled.skills if s.skill != "scoop"]
