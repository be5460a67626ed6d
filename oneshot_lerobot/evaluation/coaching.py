"""`oneshot coach`: a person's goal quantity and coaching input, and a bandit that tunes one skill until the robot
delivers it (paper section III-E, IV-B).

A coaching of policy P into P2:
1. the input: a goal G (g), a skill of the sequence, an axis of {x, y, z, roll, pitch, yaw} and a direction
   (`learning.bandit.coach_arms`: the arms are offsets from the demonstrated pose along it);
2. trials on the twin through the one runner (`trials.TrialJob`). Branched (the default): one full run captures the
   twin at the start of the coached skill, and every trial re-runs from that state with the arm's offset
   (`coach_<axis>` tunable) to the end of the sequence; an arm played again on that branch is not simulated again
   (the twin is deterministic and a branched trial is a function of its branch and its arm: the first run's trial
   is reused, its row saying `same_as_trial`, its episode stored again); `full_trials=True`: every trial a full
   episode on its own bed, as a real robot would;
3. the reward comes from what the wrist F/T weighed: the payload held still before the pour minus after it (the
   unscoop's two still reads); for a skill coached ahead of a metered pour (the scoop), the payload held still
   before the pour, aimed at a band above the goal (`coached_quantity`, `learning.bandit.carry_band`); the twin's
   masses only score (`truth_delivered_kg`);
4. P2: P's files with the greedy arm set, `qtables/coach_<skill>_<axis>.{npz,json}` (the bandit's values per arm),
   `coach/rollouts` (a LeRobot v3.0 dataset, one episode per trial, the records in `meta/coach.json`), the plots
   (`coach/rewards.png`: expected reward per arm over trials; `coach/delivered.png`: grams per trial and the goal
   band), `coach_report.json`, and `coach_answers.json` (this goal's answer added to any the input policy had:
   `oneshot eval --goal-g` interpolates between them).

A coach may change the input between trials (the paper's dialogue): the run of the old input ends there with
its answer set, and a new run starts from that policy with the new input for the trials left (`oneshot coach
--interactive` chains them). The last run's folder is the coached policy; each earlier input's trial dataset, plots
and report are kept in it under `coach/earlier/<k>_<skill>_<axis>_<direction>/`, its table beside the last's.

`rebuild_offline(rollouts)` gets the same values from the stored records alone.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from .._util import json_default
from ..constants import COACH_META_FILE
from ..learning.bandit import (
    BANDIT_FORMAT,
    CONVERGED_RUN,
    POURS,
    BanditSettings,
    CoachBandit,
    CoachingError,
    CoachTrial,
    arm_label,
    coach_arms,
    converged_trial,
    delivery_order,
    direction_sign,
    expected_order,
    replay,
)
from ..outputs import atomic_output, refuse_existing
from ..parallel import RunnerConfig
from ..policies.oneshot import policy_folder as pf
from ..skills.spec import POUR_GOAL, POUR_SKILL, coach_parameter
from .replay import REPLAY_META_KEY, replay_meta
from .suite import EvalSuite, load_suite

DEFAULT_COACH_TRIALS = 12
ROLLOUTS_DIR = f"{pf.COACH_DIR}/rollouts"
EARLIER_DIR = f"{pf.COACH_DIR}/earlier"  # the trials of the inputs a coach changed away from, one folder each
PLOTS = {"rewards": "rewards.png", "delivered": "delivered.png"}
COACH_SEED_BASE = 700_000  # coaching episodes stay clear of eval (1000 + i) and self-evaluation (500 000 + ...)
PACKING_FRACTION = 0.6  # of steel balls poured into a box: what a container holds at most
STEEL_DENSITY = 7850.0  # kg/m^3
GOAL_MATCH_KG = 1e-9  # two goals this close are the same goal
ANSWER_RULE = {  # how the coached arm follows from the table (`CoachBandit.greedy`), stored with it
    "epsilon": "the tried arm of the highest value (first of a tie); an untried arm's 0 only steers the search",
    "model": "the tried arm whose mean F/T-delivered quantity came nearest the goal (coached ahead of a metered pour: "
             "of the arms that delivered the goal, the one that carried nearest the band's middle); the fit only "
             "steers the search"}


@dataclass(frozen=True)
class CoachInput:
    """What the person said: the goal and the coaching input."""

    goal_kg: float
    skill: str = "unscoop"
    axis: str = "pitch"
    direction: str = "down"

    def to_json(self) -> dict:
        return {"goal_g": round(1000 * self.goal_kg, 3), "skill": self.skill, "axis": self.axis,
                "direction": self.direction}


def _untried_towards_goal(report: dict[str, Any], means: dict[int, float], *, more: bool) -> list[int]:
    """The untried arms beyond the tried ones on the side that delivers more (`more`) or less: that side from the
    tried arms' slope where two were tried, else from `expected_order`."""
    arms = sorted(means)
    c = report["input"]
    prior = expected_order(c.get("skill", ""), c.get("axis", ""), c.get("direction", ""))
    order = delivery_order(arms, [means[a] for a in arms], prior)
    outwards = (order > 0) == more  # towards higher arm indices
    n = len(report.get("arms") or [])
    return list(range(max(arms) + 1, n)) if outwards else list(range(0, min(arms)))


