"""The metered pour under other skill gains, on design beds, at the pour alone.

For each demo seed's self-evaluated policy (cached by benchmarks/selfeval.py) with the scoop moved by --scoop-z-mm
(e.g. a coached 100 g answer) and the pour metered to --goal-g, the twin is saved at the unscoop's start on each bed
(one full trial per bed, kept in OUT/<seed>_<goal>g/captures.pkl for the next run), and then only the pour is
replayed from it under each set of gains (a JSON object of name -> {gain: value}, `SkillGains`' names, as a
policy's `skill_gains`). The twin is deterministic, so a set's pour repeats a full episode's to the flick; a
pour costs about a third of an episode. Printed per set beside the default: within +-5 g of the goal (ground
truth, spilled <= 10 g), overshot, short. Beds come from suite seed --bed-seed (keep them apart from the
benchmarks' eval seeds, 1000+).

Run:  .venv/bin/python benchmarks/pour_gains.py --seeds 202 --scoop-z-mm -6.5 --goal-g 100 --beds 12 [--pour-pitch-rad 0.6] \
          --gains '{"gentle": {"METER_LAST": 0.009, "METER_LAST_BACKOFF": 0.85, "METER_LAST_GROWTH": 1.07}}'
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import shutil
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("SVT_LOG", "1")

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from oneshot_lerobot.constants import SUCCESS_MAX_SPILL_KG  # noqa: E402
from oneshot_lerobot.evaluation.report import within_goal  # noqa: E402

G_PER_KG, M_PER_MM = 1000.0, 0.001
DEFAULT = "default"


def main() -> int:
    from oneshot_lerobot.evaluation.coaching import coached_skill_index, policy_with, trial_job
    from oneshot_lerobot.evaluation.evaluator import nominal_twin
    from oneshot_lerobot.evaluation.suite import load_suite
    from oneshot_lerobot.evaluation.trials import run_trials
    from oneshot_lerobot.parallel import RunnerConfig
    from oneshot_lerobot.policies.oneshot import policy_folder as pf
    from oneshot_lerobot.skills.library import SkillGains
    from oneshot_lerobot.skills.spec import coach_parameter

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[202])
    ap.add_argument("--scoop-z-mm", type=float, nargs="+", default=[0.0],
                    help="the scoop's coach_z per demo seed (mm, negative: deeper), one value or one per seed")
    ap.add_argument("--goal-g", type=float, default=100.0)
    ap.add_argument("--pour-pitch-rad", type=float, default=0.0,
                    help="the unscoop's coach_pitch in the replays (rad, nose down): a coached partial goal's arm "
                         "(e.g. 0.6); the pour meters where the floor is near level, whose pose along the path "
                         "depends on it")
    ap.add_argument("--beds", type=int, default=12)
    ap.add_argument("--bed-seed", type=int, default=3000)
    ap.add_argument("--gains", default="{}", help="JSON: set name -> {gain: value}; the default gains always run")
    ap.add_argument("--no-default", action="store_true",
                    help="skip the default gains (their pours on these beds are known from an earlier run)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--cache", default=str(REPO / "out" / "bench_selfeval"))
    ap.add_argument("--out", default=str(REPO / "out" / "pour_gains"))
    args = ap.parse_args()
    sets = {**({} if args.no_default else {DEFAULT: {}}), **json.loads(args.gains)}
    for gains in sets.values():
        SkillGains.with_overrides(gains)  # an unknown gain fails here, before any trial
    depths = args.scoop_z_mm if len(args.scoop_z_mm) > 1 else args.scoop_z_mm * len(args.seeds)
    if len(depths) != len(args.seeds):
        ap.error("--scoop-z-mm: one value, or one per --seeds")
    goal = args.goal_g / G_PER_KG
    suite = load_suite().replace(episodes=args.beds, seed=args.bed_seed)
    beds = suite.episode_seeds()
    runner = RunnerConfig(workers=args.workers)
    totals = {name: [0, 0] for name in sets}
    for seed, depth_mm in zip(args.seeds, depths):
        tuned = Path(args.cache) / str(seed) / "tuned"
        if not (tuned / "skill_sequence.json").is_file():
            print(f"demo seed {seed}: no self-evaluated policy at {tuned}: run benchmarks/selfeval.py first")
            return 2
        sequence = pf.read_skill_sequence(tuned)
        scoop, pour = coached_skill_index(sequence, "scoop"), coached_skill_index(sequence, "unscoop")
        twin = nominal_twin(tuned)
        folder = Path(args.out) / f"{seed}_{args.goal_g:g}g_z{depth_mm:+g}mm"
        base = policy_with(tuned, {(scoop, "coach_z"): depth_mm * M_PER_MM}, folder / "policy", overwrite=True)
        store = folder / "captures.pkl"
        captures = pickle.loads(store.read_bytes()) if store.is_file() else {}

        def job(policy: Path, bed: int, branch: bytes | None):
            pitch = args.pour_pitch_rad if branch is not None else 0.0  # the capture ends before the pour
            return trial_job(policy, twin, suite, sequence, pour, coach_parameter("pitch"), pitch, bed,
                             branch=branch, capture=branch is None, trace=False, pour_goal_kg=goal)

        todo = [b for b in beds if b not in captures]
        if todo:
            t0 = time.perf_counter()
            for bed, result in zip(todo, run_trials([job(base, b, None) for b in todo], runner)):
                captures[bed] = result.captured
            store.write_bytes(pickle.dumps(captures))
            print(f"demo seed {seed}: saved the twin at the pour's start on {len(todo)} beds "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)
        for name, gains in sets.items():
            policy = folder / f"policy_{name}"
            shutil.rmtree(policy, ignore_errors=True)
            shutil.copytree(base, policy)
            config = pf.read_policy_config(policy)
            config["skill_gains"] = {**(config.get("skill_gains") or {}), **gains}
            (policy / pf.CONFIG_FILE).write_text(json.dumps(config, indent=2))
            t0 = time.perf_counter()
            counts = {"within": 0, "overshot": 0, "short": 0, "spilled": 0}
            for bed, r in zip(beds, run_trials([job(policy, b, captures[b]) for b in beds], runner)):
                moved, spilled = r.masses.get("target", 0.0), r.masses.get("spilled", 0.0)
                cause = ("within" if within_goal(moved, spilled, goal) else
                         "spilled" if spilled > SUCCESS_MAX_SPILL_KG else
                         "overshot" if moved > goal else "short")
                counts[cause] += 1
                report = next((s for s in r.skills if s.get("skill") == "unscoop"), {})
                rolled = report.get("rolled_from_flick")
                flicks = " ".join(("rolled " if i == rolled else "") + f"{f['rad']:.2f}:{G_PER_KG * f['sent_kg']:.0f}"
                                  for i, f in enumerate(report.get("flicks") or []))
                print(f"  {name} demo {seed} bed {bed}: {cause}, {G_PER_KG * moved:.1f} g (flicks rad:g {flicks})",
                      flush=True)
            totals[name][0] += counts["within"]
            totals[name][1] += len(beds)
            print(f"{name} demo seed {seed}: {counts['within']}/{len(beds)} within +-5 g of {args.goal_g:g} g, "
                  f"{counts['overshot']} overshot, {counts['short']} short, {counts['spilled']} spilled "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)
    for name, (hit, n) in totals.items():
        peer = f" (default {totals[DEFAULT][0]}/{n})" if DEFAULT in totals and name != DEFAULT else ""
        print(f"{name}: {hit}/{n} within +-5 g of {args.goal_g:g} g{peer}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
