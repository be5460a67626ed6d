"""Segmentation accuracy: one-shot inference on N twin demonstrations against the demonstrator's ground truth.

Each demo (a different seed: container positions, ball count, speeds, tremor) is recorded as a bag, converted with
the shipped Kinect recipe, and inferred twice: from pixels (RGB-D perception) and from the ground-truth poses, so
perception's share of the error is visible. Printed per pose source: sequences equal to the ground truth (approach,
scoop, lift = retract, move to goal = transport, unscoop), the median segment-boundary error (frames at 30 fps) and
the frame-level skill F1 (macro), beside the goals (>= 19 of 20, <= 3 frames, >= 0.95).

Run:  .venv/bin/python benchmarks/segmentation_accuracy.py [--demos 20] [--workers 2]
Recordings and datasets are cached under benchmarks/results/demos/ (git-ignored).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("SVT_LOG", "1")

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
CACHE = REPO / "benchmarks" / "results" / "demos"
GOAL_CORRECT = 19 / 20
GOAL_BOUNDARY = 3.0
GOAL_F1 = 0.95


def demo_dataset(seed: int) -> Path:
    """Record and convert demo `seed` once; later runs reuse it."""
    import shutil

    from oneshot_lerobot.bags.convert import convert_bags
    from oneshot_lerobot.bags.recipe import load_recipe
    from oneshot_lerobot.twin.recorder import record_demonstration

    out = CACHE / f"seed_{seed:03d}"
    if (out / "meta" / "info.json").is_file():
        return out
    CACHE.mkdir(parents=True, exist_ok=True)
    bag = CACHE / f"seed_{seed:03d}_bag"
    record_demonstration(bag, "mcap", seed=seed, progress=False, overwrite=True)
    convert_bags([bag], load_recipe(REPO / "datasets" / "recipes" / "twin_kinect.yaml"), out, quiet=True, overwrite=True)
    shutil.rmtree(bag)
    return out


def evaluate(root: Path) -> dict:
    import numpy as np

    from oneshot_lerobot.learn import (
        DEFAULT_OBJECTS,
        _container_geometry,
        _tool_id,
        ground_truth_phases,
        ground_truth_poses,
        load_episode,
    )
    from oneshot_lerobot.perception.objects import load_objects
    from oneshot_lerobot.perception.tracker import track_episode
    from oneshot_lerobot.pik.classifier import SkillClassifier
    from oneshot_lerobot.pik.infer import PHASE_TO_SKILL, boundary_errors, frame_f1, infer_skills

    ep = load_episode(root, 0)
    db = load_objects(DEFAULT_OBJECTS)
    geometry = _container_geometry(db)
    clf = SkillClassifier.train()
    truth_frames = [PHASE_TO_SKILL[p] for p in ground_truth_phases(ep)]
    bounds = [i for i in range(1, len(truth_frames)) if truth_frames[i] != truth_frames[i - 1]]
    truth = [truth_frames[0]] + [truth_frames[i] for i in bounds]
    gt = ground_truth_poses(ep)
    t0 = time.perf_counter()
    tracked = track_episode(root, db, 0)
    track_s = time.perf_counter() - t0
    sources = {
        "perception": (tracked[_tool_id(db)].poses, {k: tracked[k].poses for k in geometry}),
        "ground truth": (gt["tool"], {k: gt[k] for k in geometry}),
    }
    out = {"frames": len(truth_frames), "track_s": track_s}
    for name, (tool, containers) in sources.items():
        try:
            inf = infer_skills(tool, containers, geometry, ep.fps, clf)
            errors = boundary_errors([s.start for s in inf.segments[1:]], bounds)
            out[name] = {"correct": inf.skills == truth, "skills": inf.skills, "errors": errors,
                         "f1": frame_f1(inf.frame_labels(), truth_frames)}
        except ValueError as exc:
            out[name] = {"correct": False, "skills": [f"error: {exc}"], "errors": [99] * len(bounds), "f1": 0.0}
    del np
    return out


def _one(seed: int) -> tuple[int, dict]:
    return seed, evaluate(demo_dataset(seed))


def main() -> None:
    import numpy as np

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--demos", type=int, default=20)
    p.add_argument("--first-seed", type=int, default=100)
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args()
    seeds = list(range(args.first_seed, args.first_seed + args.demos))
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        results = dict(pool.map(_one, seeds))
    print(f"segmentation accuracy on {len(seeds)} twin demos (seeds {seeds[0]}..{seeds[-1]}), "
          f"{time.perf_counter() - t0:.0f} s")
    for seed in seeds:
        r = results[seed]
        line = "  ".join(f"{src}: {'ok ' if r[src]['correct'] else 'BAD'} err {r[src]['errors']} F1 {r[src]['f1']:.3f}"
                         for src in ("perception", "ground truth"))
        print(f"  seed {seed}: {line}")
        for src in ("perception", "ground truth"):
            if not r[src]["correct"]:
                print(f"      {src} inferred: {' -> '.join(r[src]['skills'])}")
    print(f"{'poses':14s} {'sequences':>10s} {'boundary err':>13s} {'frame F1':>9s}   goals: >= {GOAL_CORRECT * len(seeds):.0f}/"
          f"{len(seeds)}, median <= {GOAL_BOUNDARY:.0f} frames, F1 >= {GOAL_F1}")
    for src in ("perception", "ground truth"):
        correct = sum(results[s][src]["correct"] for s in seeds)
        errors = [e for s in seeds for e in results[s][src]["errors"]]
        f1 = float(np.mean([results[s][src]["f1"] for s in seeds]))
        med = float(np.median(errors))
        met = correct >= GOAL_CORRECT * len(seeds) and med <= GOAL_BOUNDARY and f1 >= GOAL_F1
        print(f"{src:14s} {correct:>5d}/{len(seeds):<4d} {med:>10.1f} fr {f1:>9.3f}   {'all met' if met else 'NOT all met'}")
    print(f"perception tracking: median {np.median([results[s]['track_s'] for s in seeds]):.1f} s per demo "
          f"({np.median([results[s]['frames'] / results[s]['track_s'] for s in seeds]):.0f} frames/s)")


if __name__ == "__main__":
    main()