def unmet_goal_advice(report: dict[str, Any]) -> str | None:
    """What to tell the person when no trial's F/T reading met the goal (None when one did): whether the tried arms
    made no difference (on the twin every tilt of the pour delivers all the scoop carries), every one fell short or
    went over, or two neighbouring arms stepped over the goal (this input cannot meet it), and what to try. From the
    robot's own readings only (the F/T's delivered grams per arm)."""
    trials = report.get("per_trial") or []
    if not trials or any(t.get("reached") for t in trials):
        return None
    goal_g, tol_g, axis = report["input"]["goal_g"], report["tolerance_g"], report["input"]["axis"]
    by_arm: dict[int, list[float]] = {}
    for t in trials:
        by_arm.setdefault(int(t["arm"]), []).append(1000 * float(t["delivered_kg"]))
    means = {arm: float(np.mean(g)) for arm, g in by_arm.items()}
    below = [a for a, g in means.items() if g < goal_g]
    above = [a for a, g in means.items() if g > goal_g]
    head = f"warning: no trial delivered {goal_g:g} +-{tol_g:g} g by the F/T"
    least, most = min(means.values()), max(means.values())
    if len(means) > 1 and most - least <= tol_g:
        carry = "up to carry less" if least > goal_g else "down to carry more"
        return (f"{head}; the {len(means)} tried arms made no difference ({least:.1f}-{most:.1f} g): this input does "
                f"not change the quantity here, coach another (e.g. --skill scoop --axis z --direction {carry})")
    if not above or not below:
        arm = (max if not above else min)(means, key=means.get)
        untried = _untried_towards_goal(report, means, more=not above)
        said = (f"every tried arm fell short (the most: {means[arm]:.1f} g, arm {arm})" if not above else
                f"every tried arm delivered more (the least: {means[arm]:.1f} g, arm {arm})")
        if untried:
            return (f"{head}; {said}, and the arms that would deliver {'more' if not above else 'less'} (arms "
                    f"{min(untried)}-{max(untried)}) are untried: more --trials")
        if not above:
            return (f"{head}; {said}: give a coaching input that carries more (e.g. --skill scoop --axis z "
                    f"--direction down)")
        return (f"{head}; {said}: coach the other direction, or an input that carries less (e.g. --skill scoop "
                f"--axis z --direction up)")
    lo = min(below, key=lambda a: goal_g - means[a])
    hi = min(above, key=lambda a: means[a] - goal_g)
    if abs(lo - hi) == 1:
        return (f"{head}; neighbouring arms step over it ({means[lo]:.1f} g at arm {lo}, {means[hi]:.1f} g at arm "
                f"{hi}): this input on {axis} cannot meet the goal, coach another (the scoop on z sets what the pour "
                f"carries) or set the goal at what an arm delivers")
    return (f"{head}; it lies between arm {lo} ({means[lo]:.1f} g) and arm {hi} ({means[hi]:.1f} g), and the arms "
            f"between are untried: more --trials")


def convergence_line(report: dict[str, Any]) -> str:
    """Where the run converged (3 greedy trials in a row within the tolerance of the goal, ground truth), or that it
    did not (`bandit.converged_trial` is None)."""
    criterion = f"{CONVERGED_RUN} greedy trials in a row within +-{report['tolerance_g']:g} g of the goal, ground truth"
    if report["converged_trial"] is None:
        return f"not converged within {report['trials']} trials ({criterion})"
    return f"converged ({criterion}) after {report['converged_trial']} trials"


