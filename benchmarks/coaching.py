"""Coaching over policies learned from several demonstrations, both bandit methods, beside the issue's goals.

For each demo seed (its self-evaluated policy, cached by benchmarks/selfeval.py under --cache) and coaching seed
(one bed each, as `oneshot coach --seed`):
- `--pour metered` (the default, as `oneshot coach`): the pour is metered to the goal (flicked out and weighed with
  the F/T after each flick, `unscoop.pour_goal`). The partial goals (--goals-g, default 15 25 35 g) are coached with
  the paper's input, the unscoop on pitch, down; the full goal (--full-goal-g, the paper's 100 g, more than the
  demonstrated scoop carries on some beds) on the scoop, z (a deeper scoop carries more; the metered pour then
  delivers the goal of it), as the issue says; that bandit is rewarded on the payload the F/T weighed the scoop
  carrying to the pour, aimed 20-40 g above the goal (`bandit.CARRY_RESERVE_KG`, as `oneshot coach`). Its
  direction is the one a person watching the bed's uncoached trial gives (`bandit.scoop_direction`, as make
  demo): down, dig deeper, unless the F/T weighed the scoop carrying more than that band, then up;
- `--pour open` (the pour of before: all that leaves at the coached tilt): the partial goals are coached on the
  scoop, z, up (a shallower scoop carries less), the full goal on the scoop, z, in the direction a person watching
  the uncoached trial would say (down where it delivered less, up where more): an open pour of this open-front
  scoop is all or nothing (README);
- trials branch from one saved twin state at the coached skill's start. The twin is deterministic (an arm replayed
  from the same state delivers the same grams), so each arm of a bed (and, metered, of a goal) runs once and every
  bandit (methods) plays on those outcomes (`learning.bandit.simulate`, the choose -> trial -> update loop of
  `oneshot coach`). One real `oneshot coach` run per demo checks this: its trials must match the memoised outcomes
  gram for gram.
Figures, each beside its goal:
1. trials until the greedy arm delivered within +-5 g of the goal (ground truth) on 3 consecutive trials: median
   per method (goal <= 10; the paper: within 30);
2. the coached policy (the first coaching seed's answer) on --episodes eval episodes of the default suite
   (containers moved up to +-5 cm, 270-330 balls): share with |transferred - G| <= 5 g and spilled <= 10 g (goal >=
   80%);
3. the goal between the first and last partial goals by interpolation (`oneshot eval --goal-g`, from a policy
   really coached at both): share within +-5 g (goal >= 70%);
4. |F/T delivered - true delivered| over every coached eval episode (goals: median <= 2 g, p90 <= 4 g; also
   benchmarks/ft_delivered.py's, over uncoached episodes).

Run:  .venv/bin/python benchmarks/coaching.py [--seeds 0 101 202] [--coach-seeds 0 1 2 3 4] [--goals-g [15 25 35]]
      [--full-goal-g 100] [--methods epsilon model] [--trials 12] [--episodes 20] [--pour metered|open]
      [--eval-methods epsilon] [--eval-goals-g 25 100] [--bandit-only]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("SVT_LOG", "1")

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from oneshot_lerobot.learning.bandit import GOAL_TOLERANCE_KG as TOLERANCE_KG  # noqa: E402  (the one +-5 g band)

GOAL_TRIALS = 10
GOAL_WITHIN_PC = 80.0
GOAL_INTERPOLATED_PC = 70.0
FT_MEDIAN_G, FT_P90_G = 2.0, 4.0  # |F/T delivered - true|: the limits (one ball is 4.1 g)
# the coached skill and axis per pour, for the partial goals and for the full goal
INPUTS = {"metered": {"partial": ("unscoop", "pitch"), "full": ("scoop", "z")},
          "open": {"partial": ("scoop", "z"), "full": ("scoop", "z")}}
OPEN_GOAL = -1  # the arm table's goal key of an open pour (its outcomes do not depend on the goal)
OUTCOME_FIELDS = 4  # an arm table's outcome: F/T delivered, true delivered, spilled, F/T carried


def within(eval_info: dict, goal_kg: float) -> float:
    """Per cent of episodes with |transferred - goal| <= 5 g and at most 10 g spilled (ground truth; the eval's own
    rule, `report.within_goal`)."""
    from oneshot_lerobot.evaluation.report import within_goal

    ok = [within_goal(e["transferred_g"] / 1000, e["spilled_g"] / 1000, goal_kg) for e in eval_info["per_episode"]]
    return 100.0 * sum(ok) / max(len(ok), 1)


def ft_errors_g(eval_info: dict) -> list[float]:
    """|F/T delivered - true delivered| (g) per eval episode whose pour was weighed (the robot's own measure of what
    it delivered, what the bandit's reward reads, against the twin's target container)."""
    out = []
    for e in eval_info["per_episode"]:
        ft = (e.get("ft_estimate_g") or {}).get("delivered_g")
        if ft is not None:
            out.append(abs(ft - e["transferred_g"]))
    return out


def coach_direction(pour: str, table: ArmTable, bed: int, goal_kg: float, *, partial: bool) -> str:
    """The coached direction for a goal, as a person watching the uncoached trial on `bed` would give it. Metered:
    the paper's input, down, on the pour; for the full goal, the scoop's depth by what the F/T weighed it carrying
    (`bandit.scoop_direction`, as make demo: down, dig deeper, unless it carries more than its band). Open: up for
    a partial goal (a shallower scoop), and for the full goal more (down) or less (up) by what it delivered."""
    from oneshot_lerobot.learning.bandit import scoop_direction

    if pour == "metered":
        return "down" if partial else scoop_direction(table.uncoached[bed][3], goal_kg)
    if partial:
        return "up"
    return "down" if table.uncoached[bed][1] < goal_kg else "up"


class ArmTable:
    """The outcome of every (bed, goal, arm) trial run so far: (F/T delivered kg, true delivered kg, spilled kg, F/T
    carried kg or None). An open pour's outcomes do not depend on the goal (key OPEN_GOAL); a metered pour's do (its
    pour_goal)."""

    def __init__(self, folder: Path, suite, workers: int, pour: str, skill: str, axis: str,
                 cache: Path | None = None) -> None:
        from oneshot_lerobot.evaluation.coaching import coached_skill_index
        from oneshot_lerobot.evaluation.evaluator import nominal_twin
        from oneshot_lerobot.parallel import RunnerConfig
        from oneshot_lerobot.policies.oneshot import policy_folder as pf
        from oneshot_lerobot.skills.spec import coach_parameter

        self.folder, self.suite, self.pour = folder, suite, pour
        self.skill, self.axis = skill, axis
        self.twin = nominal_twin(folder)
        self.sequence = pf.read_skill_sequence(folder)
        self.index = coached_skill_index(self.sequence, self.skill)
        self.parameter = coach_parameter(self.axis)
        self.runner = RunnerConfig(workers=workers)
        self.branches: dict[int, bytes] = {}
        self.uncoached: dict[int, tuple[float, float, float]] = {}
        self.outcomes: dict[tuple[int, int, float], tuple[float, float, float]] = {}
        self.trials_run = 0
        self.cache = cache  # a JSON of the outcomes so far: a re-run (e.g. another method) replays them
        if cache is not None and cache.is_file():
            saved = json.loads(cache.read_text())
            if all(len(v) == OUTCOME_FIELDS for v in saved["uncoached"].values()):  # else: from before carried
                self.uncoached = {int(k): tuple(v) for k, v in saved["uncoached"].items()}
                self.outcomes = {(int(b), int(g), float(a)): tuple(v) for b, g, a, *v in saved["outcomes"]}

    def goal_key(self, goal_kg: float) -> int:
        return round(goal_kg * 1e6) if self.pour == "metered" else OPEN_GOAL  # mg

    def save(self) -> None:
        if self.cache is not None:
            self.cache.parent.mkdir(parents=True, exist_ok=True)
            self.cache.write_text(json.dumps({"uncoached": {str(k): v for k, v in self.uncoached.items()},
                                              "outcomes": [[*k, *v] for k, v in self.outcomes.items()]}))

    def _job(self, bed: int, goal: int, value: float, capture: bool = False):
        from oneshot_lerobot.evaluation.coaching import trial_job

        return trial_job(self.folder, self.twin, self.suite, self.sequence, self.index, self.parameter, value, bed,
                         branch=None if capture else self.branches[bed], capture=capture, trace=False,
                         pour_goal_kg=goal / 1e6 if goal != OPEN_GOAL else None)

    @staticmethod
    def _outcome(result) -> tuple[float, float, float, float | None]:
        from oneshot_lerobot.evaluation.coaching import carried_kg, delivered_kg

        return (delivered_kg(result), float(result.masses.get("target", 0.0)),
                float(result.masses.get("spilled", 0.0)), carried_kg(result))

    def capture(self, beds: list[int]) -> None:
        """The uncoached trial of each bed (an open pour), saving the twin at the coached skill's start."""
        from oneshot_lerobot.evaluation.trials import run_trials

        todo = [b for b in beds if b not in self.branches]
        for bed, result in zip(todo, run_trials([self._job(b, OPEN_GOAL, 0.0, capture=True) for b in todo],
                                                self.runner)):
            self.branches[bed] = result.captured
            self.uncoached[bed] = self._outcome(result)
            self.trials_run += 1
        self.save()

    def _branch(self, bed: int) -> None:
        if bed not in self.branches:
            self.capture([bed])

    def get(self, keys: list[tuple[int, int, float]]) -> list[tuple[float, float, float]]:
        from oneshot_lerobot.evaluation.trials import run_trials

        todo = sorted({k for k in keys if k not in self.outcomes})
        for bed in sorted({b for b, _, _ in todo}):
            self._branch(bed)
        for key, result in zip(todo, run_trials([self._job(*k) for k in todo], self.runner)):
            self.outcomes[key] = self._outcome(result)
            self.trials_run += 1
        if todo:
            self.save()
        return [self.outcomes[k] for k in keys]


