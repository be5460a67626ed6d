"""`inspect`'s terminal table: one block per bag, one row per topic, and notes on clocks that disagree."""

from __future__ import annotations

import datetime as _dt
from collections.abc import Sequence

from .report import BagReport

__all__ = ["format_report"]


def _human_size(n: int) -> str:
    size = float(n)
    for unit in ("B", "kB", "MB", "GB"):
        if size < 1000 or unit == "GB":
            return f"{size:.0f} {unit}" if unit == "B" else f"{size:.1f} {unit}"
        size /= 1000
    return f"{n} B"  # pragma: no cover


def _fmt(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def format_report(report: BagReport | Sequence[BagReport]) -> str:
    """A terminal table: per bag a header line (format, duration, size), one row per topic, and plain-words
    notes on topics whose stamps are not on the log clock."""
    reports = [report] if isinstance(report, BagReport) else list(report)
    blocks: list[str] = []
    for r in reports:
        start = (
            ""
            if r.start_ns is None
            else ", from "
            + _dt.datetime.fromtimestamp(r.start_ns / 1e9, _dt.UTC).strftime("%Y-%m-%d %H:%M:%S UTC")
        )
        head = (
            f"{r.path}  [{r.storage}]  {r.duration:.2f} s, {_human_size(r.size_bytes)}, "
            f"{r.message_count} messages, {len(r.topics)} topics{start}"
        )
        rows = [("topic", "type", "count", "rate Hz", "max gap s", "skew ms med/p95", "details")]
        for t in r.topics:
            gap = _fmt(t.max_gap_s, ".3f") + (f" ({t.n_gaps} gaps)" if t.n_gaps else "")
            skew = "-" if t.skew_ms_median is None else f"{t.skew_ms_median:.1f}/{t.skew_ms_p95:.1f}"
            rows.append((t.topic, t.msgtype, str(t.count), _fmt(t.rate_hz, ".1f"), gap, skew, t.details()))
        widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]) - 1)]
        right = {2, 3, 4}
        lines = [head]
        for k, row in enumerate(rows):
            cells = [
                row[i].rjust(widths[i]) if i in right and k else row[i].ljust(widths[i])
                for i in range(len(widths))
            ]
            lines.append(("  " + "  ".join(cells) + "  " + row[-1]).rstrip())
        lines.extend(f"  {note}" for note in r.clock_notes())
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)
