"""Conversion speed: `oneshot convert` on a 60 s bag like the twin's, beside the limit, in one run.

The bag: RGB 640x480 rgb8 and depth 16UC1 at 30 Hz (frames rendered by the twin, played back and forth to fill
60 s), wrench at 500 Hz, joint states at 100 Hz, /tf at 30 Hz. The limit is what no converter can avoid: reading
every message of the bag raw with rosbags, plus encoding the same RGB frames with the same codec and settings
through PyAV (LeRobot's streaming encoder: libsvtav1, yuv420p, g=2, crf=30). Goal: conversion <= 1.3x the limit
with one worker; near-linear speed-up with 2 workers on 2 bags, on either backend of the one runner (`process`:
worker processes that write their bag's dataset in place; `ray`: a local Ray instance of 2 CPUs whose workers
return each bag's dataset to the driver as bytes, as they would from another node).

Run:  .venv/bin/python benchmarks/convert_speed.py [--seconds 60] [--format ros1] [--skip-ray]
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # a script decides its process's environment (the library never does)
os.environ.setdefault("HF_HUB_OFFLINE", "1")  # local datasets only, as the CLI's `convert`
os.environ.setdefault("SVT_LOG", "1")

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from oneshot_lerobot.constants import NS_PER_S  # noqa: E402 - after the path to the checkout

CACHE = REPO / "benchmarks" / "results"
GOAL_RATIO = 1.3
S = NS_PER_S
EPOCH = 1_767_225_600 * S


def twin_frames():
    """RGB and depth frames of one recorded twin demonstration (cached under benchmarks/results/)."""
    import numpy as np

    cache = CACHE / "twin_frames.npz"
    if cache.exists():
        z = np.load(cache)
        return z["rgb"], z["depth"]
    import mujoco

    from oneshot_lerobot.twin.demonstrator import make_demo_plan
    from oneshot_lerobot.twin.recorder import demo_config, human_hold
    from oneshot_lerobot.twin.sim import TwinSim

    cfg = demo_config(0)
    sim = TwinSim(cfg)
    plan = make_demo_plan(cfg, 0)
    ix = sim.index
    sim.reset(0, hold=human_hold(sim, plan))
    rgbs, depths = [], []
    steps_per_frame = round(1 / 30 / sim.dt)
    while sim.time < plan.duration:
        rgb, depth = sim.render_rgbd()
        rgbs.append(rgb)
        depths.append(depth)
        for _ in range(steps_per_frame):
            sim.data.ctrl[ix.hand_actuators] = plan.hand_target(sim.time)
            mujoco.mj_step(sim.model, sim.data)
    CACHE.mkdir(parents=True, exist_ok=True)
    np.savez(cache, rgb=np.stack(rgbs), depth=np.stack(depths))
    return np.stack(rgbs), np.stack(depths)


def write_bag(path: Path, fmt: str, seconds: float, rgb, depth) -> None:
    import numpy as np

    from oneshot_lerobot.bags.writer import BagWriter, Transform

    n = len(rgb)
    order = np.concatenate([np.arange(n), np.arange(n - 2, 0, -1)])  # play back and forth: no jump cut
    frames = int(seconds * 30)
    names = [f"right_{j}" for j in ("s0", "s1", "e0", "e1", "w0", "w1", "w2")]
    K = np.array([[525.0, 0, 319.5], [0, 525.0, 239.5], [0, 0, 1]])
    with BagWriter(path, fmt, overwrite=True) as w:
        ft_every, js_every = S // 500, S // 100
        t_ft = t_js = 0
        for k in range(frames):
            t = k * S // 30
            while t_ft <= t:
                w.write_wrench("/wrist/ft", log_ns=EPOCH + t_ft + 500_000, stamp_ns=EPOCH + t_ft, frame_id="wrist_ft",
                               force=(0.1, 0.2, 1.8 + 1e-3 * (t_ft % 97)), torque=(0.01, 0.02, 0.0))
                t_ft += ft_every
            while t_js <= t:
                q = np.sin(np.arange(7) + t_js / S)
                w.write_joint_state("/joint_states", log_ns=EPOCH + t_js, stamp_ns=EPOCH + t_js, names=names,
                                    position=q, velocity=0.1 * q, effort=q)
                t_js += js_every
            i = order[k % len(order)]
            log = EPOCH + t + 35_000_000
            w.write_image("/camera/rgb/image_raw", log_ns=log, stamp_ns=EPOCH + t, frame_id="cam", image=rgb[i], encoding="rgb8")
            w.write_image("/camera/depth/image_raw", log_ns=log, stamp_ns=EPOCH + t, frame_id="cam", image=depth[i], encoding="16UC1")
            w.write_camera_info("/camera/rgb/camera_info", log_ns=log, stamp_ns=EPOCH + t, frame_id="cam", width=640, height=480, K=K)
            w.write_tf("/tf", log_ns=EPOCH + t, transforms=[Transform(EPOCH + t, "world", child, (0.02, 0.13, 0.006), (0, 0, 0, 1))
                                                             for child in ("source", "target", "scoop_tcp")])
            w.write_string("/demo/phase", log_ns=EPOCH + t, text=("approach", "scoop", "lift")[(k // 90) % 3])


def limit_seconds(bag: Path, rgb, frames: int) -> tuple[float, float]:
    """(raw read s, PyAV encode s) for the bag and its RGB frames."""
    import av
    import numpy as np
    from rosbags.highlevel import AnyReader

    t0 = time.perf_counter()
    total = 0
    with AnyReader([bag]) as reader:
        for _, _, raw in reader.messages():
            total += len(raw)
    read_s = time.perf_counter() - t0
    n = len(rgb)
    order = np.concatenate([np.arange(n), np.arange(n - 2, 0, -1)])
    out = Path(tempfile.mkdtemp()) / "limit.mp4"
    t0 = time.perf_counter()
    with av.open(str(out), "w") as container:
        stream = container.add_stream("libsvtav1", rate=30, options={"g": "2", "crf": "30"})
        stream.width, stream.height, stream.pix_fmt = 640, 480, "yuv420p"
        for k in range(frames):
            frame = av.VideoFrame.from_ndarray(rgb[order[k % len(order)]], format="rgb24")
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    encode_s = time.perf_counter() - t0
    shutil.rmtree(out.parent)
    return read_s, encode_s


def convert_seconds(bags: list[Path], out: Path, workers: int, backend: str = "process") -> tuple[float, int]:
    from oneshot_lerobot.bags.convert import convert_bags
    from oneshot_lerobot.bags.recipe import load_recipe
    from oneshot_lerobot.parallel import RunnerConfig
    from oneshot_lerobot.resources import TWIN_RECIPE

    recipe = load_recipe(TWIN_RECIPE)
    t0 = time.perf_counter()
    summary = convert_bags(bags, recipe, out, runner=RunnerConfig(backend, workers), overwrite=True, quiet=True)
    return time.perf_counter() - t0, summary.frames


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=60.0)
    p.add_argument("--format", choices=("ros1", "mcap", "sqlite3"), default="ros1")
    p.add_argument("--skip-parallel", action="store_true")
    p.add_argument("--skip-ray", action="store_true", help="no Ray row (Ray's start takes a few seconds)")
    args = p.parse_args()
    rgb, depth = twin_frames()
    work = Path(tempfile.mkdtemp(prefix="convert_speed_"))
    try:
        bags = [work / ("a.bag" if args.format == "ros1" else "a"), work / ("b.bag" if args.format == "ros1" else "b")]
        for bag in bags[: 1 if args.skip_parallel else 2]:
            write_bag(bag, args.format, args.seconds, rgb, depth)
        size = sum(f.stat().st_size for f in bags[0].rglob("*")) if bags[0].is_dir() else bags[0].stat().st_size
        frames = int(args.seconds * 30)
        print(f"convert speed: {args.seconds:.0f} s {args.format} bag, {size / 1e9:.2f} GB (RGB+depth 640x480 @30 Hz, "
              f"wrench 500 Hz, joints 100 Hz), {os.cpu_count()} cores")
        read_s, encode_s = limit_seconds(bags[0], rgb, frames)
        limit = read_s + encode_s
        conv_s, n = convert_seconds(bags[:1], work / "ds1", 1)
        ratio = conv_s / limit
        print(f"{'':34s} {'seconds':>8s} {'frames/s':>9s}")
        print(f"{'limit: raw read (rosbags)':34s} {read_s:8.1f}")
        print(f"{'limit: RGB encode (PyAV libsvtav1)':34s} {encode_s:8.1f}")
        print(f"{'limit: total':34s} {limit:8.1f} {frames / limit:9.1f}")
        print(f"{'oneshot convert, 1 worker':34s} {conv_s:8.1f} {n / conv_s:9.1f}   ratio to limit {ratio:.2f}x "
              f"(goal <= {GOAL_RATIO}x: {'met' if ratio <= GOAL_RATIO else 'NOT met'})")
        if not args.skip_parallel:
            one_s, _ = convert_seconds(bags, work / "ds2a", 1)
            two_s, n2 = convert_seconds(bags, work / "ds2b", 2)
            print(f"{'2 bags, 1 worker':34s} {one_s:8.1f} {n2 / one_s:9.1f}")
            print(f"{'2 bags, 2 workers':34s} {two_s:8.1f} {n2 / two_s:9.1f}   speed-up {one_s / two_s:.2f}x (ideal 2.00x)")
            if not args.skip_ray:  # Ray's start-up and shutdown are inside the time, as a user sees them
                ray_s, _ = convert_seconds(bags, work / "ds2c", 2, "ray")
                print(f"{'2 bags, Ray with 2 CPUs':34s} {ray_s:8.1f} {n2 / ray_s:9.1f}   speed-up "
                      f"{one_s / ray_s:.2f}x (ideal 2.00x)")
        print("peer converters (sige0002/rosbag2lerobot, rosbag2_py-based): not measured in this run")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
