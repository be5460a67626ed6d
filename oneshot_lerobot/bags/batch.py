"""Many bags in one run: what became of each (`BagStatus`), the summary scripts read (`--json`), and the dry run's
alignment report.

A status is one of:
- `converted`: its episodes are in the dataset written by this run;
- `already_present`: `--resume` found its sha256 in the dataset's provenance, so it was not converted again;
- `failed`: it could not be converted (the reason is one line); with `--skip-failed` the others still are;
- `skipped`: not converted because the run stopped at another bag's failure (without `--skip-failed`);
- `checked`: `--dry-run` found it convertible (nothing was written).
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, TextIO

from .episode_writer import ConversionError

CONVERTED, ALREADY_PRESENT, FAILED, SKIPPED, CHECKED = "converted", "already_present", "failed", "skipped", "checked"
STATUSES = (CONVERTED, ALREADY_PRESENT, FAILED, SKIPPED, CHECKED)
REPORT_COLUMNS = ("fresh", "held", "stale", "missing", "dropped samples")


@dataclass
class BagStatus:
    """What one bag of the run became."""

    bag: str  # its path as given
    status: str
    reason: str | None = None
    episodes: int | None = None
    frames: int | None = None
    sha256: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def line(self) -> str:
        counts = f": {self.episodes} episode(s), {self.frames} frames" if self.frames is not None else ""
        why = f": {self.reason}" if self.reason else ""
        return f"  {self.status.replace('_', ' '):15s} {self.bag}{counts}{why}"


class BatchFailed(ConversionError):
    """A bag stopped the run (no `--skip-failed`), or no bag at all converted: the message names the bag(s), and
    `statuses` says what became of every bag (nothing was written at --out)."""

    def __init__(self, message: str, statuses: list[BagStatus]) -> None:
        super().__init__(message)
        self.statuses = statuses


def counts(statuses: list[BagStatus]) -> dict[str, int]:
    return {s: sum(b.status == s for b in statuses) for s in STATUSES}


def summary_json(statuses: list[BagStatus], *, out: Path | None, repo_id: str | None, dry_run: bool,
                 episodes: int | None = None, frames: int | None = None, seconds: float | None = None,
                 error: str | None = None, alignments: list[dict | None] | None = None) -> dict[str, Any]:
    """`convert --json`: per bag its status, reason, episodes, frames, sha256; the totals; where the dataset is."""
    bags = [s.to_dict() for s in statuses]
    if alignments is not None:
        for entry, alignment in zip(bags, alignments):
            entry["alignment"] = alignment
    return {
        "out": str(out) if out is not None else None,  # None: nothing was written
        "repo_id": repo_id,
        "dry_run": dry_run,
        "ok": error is None and not any(s.status == FAILED for s in statuses),
        "error": error,
        "bags": bags,
        "totals": {"bags": len(statuses), **counts(statuses), "episodes": episodes, "frames": frames},
        "seconds": None if seconds is None else round(seconds, 3),
    }


def status_lines(statuses: list[BagStatus]) -> list[str]:
    """The bags that did not simply convert (all of them when any did not), one line each."""
    if all(s.status == CONVERTED for s in statuses):
        return []
    c = counts(statuses)
    head = ", ".join(f"{n} {s.replace('_', ' ')}" for s, n in c.items() if n)
    return [f"bags: {head}"] + [s.line() for s in statuses if s.status != CONVERTED]


# ------------------------------------------------------------------------------------------------ dry run
def alignment_lines(name: str, alignment: dict[str, Any]) -> list[str]:
    """One bag's dry-run report: per episode its frames and span, per stream how the frames took its samples."""
    eps = alignment["episodes"]
    frames = sum(e["frames"] for e in eps)
    clock = alignment.get("clock") or {}
    on = "" if clock.get("aligned_on", "log") == "log" else ", aligned on its header clock"
    lines = [f"{name}: {len(eps)} episode(s), {frames} frames of a {alignment['duration_s']:.2f} s "
             f"bag{on}"]
    for i, ep in enumerate(eps):
        lines.append(f"  episode {i}: {ep['frames']} frames, {ep['start_s']:.3f} s to {ep['end_s']:.3f} s")
        width = max([len(k) for k in ep["streams"]] + [len("stream")])
        lines.append(f"    {'stream':{width}s}  " + "  ".join(f"{c:>7s}" for c in REPORT_COLUMNS))
        for key, r in ep["streams"].items():
            cells = (r["frames_fresh"], r["frames_held"], r["frames_stale"], r["frames_missing"],
                     r["samples_dropped"])
            lines.append(f"    {key:{width}s}  " + "  ".join(f"{v:>{max(7, len(c))}d}"
                                                           for v, c in zip(cells, REPORT_COLUMNS)))
    if alignment.get("missing_optional_topics"):
        lines.append(f"  optional topics absent (their features are left out): "
                     f"{', '.join(alignment['missing_optional_topics'])}")
    return lines


def dry_run_lines(statuses: list[BagStatus], alignments: list[dict | None]) -> list[str]:
    blocks: list[str] = []
    for status, alignment in zip(statuses, alignments):
        if alignment is not None:
            blocks.extend(alignment_lines(status.bag, alignment))
        else:
            blocks.append(f"{status.bag}: FAILED: {status.reason}")
    c = counts(statuses)
    blocks.append(f"dry run: {c[CHECKED]} of {len(statuses)} bag(s) would convert"
                  + (f", {c[FAILED]} would fail" if c[FAILED] else "") + "; nothing was written")
    return blocks


# ------------------------------------------------------------------------------------------------ --json
@contextlib.contextmanager
def stdout_for_json() -> Iterator[TextIO]:
    """While the run works, everything written to stdout (by this process, native libraries, or worker processes
    started meanwhile) goes to stderr; yields the real stdout, which then carries only the JSON summary."""
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)
    real = os.fdopen(os.dup(saved), "w")
    previous = sys.stdout
    sys.stdout = sys.stderr
    try:
        yield real
    finally:
        sys.stdout = previous
        sys.stderr.flush()
        os.dup2(saved, 1)
        os.close(saved)
        real.flush()
        real.close()