@dataclass
class CoachResult:
    out: Path
    report: dict[str, Any]
    next_input: CoachInput | None = None  # the input the coach changed to after the last trial (the run ended there)

    def lines(self) -> list[str]:
        r = self.report
        c = r["input"]
        best = r["greedy_arm"]
        return [
            f"coaching: goal {c['goal_g']:g} g, {c['skill']} on {c['axis']} {c['direction']}, {r['method']}, "
            f"{r['trials']} {'full' if r['full_trials'] else 'branched'} trials",
            f"answer: {c['axis']} offset {arm_label(r['arms'][best], c['axis'])} (arm {best}); its trials delivered "
            f"{r['greedy_delivered_g']} g by the F/T" + (
                f", carrying {r['greedy_carried_g']} g to the metered pour (aimed at {r['target_g']:g} +-"
                f"{r['band_g']:g} g)" if r.get("quantity") == "carried" else ""),
            *([advice] if (advice := unmet_goal_advice(r)) else []),
            f"{convergence_line(r)}; wall {r['wall_s']:.0f} s",
            f"policy folder: {self.out} (table {self.out / pf.QTABLES_DIR / (r['qtable'] + '.json')})",
            f"trial dataset: {self.out / ROLLOUTS_DIR}",
            f"plots: {self.out / pf.COACH_DIR / PLOTS['rewards']}, {self.out / pf.COACH_DIR / PLOTS['delivered']}",
        ]


def coached_skill_index(sequence, skill: str) -> int:
    for i, spec in enumerate(sequence.skills):
        if spec.skill == skill and spec.has_demonstration:
            return i
    raise CoachingError(f"--skill {skill!r}: the policy's skill sequence ({' -> '.join(sequence.names)}) has no "
                        f"such demonstrated skill")


def container_capacity_kg(folder: Path, container: str = "target") -> float:
    """What the goal container holds at most (its inner volume packed with steel balls)."""
    from ..perception.objects import load_objects

    db = load_objects(folder / pf.OBJECTS_FILE)
    if container not in db:
        return float("inf")
    d = db[container].dimensions
    try:
        volume = float(d["inner_length"]) * float(d["inner_width"]) * float(d["inner_height"])
    except KeyError:
        return float("inf")
    return volume * PACKING_FRACTION * STEEL_DENSITY


def check_goal(policy: str | Path, goal_kg: float) -> None:
    """CoachingError (one line) for a goal at or below 0 g or beyond what the target container holds."""
    if not goal_kg > 0:
        raise CoachingError(f"--goal-g {1000 * goal_kg:g}: the goal must be more than 0 g")
    capacity = container_capacity_kg(pf.resolve_policy_folder(policy))
    if goal_kg > capacity:
        raise CoachingError(f"--goal-g {1000 * goal_kg:g}: the target container holds at most about "
                            f"{1000 * capacity:.0f} g")


def check_input(folder: Path, sequence, request: CoachInput, trials: int) -> int:
    """The coached skill's index; CoachingError (one line) for a request that cannot run."""
    check_goal(folder, request.goal_kg)
    if trials < 1:
        raise CoachingError(f"--trials {trials}: coaching needs at least 1 trial")
    direction_sign(request.axis, request.direction)
    return coached_skill_index(sequence, request.skill)


def coach_seed(seed: int) -> int:
    return COACH_SEED_BASE + 10_000 * seed


def pour_skill_indices(sequence) -> list[int]:
    """The skills of the sequence that pour (the unscoop): what a metered pour's goal is set on."""
    return [i for i, spec in enumerate(sequence.skills) if spec.skill == POUR_SKILL]


def pour_goal_values(sequence, goal_kg: float) -> dict[tuple[int, str], float]:
    """The tunables ((skill index, parameter) -> value, as `policy_with` takes them) that meter every pour of the
    sequence to `goal_kg`."""
    return {(i, POUR_GOAL): goal_kg for i in pour_skill_indices(sequence)}


def pour_goal_kg(sequence) -> float | None:
    """The goal (kg) the sequence's pour is metered to, or None for an open pour: what an eval scores the policy
    against."""
    goals = [sequence.skills[i].tunables[POUR_GOAL] for i in pour_skill_indices(sequence)
             if POUR_GOAL in sequence.skills[i].tunables]
    return float(goals[0]) if goals else None


def with_pour_goal(sequence, goal_kg: float | None):
    """The sequence with every pour metered to `goal_kg`, or open (the tunable removed) for None."""
    for i in pour_skill_indices(sequence):
        spec = sequence.skills[i]
        spec = spec.with_tunable(POUR_GOAL, goal_kg) if goal_kg is not None else spec.without_tunable(POUR_GOAL)
        sequence = sequence.replace_skill(i, spec)
    return sequence


