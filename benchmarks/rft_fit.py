"""RFT calibration on the twin: predicted vs measured mean drag force on held-out drags.

The robot calibrates both RFT laws (`oneshot_lerobot.rft.calibration`) with straight drags through the twin's
bed (fit plan: FIT_PITCHES x FIT_DEPTHS), then drags at attack angles and a depth the fit never saw (HELD_OUT_*,
HELD_OUT_SEEDS beds each) and compares each law's prediction with the F/T's mean drag force:

- median relative error over the held-out drags (goal <= 25%);
- Spearman rank correlation over the held-out attack angles, each angle's drags averaged (goal >= 0.8).

The bed's surface is measured by touch (`probe_surface`); the source container's pose comes from the twin's
configuration in place of perception (its size from the object database). Every drag is a full run on a fresh bed
(no branching from saved states).

    python benchmarks/rft_fit.py [--balls 200] [--write-default]

`--write-default` writes the fit to `oneshot_lerobot/rft/default_calibration.json` (the shipped default), the
held-out figures recorded in its procedure and its preferred law the one with the lower held-out error.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

GOAL_MEDIAN_RELATIVE_ERROR = 0.25
GOAL_SPEARMAN = 0.8
FIT_PITCHES = (-0.1, 0.1, 0.3, 0.5, 0.7)  # rad, nose down
FIT_DEPTHS = (0.006, 0.014)  # m, of the tool's lowest corner below the measured surface
HELD_OUT_PITCHES = (-0.2, 0.0, 0.2, 0.4, 0.6, 0.8)
HELD_OUT_DEPTHS = (0.010,)
HELD_OUT_SEEDS = 2
DEFAULT_BALLS = 200  # a bed about 1.8 cm deep in the cell's source container


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--balls", type=int, default=DEFAULT_BALLS)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--write-default", action="store_true")
    args = parser.parse_args()

    from scipy.stats import spearmanr

    from oneshot_lerobot.perception.objects import load_objects
    from oneshot_lerobot.resources import TWIN_OBJECTS
    from oneshot_lerobot.rft.calibration import (
        DEFAULT_CALIBRATION,
        drag,
        fit_calibration,
        predicted_drag,
        probe_surface,
        quality,
    )
    from oneshot_lerobot.rft.model import LAWS, LiLaw, RFTModel, scoop_dimensions, scoop_plates
    from oneshot_lerobot.twin.config import TwinConfig, source_bed_site
    from oneshot_lerobot.twin.env import make_env

    t0 = time.perf_counter()
    db = load_objects(TWIN_OBJECTS)
    dims = scoop_dimensions(db)
    cfg = TwinConfig(n_balls=args.balls)
    env = make_env(cfg, obs_type="state", render_mode=None, max_episode_steps=100_000)
    site = source_bed_site(cfg, db["source"].dimensions)
    probe_model = RFTModel(scoop_plates(dims), LiLaw())  # its geometry plans the drags
    surface = probe_surface(env, site, probe_model, seed=args.seed)
    site = site.with_surface(surface)
    print(f"bed: {args.balls} balls, surface by touch at z = {1000 * surface:.1f} mm "
          f"(floor {1000 * cfg.source.wall:.1f} mm)")

    seed = args.seed + 1
    fit_runs = []
    for p in FIT_PITCHES:
        for d in FIT_DEPTHS:
            fit_runs.append(drag(env, site, probe_model, p, d, seed=seed))
            seed += 1
    held = []
    for p in HELD_OUT_PITCHES:
        for d in HELD_OUT_DEPTHS:
            for _ in range(HELD_OUT_SEEDS):
                held.append(drag(env, site, probe_model, p, d, seed=seed))
                seed += 1
    env.close()
    t_drags = time.perf_counter() - t0

    cal = fit_calibration(dims, fit_runs, procedure={
        "twin": {"n_balls": args.balls, "ball_radius_m": cfg.ball_radius, "seed": args.seed},
        "surface_z_m": surface, "surface_from": "touch probe", "fit_pitches_rad": list(FIT_PITCHES),
        "fit_depths_m": list(FIT_DEPTHS)})
    measured = np.array([r.mean_drag for r in held])
    print(f"\n{len(fit_runs)} fit drags, {len(held)} held-out drags ({HELD_OUT_SEEDS} beds per angle x depth), "
          f"{t_drags:.0f} s of drags")
    print(f"{'law':<10} {'fit params':<52} {'fit R2':>7} {'fit med.rel.err':>16}")
    for name in LAWS:
        fit = cal.laws[name]
        params = ", ".join(f"{k}={v:.3g}" for k, v in fit["params"].items() if k != "rho")
        params += f", offset={1000 * fit['surface_offset_m']:.1f} mm"
        print(f"{name:<10} {params:<52} {fit['quality']['r2']:>7.2f} {fit['quality']['median_relative_error']:>16.1%}")

    print("\nheld-out drags: pitch (rad), depth (mm), measured N, predicted N per law")
    preds = {}
    for name in LAWS:
        model = cal.model(name)
        preds[name] = np.array([predicted_drag(model, r, cal.surface_offset(name)) for r in held])
    for i, r in enumerate(held):
        cols = "  ".join(f"{name} {preds[name][i]:5.2f}" for name in LAWS)
        print(f"  {r.pitch:+.2f}  {1000 * r.depth:4.1f}  measured {r.mean_drag:5.2f}  {cols}")

    print(f"\n{'law':<10} {'held-out med.rel.err':>21} {'goal':>7}   {'Spearman (angles)':>18} {'goal':>6}   R2")
    held_out = {}
    for name in LAWS:
        q = quality(measured, preds[name])
        angle_meas, angle_pred = [], []
        for p in HELD_OUT_PITCHES:
            idx = [i for i, r in enumerate(held) if r.pitch == p]
            angle_meas.append(measured[idx].mean())
            angle_pred.append(preds[name][idx].mean())
        rho = float(spearmanr(angle_meas, angle_pred).statistic)
        held_out[name] = {**q, "spearman_angles": rho}
        mark = "*" if name == cal.preferred else " "
        print(f"{name + mark:<10} {q['median_relative_error']:>21.1%} {'<= ' + format(GOAL_MEDIAN_RELATIVE_ERROR, '.0%'):>7}"
              f"   {rho:>18.2f} {'>= ' + str(GOAL_SPEARMAN):>6}   {q['r2']:.2f}")
    print("(* the preferred law: the lower median relative error on the fit drags)")
    print(f"wall time {time.perf_counter() - t0:.0f} s")

    if args.write_default:
        # the shipped default prefers the law that predicted the held-out drags better (model selection on them)
        cal.preferred = min(held_out, key=lambda n: held_out[n]["median_relative_error"])
        cal.procedure["preferred_by"] = "held-out median relative error"
        cal.procedure["held_out"] = {"pitches_rad": list(HELD_OUT_PITCHES), "depths_m": list(HELD_OUT_DEPTHS),
                                     "beds_per_condition": HELD_OUT_SEEDS, "quality": held_out}
        cal.save(DEFAULT_CALIBRATION, overwrite=True)
        print(f"wrote {DEFAULT_CALIBRATION}")


if __name__ == "__main__":
    main()
