"""Success of a policy learned from ONE twin demonstration, beside the replay baseline, on the issue's eval.

20 episodes of the default suite (containers moved up to +-5 cm per axis from where they stood in the demo, 270-330
balls, 15 s at most), the learned skill policy (mode skills) and then the same episodes (same seeds) with the
demonstrator's own trajectory replayed open loop (mode replay, no re-targeting). Printed side by side: success rate
(>= 40 g transferred and <= 10 g spilled, ground truth) beside the goal (>= 80%), median grams transferred and
spilled, effort, duration, and skill timeouts. Print only; the rollout dataset is not written (it does not change
the figures and costs about half the time on 2 cores).

Run:  .venv/bin/python benchmarks/eval_success.py [POLICY] [--episodes 20] [--workers 2] [--keep DIR]
POLICY defaults to out/demo/policy (what `make demo` learns).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("SVT_LOG", "1")

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
DEFAULT_POLICY = REPO / "out" / "demo" / "policy"
GOAL_PC_SUCCESS = 80.0  # %, the must-reach figure for the learned policy
MODES = ("skills", "replay")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy", nargs="?", default=str(DEFAULT_POLICY), help="policy folder (default out/demo/policy)")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=None, help="seed of episode 0 (default: the suite's)")
    parser.add_argument("--suite", default=str(REPO / "eval" / "default.yaml"))
    parser.add_argument("--workers", type=int, default=None, help="worker processes (default min(2, CPUs))")
    parser.add_argument("--keep", default=None, help="keep each mode's eval_info.json and plot under this folder")
    args = parser.parse_args()

    from oneshot_lerobot.evaluation import evaluate
    from oneshot_lerobot.evaluation.suite import load_suite

    policy = Path(args.policy)
    if not (policy / "config.json").is_file():
        print(f"eval_success: {policy} is not a policy folder: run `make demo` first or pass a policy folder",
              file=sys.stderr)
        return 2
    suite = load_suite(args.suite).replace(episodes=args.episodes, seed=args.seed)
    root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="eval_success-"))
    results = {}
    try:
        for mode in MODES:
            t0 = time.perf_counter()
            print(f"{mode}: {suite.describe()}", flush=True)
            results[mode] = evaluate(policy, root / mode, suite=suite, mode=mode, workers=args.workers, videos=0,
                                     overwrite=True, rollouts=False)
            print(f"{mode}: {time.perf_counter() - t0:.0f} s", flush=True)
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)
    print(f"\npolicy {policy.resolve()}, learned from one twin demo; {suite.describe()}")
    print(table(results))
    ok = results["skills"].pc_success >= GOAL_PC_SUCCESS
    print(f"\nlearned policy: {results['skills'].pc_success:.0f}% success, goal >= {GOAL_PC_SUCCESS:.0f}%: "
          f"{'reached' if ok else 'NOT reached'}; replay baseline {results['replay'].pc_success:.0f}%")
    if args.keep:
        print(f"eval_info.json and metrics.png of each mode under {root.resolve()}")
    return 0


def table(results: dict) -> str:
    rows = [
        ("success rate (%)", "pc_success", "{:.0f}", f">= {GOAL_PC_SUCCESS:.0f}"),
        ("episodes succeeded", "n_success", "{:d}", ""),
        ("median transferred (g)", "median_transferred_g", "{:.1f}", ">= 40 per episode"),
        ("median spilled (g)", "median_spilled_g", "{:.1f}", "<= 10 per episode"),
        ("median scooped (g)", "median_scooped_g", "{:.1f}", ""),
        ("median F/T delivered (g)", "median_ft_delivered_g", "{:.1f}", ""),
        ("median effort (J)", "median_effort_j", "{:.1f}", ""),
        ("median duration (s)", "median_duration_s", "{:.1f}", ""),
        ("episodes with a skill timeout", "n_skill_timeouts", "{:d}", ""),
        ("wall time / episode (s, all workers)", "eval_ep_s", "{:.1f}", ""),
    ]
    header = f"{'':<36}{'learned (skills)':>18}{'replay baseline':>18}{'goal':>20}"
    lines = [header, "-" * len(header)]
    for label, key, fmt, goal in rows:
        cells = []
        for mode in MODES:
            v = results[mode].info["aggregated"].get(key)
            try:
                cells.append(fmt.format(v) if v == v else "-")  # NaN -> "-"
            except (TypeError, ValueError):
                cells.append("-")
        lines.append(f"{label:<36}{cells[0]:>18}{cells[1]:>18}{goal:>20}")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