def metered_tunables(sequence, goal_kg: float | None) -> dict[str, dict[str, float]]:
    """The tunables that make the pour metered to `goal_kg` (`unscoop.pour_goal`); {} for an open pour (None) or a
    sequence that does not pour."""
    if goal_kg is None or not pour_skill_indices(sequence):
        return {}
    return {POUR_SKILL: {POUR_GOAL: goal_kg}}


def trial_job(folder: Path, twin, suite: EvalSuite, sequence, index: int, parameter: str, arm_value: float,
              seed: int, *, branch: bytes | None = None, capture: bool = False, trace: bool = True,
              pour_goal_kg: float | None = None):
    """One coaching trial: the whole sequence on episode `seed`'s bed with skill `index`'s `parameter` at
    `arm_value`, branched from `branch` (the twin saved at that skill's start) or saving it (`capture`); with
    `pour_goal_kg` the pour is metered to it."""
    from .trials import TrialJob

    tunables = metered_tunables(sequence, pour_goal_kg)
    if arm_value:
        name = sequence.skills[index].skill
        tunables[name] = {**tunables.get(name, {}), parameter: arm_value}
    return TrialJob(str(folder), twin, seed=seed, n_balls=suite.ball_count_for(seed),
                    container_shift_m=suite.container_shift_m, max_steps=suite.max_episode_steps, trace=trace,
                    start_skill=index if branch is not None else None, branch=branch,
                    capture_at=index if capture else None, stop_skill=len(sequence) - 1, tunables=tunables)


def delivered_kg(result) -> float:
    """What the F/T says left the scoop over the target (kg; 0 where the pour did not weigh)."""
    value = result.ft_estimate.get("delivered_kg")
    return float(value) if value is not None else 0.0


def carried_kg(result) -> float | None:
    """What the F/T weighed the scoop carrying to the pour (kg: the payload held still before it); None where the
    trial never reached the pour."""
    value = result.ft_estimate.get("carried_kg")
    return float(value) if value is not None else None


def coached_quantity(sequence, index: int, pour_goal: float | None) -> str:
    """What the bandit's reward reads for coaching skill `index` (`learning.bandit.QUANTITIES`): the carried payload
    for a skill ahead of a metered pour (the pour then delivers the goal of it), else the delivered quantity."""
    pours = pour_skill_indices(sequence)
    return "carried" if pour_goal is not None and pours and index < min(pours) else "delivered"


