"""Tests of :mod:`oneshot_lerobot.bags.inspect` on real bags: written with BagWriter in all three containers, and
the shared fixtures from outside the project (copied into ``tmp_path`` first)."""

from __future__ import annotations

import shutil
import sqlite3
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from oneshot_lerobot.bags.inspect import (
    BagReadError,
    BagReport,
    format_report,
    inspect_bag,
    suggest_recipe,
    write_recipe,
)
from oneshot_lerobot.bags.recipe import load_recipe, parse_recipe
from oneshot_lerobot.bags.writer import BagFormat, BagWriter, Transform
from tests.conftest import SHARED_FIXTURES

FORMATS: tuple[BagFormat, ...] = ("ros1", "mcap", "sqlite3")
FIXTURE_BAGS = SHARED_FIXTURES / "bags"
HUMAN_POSE = FIXTURE_BAGS / "human_pose_demo_ros1.bag"
CDR_TEST = {"mcap": FIXTURE_BAGS / "rosbag2_cdr_test_mcap", "sqlite3": FIXTURE_BAGS / "rosbag2_cdr_test_sqlite3"}

T0 = 1_767_225_600 * 10**9
MS = 1_000_000
S = 1_000_000_000
DURATION_S = 3
CAMERA_HZ, WRENCH_HZ, JOINT_HZ, GAPPY_HZ = 30, 500, 100, 50
CAMERA_LAG_MS = 35.0  # header stamps this much behind the log time
JITTER_MS = 2.0  # +- uniform on the camera log times
H, W = 6, 8
JOINTS = ("right_s0", "right_s1", "right_e0")
GRIPPER = "gripper_finger"
HOLE_S = (1.0, 2.0)  # /gappy/ft records nothing in here
PHASES = ("idle", "scoop", "pour")
TF_EDGES = (("world", "source"), ("world", "target"), ("world", "scoop_tcp"))
STATIC_EDGE = ("world", "camera_rgb_optical_frame")

N_FRAMES = DURATION_S * CAMERA_HZ
N_WRENCH = DURATION_S * WRENCH_HZ
N_JOINTS = DURATION_S * JOINT_HZ
N_GAPPY = sum(1 for i in range(DURATION_S * GAPPY_HZ) if not HOLE_S[0] <= i / GAPPY_HZ < HOLE_S[1])


def bag_path(root: Path, fmt: BagFormat, stem: str = "demo") -> Path:
    return root / (f"{stem}.bag" if fmt == "ros1" else stem)


