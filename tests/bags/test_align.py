"""Zero-order hold never reads the future; staleness, holds and drops are counted; spans trim to required data."""

import numpy as np
import pytest

from oneshot_lerobot.bags.align import (
    AlignmentError,
    StreamTiming,
    align,
    check_monotonic,
    frame_times,
    valid_span,
)

S = 1_000_000_000


def test_zero_order_hold_takes_latest_at_or_before_never_later():
    stamps = np.array([0, 10, 20, 35, 60], dtype=np.int64) * S // 100
    frames = np.array([0, 5, 10, 19, 34, 36, 70], dtype=np.int64) * S // 100
    a = align(StreamTiming("x", stamps, max_age=0.1, required=True), frames)
    assert a.index.tolist() == [0, 0, 1, 1, 2, 3, 4]
    assert (stamps[a.index] <= frames).all()


def test_frames_before_the_first_sample_are_missing_and_old_samples_stale():
    stamps = np.array([100, 200], dtype=np.int64) * S // 1000  # 0.1 s, 0.2 s
    frames = np.array([50, 150, 250, 400], dtype=np.int64) * S // 1000
    a = align(StreamTiming("x", stamps, max_age=0.1, required=True), frames)
    assert a.index.tolist() == [-1, 0, 1, 1]
    assert a.missing == 1
    assert a.stale == 1  # the 0.2 s sample is 0.2 s old at 0.4 s
    assert a.held == 1 and a.fresh == 2


def test_fast_stream_drops_and_slow_stream_holds():
    frames = frame_times(0, S, 30)
    fast = align(StreamTiming("ft", np.arange(0, S + 1, S // 500, dtype=np.int64), 0.01, True), frames)
    slow = align(StreamTiming("joints", np.arange(0, S + 1, S // 10, dtype=np.int64), 0.2, True), frames)
    assert fast.held == 0 and fast.dropped > 400
    assert slow.dropped == 0 and slow.held == frames.size - 11


def test_span_trims_to_required_streams_and_frame_count():
    a = StreamTiming("cam", np.arange(S // 2, 9 * S, S // 30, dtype=np.int64), 0.1, True)
    b = StreamTiming("ft", np.arange(S, 10 * S, S // 500, dtype=np.int64), 0.01, True)
    c = StreamTiming("optional", np.arange(0, 3 * S, S, dtype=np.int64), 0.1, False)
    lo, hi = valid_span([a, b, c])
    assert lo == S and hi == a.stamps[-1]
    frames = frame_times(lo, hi, 30)
    assert abs(frames.size - (hi - lo) / S * 30) <= 1
    assert np.all(np.diff(frames) >= S // 30)


def test_required_stream_without_samples_is_an_error():
    with pytest.raises(AlignmentError, match="no samples"):
        valid_span([StreamTiming("a", np.zeros(0, dtype=np.int64), 0.1, True),
                    StreamTiming("b", np.array([1, 2], dtype=np.int64), 0.1, True)])


def test_non_monotonic_stamps_are_refused_with_the_place():
    with pytest.raises(AlignmentError, match=r"/cam \(x\): stamps go backwards at message 2"):
        check_monotonic("x", "/cam", np.array([0, 10, 5, 20], dtype=np.int64))
