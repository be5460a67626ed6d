"""Replay determinism: an eval's rollout episodes re-run from their dataset alone, across worker counts and backends.

The same episodes of a learned policy are evaluated with 1 worker process, 2 worker processes and 2 Ray workers;
each run's rollout dataset is compared with the others' (observation.state and action, frame by frame) and each
episode is replayed (`oneshot replay`) from its dataset. Printed beside the limit, zero: the largest state
difference between runs and the largest replay divergence (TCP position, angle, joints, wrench), and the replay's
wall time per episode beside the episode's own.

Run:  .venv/bin/python benchmarks/replay_determinism.py [--policy out/demo/policy] [--episodes 2]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("SVT_LOG", "1")

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
LIMIT = 0.0  # the contract: bit-identical on one machine
CONFIGS = (("1 process", "process", 1), ("2 processes", "process", 2), ("2 Ray workers", "ray", 2))


def main() -> int:
    import numpy as np
    import pandas as pd

    from oneshot_lerobot.evaluation import evaluate
    from oneshot_lerobot.evaluation.replay import replay
    from oneshot_lerobot.evaluation.suite import load_suite
    from oneshot_lerobot.parallel import RunnerConfig

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default=str(REPO / "out" / "demo" / "policy"))
    parser.add_argument("--episodes", type=int, default=2)
    args = parser.parse_args()
    policy = Path(args.policy)
    if not (policy / "config.json").is_file():
        print(f"{policy}: not a policy folder: run `make demo` first or pass --policy", file=sys.stderr)
        return 2
    suite = load_suite().replace(episodes=args.episodes)
    work = Path(tempfile.mkdtemp(prefix="replay-determinism-"))
    tables, rows = {}, []
    for name, backend, workers in CONFIGS:
        t0 = time.perf_counter()
        out = work / name.replace(" ", "_")
        evaluate(policy, out, suite=suite, workers=workers, backend=backend, videos=0, progress=False)
        eval_s = time.perf_counter() - t0
        files = sorted((out / "rollouts" / "data").rglob("*.parquet"))
        tables[name] = pd.concat([pd.read_parquet(f, columns=["episode_index", "observation.state", "action"])
                                  for f in files])
        t0 = time.perf_counter()
        result = replay(out / "rollouts", work / f"replay_{name.replace(' ', '_')}", episodes=None,
                        runner=RunnerConfig(backend, workers), progress=False)
        replay_s = time.perf_counter() - t0
        worst = {k: max(ep["max"][k] for ep in result.report["episodes"]) for k in
                 ("tcp_pos_m", "tcp_angle_rad", "joint_rad", "force_n", "torque_nm")}
        rows.append((name, worst, result.report["all_exact"], eval_s / args.episodes, replay_s / args.episodes))
    base = tables[CONFIGS[0][0]]
    print(f"\n== replay determinism: {args.episodes} episodes of {policy} (default suite), this machine ==")
    for name, table in tables.items():
        same_len = len(table) == len(base)
        diff = (max(float(np.max(np.abs(np.stack(table[k].to_numpy()) - np.stack(base[k].to_numpy()))))
                    for k in ("observation.state", "action")) if same_len else float("inf"))
        print(f"  rollouts of {name:14s} vs {CONFIGS[0][0]}: max |difference| {diff:g}   limit {LIMIT:g}")
    for name, worst, exact, eval_s, replay_s in rows:
        print(f"  replay of {name:14s}: max TCP {1000 * worst['tcp_pos_m']:g} mm, angle {worst['tcp_angle_rad']:g} "
              f"rad, joints {worst['joint_rad']:g} rad, force {worst['force_n']:g} N, torque {worst['torque_nm']:g} "
              f"N m; bit-identical {exact}   limit {LIMIT:g}; {replay_s:.1f} s per episode replayed vs "
              f"{eval_s:.1f} s evaluated")
    return 0


if __name__ == "__main__":
    sys.exit(main())