def main() -> int:
    import numpy as np

    from oneshot_lerobot.evaluation import evaluate
    from oneshot_lerobot.evaluation.coaching import (
        CoachInput,
        coach,
        coach_seed,
        coached_quantity,
        goal_policy,
        policy_with,
        pour_goal_values,
    )
    from oneshot_lerobot.evaluation.suite import load_suite
    from oneshot_lerobot.learning.bandit import (
        CoachBandit,
        arm_label,
        coach_arms,
        converged_trial,
        expected_order,
        simulate,
    )

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 101, 202])
    ap.add_argument("--coach-seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--goals-g", type=float, nargs="*", default=[15.0, 25.0, 35.0],
                    help="the partial goals (none: the full goal alone, its real `oneshot coach` run the memo check)")
    ap.add_argument("--full-goal-g", type=float, default=100.0)
    ap.add_argument("--methods", nargs="+", default=["epsilon", "model"])
    ap.add_argument("--trials", type=int, default=12)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--cache", default=str(REPO / "out" / "bench_selfeval"))
    ap.add_argument("--out", default=str(REPO / "out" / "bench_coaching"))
    ap.add_argument("--eval-methods", nargs="+", default=None,
                    help="the methods whose coached policies are evaluated (default: every --methods); a metered "
                         "pour meters alike from every arm that reaches level, so one method's eval may do")
    ap.add_argument("--pour", choices=("metered", "open"), default="metered",
                    help="metered: every goal coached on the unscoop's pitch, the pour metered to it (default); open: "
                         "the pour of before, the goals coached on the scoop's depth")
    ap.add_argument("--eval-goals-g", type=float, nargs="+", default=None,
                    help="the goals whose coached policies are evaluated (default: the middle partial goal and the "
                         "full goal)")
    ap.add_argument("--bandit-only", action="store_true",
                    help="trials to converge only (no real coaching run, no evaluations); outcomes are kept in "
                         "OUT/<seed>/arm_table.json and replayed by the next run")
    args = ap.parse_args()
    eval_methods = args.eval_methods or args.methods
    eval_goals_g = {round(g, 6) for g in (args.eval_goals_g or
                                          [*args.goals_g[len(args.goals_g) // 2:][:1], args.full_goal_g])}
    out = Path(args.out)
    suite = load_suite()
    eval_suite = suite.replace(episodes=args.episodes)
    goals = [g / 1000.0 for g in args.goals_g] + [args.full_goal_g / 1000.0]
    converged: dict[str, dict[str, list]] = {m: {f"{1000 * g:g}": [] for g in goals} for m in args.methods}
    hits: dict[str, list] = {}
    interpolated: list[float] = []
    ft_errors: list[float] = []  # g, over every coached eval episode
    checks: list[str] = []
    memo_ok = True  # every real `oneshot coach` run saw the outcomes the bandits were replayed on
    for seed in args.seeds:
        t0 = time.perf_counter()
        policy = Path(args.cache) / str(seed) / "tuned"
        if not (policy / "skill_sequence.json").is_file():
            print(f"demo seed {seed}: no self-evaluated policy at {policy}: run benchmarks/selfeval.py --seeds "
                  f"{seed} first")
            return 2
        tables: dict[tuple[str, str], ArmTable] = {}
        for skill, axis in INPUTS[args.pour].values():
            if (skill, axis) not in tables:
                name = f"arm_table_{args.pour}" + ("" if (skill, axis) == INPUTS[args.pour]["partial"] else f"_{skill}")
                tables[(skill, axis)] = ArmTable(policy, suite, args.workers, args.pour, skill, axis,
                                                 out / str(seed) / f"{name}.json")
        partial_table, full_table = (tables[INPUTS[args.pour][k]] for k in ("partial", "full"))
        beds = [coach_seed(cs) for cs in args.coach_seeds]
        for t in tables.values():
            t.capture([b for b in beds if b not in t.uncoached])
        bandits, tags = [], []
        for cs, bed in zip(args.coach_seeds, beds):
            for goal in goals:
                table = partial_table if goal in goals[:-1] else full_table
                direction = coach_direction(args.pour, table, bed, goal, partial=goal in goals[:-1])
                arms = coach_arms(table.axis, direction)
                quantity = coached_quantity(table.sequence, table.index, goal if args.pour == "metered" else None)
                for method in args.methods:
                    bandits.append(CoachBandit(arms, goal, method, seed=cs, quantity=quantity,
                                               order=expected_order(table.skill, table.axis, direction)))
                    tags.append((cs, bed, goal, method, arms, table))

        def outcomes(batch):
            got: dict[int, tuple[float, float, float]] = {}
            for t in tables.values():  # each table's trials in one batch of jobs
                mine = [(i, arm) for i, arm in batch if tags[i][5] is t]
                for (i, _), o in zip(mine, t.get([(tags[i][1], t.goal_key(tags[i][2]), tags[i][4][arm])
                                                  for i, arm in mine])):
                    got[i] = o
            return [(got[i][0], got[i][1], got[i][3]) for i, _ in batch]

        histories = simulate(bandits, args.trials, outcomes)
        answers: dict[tuple[float, str], tuple[float, ArmTable]] = {}  # (goal, method) -> the coached arm
        for bandit, (cs, bed, goal, method, arms, table), (greedy, truths) in zip(bandits, tags, histories):
            c = converged_trial(bandit.records, truths, goal, greedy, TOLERANCE_KG)
            converged[method][f"{1000 * goal:g}"].append(c)
            if cs == args.coach_seeds[0]:
                answers[(goal, method)] = (arms[bandit.greedy()], table)
            tried = table.outcomes[(bed, table.goal_key(goal), arms[bandit.greedy()])]  # a tried arm answers
            print(f"demo seed {seed} coach seed {cs} goal {1000 * goal:g} g {method}: converged after {c} trials, "
                  f"answer {table.skill} {arm_label(arms[bandit.greedy()], table.axis)} delivering "
                  f"{1000 * tried[1]:.1f} g" + (f", carrying {1000 * tried[3]:.1f} g to the pour"
                                                 if bandit.quantity == "carried" and tried[3] is not None else "") +
                  f" (uncoached {1000 * table.uncoached[bed][1]:.1f} g)", flush=True)
        trials_run = sum(t.trials_run for t in tables.values())
        if args.bandit_only:
            print(f"demo seed {seed}: {trials_run} twin trials, {time.perf_counter() - t0:.0f} s")
            continue
        partial = len(goals) > 1
        # one real `oneshot coach` run: it must see the memoised outcomes (the lowest partial goal's, or the full
        # goal's where no partial goal runs)
        table = partial_table if partial else full_table
        skill, axis = table.skill, table.axis
        lo, hi = goals[0], goals[-2 if partial else -1]
        first = out / str(seed) / ("coached_lo" if partial else "coached_full")
        real_direction = coach_direction(args.pour, table, beds[0], lo, partial=partial)
        real = coach(policy, first, CoachInput(lo, skill, axis, real_direction), trials=args.trials,
                     method=args.methods[0], seed=args.coach_seeds[0], overwrite=True, progress=False, pour=args.pour)
        rows = real.report["per_trial"]
        bed = beds[0]
        memo = table.get([(bed, table.goal_key(lo), r["arm_value"]) for r in rows])
        same = sum(abs(r["delivered_kg"] - m[0]) < 1e-9 and (r["carried_kg"] or 0.0) == (m[3] or 0.0)
                   for r, m in zip(rows, memo))
        checks.append(f"demo seed {seed}: `oneshot coach` ({skill} {axis}, {1000 * lo:g} g) matched the memoised "
                      f"outcomes on {same}/{len(rows)} trials")
        print(checks[-1])
        memo_ok = memo_ok and same == len(rows)
        both = out / str(seed) / "coached_lo_hi"
        if partial:
            coach(first, both, CoachInput(hi, skill, axis, real_direction), trials=args.trials,
                  method=args.methods[0], seed=args.coach_seeds[0], overwrite=True, progress=False, pour=args.pour)
        # evaluations: each distinct coached policy once (an open pour's by its arm, a metered one's by arm and goal)
        evaluated: dict[tuple[str, float, int], dict] = {}
        for (goal, method), (value, t) in sorted(answers.items(), key=lambda kv: kv[0]):
            if round(1000 * goal, 6) not in eval_goals_g or method not in eval_methods:
                continue
            key = (t.skill, value, t.goal_key(goal))
            name = (f"{t.skill}_{t.axis}{value:+.4g}" if t is not partial_table else f"{t.axis}{value:+.4g}") + \
                ("" if key[2] == OPEN_GOAL else f"_{1000 * goal:g}g")
            if key not in evaluated:
                values = {(t.index, t.parameter): value}
                if args.pour == "metered":
                    values.update(pour_goal_values(t.sequence, goal))
                folder = policy_with(policy, values, out / str(seed) / name, overwrite=True)
                evaluated[key] = evaluate(folder, out / str(seed) / f"eval_{name}", suite=eval_suite,
                                          workers=args.workers, overwrite=True, progress=False, rollouts=False,
                                          videos=0).info
                ft_errors.extend(ft_errors_g(evaluated[key]))
            pc = within(evaluated[key], goal)
            hits.setdefault(f"{method} {1000 * goal:g} g", []).append(pc)
            med = evaluated[key]["aggregated"]["median_transferred_g"]
            print(f"demo seed {seed} goal {1000 * goal:g} g {method}: {t.skill} {arm_label(value, t.axis)}, {pc:.0f}% "
                  f"of {args.episodes} eval episodes within +-5 g (median {med:.1f} g)", flush=True)
        if not partial:
            print(f"demo seed {seed}: {sum(t.trials_run for t in tables.values())} twin trials, "
                  f"{time.perf_counter() - t0:.0f} s", flush=True)
            continue
        middle = (lo + hi) / 2
        derived = goal_policy(both, middle, out / str(seed) / "between_policy", overwrite=True)
        info = evaluate(derived, out / str(seed) / "between_eval", suite=eval_suite, workers=args.workers,
                        overwrite=True, progress=False, rollouts=False, videos=0).info
        interpolated.append(within(info, middle))
        ft_errors.extend(ft_errors_g(info))
        print(f"demo seed {seed} goal {1000 * middle:g} g interpolated between {1000 * lo:g} and {1000 * hi:g} g: "
              f"{interpolated[-1]:.0f}% within +-5 g (median {info['aggregated']['median_transferred_g']:.1f} g); "
              f"{sum(t.trials_run for t in tables.values())} twin trials, {time.perf_counter() - t0:.0f} s")
    print()
    for check in checks:
        print(check)
    for method in args.methods:
        every = [c for cs in converged[method].values() for c in cs]
        done = [c for c in every if c is not None]
        med = float(np.median([c if c is not None else np.inf for c in every]))
        per_goal = ", ".join(f"{g} g {float(np.median([c if c is not None else np.inf for c in cs])):g}"
                             for g, cs in converged[method].items())
        print(f"{method}: trials to converge, median {med:g} (goal <= {GOAL_TRIALS}; the paper: within 30); "
              f"{len(done)}/{len(every)} converged within {args.trials} trials; per goal: {per_goal}")
    for name, pcs in hits.items():
        print(f"coached policy {name}: within +-5 g, worst demo {min(pcs):.0f}%, median {float(np.median(pcs)):.0f}% "
              f"(goal >= {GOAL_WITHIN_PC:g}%)")
    if interpolated:
        print(f"interpolated goal: within +-5 g, worst demo {min(interpolated):.0f}%, median "
              f"{float(np.median(interpolated)):.0f}% (goal >= {GOAL_INTERPOLATED_PC:g}%)")
    if ft_errors:
        print(f"F/T delivered vs true over {len(ft_errors)} coached eval episodes: median "
              f"{float(np.median(ft_errors)):.2f} g (goal <= {FT_MEDIAN_G:g} g), p90 "
              f"{float(np.percentile(ft_errors, 90)):.2f} g (goal <= {FT_P90_G:g} g), max {max(ft_errors):.2f} g")
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps({"pour": args.pour, "converged": converged, "within_pc": hits,
                                                  "interpolated_pc": interpolated, "checks": checks,
                                                  "ft_error_g": ft_errors}, indent=1))
    if not memo_ok:
        print("the memoised outcomes differ from a real `oneshot coach` run: the bandit figures above are not valid")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
