"""Which clock a stream's stamps run on, and whether a recipe's streams can be aligned on one.

A bag has one **log clock** (the recorder's receive time, wall time). A header stamp is the publisher's clock: the
log clock give or take transport and processing delays (milliseconds to seconds), or a different clock altogether:
simulation time (`use_sim_time`, seconds since the simulator started, decades behind wall time) or a machine whose
clock is not synchronised. Aligning a stream stamped on one clock against a stream stamped on another would pair
samples that are decades apart, so:

- `inspect` says per topic whether its header stamps are on the log clock, and whether the topics that are not
  agree among themselves (`clock_notes`);
- `convert` probes the first messages of every recipe stream (`probe_clocks`) and refuses, naming the streams and
  the fix, a recipe whose streams are on clocks further apart than `CLOCK_AGREEMENT_S`; otherwise it aligns on the
  streams' common clock (`BagClock`) and reports spans on it.
"""

from __future__ import annotations

import statistics
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Final

from ..constants import NS_PER_S

CLOCK_AGREEMENT_S: Final = 60.0
"""s: two stamps of one moment further apart than this are on different clocks. No transport or processing delay of
a recording comes near a minute (they are milliseconds, a few seconds for a slow pipeline), while simulation time
is decades off wall time and an unsynchronised machine typically minutes to hours: a minute separates the two."""
PROBE_MESSAGES: Final = 5  # first messages of a topic whose stamps decide its clock
LOG: Final = "log"
HEADER: Final = "header"


def describe_offset(offset_s: float) -> str:
    """`offset_s` (log time minus stamp, s) in words: '1.78e+09 s behind the log clock (simulation time?)'."""
    where = "behind" if offset_s > 0 else "ahead of"
    guess = " (simulation time?)" if offset_s > 10 * 365 * 86400 else " (an unsynchronised clock?)"
    return f"{abs(offset_s):.3g} s {where} the log clock{guess}"


def on_log_clock(offset_s: float) -> bool:
    return abs(offset_s) <= CLOCK_AGREEMENT_S


def agree(offsets_s: Iterable[float]) -> bool:
    """Whether stamps with these offsets from the log clock run on one clock."""
    values = list(offsets_s)
    return not values or max(values) - min(values) <= CLOCK_AGREEMENT_S


# ------------------------------------------------------------------------------------------------ inspect
def clock_notes(offsets_s: dict[str, float]) -> list[str]:
    """Plain-words lines about the topics (name -> median log minus header stamp, s) whose header clock is not
    the log clock; [] when every header clock is the log clock."""
    foreign = {t: o for t, o in offsets_s.items() if not on_log_clock(o)}
    if not foreign:
        return []
    lines = [
        f"clock: the header stamps of {topic} are not on the log clock: they run {describe_offset(o)}"
        for topic, o in sorted(foreign.items())
    ]
    if len(foreign) > 1:
        together = (
            "agree among themselves" if agree(foreign.values()) else "do not agree among themselves either"
        )
        lines.append(f"clock: those header clocks {together} (within {CLOCK_AGREEMENT_S:g} s)")
    on_log = sorted(t for t in offsets_s if t not in foreign)
    if on_log:
        lines.append(
            f"clock: {', '.join(on_log)} stamp on the log clock; a recipe may align either group, not both "
            "(give the others `stamp: log`)"
        )
    else:
        lines.append(
            "clock: align these streams on their header stamps together, or all on `stamp: log`; never a "
            "header-stamped one beside a log-time one"
        )
    return lines


# ------------------------------------------------------------------------------------------------ convert
@dataclass(frozen=True)
class StreamClock:
    """How one recipe stream is stamped, measured on its first messages."""

    key: str
    topic: str
    stamp: str  # the recipe's choice: "header" or "log"
    header_offset_s: float | None  # median log time minus header stamp; None: no header stamps seen

    @property
    def offset_s(self) -> float | None:
        """Log time minus the stamps the recipe aligns it on (0 for log time; None: not known yet)."""
        return 0.0 if self.stamp == LOG else self.header_offset_s


@dataclass(frozen=True)
class BagClock:
    """The clock a bag's streams are aligned on: the log clock, or one header clock `offset_ns` behind it."""

    aligned_on: str = LOG
    offset_ns: int = 0  # log time minus the alignment clock

    def to_dict(self) -> dict[str, Any]:
        return {"aligned_on": self.aligned_on, "log_minus_clock_s": round(self.offset_ns / NS_PER_S, 6)}


def common_clock(bag: Any, clocks: Sequence[StreamClock]) -> tuple[BagClock, str | None]:
    """The clock `clocks` share, and None; or the log clock and a one-line refusal naming the streams and the fix."""
    known = [c for c in clocks if c.offset_s is not None]
    if not known:
        return BagClock(), None
    offsets = [c.offset_s for c in known]
    if agree(offsets):
        if all(on_log_clock(o) for o in offsets):
            return BagClock(), None
        return BagClock(HEADER, int(round(statistics.median(offsets) * NS_PER_S))), None
    foreign = [c for c in known if not on_log_clock(c.offset_s)]
    on_log = [c for c in known if on_log_clock(c.offset_s)]
    spread = max(offsets) - min(offsets)
    names = ", ".join(f"{c.key} ({c.topic})" for c in foreign)
    fix = f"use `stamp: log` for {', '.join(c.key for c in foreign)}"
    if on_log:
        beside = ", ".join(
            f"{c.key} ({c.topic}, {'log time' if c.stamp == LOG else 'header stamps'})" for c in on_log
        )
        switchable = [c for c in on_log if c.stamp == LOG]
        foreign_offsets = [c.offset_s for c in foreign]
        if (
            switchable == on_log
            and agree(foreign_offsets)
            and all(
                c.header_offset_s is not None and agree([*foreign_offsets, c.header_offset_s]) for c in on_log
            )
        ):
            fix += f", or `stamp: header` for {', '.join(c.key for c in on_log)}"
        text = (
            f"{bag}: the recipe aligns streams on clocks {spread:.3g} s apart: the header stamps of {names} run "
            f"{describe_offset(statistics.median(foreign_offsets))}, beside {beside} on the log clock; {fix}"
        )
    else:
        text = (
            f"{bag}: the recipe aligns streams on header clocks {spread:.3g} s apart ({names}): they do not "
            f"agree among themselves; {fix}"
        )
    return BagClock(), text


def header_offsets_s(pairs: Iterable[tuple[int, int | None]]) -> float | None:
    """Median log time minus header stamp (s) of (log_ns, stamp_ns) pairs; None when no pair has a stamp."""
    values = [(log - stamp) / NS_PER_S for log, stamp in pairs if stamp]
    return statistics.median(values) if values else None