def coach(policy: str | Path, out: str | Path, request: CoachInput, *, trials: int = DEFAULT_COACH_TRIALS,
          method: str = "epsilon", seed: int = 0, full_trials: bool = False, suite: EvalSuite | None = None,
          runner: RunnerConfig | None = None, settings: BanditSettings | None = None, overwrite: bool = False,
          progress: bool = True, between_trials=None, earlier: tuple[Path, ...] = (),
          publish_as: Path | None = None, pour: str = "metered") -> CoachResult:
    """Coach `policy` into `out` (see the module doc). `between_trials(bandit, row, trials_left)` is called after
    each trial; it may return a CoachInput of the same goal and skill with another axis or direction (a person at the
    robot changing the input): the run ends after that trial with its answer, and the result's `next_input` says
    what to run next. `earlier`: the folders of this coaching's earlier inputs (kept under EARLIER_DIR);
    `publish_as`: where `out` will be moved once the coaching is over (the tables' dataset paths), default `out`.
    `pour`: "metered" (the pour flicks out the goal by the F/T, in the trials and in the coached policy) or "open"."""
    from .evaluator import nominal_twin
    from .trials import run_trials

    t0 = time.perf_counter()
    folder = pf.resolve_policy_folder(policy)
    out = Path(out)
    if folder.resolve().is_relative_to(out.resolve()):
        raise CoachingError(f"--out {out} is the policy folder or holds it: write the coached policy to a new folder")
    refuse_existing(out, overwrite=overwrite, what="policy folder")
    publish_as = Path(publish_as or out)
    sequence = pf.read_skill_sequence(folder)
    index = check_input(folder, sequence, request, trials)
    if pour not in POURS:
        raise CoachingError(f"--pour {pour!r}: one of {', '.join(POURS)}")
    pour_goal = request.goal_kg if pour == "metered" else None
    settings = settings or BanditSettings()
    arms = coach_arms(request.axis, request.direction)
    quantity = coached_quantity(sequence, index, pour_goal)
    bandit = CoachBandit(arms, request.goal_kg, method, settings, seed,
                         expected_order(request.skill, request.axis, request.direction), quantity)
    suite = suite or load_suite()
    twin = nominal_twin(folder)
    runner = runner or RunnerConfig()
    episode = coach_seed(seed)
    parameter = coach_parameter(request.axis)

    def job(t: int, arm_value: float, branch: bytes | None = None, capture: bool = False):
        return trial_job(folder, twin, suite, sequence, index, parameter, arm_value,
                         episode + t if full_trials else episode, branch=branch, capture=capture,
                         pour_goal_kg=pour_goal)

    from tqdm import tqdm

    rows: list[dict[str, Any]] = []
    traces: list[list[dict]] = []
    greedy_history: list[int] = []
    value_history: list[list[float]] = []
    truths: list[float] = []
    branch = capture_trial = next_input = None
    tried: dict[float, tuple[int, Any]] = {}  # branched trials by arm value (see `same_as_trial`)
    planned = trials
    bar = tqdm(total=trials, desc="coach", unit="trial", disable=not progress, dynamic_ncols=True)
    try:
        for t in range(trials):
            arm = bandit.choose(t)
            value = bandit.arms[arm]
            first = not full_trials and branch is None  # runs from the start, saves the twin before the skill
            same_as = tried.get(value) if branch is not None else None
            if same_as is not None:  # the same branch and arm: the deterministic twin would repeat it exactly
                result = same_as[1]
            else:
                (result,) = run_trials([job(t, value, branch=branch, capture=first)], runner)
                if result.branched:
                    tried[value] = (t, result)
            if first:
                branch, capture_trial = result.captured, t
                if branch is None:
                    raise CoachingError(f"the trial never reached the {request.skill} (skill {index}): nothing to "
                                        "branch from; its skills: " + ", ".join(
                                            f"{s['skill']} {s['outcome']}" for s in result.skills))
            delivered = delivered_kg(result)
            truth = float(result.masses.get("target", 0.0))
            record = CoachTrial(t, arm, delivered, carried_kg(result))
            reward = bandit.update(record)
            greedy_history.append(bandit.greedy())
            value_history.append(bandit.values.tolist())
            truths.append(truth)
            row = {**record.to_json(), "arm_value": value, "reward": reward, "epsilon": settings.epsilon(t),
                   "reached": abs(delivered - request.goal_kg) <= settings.tolerance_kg,
                   "truth_delivered_kg": truth, "truth_spilled_kg": float(result.masses.get("spilled", 0.0)),
                   "seed": result.seed, "n_balls": result.n_balls, "branched": result.branched,
                   "first_step": result.first_step, "branched_from": capture_trial if result.branched else None,
                   "greedy_after": greedy_history[-1], "steps": result.steps,
                   "same_as_trial": None if same_as is None else same_as[0],
                   "wall_s": 0.0 if same_as is not None else round(result.wall_s, 2)}
            rows.append(row)
            traces.append(result.trace or [])
            bar.set_postfix_str(f"arm {arm_label(value, request.axis)} delivered {1000 * delivered:.1f} g (goal "
                                f"{1000 * request.goal_kg:g} g) reward {reward:+.2f} eps {settings.epsilon(t):.2f}")
            bar.update(1)
            if between_trials is not None:
                changed = between_trials(bandit, row, planned - t - 1)
                if changed is not None and (changed.axis, changed.direction) != (request.axis, request.direction):
                    if (changed.goal_kg, changed.skill) != (request.goal_kg, request.skill):
                        raise CoachingError("a change of input between trials keeps the goal and the skill: run "
                                            "`oneshot coach` again for another")
                    direction_sign(changed.axis, changed.direction)
                    next_input, trials = changed, t + 1  # this input's run ends here, with its answer
                    break
    finally:
        bar.close()

    greedy = bandit.greedy()
    tuned_value = bandit.arms[greedy]
    tuned = with_pour_goal(sequence, pour_goal)  # the coached policy meters its pour to the goal too (or pours open)
    spec = tuned.skills[index].with_tunable(parameter, tuned_value)
    tuned = tuned.replace_skill(index, spec)
    name = f"coach_{request.skill}_{request.axis}"
    previous = [json.loads((Path(e) / pf.COACH_REPORT_FILE).read_text()) for e in earlier]  # read once
    # the policy the person coached: for a later input of the same coaching, the one its first input started from
    origin = previous[0]["policy"] if previous else str(folder)
    report = {
        "format": BANDIT_FORMAT, "tool": f"oneshot-lerobot {__version__}", "policy": origin, "out": str(publish_as),
        "input": request.to_json(), "method": method, "trials": trials, "full_trials": full_trials, "seed": seed,
        "pour": pour, "quantity": quantity, "target_g": round(1000 * bandit.target_kg, 3),
        "band_g": round(1000 * bandit.band_kg, 3),
        "skill_index": index, "parameter": parameter, "unit": spec.tunable(parameter).unit, "arms": list(arms),
        "settings": settings.to_json(), "tolerance_g": 1000 * settings.tolerance_kg,
        "greedy_arm": greedy, "greedy_value": tuned_value,
        "greedy_delivered_g": [round(1000 * r["delivered_kg"], 1) for r in rows if r["arm"] == greedy],
        "greedy_carried_g": [None if r["carried_kg"] is None else round(1000 * r["carried_kg"], 1) for r in rows
                             if r["arm"] == greedy],
        "converged_trial": converged_trial(bandit.records, truths, request.goal_kg, greedy_history,
                                           settings.tolerance_kg),
        "values": bandit.values.tolist(), "counts": bandit.counts.tolist(), "value_history": value_history,
        "greedy_history": greedy_history, "suite": suite.to_dict(), "runner": runner.describe(), "qtable": name,
        "per_trial": rows, "trials_planned": planned,
        "changed_to": None if next_input is None else next_input.to_json(),
        "earlier": [r["input"] for r in previous],
    }
    # where this run's trials will be read from once the coaching is over: an input the coach changed away from
    # goes under EARLIER_DIR of the folder the last input's run becomes
    rollouts_home = (publish_as / earlier_dir(len(earlier) + 1, request.to_json()) / "rollouts" if next_input is not None
                     else publish_as / ROLLOUTS_DIR)
    answers = [a for a in read_answers(folder) if not (a["skill_index"] == index and a["parameter"] == parameter
                                                        and abs(a["goal_kg"] - request.goal_kg) < GOAL_MATCH_KG)]
    answers.append({"goal_kg": request.goal_kg, "skill": request.skill, "skill_index": index, "parameter": parameter,
                    "value": tuned_value, "method": method, "trials": trials})
    with atomic_output(out, overwrite=overwrite, what="policy folder") as staging:
        staging.mkdir()
        pf.copy_policy_files(folder, staging)
        shutil.rmtree(staging / pf.COACH_DIR, ignore_errors=True)
        for k, (folder_k, report_k) in enumerate(zip(earlier, previous), 1):  # earlier inputs' trials, plots, reports
            kept = staging / earlier_dir(k, report_k["input"])
            shutil.copytree(Path(folder_k) / pf.COACH_DIR, kept, ignore=shutil.ignore_patterns("earlier"))
            shutil.copy2(Path(folder_k) / pf.COACH_REPORT_FILE, kept / pf.COACH_REPORT_FILE)
        pf.write_skill_sequence(staging, tuned)
        _artefact(bandit, index, name, parameter, spec, request, method, seed, trials,
                  rollouts_home.resolve()).save(staging, overwrite=True)
        meta = {"format": BANDIT_FORMAT, "tool": f"oneshot-lerobot {__version__}", "policy": origin,
                "input": request.to_json(), "goal_kg": request.goal_kg, "method": method, "seed": seed,
                "quantity": quantity, "arms": list(arms), "settings": settings.to_json(), "skill_index": index,
                "parameter": parameter, "trials": rows,
                REPLAY_META_KEY: replay_meta(twin, container_shift_m=suite.container_shift_m,
                                             max_steps=suite.max_episode_steps)}
        from .selfeval import write_rollouts

        write_rollouts(staging / ROLLOUTS_DIR, traces, rows, meta, sequence.names, meta_file=COACH_META_FILE,
                       repo_id="local/oneshot_coach",
                       task=f"coaching: deliver {1000 * request.goal_kg:g} g ({request.skill}, {request.axis} "
                            f"{request.direction})",
                       description="Coaching trials of a one-shot policy on the MuJoCo twin (`oneshot coach`)",
                       tags=("coaching", "mujoco-twin"),
                       provenance=[f"policy: `{origin}`, goal {1000 * request.goal_kg:g} g, {request.skill} on "
                                   f"{request.axis} {request.direction}, {method}",
                                   f"bandit records in `{COACH_META_FILE}`"])
        report["wall_s"] = round(time.perf_counter() - t0, 1)
        plot_rewards(staging / pf.COACH_DIR / PLOTS["rewards"], value_history, arms, request.axis)
        plot_delivered(staging / pf.COACH_DIR / PLOTS["delivered"], rows, request.goal_kg, settings.tolerance_kg)
        (staging / pf.COACH_REPORT_FILE).write_text(json.dumps(report, indent=1, default=json_default))
        (staging / pf.COACH_ANSWERS_FILE).write_text(json.dumps({"format": BANDIT_FORMAT, "answers": answers},
                                                                indent=1))
        from ..learn import _write_lerobot_files

        _write_lerobot_files(staging)
    return CoachResult(out, report, next_input)


