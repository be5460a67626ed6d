"""Recorded bags reopen with rosbags' AnyReader with the expected topics, rates, encodings and sizes."""

import numpy as np
import pytest

from oneshot_lerobot.bags.writer import BagExistsError
from oneshot_lerobot.twin.demonstrator import PHASES
from oneshot_lerobot.twin.recorder import (
    MASS_NAMES,
    TOPIC_DEPTH,
    TOPIC_DEPTH_INFO,
    TOPIC_JOINTS,
    TOPIC_MASSES,
    TOPIC_PHASE,
    TOPIC_RGB,
    TOPIC_RGB_INFO,
    TOPIC_TF,
    TOPIC_TF_STATIC,
    TOPIC_WRENCH,
    record_demonstration,
)
from tests.conftest import small_config

HUMAN_TOPICS = {TOPIC_RGB, TOPIC_DEPTH, TOPIC_RGB_INFO, TOPIC_DEPTH_INFO, TOPIC_TF, TOPIC_TF_STATIC, TOPIC_PHASE,
                TOPIC_MASSES}


def _bag_path(tmp_path, fmt):
    return tmp_path / ("demo.bag" if fmt == "ros1" else "demo")


def _read(path):
    from rosbags.highlevel import AnyReader

    with AnyReader([path]) as reader:
        topics = {c.topic: c for c in reader.connections}
        msgs = {}
        for conn, log_ns, raw in reader.messages():
            msgs.setdefault(conn.topic, []).append((log_ns, reader.deserialize(raw, conn.msgtype), conn))
        return topics, msgs


@pytest.mark.parametrize("fmt", ["ros1", "mcap", "sqlite3"])
def test_human_demo_bag(tmp_path, fmt):
    out = _bag_path(tmp_path, fmt)
    summary = record_demonstration(out, fmt, seed=2, n_balls=20, base=small_config(), progress=False)
    assert out.exists()
    assert not [p for p in tmp_path.iterdir() if ".partial" in p.name]
    topics, msgs = _read(out)
    assert set(topics) == HUMAN_TOPICS
    cam = small_config().camera
    frames = msgs[TOPIC_RGB]
    assert abs(len(frames) - summary.duration * 30.0) <= 2
    for _, img, _ in frames[:3]:
        assert (img.width, img.height, img.encoding) == (cam.width, cam.height, "rgb8")
        assert img.step == cam.width * 3
    depths = msgs[TOPIC_DEPTH]
    _, depth, _ = depths[len(depths) // 2]
    assert depth.encoding == "16UC1"
    d = np.frombuffer(depth.data, dtype=np.uint16).reshape(depth.height, depth.step // 2)[:, : depth.width]
    valid = d[d > 0]
    # the far edge of the image looks past the table (no return, 0 like a Kinect); the table is ~0.8 m below
    assert valid.size > 0.8 * d.size and 400 < np.median(valid) < 1500
    # header stamps are the exposure: the driver logs them tens of ms later
    lags = [(log - (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)) / 1e9 for log, m, _ in frames]
    assert 0.02 < np.median(lags) < 0.06 and min(lags) > 0
    info = msgs[TOPIC_RGB_INFO][0][1]
    k = info.K if hasattr(info, "K") else info.k
    assert k[0] == pytest.approx(cam.fx) and k[2] == pytest.approx(cam.cx)
    # rates: camera, tf and phase at 30 Hz
    for topic in (TOPIC_RGB, TOPIC_DEPTH, TOPIC_TF, TOPIC_PHASE):
        times = np.array([t for t, _, _ in msgs[topic]]) / 1e9
        assert np.median(np.diff(times)) == pytest.approx(1 / 30, abs=0.004)
    assert {m.data for _, m, _ in msgs[TOPIC_PHASE]} <= set(PHASES)
    # ground-truth masses with every frame, in MASS_NAMES order: the balls start in the source and are all counted
    masses = np.array([m.data for _, m, _ in msgs[TOPIC_MASSES]])
    assert len(masses) == len(msgs[TOPIC_PHASE]) and masses.shape[1] == len(MASS_NAMES)
    target, source = MASS_NAMES.index("target"), MASS_NAMES.index("source")
    assert masses[0, target] == 0.0 and masses[0, source] > 0
    assert np.allclose(masses.sum(axis=1), masses[0].sum())
    assert masses[-1, target] * 1000 == pytest.approx(summary.final_mass_g["target"])
    assert len(msgs[TOPIC_TF_STATIC]) == 1
    conn = topics[TOPIC_TF_STATIC]
    if fmt == "ros1":
        assert conn.ext.latching == 1
    else:
        assert "transient_local" in str(conn.ext.offered_qos_profiles).lower()
    children = {t.child_frame_id for t in msgs[TOPIC_TF][0][1].transforms}
    assert children == {"source", "target", "scoop_tcp"}


def test_robot_bag_has_wrench_and_joints(tmp_path):
    out = tmp_path / "robot"
    summary = record_demonstration(out, "mcap", seed=0, n_balls=20, operator="robot", base=small_config(),
                                   progress=False)
    topics, msgs = _read(out)
    assert {TOPIC_WRENCH, TOPIC_JOINTS} <= set(topics)
    ft_times = np.array([t for t, _, _ in msgs[TOPIC_WRENCH]]) / 1e9
    assert len(ft_times) / summary.duration == pytest.approx(500, rel=0.02)
    joints = msgs[TOPIC_JOINTS]
    assert len(joints) / summary.duration == pytest.approx(100, rel=0.02)
    assert list(joints[0][1].name) == ["right_s0", "right_s1", "right_e0", "right_e1", "right_w0", "right_w1", "right_w2"]
    # at rest, before the arm moves, the wrist carries just the scoop: |F| = m_tool g
    first = msgs[TOPIC_WRENCH][0][1].wrench.force
    assert np.linalg.norm([first.x, first.y, first.z]) == pytest.approx(small_config().scoop.mass * 9.81, rel=0.05)


def test_existing_output_is_refused_and_kept(tmp_path):
    out = tmp_path / "demo.bag"
    out.write_bytes(b"somebody's bag")
    with pytest.raises(BagExistsError, match="--overwrite"):
        record_demonstration(out, "ros1", seed=0, n_balls=10, base=small_config(), progress=False)
    assert out.read_bytes() == b"somebody's bag"
    record_demonstration(out, "ros1", seed=0, n_balls=10, base=small_config(), progress=False, overwrite=True)
    topics, _ = _read(out)
    assert TOPIC_RGB in topics
