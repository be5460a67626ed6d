"""Bad input to `oneshot convert`: one clear line, exit code 2, nothing left at --out; Ctrl-C leaves nothing."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from oneshot_lerobot.bags.writer import BagWriter
from tests.conftest import REPO_ROOT, sigint_as_in_a_terminal

ONESHOT = [sys.executable, "-m", "oneshot_lerobot.cli"]
S = 1_000_000_000
RECIPE = """version: 1
fps: 30
task: test
cameras:
  cam:
    rgb: {topic: /cam/image, stamp: header}
streams:
  - {key: observation.force, topic: /ft, field: wrench, stamp: header, max_age: 0.5}
"""


def _bag(path: Path, *, frames: int = 30, encoding: str = "rgb8", backwards_at: int | None = None, ft: bool = True):
    # 64x48: SVT-AV1 (the default codec) refuses tiny frames (see test_images_too_small_for_av1)
    img = np.zeros((48, 64, 3), np.uint8) if encoding in ("rgb8", "bgr8") else np.zeros((48, 64), np.uint16)
    with BagWriter(path, "ros1") as w:
        for k in range(frames):
            stamp = k * S // 30 + S
            if backwards_at is not None and k == backwards_at:
                stamp -= S // 5
            w.write_image("/cam/image", log_ns=k * S // 30 + S + 30_000_000, stamp_ns=stamp, frame_id="cam",
                          image=img, encoding=encoding if encoding in ("rgb8", "bgr8", "16UC1") else "rgb8")
            if ft:
                w.write_wrench("/ft", log_ns=k * S // 30 + S, stamp_ns=k * S // 30 + S, frame_id="ft",
                               force=(0, 0, k), torque=(0, 0, 0))
    return path


def _convert(tmp_path: Path, bag: Path, recipe_text: str = RECIPE, *extra: str):
    recipe = tmp_path / "r.yaml"
    recipe.write_text(recipe_text)
    out = tmp_path / "ds"
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run([*ONESHOT, "convert", str(bag), "--recipe", str(recipe), "--out", str(out), "--quiet", *extra],
                          capture_output=True, text=True, cwd=REPO_ROOT, env=env, timeout=300)
    return proc, out


def _assert_refused(proc, out: Path, fragment: str):
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert fragment in lines[-1], lines[-1]
    assert "Traceback" not in proc.stderr
    assert not out.exists()
    assert not [p for p in out.parent.iterdir() if ".partial" in p.name]


def test_truncated_bag(tmp_path):
    bag = _bag(tmp_path / "full.bag", frames=60)
    cut = tmp_path / "cut.bag"
    cut.write_bytes(bag.read_bytes()[: bag.stat().st_size // 2])
    proc, out = _convert(tmp_path, cut)
    _assert_refused(proc, out, "truncated or corrupt")


def test_empty_bag(tmp_path):
    bag = tmp_path / "empty.bag"
    with BagWriter(bag, "ros1"):
        pass
    proc, out = _convert(tmp_path, bag)
    _assert_refused(proc, out, "no messages")


def test_missing_required_topic_lists_what_exists(tmp_path):
    bag = _bag(tmp_path / "noft.bag", ft=False)
    proc, out = _convert(tmp_path, bag)
    _assert_refused(proc, out, "required topic /ft is not in the bag; it has: /cam/image (sensor_msgs/msg/Image)")


def test_unsupported_encoding(tmp_path):
    bag = tmp_path / "yuv.bag"
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    Image, Header, Time = ts.types["sensor_msgs/msg/Image"], ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    with Writer(bag) as w:
        conn = w.add_connection("/cam/image", "sensor_msgs/msg/Image", typestore=ts)
        ft = w.add_connection("/ft", "geometry_msgs/msg/WrenchStamped", typestore=ts)
        W, V = ts.types["geometry_msgs/msg/WrenchStamped"], ts.types["geometry_msgs/msg/Vector3"]
        Wr = ts.types["geometry_msgs/msg/Wrench"]
        for k in range(10):
            t = S + k * S // 30
            hdr = Header(seq=k, stamp=Time(sec=t // S, nanosec=t % S), frame_id="cam")
            msg = Image(header=hdr, height=2, width=4, encoding="yuv422", is_bigendian=0, step=8,
                        data=np.zeros(16, np.uint8))
            w.write(conn, t, ts.serialize_ros1(msg, "sensor_msgs/msg/Image"))
            wm = W(header=hdr, wrench=Wr(force=V(x=0, y=0, z=0), torque=V(x=0, y=0, z=0)))
            w.write(ft, t, ts.serialize_ros1(wm, "geometry_msgs/msg/WrenchStamped"))
    proc, out = _convert(tmp_path, bag)
    _assert_refused(proc, out, "unsupported image encoding 'yuv422' on /cam/image")


def test_non_monotonic_stamps(tmp_path):
    bag = _bag(tmp_path / "back.bag", backwards_at=12)
    proc, out = _convert(tmp_path, bag)
    _assert_refused(proc, out, "stamps go backwards at message 12")


def test_recipe_that_does_not_parse(tmp_path):
    bag = _bag(tmp_path / "ok.bag")
    proc, out = _convert(tmp_path, bag, RECIPE.replace("fps: 30", "fps: 30\nfpz: 1"))
    _assert_refused(proc, out, "unknown key 'fpz'")


def test_output_exists_is_kept(tmp_path):
    bag = _bag(tmp_path / "ok.bag")
    (tmp_path / "ds").mkdir()
    (tmp_path / "ds" / "mine.txt").write_text("keep")
    proc, out = _convert(tmp_path, bag)
    assert proc.returncode == 2 and "--overwrite" in proc.stderr.strip().splitlines()[-1]
    assert (out / "mine.txt").read_text() == "keep"


def test_images_too_small_for_av1(tmp_path):
    bag = tmp_path / "tiny.bag"
    img = np.zeros((8, 10, 3), np.uint8)
    with BagWriter(bag, "ros1") as w:
        for k in range(10):
            t = S + k * S // 30
            w.write_image("/cam/image", log_ns=t, stamp_ns=t, frame_id="cam", image=img, encoding="rgb8")
            w.write_wrench("/ft", log_ns=t, stamp_ns=t, frame_id="ft", force=(0, 0, k), torque=(0, 0, 0))
    proc, out = _convert(tmp_path, bag)
    _assert_refused(proc, out, "needs at least 32 px a side: pass --vcodec h264")


def test_wrong_flag(tmp_path):
    proc = subprocess.run([*ONESHOT, "convert", "x.bag", "--recipe", "r.yaml", "--out", "o", "--workerz", "2"],
                          capture_output=True, text=True, cwd=REPO_ROOT)
    assert proc.returncode == 2 and "unrecognized arguments: --workerz" in proc.stderr


def test_ctrl_c_leaves_nothing(tmp_path):
    bag = _bag(tmp_path / "long.bag", frames=900)
    recipe = tmp_path / "r.yaml"
    recipe.write_text(RECIPE)
    out = tmp_path / "ds"
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.Popen([*ONESHOT, "convert", str(bag), "--recipe", str(recipe), "--out", str(out), "--quiet"],
                            cwd=REPO_ROOT, env=env, preexec_fn=sigint_as_in_a_terminal, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120

    def writing() -> bool:
        """The dataset's own files are there: LeRobot is imported and writing. (A SIGINT that lands while CPython
        runs an import lock's weakref callback is printed as "Exception ignored" and lost, as a second Ctrl-C
        would not be; the test waits until the imports are over instead of racing them.)"""
        return any(".partial" in p.name and any(p.rglob("info.json")) for p in tmp_path.iterdir())

    while time.time() < deadline and not writing():
        time.sleep(0.05)
    assert writing(), "the conversion never started writing"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if ".partial" in p.name]