def earlier_dir(k: int, coach_input: dict) -> str:
    """Where the k-th input of a coaching (one the coach changed away from; `CoachInput.to_json()`, as its report
    stores it) keeps its trials, in the coached policy folder."""
    return f"{EARLIER_DIR}/{k}_{coach_input['skill']}_{coach_input['axis']}_{coach_input['direction']}"


def read_answers(folder: str | Path) -> list[dict]:
    """Every coached goal's answer in a policy folder ([] for an uncoached one)."""
    path = Path(folder) / pf.COACH_ANSWERS_FILE
    if not path.is_file():
        return []
    try:
        return list(json.loads(path.read_text())["answers"])
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise CoachingError(f"{path}: not a coaching answers file ({exc})") from None


def apply_goal(folder: str | Path, goal_kg: float) -> dict[tuple[int, str], float]:
    """The coached parameters ((skill index, parameter) -> value) that make the coached policy in `folder` deliver
    `goal_kg`: each interpolated between its coached goals. Where inputs were coached on different parameters (the
    scoop's z at one goal, then the pour's pitch at two), the ones coached at two or more goals are interpolated and
    one coached at a single goal keeps the value the folder holds; where every one was coached at a single goal,
    only those goals can be run."""
    from ..learning.bandit import goal_value

    if not goal_kg > 0:
        raise CoachingError(f"--goal-g {1000 * goal_kg:g}: the goal must be more than 0 g")
    answers = read_answers(folder)
    if not answers:
        raise CoachingError(f"--goal-g: {folder} has no coached goals ({pf.COACH_ANSWERS_FILE}); coach it first with "
                            "`oneshot coach`")
    by: dict[tuple[int, str], list[dict]] = {}
    for a in answers:
        by.setdefault((int(a["skill_index"]), a["parameter"]), []).append(a)
    if len(by) == 1:
        return {key: goal_value(rows, goal_kg) for key, rows in by.items()}
    ranged = {key: rows for key, rows in by.items() if len({round(float(r["goal_kg"]), 9) for r in rows}) > 1}
    if ranged:
        return {key: goal_value(rows, goal_kg) for key, rows in ranged.items()}
    at_goal = {key: goal_value(rows, goal_kg) for key, rows in by.items()
               if math.isclose(float(rows[0]["goal_kg"]), goal_kg, abs_tol=GOAL_MATCH_KG)}
    if not at_goal:
        goals = ", ".join(sorted({f"{1000 * float(rows[0]['goal_kg']):g}" for rows in by.values()}, key=float))
        raise CoachingError(f"--goal-g {1000 * goal_kg:g}: each coached input was coached at one goal ({goals} g): "
                            "coach one of them at a second goal to interpolate between")
    return at_goal


