"""The wrist F/T's delivered quantity against the twin's truth, over eval episodes, beside the issue's limits.

The unscoop weighs the payload held still before the pour and after orienting back; their difference is what the
robot says it delivered. For each demo seed (policies learned as in benchmarks/selfeval.py, cached under --cache),
--episodes full episodes of the default suite (containers moved +-5 cm, 270-330 balls): |F/T delivered - true
delivered| (g), median and p90 over all of them (limits: 2 g and 4 g; one ball is 4.1 g), and how many episodes
ended before their last skill did (limit: 0).

Run:  .venv/bin/python benchmarks/ft_delivered.py [--seeds 0 101] [--episodes 10] [--workers 2]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
LIMIT_MEDIAN_G = 2.0
LIMIT_P90_G = 4.0


def main() -> int:
    import numpy as np

    from benchmarks.selfeval import policy_for
    from oneshot_lerobot.evaluation.evaluator import nominal_twin
    from oneshot_lerobot.evaluation.suite import load_suite
    from oneshot_lerobot.evaluation.trials import TrialJob, run_trials
    from oneshot_lerobot.parallel import RunnerConfig

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 101])
    ap.add_argument("--episodes", type=int, default=10, help="episodes per demo seed")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--cache", default=str(REPO / "out" / "bench_selfeval"))
    args = ap.parse_args()
    suite = load_suite()
    errors, cut_short, rows = [], 0, []
    for seed in args.seeds:
        policy, _ = policy_for(seed, Path(args.cache))
        twin = nominal_twin(policy)
        jobs = [TrialJob(str(policy), twin, seed=s, n_balls=suite.ball_count_for(s),
                         container_shift_m=suite.container_shift_m, max_steps=suite.max_episode_steps)
                for s in suite.episode_seeds()[:args.episodes]]
        for r in run_trials(jobs, RunnerConfig(workers=args.workers), progress=True, desc=f"demo seed {seed}"):
            unscoop = next((s for s in r.skills if s["skill"] == "unscoop"), {})
            if unscoop.get("outcome") in ("running", "pending"):
                cut_short += 1
            measured = r.ft_estimate.get("delivered_kg")
            truth = r.masses["target"]
            if measured is not None:
                errors.append(1000 * abs(measured - truth))
            rows.append((seed, r.seed, measured, truth))
            print(f"demo seed {seed} episode seed {r.seed}: F/T delivered "
                  f"{'-' if measured is None else f'{1000 * measured:.1f}'} g, true {1000 * truth:.1f} g, "
                  f"unscoop {unscoop.get('outcome')}")
    e = np.array(errors) if errors else np.array([np.inf])
    print(f"\n{len(rows)} episodes over demo seeds {args.seeds}; {len(errors)} with an F/T delivered estimate")
    print(f"|F/T - true| median {np.median(e):.2f} g (limit {LIMIT_MEDIAN_G:g} g), p90 {np.percentile(e, 90):.2f} g "
          f"(limit {LIMIT_P90_G:g} g); episodes ended before the last skill: {cut_short} (limit 0)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
