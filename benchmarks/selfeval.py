"""Self-evaluation over policies learned from several demonstrations: before vs after, beside the issue's goals.

For each twin demo seed (default 0 101 202 303 404, drawn before any figure was looked at; the gains were tuned on
seed 0 only): record the human demonstration, convert, learn (cached under --cache), then
1. the demonstrated quantity as the robot perceived it (demo_goal.json) vs the truth (the recording's ground truth);
2. `oneshot self-eval` (--trials, bootstrap rft), its wall time, and the trials to converge;
3. with --compare-bootstrap, the same with --bootstrap none: trials to converge, rft / none;
4. effort: the demonstration's orientation profile vs the learned one on the same --effort-trials trial seeds
   (approach -> scoop -> retract, weighed): scoop F/T work and joint work over the trial seeds where both meet s*.
   Like for like, the demonstration's orientation runs at the learned depth (self-evaluation also decides the
   drag's depth; what the issue compares is the orientation); the untuned profile (demonstrated orientation and
   depth) is printed beside it;
5. eval on the default suite (--episodes each, same seeds) of the untuned and the tuned policy: success rate,
   median grams moved / grams the demonstration moved.
Every figure is printed beside its goal. Trials are full (not branched).

Run:  .venv/bin/python benchmarks/selfeval.py [--seeds 0 101 202 303 404] [--trials 24] [--episodes 20]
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
GOAL_SUCCESS_PC = 90.0
GOAL_GRAMS_RATIO = 0.8
GOAL_PERCEIVED_ERR_GRAINS = 1.0
GOAL_EFFORT_SAVING = 0.20
GOAL_BOOTSTRAP_RATIO = 0.5


def policy_for(seed: int, cache: Path) -> tuple[Path, float]:
    """The policy learned from demo seed `seed` (cached) and the grams the demonstration moved (ground truth)."""
    from oneshot_lerobot.bags.convert import convert_bags
    from oneshot_lerobot.cli import TWIN_RECIPE, _recipe_with_defs
    from oneshot_lerobot.learn import learn
    from oneshot_lerobot.twin.recorder import record_demonstration

    root = cache / str(seed)
    truth_file = root / "demo_truth.json"
    if not (root / "policy" / "demo_goal.json").is_file() or not truth_file.is_file():
        root.mkdir(parents=True, exist_ok=True)
        summary = record_demonstration(root / "demo.bag", "ros1", seed=seed, overwrite=True, progress=False)
        convert_bags([root / "demo.bag"], _recipe_with_defs(str(TWIN_RECIPE), None), root / "dataset",
                     overwrite=True, quiet=True)
        learn(root / "dataset", root / "policy", overwrite=True, progress=False)
        (root / "demo.bag").unlink()
        truth_file.write_text(json.dumps({"target_g": summary.final_mass_g["target"]}))
    return root / "policy", float(json.loads(truth_file.read_text())["target_g"])


def effort_probe(policy: Path, profiles: dict, trials: int, goal, runner, *, pair: tuple[str, str]):
    """Scoop F/T work and joint work of each profile (name -> (pitch offsets, depth offset m)) on the same trial
    seeds: per profile over its trials meeting s* (weighed at least s* minus one grain), and for the two profiles of
    `pair` over the seeds where both met it (`paired`: like for like on the same beds)."""
    import numpy as np

    from oneshot_lerobot.evaluation.evaluator import nominal_twin
    from oneshot_lerobot.evaluation.selfeval import scoop_trial_job
    from oneshot_lerobot.evaluation.suite import load_suite
    from oneshot_lerobot.evaluation.trials import run_trials

    suite = load_suite()
    twin = nominal_twin(policy)
    seeds = [900_000 + i for i in range(trials)]
    out, by_seed = {}, {}
    for name, (offsets, depth) in profiles.items():
        jobs = [scoop_trial_job(policy, twin, suite, s, offsets, depth) for s in seeds]
        results = run_trials(jobs, runner)
        rows = {r.seed: (goal.reached(r.weighed_kg or 0.0),
                         next(s for s in r.skills if s["skill"] == "scoop")["ft_work_j"], r.joint_work_j,
                         r.weighed_kg or 0.0)
                for r in results}
        by_seed[name] = rows
        met = [v for v in rows.values() if v[0]]
        out[name] = {"met": len(met), "of": len(results), "depth_mm": 1000 * depth,
                     "ft_work_j": float(np.median([v[1] for v in met])) if met else None,
                     "joint_work_j": float(np.median([v[2] for v in met])) if met else None,
                     "weighed_g": float(np.median([1000 * (r.weighed_kg or 0) for r in results]))}
    a, b = (by_seed[n] for n in pair)
    both = [s for s in seeds if a[s][0] and b[s][0]]
    out["paired"] = {"profiles": list(pair), "seeds": len(both),
                     "ft_work_j": [float(np.median([x[s][1] for s in both])) if both else None for x in (a, b)],
                     "joint_work_j": [float(np.median([x[s][2] for s in both])) if both else None for x in (a, b)],
                     # specific effort (the excavation literature's measure of bucket-filling effort): the work per
                     # kilogram carried, summed over the same beds
                     "ft_j_per_kg": [_per_kg(x, both, 1) for x in (a, b)],
                     "joint_j_per_kg": [_per_kg(x, both, 2) for x in (a, b)],
                     "weighed_g": [float(np.median([1000 * x[s][3] for s in both])) if both else None for x in (a, b)]}
    return out


def _per_kg(rows: dict, seeds: list, column: int) -> float | None:
    """Work (column 1: F/T, 2: joints) per kilogram weighed, summed over `seeds`."""
    carried = sum(rows[s][3] for s in seeds)
    return sum(rows[s][column] for s in seeds) / carried if seeds and carried > 0 else None


def self_evaluation(policy: Path, out: Path, trials: int, bootstrap: str, runner, reuse: bool) -> tuple[dict, float]:
    """`oneshot self-eval`'s report and its wall time (s); with `reuse`, the report a previous run of the same
    length and bootstrap left at `out` (its own wall time)."""
    from oneshot_lerobot.evaluation.selfeval import self_evaluate
    from oneshot_lerobot.policies.oneshot import policy_folder as pf

    stored = out / pf.SELFEVAL_REPORT_FILE
    if reuse and stored.is_file():
        report = json.loads(stored.read_text())
        if report.get("trials") == trials and report.get("bootstrap") == bootstrap:
            return report, float(report["wall_s"])
    t0 = time.perf_counter()
    result = self_evaluate(policy, out, trials=trials, bootstrap=bootstrap, runner=runner, overwrite=True,
                           progress=False)
    return result.report, time.perf_counter() - t0


def greedy_settled(report: dict) -> int:
    """The trial after which the greedy decisions never changed again (the convergence criterion without its
    effort half: one trial's F/T work varies by about 17% from bed to bed, so a 5-trial running median rarely stays
    within 5% of its final value until the last trials, whatever the learner does)."""
    if "greedy_settled_trial" in report:
        return int(report["greedy_settled_trial"])
    # a report cached before the halves were stored
    from oneshot_lerobot.learning.qlearning import convergence

    history = [t["greedy_after"] for t in report["per_trial"]]
    return convergence(history, [1.0] * len(history))[0]


def evaluate_cached(folder: Path, out: Path, suite, workers: int, reuse: bool = True) -> dict:
    """The eval's aggregated figures; an untuned policy's eval on the same suite is reused (it does not change)."""
    from oneshot_lerobot.evaluation import evaluate

    info = out / "eval_info.json"
    if reuse and info.is_file():
        cached = json.loads(info.read_text())
        if len(cached["per_episode"]) == suite.episodes:
            return cached["aggregated"]
    res = evaluate(folder, out, suite=suite, workers=workers, videos=0, overwrite=True, progress=False,
                   rollouts=False)
    return res.info["aggregated"]


def main() -> int:
    import numpy as np

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 101, 202, 303, 404])
    parser.add_argument("--trials", type=int, default=24)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--effort-trials", type=int, default=8)
    parser.add_argument("--compare-bootstrap", action="store_true")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--cache", default=str(REPO / "out" / "bench_selfeval"))
    parser.add_argument("--reuse", action="store_true",
                        help="reuse the self-evaluation runs and evals a previous run of the same length left in "
                             "--cache; the effort probe runs again")
    parser.add_argument("--before-only", action="store_true",
                        help="only learn and evaluate the untuned policies (cached for the full run)")
    args = parser.parse_args()

    from oneshot_lerobot.evaluation.suite import load_suite
    from oneshot_lerobot.learning.qlearning import Goal
    from oneshot_lerobot.parallel import RunnerConfig
    from oneshot_lerobot.perception.quantity import DEFAULT_MEDIUM
    from oneshot_lerobot.policies.oneshot import policy_folder as pf

    cache = Path(args.cache)
    runner = RunnerConfig(workers=args.workers)
    suite = load_suite().replace(episodes=args.episodes)
    grain = DEFAULT_MEDIUM.grain_mass_kg
    rows = []
    if args.before_only:
        for seed in args.seeds:
            policy, _ = policy_for(seed, cache)
            agg = evaluate_cached(policy, cache / str(seed) / "eval_before", suite, args.workers)
            print(f"demo seed {seed}: untuned {agg['pc_success']:.0f}% success, median "
                  f"{agg['median_transferred_g']:.0f} g", flush=True)
        return 0
    for seed in args.seeds:
        t0 = time.perf_counter()
        policy, truth_g = policy_for(seed, cache)
        goal = pf.read_demo_goal(policy)["carried"]
        perceived_g = 1000 * goal["mass_kg"]
        tuned = cache / str(seed) / "tuned"
        se, se_wall = self_evaluation(policy, tuned, args.trials, "rft", runner, args.reuse)
        row = {"seed": seed, "demo_g": truth_g, "perceived_g": perceived_g,
               "perceived_err_grains": abs(perceived_g - truth_g) / (1000 * grain), "selfeval_wall_s": se_wall,
               "converged_rft": se["converged_trial"], "greedy_settled_rft": greedy_settled(se),
               "greedy": se["greedy_offsets"]}
        if args.compare_bootstrap:
            none, _ = self_evaluation(policy, cache / str(seed) / "tuned_none", args.trials, "none", runner,
                                      args.reuse)
            row["converged_none"] = none["converged_trial"]
            row["greedy_settled_none"] = greedy_settled(none)
        depth = se["greedy_depth_offset_m"]
        demo_profile = [0.0] * len(se["greedy_offsets"])  # the demonstration's orientation: no offsets
        probe = effort_probe(policy, {"untuned": (demo_profile, 0.0), "demo": (demo_profile, depth),
                                      "learned": (se["greedy_offsets"], depth)},
                             args.effort_trials, Goal(**se["goal"]), runner,
                             pair=("demo", "learned"))
        row["effort"] = probe
        for name, folder in (("before", policy), ("after", tuned)):
            agg = evaluate_cached(folder, cache / str(seed) / f"eval_{name}", suite, args.workers,
                                  reuse=name == "before" or args.reuse)
            row[f"success_{name}"] = agg["pc_success"]
            row[f"grams_{name}"] = agg["median_transferred_g"]
        row["wall_s"] = time.perf_counter() - t0
        rows.append(row)
        e = probe
        print(f"demo seed {seed}: demo moved {truth_g:.0f} g, perceived {perceived_g:.1f} g "
              f"(err {row['perceived_err_grains']:.1f} grains); success {row['success_before']:.0f}% -> "
              f"{row['success_after']:.0f}%; median moved {row['grams_before']:.0f} -> {row['grams_after']:.0f} g; "
              f"s* met untuned {e['untuned']['met']}/{e['untuned']['of']}, demo orientation at the learned depth "
              f"({depth * 1000:+.0f} mm) {e['demo']['met']}/{e['demo']['of']}, learned "
              f"{e['learned']['met']}/{e['learned']['of']}; "
              f"converged after {row['converged_rft']} trials; self-eval {se_wall:.0f} s", flush=True)
        (cache / "results.json").write_text(json.dumps(rows, indent=1))

    print(f"\n== self-evaluation over {len(rows)} demonstrations (demo seeds {args.seeds}), {args.trials} trials "
          f"each (full trials, not branched), {args.episodes} eval episodes each ==")
    worst = min(r["success_after"] for r in rows)
    before_pc = ", ".join(format(r["success_before"], ".0f") + "%" for r in rows)
    after_pc = ", ".join(format(r["success_after"], ".0f") + "%" for r in rows)
    print(f"success after self-eval, worst demo: {worst:.0f}%   goal >= {GOAL_SUCCESS_PC:.0f}% for every demo   "
          f"(before: {before_pc}; after: {after_pc})")
    ratios = [r["grams_after"] / r["demo_g"] for r in rows]
    before = [r["grams_before"] / r["demo_g"] for r in rows]
    print(f"grams moved / grams demonstrated, median: {np.median(ratios):.2f}   goal >= {GOAL_GRAMS_RATIO}   "
          f"(before {np.median(before):.2f}; per demo after {', '.join(format(x, '.2f') for x in ratios)})")
    print(f"perceived demonstrated quantity, median error: {np.median([r['perceived_err_grains'] for r in rows]):.1f} "
          f"grains   goal <= {GOAL_PERCEIVED_ERR_GRAINS:.0f}")
    savings, specific = [], []
    for r in rows:
        e = r["effort"]
        d, learned, paired = e["demo"], e["learned"], e.get("paired") or {}
        if paired.get("seeds"):
            (ft_d, ft_l), (j_d, j_l) = paired["ft_work_j"], paired["joint_work_j"]
            saving = 1 - ft_l / ft_d
            savings.append(saving)
            print(f"effort, demo seed {r['seed']}: F/T work {ft_l:.3f} vs {ft_d:.3f} J ({100 * saving:+.0f}% saved; "
                  f"goal >= {100 * GOAL_EFFORT_SAVING:.0f}%), joint work {j_l:.1f} vs {j_d:.1f} J "
                  f"({100 * (1 - j_l / j_d):+.0f}% saved), learned vs the demonstration's orientation at the learned "
                  f"depth ({d['depth_mm']:+.0f} mm) on the {paired['seeds']} beds where both met s*")
            if paired.get("ft_j_per_kg"):
                (sd, sl), (jd, jl), (gd, gl) = paired["ft_j_per_kg"], paired["joint_j_per_kg"], paired["weighed_g"]
                specific.append(1 - sl / sd)
                print(f"   per kilogram carried on those beds (median {gl:.0f} g learned, {gd:.0f} g demonstration): "
                      f"F/T {sl:.2f} vs {sd:.2f} J/kg ({100 * (1 - sl / sd):+.0f}%), joints {jl:.0f} vs {jd:.0f} J/kg "
                      f"({100 * (1 - jl / jd):+.0f}%)")
        else:
            print(f"effort, demo seed {r['seed']}: s* met by the demonstration's orientation {d['met']}/{d['of']}, "
                  f"learned {learned['met']}/{learned['of']}, never both on one bed: no like-for-like comparison")
    if savings:
        print(f"effort saving (F/T work), median over {len(savings)} demos with a like-for-like comparison: "
              f"{100 * np.median(savings):+.0f}%   goal >= {100 * GOAL_EFFORT_SAVING:.0f}%")
    if specific:
        print(f"specific effort (F/T work per kilogram carried, the excavation literature's measure), median saving "
              f"over the same demos: {100 * np.median(specific):+.0f}%   (beside the goal above, not instead of it)")
    if args.compare_bootstrap:
        settled = [np.median([r[f"greedy_settled_{b}"] for r in rows]) for b in ("rft", "none")]
        print(f"greedy decisions unchanged from trial, median: rft {settled[0]:.0f}, none {settled[1]:.0f} "
              f"(the criterion below without its effort half)")
        ratio = np.median([r["converged_rft"] for r in rows]) / max(np.median([r["converged_none"] for r in rows]), 1)
        print(f"trials to converge, median: rft {np.median([r['converged_rft'] for r in rows]):.0f}, none "
              f"{np.median([r['converged_none'] for r in rows]):.0f}: ratio {ratio:.2f}   goal <= {GOAL_BOOTSTRAP_RATIO}"
              f"   (not converged within {args.trials}, counted as {args.trials}: rft "
              f"{sum(r['converged_rft'] >= args.trials for r in rows)}/{len(rows)}, none "
              f"{sum(r['converged_none'] >= args.trials for r in rows)}/{len(rows)})")
    print(f"self-evaluation wall time ({args.trials} trials, {args.workers} workers), median: "
          f"{np.median([r['selfeval_wall_s'] for r in rows]):.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