def goal_policy(folder: str | Path, goal_kg: float, out: str | Path, *, overwrite: bool = False) -> Path:
    """A copy of the coached policy in `folder` at `out` whose coached parameters deliver `goal_kg` (interpolated
    between its coached goals), its pour metered to `goal_kg` where the coached policy meters: what `oneshot eval
    --goal-g` evaluates."""
    values = apply_goal(folder, goal_kg)
    sequence = pf.read_skill_sequence(pf.resolve_policy_folder(folder))
    metered = {key: v for key, v in pour_goal_values(sequence, goal_kg).items()
               if POUR_GOAL in sequence.skills[key[0]].tunables}
    return policy_with(folder, {**values, **metered}, out, overwrite=overwrite)


def policy_with(folder: str | Path, values: dict[tuple[int, str], float], out: str | Path, *,
                overwrite: bool = False) -> Path:
    """A copy of the policy in `folder` at `out` with tunables set ((skill index, parameter) -> value)."""
    folder = pf.resolve_policy_folder(folder)
    sequence = pf.read_skill_sequence(folder)
    for (index, name), value in values.items():
        sequence = sequence.replace_skill(index, sequence.skills[index].with_tunable(name, value))
    with atomic_output(out, overwrite=overwrite, what="policy folder") as staging:
        staging.mkdir()
        pf.copy_policy_files(folder, staging)
        pf.write_skill_sequence(staging, sequence)
        from ..learn import _write_lerobot_files

        _write_lerobot_files(staging)
    return Path(out)


