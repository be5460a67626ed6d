"""Honest time alignment of message streams onto a dataset's fixed-fps grid.

Rule: a frame at time t takes, from each stream, the latest sample stamped at or before t (zero-order hold); never
a later one, so no observation carries information from its future. A sample older than the stream's `max_age` at
t is stale: it is still held (the dataset has no holes) but counted, so the provenance says how much of the data
was old. Episodes are trimmed to the span where every required stream has a fresh sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..constants import NS_PER_S
from ..errors import OneShotError


class AlignmentError(OneShotError, ValueError):
    """The streams cannot be aligned (e.g. a required stream never has a sample inside the episode)."""


@dataclass
class StreamTiming:
    """Sample stamps of one stream, in ns, non-decreasing."""

    key: str
    stamps: np.ndarray  # int64
    max_age: float  # s
    required: bool


@dataclass
class StreamAlignment:
    """Which sample each frame takes, and what that cost."""

    key: str
    index: np.ndarray  # int64 per frame, -1 where no sample exists yet
    age_s: np.ndarray  # float64 per frame, age of the held sample (nan where none)
    n_samples: int  # samples inside the episode span (including the one held into its first frame)
    fresh: int  # frames whose sample is first used there
    held: int  # frames that repeat the previous frame's sample (the stream is slower than the fps)
    stale: int  # frames whose sample is older than max_age
    missing: int  # frames before the stream's first sample
    dropped: int  # samples inside the span that no frame took (the stream is faster than the fps)

    def report(self) -> dict[str, int | float]:
        ages = self.age_s[np.isfinite(self.age_s)]
        return {
            "frames_fresh": self.fresh,
            "frames_held": self.held,
            "frames_stale": self.stale,
            "frames_missing": self.missing,
            "samples_in_span": self.n_samples,
            "samples_dropped": self.dropped,
            "age_ms_median": round(float(np.median(ages)) * 1e3, 3) if ages.size else None,
            "age_ms_max": round(float(ages.max()) * 1e3, 3) if ages.size else None,
        }


def valid_span(streams: list[StreamTiming], start_ns: int | None = None, end_ns: int | None = None) -> tuple[int, int]:
    """[first, last] ns where every required stream has a sample.

    The span starts at the latest first sample among required streams and ends at the earliest last sample (a
    value is not held past the end of its stream); `start_ns`/`end_ns` (an episode split) narrow it further."""
    required = [s for s in streams if s.required]
    if not required:
        required = streams
    lo = max(int(s.stamps[0]) for s in required if s.stamps.size)
    hi = min(int(s.stamps[-1]) for s in required if s.stamps.size)
    empty = [s.key for s in required if not s.stamps.size]
    if empty:
        raise AlignmentError(f"required stream {empty[0]} has no samples")
    if start_ns is not None:
        lo = max(lo, start_ns)
    if end_ns is not None:
        hi = min(hi, end_ns)
    return lo, hi


def frame_times(start_ns: int, end_ns: int, fps: int) -> np.ndarray:
    """Frame stamps start + k/fps (ns) for every k with the stamp inside [start, end]."""
    if end_ns < start_ns:
        return np.zeros(0, dtype=np.int64)
    n = int((end_ns - start_ns) * fps // NS_PER_S) + 1
    return start_ns + (np.arange(n, dtype=np.int64) * NS_PER_S) // fps


def align(stream: StreamTiming, frames_ns: np.ndarray) -> StreamAlignment:
    """Zero-order hold of `stream` onto `frames_ns`: the latest sample at or before each frame."""
    idx = np.searchsorted(stream.stamps, frames_ns, side="right").astype(np.int64) - 1
    return alignment_from_index(stream, frames_ns, idx)


def alignment_from_index(stream: StreamTiming, frames_ns: np.ndarray, idx: np.ndarray) -> StreamAlignment:
    """The accounting of a zero-order hold already decided (idx[k] = sample of frame k, -1 = none)."""
    stamps = stream.stamps
    have = idx >= 0
    age = np.full(frames_ns.shape, np.nan)
    age[have] = (frames_ns[have] - stamps[idx[have]]) / NS_PER_S
    stale = have & (age > stream.max_age)
    previous = np.concatenate([[-2], idx[:-1]]) if idx.size else idx
    held = have & (idx == previous)
    fresh = have & ~held
    if frames_ns.size:
        first_used = idx[have][0] if have.any() else 0
        in_span = (stamps <= frames_ns[-1]).sum() - max(int(first_used), 0)
        used = len(np.unique(idx[have]))
    else:
        in_span, used = 0, 0
    return StreamAlignment(
        key=stream.key,
        index=idx,
        age_s=age,
        n_samples=int(in_span),
        fresh=int(fresh.sum()),
        held=int(held.sum()),
        stale=int(stale.sum()),
        missing=int((~have).sum()),
        dropped=int(max(in_span - used, 0)),
    )


def check_monotonic(key: str, topic: str, stamps: np.ndarray) -> None:
    """Refuse a stream whose stamps go backwards (a driver bug or a wrong stamp choice), naming where."""
    if stamps.size < 2:
        return
    back = np.flatnonzero(np.diff(stamps) < 0)
    if back.size:
        i = int(back[0])
        raise AlignmentError(
            f"{topic} ({key}): stamps go backwards at message {i + 1} ({stamps[i]} -> {stamps[i + 1]} ns, "
            f"{back.size} times in all); use `stamp: log` for this stream in the recipe if its header stamps are unreliable"
        )
