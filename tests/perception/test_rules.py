"""The status rules of the tracker on synthetic detection sequences: seen, interpolated, held, lost, outliers,
repeated frames and the smoother."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from oneshot_lerobot.geometry import rotation_angle
from oneshot_lerobot.perception.tracker import MAX_GAP, MAX_HOLD, apply_track_rules


def _angle_deg(q_a, q_b):
    """deg between quaternions of the same order (the poses' x y z w)."""
    return np.degrees(rotation_angle(q_a, q_b))

N = 80


def _sequence(n=N, speed=0.002, yaw_rate_deg=1.0):
    """A pose moving along x at `speed` m/frame while yawing at `yaw_rate_deg` per frame: (poses (n, 7), conf)."""
    t = np.arange(n)
    pos = np.column_stack([0.1 + speed * t, 0.05 + 0 * t, 0.2 + 0 * t])
    quat = Rotation.from_euler("z", np.radians(yaw_rate_deg * t)[:, None]).as_quat()
    return np.column_stack([pos, quat]), np.full(n, 0.9)


def _hide(poses, conf, frames):
    poses, conf = poses.copy(), conf.copy()
    poses[list(frames)] = np.nan
    conf[list(frames)] = 0.0
    return poses, conf


def test_all_seen_is_seen_and_unchanged_for_uniform_motion():
    truth, conf = _sequence()
    poses, c, status = apply_track_rules(truth, conf)
    assert set(status) == {"seen"}
    np.testing.assert_allclose(poses[:, :3], truth[:, :3], atol=1e-9)
    assert _angle_deg(poses[:, 3:], truth[:, 3:]).max() < 1e-6
    np.testing.assert_allclose(c, 0.9)


def test_gap_of_max_gap_frames_is_interpolated():
    truth, conf = _sequence()
    gap = range(20, 20 + MAX_GAP)
    raw, rc = _hide(truth, conf, gap)
    poses, c, status = apply_track_rules(raw, rc)
    assert all(status[i] == "interpolated" for i in gap)
    assert status[19] == "seen" and status[20 + MAX_GAP] == "seen"
    # uniform motion: linear position and slerp rotation give the truth back
    np.testing.assert_allclose(poses[list(gap), :3], truth[list(gap), :3], atol=1e-9)
    assert _angle_deg(poses[list(gap), 3:], truth[list(gap), 3:]).max() < 1e-6
    # confidence falls towards the middle of the gap and stays below the detections'
    mid = 20 + MAX_GAP // 2
    assert 0 < c[mid] < c[20] < 0.9 and c[mid] < c[20 + MAX_GAP - 1] < 0.9
    assert c[20] == pytest.approx(0.9 * (1 - 1 / (MAX_GAP + 1)))  # straight uniform motion: no path penalty


def test_longer_gap_is_held_then_lost():
    truth, conf = _sequence()
    gap = list(range(20, 20 + MAX_GAP + 1))
    raw, rc = _hide(truth, conf, gap)
    poses, c, status = apply_track_rules(raw, rc)
    held = gap[:MAX_HOLD]
    lost = gap[MAX_HOLD:]
    assert all(status[i] == "held" for i in held)
    assert all(status[i] == "lost" for i in lost)
    np.testing.assert_allclose(poses[held], np.repeat(poses[19:20], len(held), axis=0))
    assert np.all(np.isnan(poses[lost])) and np.all(c[lost] == 0)
    assert np.all(np.diff(c[held]) < 0) and c[held[0]] < 0.9  # decaying
    assert status[gap[-1] + 1] == "seen"


def test_before_the_first_and_after_the_last_detection():
    truth, conf = _sequence()
    raw, rc = _hide(truth, conf, list(range(0, 10)) + list(range(60, N)))
    poses, c, status = apply_track_rules(raw, rc)
    assert all(status[:10] == "lost") and np.all(np.isnan(poses[:10]))
    assert all(status[60:60 + MAX_HOLD] == "held")
    assert all(status[60 + MAX_HOLD:] == "lost") and np.all(c[60 + MAX_HOLD:] == 0)


def test_never_seen_is_lost_everywhere():
    poses, c, status = apply_track_rules(np.full((N, 7), np.nan), np.zeros(N))
    assert set(status) == {"lost"} and np.all(np.isnan(poses)) and np.all(c == 0)


def test_held_confidence_knows_the_object_was_moving():
    still, conf = _sequence(speed=0.0, yaw_rate_deg=0.0)
    moving, _ = _sequence(speed=0.01, yaw_rate_deg=3.0)  # 0.3 m/s, 90 deg/s
    frames = range(50, N)
    c_still = apply_track_rules(*_hide(still, conf, frames))[1]
    c_moving = apply_track_rules(*_hide(moving, conf, frames))[1]
    assert c_still[52] > 0.4 and c_moving[52] < 0.05 * c_still[52]


def test_interpolated_confidence_knows_the_path_curved():
    t = np.arange(N)
    straight, conf = _sequence(speed=0.004, yaw_rate_deg=0.0)
    curved = straight.copy()
    curved[:, 2] = 0.2 + 0.02 * np.sin(t / 3.0)  # the path bends by ~2 cm within the gap
    gap = range(30, 30 + MAX_GAP)
    c_straight = apply_track_rules(*_hide(straight, conf, gap))[1]
    c_curved = apply_track_rules(*_hide(curved, conf, gap))[1]
    assert c_curved[35] < 0.5 * c_straight[35]


def test_an_outlier_is_dropped_and_interpolated():
    truth, conf = _sequence()
    raw = truth.copy()
    raw[40, :3] += [0.0, 0.08, 0.0]  # an 8 cm jump for one frame: a mis-read or depth from another surface
    raw[50, 3:] = Rotation.from_euler("x", 60, degrees=True).as_quat()
    poses, _, status = apply_track_rules(raw, conf)
    assert status[40] == "interpolated" and status[50] == "interpolated"
    assert np.linalg.norm(poses[40, :3] - truth[40, :3]) < 1e-6
    assert _angle_deg(poses[50, 3:], truth[50, 3:]) < 1e-3


def test_repeated_frames_follow_their_original():
    truth, conf = _sequence()
    raw = truth.copy()
    repeated = np.zeros(N, bool)
    repeated[1::3] = True  # every third frame repeats the previous one (as the twin's converted demos do)
    for i in np.flatnonzero(repeated):
        raw[i] = raw[i - 1]
    poses, _, status = apply_track_rules(raw, conf, repeated=repeated)
    assert set(status) == {"seen"}
    np.testing.assert_allclose(poses[repeated], poses[np.flatnonzero(repeated) - 1])
    raw2, rc2 = _hide(raw, conf, [30])  # a repeat of an undetected frame is undetected too
    repeated2 = repeated.copy()
    repeated2[31] = True
    raw2[31], rc2[31] = raw2[30], rc2[30]
    status2 = apply_track_rules(raw2, rc2, repeated=repeated2)[2]
    assert status2[30] == status2[31] == "interpolated"


def test_smoothing_averages_noise_on_a_still_object_and_keeps_a_swung_one():
    rng = np.random.default_rng(0)
    still, conf = _sequence(speed=0.0, yaw_rate_deg=0.0)
    noisy = still.copy()
    noisy[:, :3] += rng.normal(0, 0.0004, (N, 3))  # 0.4 mm corner noise
    noisy[:, 3:] = (Rotation.from_rotvec(rng.normal(0, np.radians(0.2), (N, 3))) * Rotation.from_quat(still[:, 3:])).as_quat()
    poses = apply_track_rules(noisy, conf)[0]
    raw_err = np.linalg.norm(noisy[:, :3] - still[:, :3], axis=1)
    err = np.linalg.norm(poses[:, :3] - still[:, :3], axis=1)
    assert np.sqrt(np.mean(err**2)) < 0.75 * np.sqrt(np.mean(raw_err**2))
    assert np.mean(_angle_deg(poses[:, 3:], still[:, 3:])) < 0.8 * np.mean(_angle_deg(noisy[:, 3:], still[:, 3:]))
    # an accelerating scoop (quadratic path) is not dragged towards its neighbours
    t = np.arange(N)
    swung = still.copy()
    swung[:, 0] = 0.1 + 0.0004 * t**2
    np.testing.assert_allclose(apply_track_rules(swung, conf)[0][:, :3], swung[:, :3], atol=1e-9)
    # irregular timing (every third image repeated, the next one skipped, as in the twin's converted demos) of a
    # scoop reaching 0.5 m/s: the gate keeps each frame's own estimate rather than a fit through the stutter
    smooth_path = 0.1 + 0.0001 * t**2
    content = t - (t % 3 != 0)  # frame i shows the camera image of time i or i - 1
    jerky = still.copy()
    jerky[:, 0] = smooth_path[content]
    out = apply_track_rules(jerky, conf)[0]
    assert np.abs(out[:, 0] - jerky[:, 0]).max() < 0.0015


@pytest.mark.parametrize("max_gap, max_hold", [(0, 0), (3, 1)])
def test_rule_parameters(max_gap, max_hold):
    truth, conf = _sequence()
    raw, rc = _hide(truth, conf, [10, 11, 12])
    status = apply_track_rules(raw, rc, max_gap=max_gap, max_hold=max_hold)[2]
    if max_gap >= 3:
        assert list(status[10:13]) == ["interpolated"] * 3
    else:
        assert list(status[10:13]) == ["held"] * max_hold + ["lost"] * (3 - max_hold)
