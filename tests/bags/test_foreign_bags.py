"""Bags the converter never saw, written here with rosbags' writer as other people's recorders would: a
navigation recording on simulation time, a bag of /tf only; inspect must explain them and convert must convert the
suggested recipe as it is, or refuse a recipe that cannot work with one line naming the fix."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from oneshot_lerobot.bags.clocks import CLOCK_AGREEMENT_S
from oneshot_lerobot.bags.convert import ConversionError, convert_bags
from oneshot_lerobot.bags.inspect import format_report, inspect_bag, suggest_recipe
from oneshot_lerobot.bags.recipe import parse_recipe

S = 1_000_000_000
MS = 1_000_000
WALL0 = 1_767_225_600 * S  # log time: wall clock, 2026
SIM0 = 120 * S  # header stamps: simulation time, two minutes after the simulator started
DURATION_S = 3
ODOM_HZ, CMD_HZ, TF_HZ = 50, 20, 30


def _ros2_writer(path: Path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    return Writer(path, version=9, storage_plugin=StoragePlugin.MCAP), get_typestore(Stores.ROS2_HUMBLE)


def _write(path: Path, msgs: list[tuple[str, str, int, object]], ts) -> Path:
    writer, _ = _ros2_writer(path)
    msgs.sort(key=lambda m: m[2])
    with writer as w:
        conns = {}
        for topic, msgtype, log_ns, msg in msgs:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msgtype, typestore=ts)
            w.write(conns[topic], log_ns, ts.serialize_cdr(msg, msgtype))
    return path


def _tf(T, stamp_ns: int, parent: str, child: str, x: float):
    time = T["builtin_interfaces/msg/Time"](sec=stamp_ns // S, nanosec=stamp_ns % S)
    return T["geometry_msgs/msg/TransformStamped"](
        header=T["std_msgs/msg/Header"](stamp=time, frame_id=parent),
        child_frame_id=child,
        transform=T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=x, y=0.0, z=0.0),
            rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
    )


def write_sim_time_bag(path: Path) -> Path:
    """A robot in a simulator recorded with `use_sim_time`: /odom, /amcl_pose and /tf stamped on simulation time
    (header - log = -1.77e9 s), /cmd_vel (geometry_msgs/Twist: no header) on log time only."""
    _, ts = _ros2_writer(path)
    T = ts.types
    vec = T["geometry_msgs/msg/Vector3"]

    def header(ns: int, frame: str):
        return T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=ns // S, nanosec=ns % S), frame_id=frame
        )

    def pose(x: float):
        return T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=x, y=0.0, z=0.0),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        )

    msgs: list[tuple[str, str, int, object]] = []
    for i in range(DURATION_S * ODOM_HZ):
        dt = i * S // ODOM_HZ
        msgs.append(
            (
                "/odom",
                "nav_msgs/msg/Odometry",
                WALL0 + dt + 3 * MS,
                T["nav_msgs/msg/Odometry"](
                    header=header(SIM0 + dt, "odom"),
                    child_frame_id="base_link",
                    pose=T["geometry_msgs/msg/PoseWithCovariance"](
                        pose=pose(i * 0.01), covariance=np.zeros(36)
                    ),
                    twist=T["geometry_msgs/msg/TwistWithCovariance"](
                        twist=T["geometry_msgs/msg/Twist"](
                            linear=vec(x=0.5, y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=0.0)
                        ),
                        covariance=np.zeros(36),
                    ),
                ),
            )
        )
        if i % 5 == 0:
            msgs.append(
                (
                    "/amcl_pose",
                    "geometry_msgs/msg/PoseWithCovarianceStamped",
                    WALL0 + dt + 8 * MS,
                    T["geometry_msgs/msg/PoseWithCovarianceStamped"](
                        header=header(SIM0 + dt, "map"),
                        pose=T["geometry_msgs/msg/PoseWithCovariance"](
                            pose=pose(i * 0.01), covariance=np.zeros(36)
                        ),
                    ),
                )
            )
    for i in range(DURATION_S * CMD_HZ):
        msgs.append(
            (
                "/cmd_vel",
                "geometry_msgs/msg/Twist",
                WALL0 + i * S // CMD_HZ + MS,
                T["geometry_msgs/msg/Twist"](
                    linear=vec(x=0.5, y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=0.1)
                ),
            )
        )
    for i in range(DURATION_S * TF_HZ):
        dt = i * S // TF_HZ
        msgs.append(
            (
                "/tf",
                "tf2_msgs/msg/TFMessage",
                WALL0 + dt + 2 * MS,
                T["tf2_msgs/msg/TFMessage"](transforms=[_tf(T, SIM0 + dt, "odom", "base_link", i * 0.01)]),
            )
        )
    return _write(path, msgs, ts)


def write_tf_only_bag(path: Path) -> Path:
    """Motion capture exported as TF: /tf with two tracked bodies, /tf_static with the mocap frame."""
    _, ts = _ros2_writer(path)
    T = ts.types
    msgs: list[tuple[str, str, int, object]] = [
        (
            "/tf_static",
            "tf2_msgs/msg/TFMessage",
            WALL0,
            T["tf2_msgs/msg/TFMessage"](transforms=[_tf(T, WALL0, "world", "mocap", 1.0)]),
        )
    ]
    for i in range(DURATION_S * TF_HZ):
        t = WALL0 + i * S // TF_HZ
        msgs.append(
            (
                "/tf",
                "tf2_msgs/msg/TFMessage",
                t + MS,
                T["tf2_msgs/msg/TFMessage"](
                    transforms=[_tf(T, t, "mocap", "cup", i * 0.001), _tf(T, t, "mocap", "hand", -i * 0.001)]
                ),
            )
        )
    return _write(path, msgs, ts)


@pytest.fixture(scope="module")
def sim_bag(tmp_path_factory) -> Path:
    return write_sim_time_bag(tmp_path_factory.mktemp("sim") / "nav_sim")


def _provenance(out: Path) -> dict:
    return json.loads((out / "meta" / "conversion.json").read_text())


# ------------------------------------------------------------------------------------------------ simulation time
def test_inspect_says_the_header_clock_is_not_the_log_clock(sim_bag):
    report = inspect_bag(sim_bag)
    odom, tf, cmd = report.topic("/odom"), report.topic("/tf"), report.topic("/cmd_vel")
    assert odom.on_log_clock is False and tf.on_log_clock is False and cmd.on_log_clock is None
    assert odom.clock_offset_s == pytest.approx((WALL0 - SIM0) / S, abs=1.0)
    assert "header clock not the log clock" in odom.details() and "simulation time" in odom.details()
    assert "transform stamps not the log clock" in tf.details()
    text = format_report(report)
    assert "the header stamps of /odom are not on the log clock" in text
    assert "those header clocks agree among themselves" in text
    # the demo-like case: no note when every clock is the log clock
    assert not [
        line for line in text.splitlines() if "clock:" in line and "/cmd_vel" in line and "not" in line
    ]


def test_suggested_recipe_for_a_sim_time_bag_converts_as_it_is(tmp_path, sim_bag):
    recipe = suggest_recipe([inspect_bag(sim_bag)])
    stamps = {s.topic: s.stamp for s in recipe.streams}
    assert (
        stamps["/cmd_vel"] == "log" and stamps["/odom"] == "log"
    )  # beside a log-only stream: all on log time
    out = tmp_path / "ds"
    summary = convert_bags([sim_bag], recipe, out, quiet=True)
    ep = _provenance(out)["bags"][0]["episodes"][0]
    assert 0 <= ep["start_s"] < 1 and ep["end_s"] == pytest.approx(DURATION_S, abs=0.2)
    assert summary.frames == ep["frames"] > 30


SIM_RECIPE = """version: 1
fps: 10
task: drive
streams:
  - {key: observation.odom, topic: /odom, field: pose.pose, stamp: header}
  - {key: observation.amcl, topic: /amcl_pose, field: pose.pose, stamp: header, max_age: 0.5}
  - {key: ground_truth.base, topic: /tf, tf: {parent: odom, child: base_link}, stamp: header, required: false}
