"""Coaching over policies learned from several demonstrations, both bandit methods, beside the issue's goals.

For each demo seed (policies learned as in benchmarks/selfeval.py, cached under --cache) and coaching seed, coach
the unscoop on (pitch, down) to each --goals-g (branched trials, --trials each) with --methods, then report:
1. trials until the greedy arm delivered within +-5 g of the goal (ground truth) on 3 consecutive trials: median
   per method (goal <= 10; the paper: within 30);
2. the coached policy (the first coaching seed's) on --episodes eval episodes of the default suite: share with
   |transferred - G| <= 5 g (goal >= 80%) and spilled <= 10 g;
3. with two or more goals, the goal between the first two, by interpolation (`oneshot eval --goal-g`): share within
   +-5 g (goal >= 70%).
Every figure is printed beside its goal, per method.

Run:  .venv/bin/python benchmarks/coaching.py [--seeds 0 101 202] [--coach-seeds 0 1 2 3 4] [--goals-g 15 25 35]
      [--methods epsilon model] [--trials 12] [--episodes 20]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("SVT_LOG", "1")

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
GOAL_TRIALS = 10
GOAL_WITHIN_PC = 80.0
GOAL_INTERPOLATED_PC = 70.0
TOLERANCE_KG = 0.005
MAX_SPILL_KG = 0.010


def within(eval_info: dict, goal_kg: float) -> float:
    """Per cent of episodes with |transferred - goal| <= 5 g and at most 10 g spilled (ground truth)."""
    eps = eval_info["per_episode"]
    ok = [abs(e["transferred_g"] / 1000 - goal_kg) <= TOLERANCE_KG and e["spilled_g"] / 1000 <= MAX_SPILL_KG
          for e in eps]
    return 100.0 * sum(ok) / max(len(ok), 1)


def main() -> int:
    import numpy as np

    from benchmarks.selfeval import policy_for
    from oneshot_lerobot.evaluation import evaluate
    from oneshot_lerobot.evaluation.coaching import CoachInput, coach, goal_policy
    from oneshot_lerobot.evaluation.suite import load_suite

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 101, 202])
    ap.add_argument("--coach-seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--goals-g", type=float, nargs="+", default=[15.0, 25.0, 35.0])
    ap.add_argument("--methods", nargs="+", default=["epsilon", "model"])
    ap.add_argument("--trials", type=int, default=12)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--cache", default=str(REPO / "out" / "bench_selfeval"))
    ap.add_argument("--out", default=str(REPO / "out" / "bench_coaching"))
    args = ap.parse_args()
    out = Path(args.out)
    suite = load_suite().replace(episodes=args.episodes)
    converged: dict[str, list] = {m: [] for m in args.methods}
    hits: dict[str, list] = {m: [] for m in args.methods}
    interpolated: dict[str, list] = {m: [] for m in args.methods}
    for seed in args.seeds:
        policy, _ = policy_for(seed, Path(args.cache))
        for method in args.methods:
            for goal_g in args.goals_g:
                for cs in args.coach_seeds:
                    folder = out / str(seed) / method / f"{goal_g:g}g" / str(cs)
                    result = coach(policy, folder, CoachInput(goal_g / 1000.0),
                                   trials=args.trials, method=method, seed=cs, overwrite=True, progress=False)
                    converged[method].append(result.report["converged_trial"])
                    print(f"demo seed {seed} {method} goal {goal_g:g} g coach seed {cs}: converged after "
                          f"{result.report['converged_trial']} trials, answer {result.report['greedy_value']:+.2f}")
                first = out / str(seed) / method / f"{goal_g:g}g" / str(args.coach_seeds[0])
                info = evaluate(first, out / str(seed) / method / f"{goal_g:g}g" / "eval", suite=suite,
                                workers=args.workers, overwrite=True, progress=False, rollouts=False,
                                videos=0).info
                hits[method].append(within(info, goal_g / 1000.0))
                print(f"demo seed {seed} {method} goal {goal_g:g} g: {hits[method][-1]:.0f}% within +-5 g")
            if len(args.goals_g) >= 2:  # coach one policy at the first two goals, evaluate the one between
                g1, g2 = args.goals_g[:2]
                both = out / str(seed) / method / "both"
                coach(out / str(seed) / method / f"{g1:g}g" / str(args.coach_seeds[0]), both,
                      CoachInput(g2 / 1000.0), trials=args.trials, method=method, seed=args.coach_seeds[0],
                      overwrite=True, progress=False)
                middle = (g1 + g2) / 2
                derived = goal_policy(both, middle / 1000.0, out / str(seed) / method / "between_policy", overwrite=True)
                info = evaluate(derived, out / str(seed) / method / "between_eval", suite=suite, workers=args.workers,
                                overwrite=True, progress=False, rollouts=False, videos=0).info
                interpolated[method].append(within(info, middle / 1000.0))
                print(f"demo seed {seed} {method} goal {middle:g} g (interpolated): {interpolated[method][-1]:.0f}%")
    print()
    for method in args.methods:
        done = [c for c in converged[method] if c is not None]
        med = float(np.median(done)) if len(done) == len(converged[method]) and done else float("inf")
        print(f"{method}: trials to converge median {med:g} (goal <= {GOAL_TRIALS}; {len(done)}/"
              f"{len(converged[method])} converged); within +-5 g worst {min(hits[method]):.0f}% (goal >= "
              f"{GOAL_WITHIN_PC:g}%)" + (f"; interpolated worst {min(interpolated[method]):.0f}% (goal >= "
                                          f"{GOAL_INTERPOLATED_PC:g}%)" if interpolated[method] else ""))
    (out / "results.json").write_text(json.dumps({"converged": converged, "within_pc": hits,
                                                  "interpolated_pc": interpolated}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
