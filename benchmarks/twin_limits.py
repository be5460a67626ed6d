"""What the twin allows: measured limits beside the goals of issues 11 and 12 that this twin's physics bounds.

Three measurements, each printed beside the goal it bounds:

1. **Fill spread** (coaching's "|transferred - G| <= 5 g in >= 80% of 20 eval episodes"). The self-evaluated
   policy of each demo seed (cached by benchmarks/selfeval.py under --cache) at its greedy profile, and 2 mm
   shallower and deeper, is weighed after the retract on --beds trial beds of the default eval suite (containers
   moved up to +-5 cm, 270-330 balls). The pour empties the scoop (F/T delivered error 0.3 g), so what one open-loop
   setting delivers is what it scooped; the best share within +-5 g ANY fixed goal could reach with that setting is
   the share of beds inside the best 10 g window of the weighed grams (an oracle that picks the goal after seeing
   them): the ceiling of an open-loop coached policy at that setting. Also with the scoop following the bed's
   measured surface (`SCOOP_SURFACE_FOLLOW` 1.0 instead of 0).
2. **Pour** (coaching the unscoop's pitch to a partial pour): the demo policy's unscoop over the target, tilting at
   the default rate and 4x slower; the time between 10% and 90% of the payload leaving the scoop and the most that
   left in one control step (33 ms): a pour that sheds more than the +-5 g band in one step cannot be stopped
   inside it, whatever the stop signal. Then the pour over a side wall instead of the open front: the unscoop
   coached on roll (SIDE_POUR_ROLLS) with the nose SIDE_POUR_NOSE_UP rad up (the front closed), on the same beds:
   a cup pours in proportion to its tilt; what each roll angle delivered says whether this scoop does.
3. **Effort** (self-evaluation's ">= 20% less resistance work than the demonstration's orientation where the
   demonstration's quantity is met"): over the stored self-evaluation trials of each demo seed (both bootstraps),
   the least-squares fit of the trial's scoop F/T work on its weighed payload and drag depth, the variance the five
   waypoint pitches add to it, and, at the demonstrated quantity, the least fitted work among the pitch profiles the
   trials tried against the demonstration's orientation; that profile is then run beside the demonstration's
   orientation at the learned depth on --beds beds (the least of some twenty noisy fitted values is optimistic: the
   run says what it is worth). Beside them, the RFT least-resistance path's predicted saving.

Run:  .venv/bin/python benchmarks/twin_limits.py [--seeds 0 101 202 303 404] [--beds 10]
      (after benchmarks/selfeval.py has filled --cache; about 15 minutes on 2 cores)
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("SVT_LOG", "1")

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
GOAL_WITHIN_PC = 80.0
TOLERANCE_G = 5.0
GOAL_EFFORT_SAVING = 0.20
DEPTH_STEP_M = 0.002  # the settings beside the greedy one: this much shallower and deeper
BED_SEED_BASE = 910_000  # trial beds no other benchmark draws
POUR_SLOWDOWN = 4.0  # the slow pour: the unscoop's tilt this many times slower than the default
CONTROL_STEP_S = 1 / 30.0
SIDE_POUR_ROLLS = (0.5, 0.8, 1.1, 1.4)  # rad: the side pour's roll angles (about the tool's x axis)
SIDE_POUR_NOSE_UP = 0.2  # rad nose up during the side pour, so the balls rest against the back wall, not the front
PARTS = ("fill", "pour", "effort")
MIN_FIT_R2 = 0.5  # a fit explaining less of the work says nothing about what the orientation saves
RESULTS_FILE = "twin_limits.json"  # under --cache: each part's last results (a run of some --parts prints all)


def best_window_share(grams, tolerance_g: float = TOLERANCE_G) -> tuple[float, float]:
    """The largest share of `grams` inside one window of +-tolerance_g, and the window's centre (the goal an
    oracle would pick after seeing the outcomes)."""
    import numpy as np

    g = np.sort(np.asarray(grams, float))
    best, centre = 0, float(g[0]) if len(g) else 0.0
    for i, lo in enumerate(g):
        n = int(np.searchsorted(g, lo + 2 * tolerance_g, side="right")) - i
        if n > best:
            best, centre = n, float(lo + tolerance_g)
    return best / max(len(g), 1), centre


def with_gains(policy: Path, out: Path, gains: dict) -> Path:
    """A copy of the policy folder whose config sets these runtime gains (cached)."""
    if not (out / "config.json").is_file():
        shutil.rmtree(out, ignore_errors=True)
        shutil.copytree(policy, out)
        config = json.loads((out / "config.json").read_text())
        config["skill_gains"] = {**config.get("skill_gains", {}), **gains}
        (out / "config.json").write_text(json.dumps(config, indent=1))
    return out


def fill_spread(seeds, cache: Path, beds: int, runner) -> list[dict]:
    import numpy as np

    from oneshot_lerobot.evaluation.evaluator import nominal_twin
    from oneshot_lerobot.evaluation.selfeval import scoop_trial_job
    from oneshot_lerobot.evaluation.suite import load_suite
    from oneshot_lerobot.evaluation.trials import run_trials
    from oneshot_lerobot.policies.oneshot import policy_folder as pf

    suite = load_suite()
    bed_seeds = [BED_SEED_BASE + i for i in range(beds)]
    jobs, keys = [], []
    for seed in seeds:
        tuned = cache / str(seed) / "tuned"
        report = json.loads((tuned / pf.SELFEVAL_REPORT_FILE).read_text())
        offsets, depth = report["greedy_offsets"], report["greedy_depth_offset_m"]
        variants = [("greedy", tuned, depth), ("2 mm shallower", tuned, depth + DEPTH_STEP_M),
                    ("2 mm deeper", tuned, depth - DEPTH_STEP_M),
                    ("greedy, following the surface",
                     with_gains(tuned, cache / str(seed) / "tuned_follow", {"SCOOP_SURFACE_FOLLOW": 1.0}), depth)]
        for name, folder, d in variants:
            twin = nominal_twin(folder)
            for bed in bed_seeds:
                jobs.append(scoop_trial_job(folder, twin, suite, bed, offsets, d))
                keys.append((seed, name, d))
    results = run_trials(jobs, runner, progress=True)
    grouped: dict[tuple, list[float]] = {}
    for key, result in zip(keys, results):
        grouped.setdefault(key, []).append(1000 * (result.weighed_kg or 0.0))
    rows = []
    for (seed, name, d), grams in grouped.items():
        share, centre = best_window_share(grams)
        rows.append({"seed": seed, "setting": name, "depth_mm": 1000 * d, "grams": grams,
                     "mean_g": float(np.mean(grams)), "sd_g": float(np.std(grams)), "best_share": share,
                     "best_goal_g": centre})
    return rows


def pour_speed(seed: int, cache: Path, runner) -> list[dict]:
    import numpy as np

    from oneshot_lerobot.evaluation.evaluator import nominal_twin
    from oneshot_lerobot.evaluation.suite import load_suite
    from oneshot_lerobot.evaluation.trials import TrialJob, run_trials
    from oneshot_lerobot.skills.library import SkillGains

    suite = load_suite()
    tuned = cache / str(seed) / "tuned"
    scale = SkillGains().UNSCOOP_TIME_SCALE
    variants = [("default tilt", tuned),
                (f"{POUR_SLOWDOWN:g}x slower tilt",
                 with_gains(tuned, cache / str(seed) / "tuned_slow_pour", {"UNSCOOP_TIME_SCALE": scale * POUR_SLOWDOWN}))]
    jobs, names = [], []
    for name, folder in variants:
        for bed in (BED_SEED_BASE, BED_SEED_BASE + 1):
            jobs.append(TrialJob(str(folder), nominal_twin(folder), seed=bed, n_balls=suite.ball_count_for(bed),
                                 container_shift_m=suite.container_shift_m, stop_skill="unscoop", trace=True,
                                 max_steps=3 * suite.max_episode_steps))
            names.append(name)
    side = [(roll, bed) for roll in SIDE_POUR_ROLLS for bed in (BED_SEED_BASE, BED_SEED_BASE + 1)]
    for roll, bed in side:
        jobs.append(TrialJob(str(tuned), nominal_twin(tuned), seed=bed, n_balls=suite.ball_count_for(bed),
                             container_shift_m=suite.container_shift_m, stop_skill="unscoop", trace=True,
                             max_steps=3 * suite.max_episode_steps,
                             tunables={"unscoop": {"coach_roll": roll, "coach_pitch": -SIDE_POUR_NOSE_UP}}))
        names.append(f"side pour, roll {roll:g} rad")
    results = run_trials(jobs, runner)
    rows = []
    for name, result in zip(names, results):
        if name.startswith("side pour"):
            held = [1000 * t["mass"]["scoop"] for t in result.trace if t["skill"] == "unscoop"]
            rows.append({"setting": name, "side": True, "payload_g": float(held[0]) if held else 0.0,
                         "delivered_g": 1000 * result.masses["target"], "spilled_g": 1000 * result.masses["spilled"]})
            continue
        held = np.array([1000 * t["mass"]["scoop"] for t in result.trace if t["skill"] == "unscoop"])
        if not len(held) or held[0] <= 0:
            continue
        start = held[0]
        first, last = int(np.argmax(held < 0.9 * start)), int(np.argmax(held < 0.1 * start))
        rows.append({"setting": name, "payload_g": float(start), "fall_s": (last - first) * CONTROL_STEP_S,
                     "largest_step_g": float(np.max(-np.diff(held)))})
    return rows


def effort_fit(seeds, cache: Path) -> list[dict]:
    """Work ~ a + b * weighed + c * depth (+ the five pitch offsets) over the stored trials of both bootstraps, and
    the profile among those tried whose fitted work at s* (median depth) is least, against the demonstration's
    orientation under the same fit: what orientation alone could save at equal fill, within what was tried (the
    fit is linear, so it is not extrapolated beyond the tried profiles)."""
    import numpy as np

    from oneshot_lerobot.policies.oneshot import policy_folder as pf

    rows = []
    for seed in seeds:
        trials, goal_g, rft_saving, learned_depth = [], None, None, 0.0
        for run in ("tuned", "tuned_none"):
            path = cache / str(seed) / run / pf.SELFEVAL_REPORT_FILE
            if not path.is_file():
                continue
            report = json.loads(path.read_text())
            trials += report["per_trial"]
            goal_g = 1000 * report["goal"]["s_star_kg"]
            if run == "tuned":  # the RFT-bootstrapped run: the policy the other figures judge
                learned_depth = report["greedy_depth_offset_m"]
            if report.get("rft_path"):
                rft_saving = report["rft_path"]["work_saving"]
        if len(trials) < 12:
            continue
        work = np.array([t["ft_work_j"] for t in trials])
        base = np.array([[1.0, 1000 * t["weighed_kg"], 1000 * t["depth_offset_m"]] for t in trials])
        pitch = np.array([t["offsets_rad"] for t in trials])
        full = np.hstack([base, pitch])

        def fit(x):
            coef = np.linalg.lstsq(x, work, rcond=None)[0]
            return 1 - ((work - x @ coef) ** 2).sum() / ((work - work.mean()) ** 2).sum(), coef

        r2_base, _ = fit(base)
        r2_full, coef = fit(full)
        fixed = coef[0] + coef[1] * goal_g + coef[2] * float(np.median(base[:, 2]))
        tried = np.unique(np.round(pitch, 6), axis=0)
        fitted = fixed + tried @ coef[3:]
        least = float(fitted.min())
        rows.append({"seed": seed, "trials": len(trials), "best_tried_offsets": tried[int(np.argmin(fitted))].tolist(),
                     "learned_depth_m": learned_depth,
                     "r2_fill_depth": float(r2_base),
                     "r2_with_pitch": float(r2_full), "demo_orientation_j": float(fixed), "least_tried_j": least,
                     "profiles_tried": len(tried),
                     "saving_tried": 1 - least / fixed if fixed > 0 and r2_full >= MIN_FIT_R2 else None,
                     "j_per_g": float(coef[1]),
                     "rft_saving": rft_saving})
    return rows


def effort_check(rows: list[dict], cache: Path, beds: int, runner) -> None:
    """The fit's best profile run for real beside the demonstration's orientation, both at the learned depth, on the
    same beds: the median F/T work and payload over the beds where both met s* (what the fit predicted, measured)."""
    import numpy as np

    from oneshot_lerobot.evaluation.evaluator import nominal_twin
    from oneshot_lerobot.evaluation.selfeval import scoop_trial_job
    from oneshot_lerobot.evaluation.suite import load_suite
    from oneshot_lerobot.evaluation.trials import run_trials
    from oneshot_lerobot.learning.qlearning import Goal, QSettings
    from oneshot_lerobot.perception.quantity import DEFAULT_MEDIUM
    from oneshot_lerobot.policies.oneshot import policy_folder as pf

    suite = load_suite()
    bed_seeds = [BED_SEED_BASE + i for i in range(beds)]
    checked = [r for r in rows if r["saving_tried"] is not None]
    jobs, keys = [], []
    for r in checked:
        policy = cache / str(r["seed"]) / "policy"
        depth = r["learned_depth_m"]
        twin = nominal_twin(policy)
        for name, offsets in (("demo", [0.0] * len(r["best_tried_offsets"])), ("fit", r["best_tried_offsets"])):
            for bed in bed_seeds:
                jobs.append(scoop_trial_job(policy, twin, suite, bed, offsets, depth))
                keys.append((r["seed"], name, bed))
    outcome = {}
    for key, result in zip(keys, run_trials(jobs, runner, progress=True)):
        outcome[key] = (result.weighed_kg or 0.0, next(x for x in result.skills if x["skill"] == "scoop")["ft_work_j"])
    for r in checked:
        policy = cache / str(r["seed"]) / "policy"
        goal = Goal.build(pf.read_demo_goal(policy)["carried"]["mass_kg"], DEFAULT_MEDIUM.grain_mass_kg, QSettings())
        both = [b for b in bed_seeds if all(goal.reached(outcome[(r["seed"], n, b)][0]) for n in ("demo", "fit"))]
        r["measured_beds"], r["beds_run"] = len(both), beds
        if both:
            work = [float(np.median([outcome[(r["seed"], n, b)][1] for b in both])) for n in ("demo", "fit")]
            carried = [float(np.median([1000 * outcome[(r["seed"], n, b)][0] for b in both])) for n in ("demo", "fit")]
            r["measured_saving"] = 1 - work[1] / work[0]
            r["measured_carried_g"] = carried


def main() -> int:
    import numpy as np

    from oneshot_lerobot.parallel import RunnerConfig

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 101, 202, 303, 404])
    parser.add_argument("--beds", type=int, default=10)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--cache", default=str(REPO / "out" / "bench_selfeval"))
    parser.add_argument("--parts", nargs="*", choices=PARTS, default=list(PARTS),
                        help="which measurements to run (none: print the stored results)")
    args = parser.parse_args()
    cache = Path(args.cache)
    missing = [s for s in args.seeds if not (cache / str(s) / "tuned" / "self_eval_report.json").is_file()]
    if missing:
        print(f"no self-evaluated policy in {cache} for demo seeds {missing}: run benchmarks/selfeval.py first",
              file=sys.stderr)
        return 2
    runner = RunnerConfig(workers=args.workers)

    stored = cache / RESULTS_FILE
    results = json.loads(stored.read_text()) if stored.is_file() else {}  # parts not run now: the last run's
    if "effort" in args.parts:
        results["effort"] = effort_fit(args.seeds, cache)
        effort_check(results["effort"], cache, args.beds, runner)
    if "pour" in args.parts:
        results["pour"] = pour_speed(args.seeds[0], cache, runner)
    if "fill" in args.parts:
        results["fill"] = fill_spread(args.seeds, cache, args.beds, runner)
    stored.write_text(json.dumps(results, indent=1))
    effort, pours, spread = (results.get(k, []) for k in ("effort", "pour", "fill"))

    print(f"\n== 1. fill spread: weighed after the retract on {len(spread[0]['grams']) if spread else 0} beds of the "
          f"default suite (containers +-5 cm, 270-330 balls) ==")
    for r in spread:
        print(f"demo seed {r['seed']:>3}, {r['setting']:<31} ({r['depth_mm']:+.0f} mm): {r['mean_g']:5.1f} g, sd "
              f"{r['sd_g']:4.1f} g; best +-{TOLERANCE_G:g} g window {100 * r['best_share']:3.0f}% "
              f"(around {r['best_goal_g']:.0f} g)")
    ceiling = np.median([max(r["best_share"] for r in spread if r["seed"] == s) for s in {r["seed"] for r in spread}])
    print(f"open-loop ceiling, median over demos of the best setting's best window: {100 * ceiling:.0f}%   "
          f"goal >= {GOAL_WITHIN_PC:.0f}% within +-{TOLERANCE_G:g} g")

    print(f"\n== 2. pour (demo seed {args.seeds[0]}'s self-evaluated policy, unscoop over the target) ==")
    for r in pours:
        if r.get("side"):
            print(f"{r['setting']:<17}: of {r['payload_g']:.0f} g, {r['delivered_g']:.0f} g into the target, "
                  f"{r['spilled_g']:.0f} g spilled")
            continue
        print(f"{r['setting']:<17}: {r['payload_g']:.0f} g left the scoop within {r['fall_s']:.2f} s (10% -> 90%), "
              f"up to {r['largest_step_g']:.0f} g in one control step (33 ms); a partial pour stopped within "
              f"+-{TOLERANCE_G:g} g needs less than {2 * TOLERANCE_G:g} g per step")

    print("\n== 3. effort: scoop F/T work over the stored self-evaluation trials (both bootstraps) ==")
    for r in effort:
        rft = "" if r["rft_saving"] is None else f"; the RFT least-resistance path predicts {100 * r['rft_saving']:.1f}%"
        saving = (f"n/a (the fit explains R^2 {r['r2_with_pitch']:.2f} < {MIN_FIT_R2})" if r["saving_tried"] is None
                  else f"{100 * r['saving_tried']:.0f}%")
        print(f"demo seed {r['seed']:>3}: {r['trials']} trials; payload and depth explain R^2 {r['r2_fill_depth']:.2f} "
              f"of the work ({1000 * r['j_per_g']:+.1f} mJ per gram carried), the five pitches add "
              f"{r['r2_with_pitch'] - r['r2_fill_depth']:+.2f}; at s* the best of the {r['profiles_tried']} profiles "
              f"tried is fitted {saving} below the demonstration's orientation{rft}")
        if r.get("measured_beds"):
            (cd, cf) = r["measured_carried_g"]
            print(f"   run on {r['beds_run']} beds at the learned depth, the {r['measured_beds']} where both met s*: "
                  f"{100 * r['measured_saving']:+.0f}% F/T work (carried {cf:.0f} vs {cd:.0f} g)")
        elif "measured_beds" in r:
            print(f"   run on {r['beds_run']} beds at the learned depth: never both met s* on one bed")
    savings = [r["saving_tried"] for r in effort if r["saving_tried"] is not None]
    measured = [r["measured_saving"] for r in effort if r.get("measured_beds")]
    if savings:
        print(f"saving the orientation alone makes at equal fill, best tried profile, median over {len(savings)} demos: "
              f"{100 * np.median(savings):.0f}% (a linear fit's estimate)")
    if measured:
        print(f"the same profiles run beside the demonstration's orientation, median over {len(measured)} demos: "
              f"{100 * np.median(measured):+.0f}% F/T work   goal >= {100 * GOAL_EFFORT_SAVING:.0f}% less")
    return 0


if __name__ == "__main__":
    sys.exit(main())