"""


def test_header_stamped_streams_on_one_sim_clock_convert_with_spans_on_that_clock(tmp_path, sim_bag):
    out = tmp_path / "ds"
    summary = convert_bags([sim_bag], parse_recipe(__import__("yaml").safe_load(SIM_RECIPE)), out, quiet=True)
    bag = _provenance(out)["bags"][0]
    assert bag["clock"]["aligned_on"] == "header"
    assert bag["clock"]["log_minus_clock_s"] == pytest.approx((WALL0 - SIM0) / S, abs=1.0)
    ep = bag["episodes"][0]
    # spans on the alignment clock: seconds into the recording, not -1.77e9 s
    assert 0 <= ep["start_s"] < 0.5 and ep["end_s"] == pytest.approx(DURATION_S, abs=0.2)
    assert ep["first_frame_stamp_ns"] == SIM0  # frames are stamped on simulation time
    # skews are measured against the common clock's offset (the median stream's): amcl arrives 5 ms after odom
    assert bag["skew"]["observation.amcl"]["median_ms"] - bag["skew"]["observation.odom"][
        "median_ms"
    ] == pytest.approx(5, abs=0.5)
    assert abs(bag["skew"]["observation.odom"]["median_ms"]) < 10
    line = next(line for line in summary.lines() if line.strip().startswith("nav_sim:"))
    assert "-1" not in line.split("frames from")[1].split("s to")[0] and "header clock" in line
    assert summary.frames == ep["frames"] == pytest.approx(DURATION_S * 10, abs=1)


def test_streams_on_clocks_that_disagree_are_refused_naming_the_fix(tmp_path, sim_bag):
    recipe = parse_recipe(
        __import__("yaml").safe_load(
            "version: 1\nfps: 10\ntask: drive\nstreams:\n"
            "  - {key: observation.odom, topic: /odom, field: pose.pose, stamp: header}\n"
            "  - {key: action, topic: /cmd_vel, stamp: log, max_age: 0.5}\n"
        )
    )
    out = tmp_path / "ds"
    with pytest.raises(ConversionError) as err:
        convert_bags([sim_bag], recipe, out, quiet=True)
    message = str(err.value)
    assert "\n" not in message
    assert "observation.odom (/odom)" in message and "action (/cmd_vel, log time)" in message
    assert "use `stamp: log` for observation.odom" in message
    assert "simulation time" in message
    assert "or `stamp: header`" not in message  # /cmd_vel has no header to switch to
    assert not out.exists() and not [p for p in tmp_path.iterdir() if ".partial" in p.name]
    assert CLOCK_AGREEMENT_S >= 10  # transport delays never trip it


# ------------------------------------------------------------------------------------------------ /tf only
def test_tf_only_bag_suggestion_converts_and_a_recipe_with_nothing_required_says_so(tmp_path, capfd):
    bag = write_tf_only_bag(tmp_path / "mocap")
    recipe = suggest_recipe([inspect_bag(bag)])
    required = [s.key for s in recipe.streams if s.required]
    assert len(required) == 1 and required[0].startswith("ground_truth.")
    out = tmp_path / "ds"
    summary = convert_bags([bag], recipe, out)  # with its progress bar
    assert summary.frames == pytest.approx(DURATION_S * 30, abs=2)
    # the bar shows the bag's name and frames of a total known from the bag's index, ending at n of n
    err = capfd.readouterr().err.replace("\r", "\n")
    totals = {int(m.group(1)) for m in re.finditer(r"convert mocap: .*? \d+/(\d+) ", err)}
    assert totals and max(totals) >= summary.frames
    assert re.search(rf"convert mocap: 100%.* {summary.frames}/{summary.frames} ", err)

    nothing = parse_recipe(
        {
            "version": 1,
            "task": "t",
            "streams": [
                {
                    "key": "ground_truth.cup",
                    "topic": "/tf",
                    "tf": {"parent": "mocap", "child": "cup"},
                    "required": False,
                }
            ],
        }
    )
    with pytest.raises(ConversionError, match="marks no stream or camera required") as err:
        convert_bags([bag], nothing, tmp_path / "ds2", quiet=True)
    assert "ground_truth.cup" in str(err.value) and "required: true" in str(err.value)
    assert "no frame where" not in str(err.value)
