"""rosbag -> LeRobot v3.0: real bags (the twin's, and other people's) through LeRobot's own writer and reader."""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from oneshot_lerobot.bags.convert import convert_bags, sha256_of
from oneshot_lerobot.bags.recipe import load_recipe
from tests.conftest import REPO_ROOT, SHARED_FIXTURES, small_config

TWIN_RECIPE = REPO_ROOT / "datasets" / "recipes" / "twin_kinect.yaml"
TEST_MSGS = REPO_ROOT / "tests" / "bags" / "msgs"
ONESHOT = [sys.executable, "-m", "oneshot_lerobot.cli"]
S = 1_000_000_000


@pytest.fixture(scope="module")
def twin_bags(tmp_path_factory):
    """Small twin recordings: human demos in all three formats, and a robot episode."""
    from oneshot_lerobot.twin.recorder import record_demonstration

    root = tmp_path_factory.mktemp("twin_bags")
    bags = {}
    for fmt in ("ros1", "mcap", "sqlite3"):
        path = root / ("human.bag" if fmt == "ros1" else f"human_{fmt}")
        bags[fmt] = (path, record_demonstration(path, fmt, seed=1, n_balls=20, base=small_config(), progress=False))
    path = root / "robot_mcap"
    bags["robot"] = (path, record_demonstration(path, "mcap", seed=2, n_balls=20, operator="robot",
                                                base=small_config(), progress=False))
    return bags


def _load(root: Path, backend: str | None = None):
    os.environ["HF_HUB_OFFLINE"] = "1"
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset("local/test", root=root, video_backend=backend)


def _bag_series(bag: Path, topic: str, stamp: str = "header", msg_definitions=()):
    """(stamps ns, messages) of a topic, straight from the bag with rosbags."""
    from oneshot_lerobot.bags.decoders import header_stamp_ns
    from oneshot_lerobot.bags.reader import deserialize, opened_bag

    out = []
    with opened_bag(bag, msg_definitions) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        for conn, log_ns, raw in reader.messages(connections=conns):
            msg = deserialize(reader, conn, raw)
            out.append((header_stamp_ns(msg) if stamp == "header" else log_ns, msg, conn.msgtype))
    return out


def _held(series, t_ns):
    """The zero-order-hold sample at t: latest at or before."""
    best = None
    for stamp, msg, msgtype in series:
        if stamp <= t_ns:
            best = (msg, msgtype)
    return best


