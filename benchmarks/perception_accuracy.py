"""Perception accuracy: tracked poses of the scoop TCP and the containers against the twin's ground truth.

Records N human demonstrations in the twin (seeds first..first+N-1, full 640x480 Kinect camera, the seed's ball count
and container placement), converts each with `datasets/recipes/twin_kinect.yaml`, tracks it with
`perception.track_episode` and `datasets/objects/twin_cell.yaml`, and compares with `ground_truth.*` (which only this
benchmark reads). Datasets and tracks are cached under benchmarks/results/perception/ (git-ignored; ~70 MB a
demonstration: each bag, ~400 MB of raw RGB-D, is deleted once converted unless --keep-bags), so a re-run only tracks
again (--retrack=no reuses the tracks too, --fresh re-records).

Printed per object: position RMSE (mm) and orientation RMSE (deg) over every frame whose status is seen or
interpolated, beside the goals (<= 10 mm, <= 5 deg); the same for seen and interpolated frames alone and for held
frames; the fraction of frames per status; whether the confidence is honest (RMSE of frames with confidence >= 0.5
against those below); and tracking speed (frames/s, decoding included, one process).

Run:  .venv/bin/python benchmarks/perception_accuracy.py [--demos 20] [--workers 2] [--first-seed 0] [--balls N]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
RESULTS = REPO / "benchmarks" / "results" / "perception"
RECIPE = REPO / "datasets" / "recipes" / "twin_kinect.yaml"
OBJECTS = REPO / "datasets" / "objects" / "twin_cell.yaml"
GOAL_POSITION_MM = 10.0
GOAL_ORIENTATION_DEG = 5.0
GT_KEYS = {"scoop": "ground_truth.scoop_pose", "source": "ground_truth.source_pose", "target": "ground_truth.target_pose"}
LABELS = {"scoop": "scoop TCP", "source": "source", "target": "target"}


def demo_dir(seed: int, balls: int | None) -> Path:
    return RESULTS / f"seed{seed:03d}_{'seeded' if balls is None else f'{balls}balls'}"


def record_and_convert(job: tuple[int, int | None, bool]) -> tuple[int, float]:
    """Record seed's demo (if not cached) and convert it; returns (seed, seconds spent). The bag (~400 MB of raw
    640x480 RGB-D) is deleted once converted unless `keep_bag`: the dataset (~70 MB) is what the benchmark reads."""
    seed, balls, keep_bag = job
    from oneshot_lerobot.bags.convert import convert_bags
    from oneshot_lerobot.bags.recipe import load_recipe
    from oneshot_lerobot.twin.config import TwinConfig
    from oneshot_lerobot.twin.recorder import record_demonstration

    t0 = time.perf_counter()
    d = demo_dir(seed, balls)
    d.mkdir(parents=True, exist_ok=True)
    bag, ds = d / "bag", d / "dataset"
    if not bag.exists():
        record_demonstration(bag, "mcap", seed=seed, n_balls=balls, base=TwinConfig(), progress=False)
    if not (ds / "meta" / "info.json").is_file():
        if ds.exists():
            shutil.rmtree(ds)
        convert_bags([bag], load_recipe(RECIPE), ds, quiet=True)
    if not keep_bag and bag.exists():
        shutil.rmtree(bag) if bag.is_dir() else bag.unlink()
    return seed, time.perf_counter() - t0


def ensure_demos(seeds: list[int], balls: int | None, workers: int, keep_bags: bool = False) -> None:
    todo = [s for s in seeds if not (demo_dir(s, balls) / "dataset" / "meta" / "info.json").is_file()]
    if not todo:
        return
    print(f"recording {len(todo)} demonstration(s) with {workers} process(es): seeds {todo}", flush=True)
    t0 = time.perf_counter()
    if workers > 1 and len(todo) > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=mp.get_context("spawn")) as pool:
            for seed, secs in pool.map(record_and_convert, [(s, balls, keep_bags) for s in todo]):
                print(f"  seed {seed}: recorded + converted in {secs:.0f} s", flush=True)
    else:
        for s in todo:
            seed, secs = record_and_convert((s, balls, keep_bags))
            print(f"  seed {seed}: recorded + converted in {secs:.0f} s", flush=True)
    print(f"  ({time.perf_counter() - t0:.0f} s)", flush=True)


def ground_truth(dataset: Path):
    import numpy as np
    import pyarrow.parquet as pq

    files = sorted((dataset / "data").glob("chunk-*/file-*.parquet"))
    table = pq.read_table(files[0], columns=list(GT_KEYS.values()) + ["ground_truth.phase"])
    out = {oid: np.asarray(table.column(key).to_pylist(), dtype=float) for oid, key in GT_KEYS.items()}
    out["phase"] = np.asarray(table.column("ground_truth.phase").to_pylist(), dtype=int).reshape(-1)
    return out


def main(argv: list[str] | None = None) -> int:
    import numpy as np

    from oneshot_lerobot.geometry import rotation_angle, xyzw_to_wxyz
    from oneshot_lerobot.perception import TrackedEpisode, load_objects, track_episode

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--demos", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2, help="processes for recording (default 2)")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--balls", type=int, default=None, help="ball count (default: each seed's own, 270-330)")
    ap.add_argument("--retrack", choices=("yes", "no"), default="yes", help="track again even if tracks are cached")
    ap.add_argument("--fresh", action="store_true", help="delete the cached recordings of these seeds first")
    ap.add_argument("--keep-bags", action="store_true", help="keep the recorded bags (~400 MB each) after conversion")
    args = ap.parse_args(argv)

    seeds = list(range(args.first_seed, args.first_seed + args.demos))
    if args.fresh:
        for s in seeds:
            shutil.rmtree(demo_dir(s, args.balls), ignore_errors=True)
    ensure_demos(seeds, args.balls, args.workers, args.keep_bags)
    db = load_objects(OBJECTS)
    errs: dict[str, dict[str, list]] = {o: {"pos": [], "rot": [], "status": [], "conf": []} for o in GT_KEYS}
    phases: list[np.ndarray] = []
    frames = 0
    track_seconds = 0.0
    per_demo = []
    for s in seeds:
        d = demo_dir(s, args.balls)
        tracks_dir = d / "tracks"
        if args.retrack == "no" and (tracks_dir / "tracks.json").is_file():
            te = TrackedEpisode.load(tracks_dir)
        else:
            te = track_episode(d / "dataset", db)
            te.save(tracks_dir)
        frames += te.n_frames
        track_seconds += te.seconds
        gt = ground_truth(d / "dataset")
        phases.append(gt["phase"])
        row = {"seed": s, "frames": te.n_frames, "fps": te.frames_per_second}
        for oid in GT_KEYS:
            tr = te[oid]
            g = gt[oid]
            pos = np.linalg.norm(tr.poses[:, :3] - g[:, :3], axis=1) * 1000.0
            rot = np.degrees(rotation_angle(xyzw_to_wxyz(tr.poses[:, 3:]), xyzw_to_wxyz(g[:, 3:])))
            for k, v in (("pos", pos), ("rot", rot), ("status", tr.status), ("conf", tr.confidence)):
                errs[oid][k].append(np.asarray(v))
            m = np.isin(tr.status, ("seen", "interpolated"))
            row[oid] = {"pos_rmse_mm": _rmse(pos[m]), "rot_rmse_deg": _rmse(rot[m]), "seen": float(np.mean(tr.status == "seen"))}
        per_demo.append(row)

    print()
    print(f"perception accuracy on {len(seeds)} twin demonstration(s) (seeds {seeds[0]}..{seeds[-1]}, 640x480, "
          f"{'seeded ball counts' if args.balls is None else f'{args.balls} balls'}), {frames} frames")
    print("errors over frames with status seen or interpolated (RMSE; max in brackets); goals: position <= "
          f"{GOAL_POSITION_MM:.0f} mm, orientation <= {GOAL_ORIENTATION_DEG:.0f} deg")
    header = (f"{'object':10s} {'pos RMSE mm':>12s} {'goal':>5s} {'rot RMSE deg':>13s} {'goal':>5s}   "
              f"{'seen':>6s} {'interp':>6s} {'held':>6s} {'lost':>6s}   {'seen-only mm/deg':>17s} "
              f"{'interp-only mm/deg':>19s} {'held mm/deg':>13s}")
    print(header)
    print("-" * len(header))
    summary: dict[str, dict] = {}
    ok_all = True
    for oid, e in errs.items():
        pos, rot = np.concatenate(e["pos"]), np.concatenate(e["rot"])
        status, conf = np.concatenate(e["status"]), np.concatenate(e["conf"])
        used = np.isin(status, ("seen", "interpolated"))
        p, r = _rmse(pos[used]), _rmse(rot[used])
        ok = p <= GOAL_POSITION_MM and r <= GOAL_ORIENTATION_DEG
        ok_all &= ok
        fr = {s: float(np.mean(status == s)) for s in ("seen", "interpolated", "held", "lost")}

        def pair(mask):
            return f"{_rmse(pos[mask]):.2f}/{_rmse(rot[mask]):.2f}" if mask.any() else "-"

        print(f"{LABELS[oid]:10s} {p:7.2f} ({np.max(pos[used]) if used.any() else float('nan'):4.1f}) "
              f"{'ok' if p <= GOAL_POSITION_MM else 'MISS':>5s} {r:7.2f} ({np.max(rot[used]) if used.any() else float('nan'):4.1f}) "
              f"{'ok' if r <= GOAL_ORIENTATION_DEG else 'MISS':>5s}   "
              f"{fr['seen']:6.1%} {fr['interpolated']:6.1%} {fr['held']:6.1%} {fr['lost']:6.1%}   "
              f"{pair(status == 'seen'):>17s} {pair(status == 'interpolated'):>19s} {pair(status == 'held'):>13s}")
        hi, lo = used & (conf >= 0.5), used & (conf < 0.5)
        summary[oid] = {"pos_rmse_mm": p, "rot_rmse_deg": r, "fractions": fr, "meets_goals": bool(ok),
                        "pos_max_mm": float(np.max(pos[used])) if used.any() else None,
                        "rot_max_deg": float(np.max(rot[used])) if used.any() else None,
                        "confidence_ge_0.5": {"frames": int(hi.sum()), "pos_rmse_mm": _rmse(pos[hi]), "rot_rmse_deg": _rmse(rot[hi])},
                        "confidence_lt_0.5": {"frames": int(lo.sum()), "pos_rmse_mm": _rmse(pos[lo]), "rot_rmse_deg": _rmse(rot[lo])}}
    print()
    print("confidence check (seen + interpolated frames): RMSE mm/deg where confidence >= 0.5 | < 0.5 (frames)")
    for oid, sm in summary.items():
        a, b = sm["confidence_ge_0.5"], sm["confidence_lt_0.5"]
        print(f"  {LABELS[oid]:10s} {a['pos_rmse_mm']:6.2f}/{a['rot_rmse_deg']:.2f} ({a['frames']}) | "
              f"{b['pos_rmse_mm']:6.2f}/{b['rot_rmse_deg']:.2f} ({b['frames']})")
    phase = np.concatenate(phases)
    names = _phase_names(demo_dir(seeds[0], args.balls) / "dataset")
    print()
    print("frames without a detection (held + interpolated + lost) by ground-truth phase:")
    for oid, e in errs.items():
        status = np.concatenate(e["status"])
        parts = [f"{names[p] if p < len(names) else p} {np.mean(status[phase == p] != 'seen'):.0%}"
                 for p in np.unique(phase)]
        print(f"  {LABELS[oid]:10s} " + ", ".join(parts))
    fps = frames / track_seconds if track_seconds > 0 else float("nan")
    print()
    print(f"tracking speed: {fps:.0f} frames/s ({frames} frames in {track_seconds:.1f} s, one process, video decode + "
          f"depth PNG decode + detection + depth refinement + rules; 30 frames/s is real time)")
    print(f"goals met: {'yes' if ok_all else 'NO'}")
    out = RESULTS / "summary.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"seeds": seeds, "frames": frames, "tracking_fps": fps, "objects": summary,
                               "per_demo": per_demo, "goals": {"position_mm": GOAL_POSITION_MM,
                                                               "orientation_deg": GOAL_ORIENTATION_DEG}}, indent=1))
    print(f"(summary: {out.relative_to(REPO)})")
    return 0 if ok_all else 1


def _phase_names(dataset: Path) -> list[str]:
    cats = json.loads((dataset / "meta" / "conversion.json").read_text()).get("categories", {})
    return list(cats.get("ground_truth.phase", []))


def _rmse(v) -> float:
    import numpy as np

    v = np.asarray(v, dtype=float)
    v = v[np.isfinite(v)]
    return float(np.sqrt(np.mean(v**2))) if len(v) else float("nan")


if __name__ == "__main__":
    raise SystemExit(main())