def _artefact(bandit: CoachBandit, index: int, name: str, parameter: str, spec, request: CoachInput, method: str,
              seed: int, trials: int, rollouts: Path):
    tunable = spec.tunable(parameter)
    lower, upper = min(bandit.arms), max(bandit.arms)
    actions = (pf.QTableVariable(f"{request.axis}_offset", tunable.unit, lower, upper, values=bandit.arms),)
    hyper = {"format": BANDIT_FORMAT, "method": method, "settings": bandit.settings.to_json(),
             "input": request.to_json(), "goal_kg": request.goal_kg, "counts": bandit.counts.tolist(),
             "epsilon_schedule": [bandit.settings.epsilon(t) for t in range(trials)],
             "answer": ANSWER_RULE[method], "quantity": bandit.quantity, "target_kg": bandit.target_kg,
             "band_kg": bandit.band_kg}
    return pf.QTableArtefact(skill=spec.skill, skill_index=index, parameter=parameter, states=(), actions=actions,
                             table=bandit.values, hyper_parameters=hyper, seed=seed, episodes=trials,
                             rollout_dataset=pf.RolloutSource(None, str(rollouts), tuple(range(trials))), name=name)


# ---------------------------------------------------------------------------------------------- offline
def rebuild_offline(rollouts: str | Path) -> CoachBandit:
    """The bandit rebuilt from a coaching trial dataset's records alone (no simulator)."""
    from ..dataset_io.reading import DatasetError, open_metadata

    rollouts = Path(rollouts)
    try:
        open_metadata(rollouts)
    except DatasetError as exc:
        raise CoachingError(f"--rollouts {rollouts}: {exc}") from None
    path = rollouts / COACH_META_FILE
    if not path.is_file():
        raise CoachingError(f"--rollouts {rollouts}: a LeRobot dataset but not a coaching trial dataset (no "
                            f"{COACH_META_FILE})")
    meta = json.loads(path.read_text())
    if meta.get("format") != BANDIT_FORMAT:
        raise CoachingError(f"--rollouts {rollouts}: {COACH_META_FILE} has format {meta.get('format')!r}, not "
                            f"{BANDIT_FORMAT!r}")
    try:
        settings = BanditSettings(**meta["settings"])
        records = [CoachTrial.from_json(r) for r in meta["trials"]]
        c = meta["input"]
        order = expected_order(c["skill"], c["axis"], c["direction"])
        return replay(meta["arms"], float(meta["goal_kg"]), meta["method"], settings, int(meta["seed"]), records, order,
                      meta.get("quantity", "delivered"))
    except CoachingError:
        raise
    except KeyError as exc:
        raise CoachingError(f"--rollouts {rollouts}: {COACH_META_FILE} lacks {exc}: the dataset was changed after "
                            "coaching wrote it") from None
    except (TypeError, ValueError, IndexError) as exc:
        raise CoachingError(f"--rollouts {rollouts}: {COACH_META_FILE}: {exc}") from None


# ---------------------------------------------------------------------------------------------- plots
def plot_rewards(path: Path, value_history: list[list[float]], arms, axis: str) -> Path:
    """The paper's figure: the expected reward of every arm (moves along `axis` in mm, turns in rad) over the
    trials."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    values = np.array(value_history)
    fig, ax = plt.subplots(figsize=(7, 4))
    for k, arm in enumerate(arms):
        ax.plot(np.arange(1, len(values) + 1), values[:, k], label=arm_label(arm, axis))
    ax.set_xlabel("trial")
    ax.set_ylabel("expected reward")
    ax.set_title("expected reward per arm")
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_delivered(path: Path, rows: list[dict], goal_kg: float, tolerance_kg: float) -> Path:
    """Delivered grams per trial (the F/T's, and the twin's truth) and the goal band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.arange(1, len(rows) + 1)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.axhspan(1000 * (goal_kg - tolerance_kg), 1000 * (goal_kg + tolerance_kg), color="tab:green", alpha=0.2,
               label="goal band")
    ax.plot(t, [1000 * r["delivered_kg"] for r in rows], "o-", label="delivered (F/T)")
    ax.plot(t, [1000 * r["truth_delivered_kg"] for r in rows], "x", label="delivered (twin truth)")
    ax.set_xlabel("trial")
    ax.set_ylabel("g")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