@pytest.mark.parametrize("fmt", ["ros1", "mcap", "sqlite3"])
def test_twin_bag_converts_losslessly(tmp_path, twin_bags, fmt):
    from oneshot_lerobot.bags.decoders import decode_depth_mm, decode_rgb
    from oneshot_lerobot.bags.depth import depth_to_mm

    bag, rec = twin_bags[fmt]
    out = tmp_path / "ds"
    summary = convert_bags([bag], load_recipe(TWIN_RECIPE), out, quiet=True)
    assert not [p for p in tmp_path.iterdir() if ".partial" in p.name]
    ds = _load(out, "pyav")
    n = len(ds)
    prov = json.loads((out / "meta" / "conversion.json").read_text())
    ep = prov["bags"][0]["episodes"][0]
    images = _bag_series(bag, "/camera/rgb/image_raw")
    span_s = (images[-1][0] - images[0][0]) / S
    assert abs(n - (span_s * 30 + 1)) <= 1 and n == summary.frames == ep["frames"]
    # the dataset's features: RGB video, lossless depth, ground truth outside observation.*
    feats = ds.meta.features
    assert feats["observation.images.kinect"]["dtype"] == "video"
    depth_ft = feats["observation.depth.kinect"]
    assert depth_ft["dtype"] == "image" and tuple(depth_ft["shape"])[2] == 3  # packed RGB, what LeRobot's tools read
    assert depth_ft["info"]["unit"] == "mm" and depth_ft["info"]["encoding"] == "rgb_packed_mm"
    gt = [k for k in feats if k.startswith("ground_truth.")]
    assert {"ground_truth.phase", "ground_truth.source_pose", "ground_truth.scoop_pose"} <= set(gt)
    assert "observation.wrench" not in feats  # a human demo has no wrist sensor: the optional stream is absent
    depths = _bag_series(bag, "/camera/depth/image_raw")
    first = ep["first_frame_stamp_ns"]
    for k in (0, n // 3, n - 1):
        item = ds[k]
        t = first + k * S // 30
        msg, msgtype = _held(depths, t)
        assert np.array_equal(depth_to_mm(item["observation.depth.kinect"]), decode_depth_mm(msg, msgtype))
        rgb_msg, rgb_type = _held(images, t)
        expected = decode_rgb(rgb_msg, rgb_type).astype(np.float32) / 255.0
        got = item["observation.images.kinect"].permute(1, 2, 0).numpy()
        assert got.shape == expected.shape and np.abs(got - expected).mean() < 0.04  # lossy video, same picture
    # provenance: the bag's hash, the recipe, per-stream reports, intrinsics
    assert prov["bags"][0]["sha256"] == sha256_of(bag)
    assert prov["recipe"]["cameras"]["kinect"]["rgb"]["topic"] == "/camera/rgb/image_raw"
    assert prov["cameras"]["kinect"]["K"][0][0] == pytest.approx(small_config().camera.fx)
    cam = ep["streams"]["observation.images.kinect"]
    assert cam["frames_missing"] == 0
    # a 30 Hz camera onto a 30 fps grid: every frame takes a new image, none is held over or skipped
    assert cam["frames_held"] == 0 and cam["samples_dropped"] == 0
    assert prov["bags"][0]["skew"]["observation.images.kinect"]["median_ms"] == pytest.approx(35, abs=6)
    assert prov["categories"]["ground_truth.phase"][:2] == ["idle", "approach"]
    phases = {int(ds[k]["ground_truth.phase"]) for k in range(0, n, 10)}
    assert phases <= set(range(6)) and len(phases) >= 4


def test_robot_bag_wrench_and_joints_are_held_values(tmp_path, twin_bags):
    from oneshot_lerobot.bags.decoders import flatten, joint_values

    bag, _ = twin_bags["robot"]
    out = tmp_path / "ds"
    convert_bags([bag], load_recipe(TWIN_RECIPE), out, quiet=True)
    ds = _load(out, "pyav")
    assert ds.meta.features["observation.state"]["names"][0] == "right_s0"
    assert ds.meta.features["observation.wrench"]["names"] == ["fx", "fy", "fz", "tx", "ty", "tz"]
    prov = json.loads((out / "meta" / "conversion.json").read_text())
    first = prov["bags"][0]["episodes"][0]["first_frame_stamp_ns"]
    wrenches = _bag_series(bag, "/wrist/ft")
    joints = _bag_series(bag, "/joint_states")
    for k in (3, len(ds) // 2, len(ds) - 2):
        t = first + k * S // 30
        item = ds[k]
        w, _ = _held(wrenches, t)
        np.testing.assert_allclose(item["observation.wrench"].numpy(), flatten(w, "wrench")[0], rtol=1e-6, atol=1e-6)
        j, _ = _held(joints, t)
        names = ds.meta.features["observation.state"]["names"]
        np.testing.assert_allclose(item["observation.state"].numpy(), joint_values(j, names), rtol=1e-6, atol=1e-6)
    streams = prov["bags"][0]["episodes"][0]["streams"]
    assert streams["observation.wrench"]["samples_dropped"] > 10 * len(ds)  # 500 Hz onto 30 Hz
    assert streams["observation.wrench"]["frames_stale"] == 0


def test_two_bags_in_parallel_make_two_episodes(tmp_path, twin_bags):
    from oneshot_lerobot.perception.frames import episode_source, iter_depth

    out = tmp_path / "ds"
    bags = [twin_bags["ros1"][0], twin_bags["mcap"][0]]
    summary = convert_bags(bags, load_recipe(TWIN_RECIPE), out, workers=2, quiet=True)
    ds = _load(out, "pyav")
    assert ds.meta.total_episodes == 2 == summary.episodes
    assert len(ds) == summary.frames
    assert int(ds[len(ds) - 1]["episode_index"]) == 1
    prov = json.loads((out / "meta" / "conversion.json").read_text())
    assert [b["bag"] for b in prov["bags"]] == [b.name for b in bags]
    # statistics: stats.json describes the packed image LeRobotDataset returns; info.json the exact mm, of both bags
    stats = json.loads((out / "meta" / "stats.json").read_text())["observation.depth.kinect"]
    assert np.array(stats["mean"]).shape == (3, 1, 1) and 0 <= np.min(stats["min"]) <= np.max(stats["max"]) <= 1
    mm = json.loads((out / "meta" / "info.json").read_text())["features"]["observation.depth.kinect"]["info"]["stats_mm"]
    assert mm["count"] == len(ds)
    depths = [d for ep in (0, 1) for _, d in iter_depth(episode_source(out, ep))]
    assert mm["max"] == max(int(d.max()) for d in depths) > 255  # true millimetres, not 8-bit
    assert mm["min"] == min(int(d.min()) for d in depths) and mm["min"] <= mm["q50"] <= mm["max"]


def test_resume_appends_to_a_dataset_with_depth_statistics(tmp_path, twin_bags):
    """The existing dataset's mm statistics (in its features' info) differ from the new bag's: LeRobot's merge still
    takes both, and the resumed dataset's statistics cover every frame."""
    out = tmp_path / "ds"
    first = convert_bags([twin_bags["ros1"][0]], load_recipe(TWIN_RECIPE), out, quiet=True)
    summary = convert_bags([twin_bags["ros1"][0], twin_bags["mcap"][0]], load_recipe(TWIN_RECIPE), out, quiet=True,
                           resume=True)
    assert summary.episodes == 2 and summary.frames > first.frames
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["features"]["observation.depth.kinect"]["info"]["stats_mm"]["count"] == summary.frames
    ds = _load(out, "pyav")
    assert int(ds[len(ds) - 1]["episode_index"]) == 1 and ds[len(ds) - 1]["observation.depth.kinect"].shape[0] == 3


def test_decodes_with_torchcodec_too(tmp_path, twin_bags):
    out = tmp_path / "ds"
    convert_bags([twin_bags["mcap"][0]], load_recipe(TWIN_RECIPE), out, quiet=True)
    a = _load(out, "pyav")[5]["observation.images.kinect"]
    try:
        b = _load(out, "torchcodec")[5]["observation.images.kinect"]
    except (RuntimeError, OSError, ImportError) as exc:  # no system FFmpeg: PyAV is the documented fallback
        pytest.skip(f"torchcodec cannot load its FFmpeg here: {exc}")
    assert (a - b).abs().mean() < 0.02


def test_human_pose_fixture_through_inspect_and_convert(tmp_path):
    """A real recording someone else made: geometry_msgs/Pose, no header, ~194 Hz."""
    from oneshot_lerobot.bags.decoders import flatten
    from oneshot_lerobot.bags.inspect import inspect_bag, suggest_recipe

    bag = tmp_path / "human_pose_demo_ros1.bag"
    shutil.copy(SHARED_FIXTURES / "bags" / "human_pose_demo_ros1.bag", bag)
    recipe = suggest_recipe([inspect_bag(bag)], task="hand-held demonstration trajectory")
    out = tmp_path / "ds"
    convert_bags([bag], recipe, out, quiet=True)
    ds = _load(out)
    key = recipe.streams[0].key
    poses = _bag_series(bag, "/pose_data", stamp="log")
    assert abs(len(ds) - ((poses[-1][0] - poses[0][0]) / S * 30 + 1)) <= 1
    first = json.loads((out / "meta" / "conversion.json").read_text())["bags"][0]["episodes"][0]["first_frame_stamp_ns"]
    for k in range(0, len(ds), 17):
        msg, _ = _held(poses, first + k * S // 30)
        np.testing.assert_allclose(ds[k][key].numpy(), flatten(msg, "")[0], rtol=1e-6, atol=1e-7)


def _strip_definitions(src: Path, dst: Path) -> Path:
    """A copy of the sqlite3 cdr_test bag with its embedded type definitions removed: types no typestore has."""
    shutil.copytree(src, dst)
    db = next(dst.glob("*.db3"))
    con = sqlite3.connect(db)
    tables = {r[0] for r in con.execute("select name from sqlite_master where type='table'")}
    if "message_definitions" in tables:
        con.execute("delete from message_definitions")
    con.commit()
    con.close()
    return dst


def test_unknown_types_need_definitions_then_convert(tmp_path):
    bag = _strip_definitions(SHARED_FIXTURES / "bags" / "rosbag2_cdr_test_sqlite3", tmp_path / "cdr")
    recipe_path = tmp_path / "cdr.yaml"
    recipe_path.write_text(
        "version: 1\nfps: 30\ntask: test\nstreams:\n"
        "  - {key: observation.basic, topic: /test_topic, stamp: log, max_age: 1.0}\n"
        "  - {key: observation.arrays, topic: /array_topic, field: float64_values, stamp: log, max_age: 1.0}\n")
    out = tmp_path / "ds"
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run([*ONESHOT, "convert", str(bag), "--recipe", str(recipe_path), "--out", str(out), "--quiet"],
                          capture_output=True, text=True, cwd=REPO_ROOT, env=env, timeout=300)
    assert proc.returncode == 2, proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    assert "test_msgs/msg/BasicTypes" in line and "msg_definitions" in line and "--msg-def" in line
    assert not out.exists()
    proc = subprocess.run([*ONESHOT, "convert", str(bag), "--recipe", str(recipe_path), "--out", str(out), "--quiet",
                           "--msg-def", str(TEST_MSGS)], capture_output=True, text=True, cwd=REPO_ROOT, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    ds = _load(out)
    assert len(ds) >= 2 and "observation.basic" in ds.meta.features
    # the mcap twin of that bag embeds its schemas: it converts with no definitions at all
    out2 = tmp_path / "ds2"
    convert_bags([SHARED_FIXTURES / "bags" / "rosbag2_cdr_test_mcap"], load_recipe(recipe_path), out2, quiet=True)
    assert len(_load(out2)) >= 2
