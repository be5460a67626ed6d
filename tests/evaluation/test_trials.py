"""Trials (`evaluation/trials.py`) on the policy learned from a twin demo: a trial branched from a state captured at
the start of the unscoop reproduces the un-branched trial bit for bit; a scoop-only trial is the full trial's
prefix; branches travel to worker processes as bytes; a re-tuned branch runs its new parameters."""

from __future__ import annotations

import dataclasses
import pickle
from pathlib import Path

import pytest

SEED, BALLS = 5, 40
SHIFT_M = 0.03


@pytest.fixture(scope="module")
def policy(tmp_path_factory) -> Path:
    from tests.policies import learned_policy_folder

    return learned_policy_folder(tmp_path_factory)


def _job(policy: Path, **changes):
    from oneshot_lerobot.evaluation.evaluator import nominal_twin
    from oneshot_lerobot.evaluation.trials import TrialJob

    return TrialJob(str(policy), nominal_twin(policy), seed=SEED, n_balls=BALLS, container_shift_m=SHIFT_M,
                    trace=True, **changes)


@pytest.fixture(scope="module")
def full(policy):
    from oneshot_lerobot.evaluation.trials import run_trial

    return run_trial(_job(policy, capture_at="unscoop"))


def test_the_full_trial_runs_the_sequence_and_captures_the_unscoop_start(full):
    names = [s["skill"] for s in full.skills]
    assert "unscoop" in names and not full.branched and full.first_step == 0
    assert isinstance(full.captured, bytes) and len(full.trace) == full.steps
    start = next(i for i, step in enumerate(full.trace) if step["skill"] == "unscoop")
    assert 0 < start < full.steps
    assert all(s["outcome"] != "pending" for s in full.skills[: names.index("unscoop")])
    assert set(full.masses) == {"source", "target", "scoop", "spilled", "in_flight"}
    assert all("ft_work_j" in s for s in full.skills) and full.ft_work_j >= 0 and full.joint_work_j > 0


def test_a_branch_from_the_unscoop_start_reproduces_the_unbranched_run(policy, full):
    from oneshot_lerobot.evaluation.trials import run_trial, trial_steps_equal

    branch = run_trial(_job(policy, start_skill="unscoop", branch=full.captured))
    k = branch.first_step
    assert branch.branched and branch.start_skill == "unscoop" and k > 0
    assert branch.trace[0]["skill"] == "unscoop" and full.trace[k]["skill"] == "unscoop"
    assert trial_steps_equal(full.trace[k:], branch.trace)  # every step after the capture, bit for bit
    assert branch.masses == full.masses and branch.skills == full.skills and branch.ft_estimate == full.ft_estimate
    assert branch.first_step + branch.steps == full.steps


def test_a_scoop_only_trial_is_the_full_trials_prefix(policy, full):
    from oneshot_lerobot.evaluation.trials import run_trial, trial_steps_equal

    scoop = run_trial(_job(policy, stop_skill="retract"))
    outcomes = {s["skill"]: s["outcome"] for s in scoop.skills}
    assert outcomes["retract"] != "pending" and outcomes["unscoop"] == "pending" and scoop.stop_skill == "retract"
    assert scoop.steps < full.steps and trial_steps_equal(full.trace[: scoop.steps], scoop.trace)
    assert "retract" in scoop.payload_kg  # the F/T payload read at the end of the retract: what was scooped


def test_branches_run_in_worker_processes_and_a_retuned_branch_runs_its_parameters(policy, full):
    from oneshot_lerobot.evaluation.trials import run_trials, trial_steps_equal
    from oneshot_lerobot.parallel import RunnerConfig

    jobs = [_job(policy, start_skill="unscoop", branch=full.captured),
            _job(policy, start_skill="unscoop", branch=full.captured,
                 tunables={"unscoop": {"pour_pitch_offset": 0.3}})]
    pickle.dumps(jobs)  # what travels to a worker
    same, tuned = run_trials(jobs, RunnerConfig("process", 2))
    k = same.first_step
    assert trial_steps_equal(full.trace[k:], same.trace)
    assert tuned.first_step == k and tuned.trace[0]["skill"] == "unscoop"
    assert not trial_steps_equal(full.trace[k:], tuned.trace)  # the pour tilts further


def test_bad_branches_are_refused_in_one_line(policy, full):
    from oneshot_lerobot.evaluation.trials import TrialError, run_trial

    with pytest.raises(TrialError, match="captured on seed 5"):
        run_trial(dataclasses.replace(_job(policy, branch=full.captured), seed=SEED + 1))
    with pytest.raises(TrialError, match="needs a branch"):
        run_trial(_job(policy, start_skill="unscoop"))
    with pytest.raises(TrialError, match="starts at 'unscoop'"):
        run_trial(_job(policy, start_skill="scoop", branch=full.captured))


POUR_BALLS = 150  # enough for this policy's scoop to bring some up (40 is not)


def test_the_episode_ends_after_the_pour_has_weighed_what_it_delivered(policy):
    """The env does not end the episode while the unscoop still pours or orients back; the unscoop weighs the payload
    still before the pour and after it, and that difference is what reached the target (one ball is 4.1 g here)."""
    from oneshot_lerobot.evaluation.trials import run_trial

    full = run_trial(dataclasses.replace(_job(policy), n_balls=POUR_BALLS))
    unscoop = next(s for s in full.skills if s["skill"] == "unscoop")
    assert full.terminated and unscoop["outcome"] == "goal", unscoop
    assert unscoop["t_end_s"] <= full.sim_time_s
    first = next(i for i, step in enumerate(full.trace) if step["skill"] == "unscoop")
    after = [step["skill"] for step in full.trace[first:] if step["skill"] != "unscoop"]
    from oneshot_lerobot.constants import CONTROL_RATE
    from oneshot_lerobot.twin.env import SETTLED_TIME

    # the episode ended within the env's settling time after the last skill, never before it
    assert set(after) <= {"done"} and len(after) <= SETTLED_TIME * CONTROL_RATE
    delivered = full.ft_estimate["delivered_kg"]
    assert delivered is not None and not full.ft_estimate["delivered_provisional"]
    assert full.masses["target"] > 0 and abs(delivered - full.masses["target"]) < 0.002