def write_demo(path: Path, fmt: BagFormat) -> None:
    """A small cell recording: RGB-D camera with info, wrench, joints, tf, tf_static, phase, and a gappy stream.

    Messages are written in log-time order per topic (the writer requires it); the reader merges the topics."""
    rng = np.random.default_rng(7)
    events: list[tuple[int, int, str, dict]] = []  # (log_ns, order, kind, kwargs)

    def add(log_ns: int, kind: str, **kw) -> None:
        events.append((log_ns, len(events), kind, kw))

    add(T0, "tf", topic="/tf_static", transforms=[Transform(T0, *STATIC_EDGE, (0.1, 0.2, 1.5), (0, 0, 0, 1))])
    for i in range(N_FRAMES):
        stamp = T0 + i * S // CAMERA_HZ
        log = stamp + int(CAMERA_LAG_MS * MS) + int(rng.uniform(-JITTER_MS, JITTER_MS) * MS)
        rgb = np.full((H, W, 3), i % 256, dtype=np.uint8)
        depth = np.full((H, W), 1000 + i, dtype=np.uint16)
        add(log, "image", topic="/camera/rgb/image_raw", stamp_ns=stamp, frame_id="rgb", image=rgb, encoding="rgb8")
        add(log, "info", topic="/camera/rgb/camera_info", stamp_ns=stamp, frame_id="rgb")
        add(log, "image", topic="/camera/depth/image_raw", stamp_ns=stamp, frame_id="depth", image=depth,
            encoding="16UC1")
        add(log, "info", topic="/camera/depth/camera_info", stamp_ns=stamp, frame_id="depth")
        edges = TF_EDGES if i % 3 == 0 else TF_EDGES[:2]
        add(stamp, "tf", topic="/tf",
            transforms=[Transform(stamp, p, c, (0.0, 0.0, float(i)), (0, 0, 0, 1)) for p, c in edges])
        add(stamp, "string", topic="/demo/phase", text=PHASES[min(i * len(PHASES) // N_FRAMES, len(PHASES) - 1)])
    for i in range(N_WRENCH):
        stamp = T0 + i * S // WRENCH_HZ
        add(stamp + MS // 2, "wrench", topic="/wrist/ft", stamp_ns=stamp, force=(0, 0, 1), torque=(0, 0, 0))
    for i in range(N_JOINTS):
        stamp = T0 + i * S // JOINT_HZ
        names = JOINTS if i % 2 == 0 else JOINTS[::-1]  # reordered names on every other message
        if i % 7 == 3:
            names = (GRIPPER,)  # a second publisher on the same topic
        add(stamp, "joints", topic="/joint_states", stamp_ns=stamp, names=names,
            position=np.arange(len(names), dtype=float), velocity=[], effort=[])
    for i in range(DURATION_S * GAPPY_HZ):
        if HOLE_S[0] <= i / GAPPY_HZ < HOLE_S[1]:
            continue
        stamp = T0 + i * S // GAPPY_HZ
        add(stamp, "wrench", topic="/gappy/ft", stamp_ns=stamp, force=(1, 0, 0), torque=(0, 0, 0))
    events.sort(key=lambda e: (e[0], e[1]))
    K = np.array([[500.0, 0, W / 2], [0, 500.0, H / 2], [0, 0, 1]])
    with BagWriter(path, fmt) as bag:
        for log, _, kind, kw in events:
            if kind == "image":
                bag.write_image(log_ns=log, **kw)
            elif kind == "info":
                bag.write_camera_info(log_ns=log, width=W, height=H, K=K, **kw)
            elif kind == "tf":
                bag.write_tf(log_ns=log, **kw)
            elif kind == "string":
                bag.write_string(log_ns=log, **kw)
            elif kind == "wrench":
                bag.write_wrench(log_ns=log, frame_id="ft", **kw)
            else:
                bag.write_joint_state(log_ns=log, **kw)


@pytest.fixture(scope="module")
def demo_bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("inspect_bags")
    out = {}
    for fmt in FORMATS:
        out[fmt] = bag_path(root / fmt, fmt)
        write_demo(out[fmt], fmt)
    return out


@pytest.fixture(scope="module")
def demo_reports(demo_bags: dict[str, Path]) -> dict[str, BagReport]:
    return {fmt: inspect_bag(path) for fmt, path in demo_bags.items()}


def copy_fixture(src: Path, tmp_path: Path) -> Path:
    dst = tmp_path / src.name
    if src.is_dir():
        shutil.copytree(src, dst)
        for p in dst.rglob("*"):
            p.chmod(0o644)
        dst.chmod(0o755)
    else:
        shutil.copyfile(src, dst)
        dst.chmod(0o644)
    return dst


# ------------------------------------------------------------------------------------------------ own bags
@pytest.mark.parametrize("fmt", FORMATS)
def test_storage_counts_and_span(demo_reports: dict[str, BagReport], demo_bags: dict[str, Path], fmt: str) -> None:
    r = demo_reports[fmt]
    assert r.storage == {"ros1": "ros1", "mcap": "ros2-mcap", "sqlite3": "ros2-sqlite3"}[fmt]
    assert r.path == demo_bags[fmt]
    assert r.size_bytes > 0
    counts = {t.topic: t.count for t in r.topics}
    assert counts == {
        "/camera/rgb/image_raw": N_FRAMES, "/camera/depth/image_raw": N_FRAMES, "/camera/rgb/camera_info": N_FRAMES,
        "/camera/depth/camera_info": N_FRAMES, "/tf": N_FRAMES, "/tf_static": 1, "/demo/phase": N_FRAMES,
        "/wrist/ft": N_WRENCH, "/joint_states": N_JOINTS, "/gappy/ft": N_GAPPY,
    }
    assert r.message_count == sum(counts.values())
    assert r.start_ns == T0
    assert r.duration == pytest.approx(DURATION_S, abs=0.1)
    assert r.topic("/wrist/ft").msgtype == "geometry_msgs/msg/WrenchStamped"
    assert all(t.deserializable for t in r.topics)


@pytest.mark.parametrize("fmt", FORMATS)
def test_rates_skews_and_gaps(demo_reports: dict[str, BagReport], fmt: str) -> None:
    r = demo_reports[fmt]
    for topic, hz in (("/camera/rgb/image_raw", CAMERA_HZ), ("/camera/depth/image_raw", CAMERA_HZ),
                      ("/wrist/ft", WRENCH_HZ), ("/joint_states", JOINT_HZ), ("/tf", CAMERA_HZ)):
        assert r.topic(topic).rate_hz == pytest.approx(hz, rel=0.02), topic
    rgb = r.topic("/camera/rgb/image_raw")
    assert rgb.has_header
    assert rgb.skew_ms_median == pytest.approx(CAMERA_LAG_MS, abs=1.0)
    assert CAMERA_LAG_MS <= rgb.skew_ms_p95 <= CAMERA_LAG_MS + JITTER_MS + 0.1
    assert rgb.skew_samples == N_FRAMES
    assert r.topic("/wrist/ft").skew_ms_median == pytest.approx(0.5, abs=0.01)
    assert r.topic("/joint_states").skew_ms_median == pytest.approx(0.0, abs=0.01)
    # no header: TF messages and strings
    for topic in ("/tf", "/demo/phase", "/tf_static"):
        t = r.topic(topic)
        assert t.has_header is False and t.skew_ms_median is None and t.skew_ms_p95 is None
    # regular streams have no gaps; the one with a 1 s hole has exactly one
    assert r.topic("/wrist/ft").n_gaps == 0
    assert r.topic("/camera/rgb/image_raw").n_gaps == 0
    gappy = r.topic("/gappy/ft")
    assert gappy.n_gaps == 1
    assert gappy.max_gap_s == pytest.approx(HOLE_S[1] - HOLE_S[0] + 1 / GAPPY_HZ, abs=1e-6)
    assert gappy.median_period_s == pytest.approx(1 / GAPPY_HZ, rel=1e-3)


@pytest.mark.parametrize("fmt", FORMATS)
def test_type_details(demo_reports: dict[str, BagReport], fmt: str) -> None:
    r = demo_reports[fmt]
    rgb, depth = r.topic("/camera/rgb/image_raw"), r.topic("/camera/depth/image_raw")
    assert (rgb.width, rgb.height, rgb.encodings) == (W, H, ("rgb8",))
    assert (depth.width, depth.height, depth.encodings) == (W, H, ("16UC1",))
    assert depth.is_depth and not rgb.is_depth
    # images: only the first message is deserialized (size and encoding of the others come from their bytes)
    assert rgb.deserialized == 1 and depth.deserialized == 1
    assert set(r.topic("/joint_states").joint_names) == {*JOINTS, GRIPPER}
    assert r.topic("/joint_states").joint_names[:3] == JOINTS  # merged by name, in order of appearance
    assert set(r.topic("/tf").tf_edges) == set(TF_EDGES)
    assert r.topic("/tf_static").tf_edges == (STATIC_EDGE,)
    assert r.topic("/demo/phase").categories == PHASES
    latched = {t.topic for t in r.topics if t.latched}
    assert latched == {"/tf_static"}


@pytest.mark.parametrize("fmt", ["mcap", "sqlite3"])
def test_bare_storage_files(demo_bags: dict[str, Path], demo_reports: dict[str, BagReport], fmt: str) -> None:
    storage_file = next(demo_bags[fmt].glob("*.mcap" if fmt == "mcap" else "*.db3"))
    r = inspect_bag(storage_file)
    assert r.storage == ("bare-mcap" if fmt == "mcap" else "bare-db3")
    assert {t.topic: t.count for t in r.topics} == {t.topic: t.count for t in demo_reports[fmt].topics}
    assert r.topic("/camera/rgb/image_raw").skew_ms_median == pytest.approx(CAMERA_LAG_MS, abs=1.0)


def test_max_header_samples_caps_the_sampling(demo_bags: dict[str, Path]) -> None:
    r = inspect_bag(demo_bags["ros1"], max_header_samples=20)
    ft = r.topic("/wrist/ft")
    assert 10 <= ft.skew_samples <= 20
    assert ft.skew_ms_median == pytest.approx(0.5, abs=0.01)
    assert r.topic("/camera/rgb/image_raw").skew_ms_median == pytest.approx(CAMERA_LAG_MS, abs=1.5)


def test_format_report_table(demo_reports: dict[str, BagReport]) -> None:
    text = format_report(demo_reports["mcap"])
    lines = text.splitlines()
    assert "[ros2-mcap]" in lines[0] and "3.0" in lines[0] and "kB" in lines[0]
    header = lines[1].split()
    assert header[:3] == ["topic", "type", "count"]
    for word in ("rate", "gap", "skew", "details"):
        assert word in lines[1]
    assert len(lines) == 2 + len(demo_reports["mcap"].topics)
    gappy = next(line for line in lines if line.strip().startswith("/gappy/ft"))
    assert "(1 gaps)" in gappy
    rgb = next(line for line in lines if line.strip().startswith("/camera/rgb/image_raw"))
    assert f"{W}x{H} rgb8" in rgb and "35." in rgb
    assert "latched" in next(line for line in lines if line.strip().startswith("/tf_static"))
    both = format_report(list(demo_reports.values()))
    assert both.count("[ros1]") == 1 and both.count("[ros2-sqlite3]") == 1


def test_suggest_recipe_for_the_cell(demo_reports: dict[str, BagReport]) -> None:
    recipe = suggest_recipe([demo_reports["ros1"]], fps=15, task="Scoop the balls.")
    assert recipe.fps == 15 and recipe.task == "Scoop the balls."
    (cam,) = recipe.cameras
    assert cam.name == "camera" and cam.required
    assert cam.rgb.topic == "/camera/rgb/image_raw" and cam.rgb.stamp == "header"
    assert cam.depth.topic == "/camera/depth/image_raw" and cam.depth.stamp == "header"
    assert cam.info == "/camera/rgb/camera_info"
    streams = {s.key: s for s in recipe.streams}
    assert set(streams) == {"observation.state", "observation.wrench", "observation.gappy_ft",
                            "ground_truth.source", "ground_truth.target", "ground_truth.scoop_tcp",
                            "ground_truth.demo_phase"}
    state = streams["observation.state"]
    assert state.topic == "/joint_states" and state.joints[:3] == JOINTS and GRIPPER in state.joints
    assert state.required and state.stamp == "header"
    assert recipe.streams[0].key == "observation.state"
    wrench = streams["observation.wrench"]
    assert (wrench.topic, wrench.field, wrench.stamp, wrench.required) == ("/wrist/ft", "wrench", "header", False)
    assert streams["observation.gappy_ft"].topic == "/gappy/ft"
    for parent, child in TF_EDGES:
        s = streams[f"ground_truth.{child}"]
        assert s.topic == "/tf" and s.tf == (parent, child) and not s.required
    assert all(s.topic != "/tf_static" for s in recipe.streams)
    phase = streams["ground_truth.demo_phase"]
    assert (phase.dtype, phase.categories, phase.stamp, phase.required) == ("category", PHASES, "log", False)
    assert all("/" not in s.key for s in recipe.streams)
    again = parse_recipe(yaml.safe_load(recipe.to_yaml()))
    assert again.cameras == recipe.cameras and again.streams == recipe.streams


def test_suggest_recipe_over_several_bags(demo_reports: dict[str, BagReport]) -> None:
    recipe = suggest_recipe(list(demo_reports.values()))
    assert [c.name for c in recipe.cameras] == ["camera"]
    assert len(recipe.streams) == 7
    assert parse_recipe(yaml.safe_load(recipe.to_yaml())).streams == recipe.streams


def test_write_recipe_refuses_to_overwrite(demo_reports: dict[str, BagReport], tmp_path: Path) -> None:
    reports = [demo_reports["sqlite3"]]
    recipe = suggest_recipe(reports)
    out = tmp_path / "recipes" / "cell.yaml"
    assert write_recipe(recipe, out, reports) == out
    text = out.read_text()
    assert text.splitlines()[0] == f"# suggested by oneshot inspect from {reports[0].path}; edit freely"
    assert load_recipe(out).streams == recipe.streams
    with pytest.raises(FileExistsError, match="--overwrite"):
        write_recipe(recipe, out, reports)
    out.write_text("# mine\n")
    with pytest.raises(FileExistsError):
        write_recipe(recipe, out, reports)
    assert out.read_text() == "# mine\n"
    write_recipe(recipe, out, reports, overwrite=True)
    assert out.read_text() == text
    assert sorted(p.name for p in out.parent.iterdir()) == ["cell.yaml"]  # no temporary left behind


def test_image_bag_is_read_without_decoding_every_image(tmp_path: Path) -> None:
    """640x480 RGB at 30 Hz: one image is deserialized, the rest is read from the bytes; a few seconds of it
    inspect well under a second (a minute, 1.7 GB, in seconds)."""
    path = tmp_path / "big.bag"
    frames = 150
    rgb = np.zeros((480, 640, 3), dtype=np.uint8)
    with BagWriter(path, "ros1") as bag:
        for i in range(frames):
            t = T0 + i * S // 30
            bag.write_image("/cam/image_raw", log_ns=t + 35 * MS, stamp_ns=t, frame_id="cam", image=rgb,
                            encoding="rgb8")
    start = time.perf_counter()
    r = inspect_bag(path)
    elapsed = time.perf_counter() - start
    t = r.topic("/cam/image_raw")
    assert t.count == frames and t.deserialized == 1 and t.skew_samples == frames
    assert (t.width, t.height) == (640, 480)
    assert elapsed < 5.0


# ------------------------------------------------------------------------------------------------ fixtures
def test_human_pose_fixture(tmp_path: Path) -> None:
    bag = copy_fixture(HUMAN_POSE, tmp_path)
    r = inspect_bag(bag)
    assert r.storage == "ros1"
    (t,) = r.topics
    assert (t.topic, t.msgtype, t.count) == ("/pose_data", "geometry_msgs/msg/Pose", 1178)
    assert r.message_count == 1178
    assert r.duration == pytest.approx(6.08, abs=0.01)
    assert t.rate_hz == pytest.approx(194, rel=0.02)
    assert t.has_header is False and t.skew_ms_median is None and t.skew_ms_p95 is None
    assert t.deserializable and not t.latched
    recipe = suggest_recipe([r])
    assert recipe.cameras == ()
    (s,) = recipe.streams
    assert (s.key, s.topic, s.field, s.stamp, s.required) == ("observation.pose_data", "/pose_data", "", "log", True)
    assert parse_recipe(yaml.safe_load(recipe.to_yaml())).streams == recipe.streams
    text = format_report(r)
    assert "/pose_data" in text and "geometry_msgs/msg/Pose" in text and "1178" in text and "no header" in text


@pytest.mark.parametrize("fmt", ["mcap", "sqlite3"])
def test_cdr_test_fixtures(tmp_path: Path, fmt: str) -> None:
    """test_msgs types are in no standard typestore; these copies embed their definitions (MCAP schemas,
    the SQLite3 message_definitions table), so they deserialize."""
    bag = copy_fixture(CDR_TEST[fmt], tmp_path)
    r = inspect_bag(bag)
    assert r.storage == f"ros2-{fmt}"
    assert {t.topic: (t.msgtype, t.count) for t in r.topics} == {
        "/array_topic": ("test_msgs/msg/Arrays", 4), "/test_topic": ("test_msgs/msg/BasicTypes", 3)}
    assert r.message_count == 7
    assert all(t.deserializable for t in r.topics)
    assert "/array_topic" in format_report(r)


@pytest.mark.parametrize("bare", [False, True])
def test_types_defined_nowhere_are_reported_not_fatal(tmp_path: Path, bare: bool) -> None:
    bag = copy_fixture(CDR_TEST["sqlite3"], tmp_path)
    db = next(bag.glob("*.db3"))
    with sqlite3.connect(db) as con:
        con.execute("DELETE FROM message_definitions")
    r = inspect_bag(db if bare else bag)
    assert r.storage == ("bare-db3" if bare else "ros2-sqlite3")
    assert {t.topic: t.count for t in r.topics} == {"/array_topic": 4, "/test_topic": 3}
    for t in r.topics:
        assert not t.deserializable
        assert t.msgtype in t.error and "--msg-def" in t.error
        assert t.has_header is None and t.skew_ms_median is None
        assert t.rate_hz is not None and t.max_gap_s is not None
    text = format_report(r)
    assert text.count("NOT DESERIALIZABLE") == 2
    with pytest.raises(ValueError, match="nothing in"):
        suggest_recipe([r])


def test_missing_types_supplied_by_msg_definitions(tmp_path: Path) -> None:
    bag = copy_fixture(CDR_TEST["sqlite3"], tmp_path)
    db = next(bag.glob("*.db3"))
    with sqlite3.connect(db) as con:
        con.execute("DELETE FROM message_definitions")
    msg_dir = tmp_path / "test_msgs" / "msg"
    msg_dir.mkdir(parents=True)
    (msg_dir / "BasicTypes.msg").write_text(
        "bool bool_value\nbyte byte_value\nchar char_value\nfloat32 float32_value\nfloat64 float64_value\n"
        "int8 int8_value\nuint8 uint8_value\nint16 int16_value\nuint16 uint16_value\nint32 int32_value\n"
        "uint32 uint32_value\nint64 int64_value\nuint64 uint64_value\n")
    r = inspect_bag(bag, msg_definitions=[msg_dir / "BasicTypes.msg"])
    assert r.topic("/test_topic").deserializable
    assert not r.topic("/array_topic").deserializable
    assert r.msg_definitions == (str((msg_dir / "BasicTypes.msg").resolve()),)


def test_not_a_bag(tmp_path: Path) -> None:
    with pytest.raises(BagReadError):
        inspect_bag(tmp_path / "missing.bag")
    (tmp_path / "folder").mkdir()
    with pytest.raises(BagReadError):
        inspect_bag(tmp_path / "folder")
    (tmp_path / "junk.bag").write_bytes(b"not a bag at all")
    with pytest.raises(BagReadError):
        inspect_bag(tmp_path / "junk.bag")


# ------------------------------------------------------------------------------------------------ other types
def write_mixed_ros2(path: Path) -> None:
    """Types BagWriter does not write (compressed images, poses, odometry, std_msgs numbers), straight with rosbags;
    joint states here carry zero header stamps, as some drivers publish them."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types

    def header(ns: int, frame: str = "") -> object:
        return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=ns // S, nanosec=ns % S),
                                         frame_id=frame)

    def pose() -> object:
        return T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=1.0, y=2.0, z=3.0),
                                           orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))

    vec = T["geometry_msgs/msg/Vector3"]
    msgs: list[tuple[str, str, int, object]] = []
    for i in range(20):
        t = T0 + i * S // 10
        msgs += [
            ("/cam/color/image_raw", "sensor_msgs/msg/Image", t + 20 * MS, T["sensor_msgs/msg/Image"](
                header=header(t, "color"), height=2, width=3, encoding="bgr8", is_bigendian=0, step=9,
                data=np.zeros(18, dtype=np.uint8))),
            ("/cam/color/image_raw/compressed", "sensor_msgs/msg/CompressedImage", t + 20 * MS,
             T["sensor_msgs/msg/CompressedImage"](header=header(t, "color"), format="bgr8; jpeg compressed bgr8",
                                                  data=np.zeros(10, dtype=np.uint8))),
            ("/cam/depth/image_raw/compressedDepth", "sensor_msgs/msg/CompressedImage", t + 25 * MS,
             T["sensor_msgs/msg/CompressedImage"](header=header(t, "depth"), format="16UC1; compressedDepth png",
                                                  data=np.zeros(10, dtype=np.uint8))),
            ("/cam/color/camera_info", "sensor_msgs/msg/CameraInfo", t + 20 * MS, T["sensor_msgs/msg/CameraInfo"](
                header=header(t, "color"), height=2, width=3, distortion_model="plumb_bob", d=np.zeros(5),
                k=np.eye(3).reshape(-1), r=np.eye(3).reshape(-1), p=np.zeros(12), binning_x=0, binning_y=0,
                roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                          do_rectify=False))),
            ("/ee_pose", "geometry_msgs/msg/PoseStamped", t + 1 * MS,
             T["geometry_msgs/msg/PoseStamped"](header=header(t, "base"), pose=pose())),
            ("/odom", "nav_msgs/msg/Odometry", t + 2 * MS, T["nav_msgs/msg/Odometry"](
                header=header(t, "odom"), child_frame_id="base",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose(), covariance=np.zeros(36)),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](linear=vec(x=0.0, y=0.0, z=0.0),
                                                       angular=vec(x=0.0, y=0.0, z=0.0)),
                    covariance=np.zeros(36)))),
            ("/gripper/width", "std_msgs/msg/Float64", t, T["std_msgs/msg/Float64"](data=0.04)),
            ("/forces", "std_msgs/msg/Float64MultiArray", t, T["std_msgs/msg/Float64MultiArray"](
                layout=T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0), data=np.arange(4.0))),
            ("/joint_states", "sensor_msgs/msg/JointState", t, T["sensor_msgs/msg/JointState"](
                header=header(0), name=list(JOINTS), position=np.zeros(3), velocity=np.zeros(0), effort=np.zeros(0))),
        ]
    msgs.sort(key=lambda m: m[2])
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {}
        for topic, msgtype, t, msg in msgs:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msgtype, typestore=ts)
            w.write(conns[topic], t, ts.serialize_cdr(msg, msgtype))


def test_compressed_images_poses_numbers_and_unstamped_headers(tmp_path: Path) -> None:
    bag = tmp_path / "mixed"
    write_mixed_ros2(bag)
    r = inspect_bag(bag)
    assert r.topic("/cam/color/image_raw/compressed").formats == ("bgr8; jpeg compressed bgr8",)
    depth = r.topic("/cam/depth/image_raw/compressedDepth")
    assert depth.formats == ("16UC1; compressedDepth png",) and depth.is_depth
    assert depth.skew_ms_median == pytest.approx(25.0, abs=1e-6) and depth.deserialized == 1
    assert r.topic("/cam/color/image_raw").encodings == ("bgr8",)
    assert r.topic("/forces").array_length == 4
    js = r.topic("/joint_states")
    assert js.has_header and not js.stamped and js.skew_ms_median is None and js.unstamped_samples == 20
    assert "stamps are zero" in js.details()

    recipe = suggest_recipe([r])
    (cam,) = recipe.cameras
    assert cam.name == "cam"
    assert cam.rgb.topic == "/cam/color/image_raw"  # the raw stream wins over its compressed twin
    assert cam.depth.topic == "/cam/depth/image_raw/compressedDepth"
    assert cam.info == "/cam/color/camera_info"
    streams = {s.key: s for s in recipe.streams}
    assert streams["observation.state"].stamp == "log"  # zero header stamps cannot be trusted
    assert streams["observation.state"].required
    assert (streams["observation.ee_pose"].field, streams["observation.ee_pose"].stamp) == ("pose", "header")
    assert streams["observation.odom"].field == "pose.pose"
    assert len(streams["observation.odom"].names) == 7
    width = streams["observation.gripper_width"]
    assert (width.field, width.names, width.stamp, width.required) == ("data", ("gripper_width",), "log", False)
    assert streams["observation.forces"].names == ("forces_0", "forces_1", "forces_2", "forces_3")
    assert parse_recipe(yaml.safe_load(recipe.to_yaml())).streams == recipe.streams
