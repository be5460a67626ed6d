"""What a conversion tells about itself: the printed summary and the dataset card's provenance lines, both read
from the provenance that `convert` writes to `meta/conversion.json`."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np

from ..constants import CONVERSION_FILE, RECIPE_COPY_FILE

LEROBOT_COLUMNS: Final = ("timestamp", "frame_index", "episode_index", "index", "task_index")
SHA_PREFIX: Final = 12  # hex digits of a bag's sha256 on the card (the full hash is in meta/conversion.json)
NAMES_SHOWN: Final = 8


def skew_stats(skews_ns: list[int], offset_ns: int = 0) -> dict[str, float] | None:
    """Median and 95th percentile (ms) of log time minus stamp, less the alignment clock's offset."""
    if not skews_ns:
        return None
    a = (np.asarray(skews_ns, dtype=np.float64) - offset_ns) / 1e6
    return {"median_ms": round(float(np.median(a)), 3), "p95_ms": round(float(np.percentile(a, 95)), 3)}


def _clock_words(bag: dict[str, Any]) -> str:
    clock = bag.get("clock") or {}
    if clock.get("aligned_on") == "header":
        return f" (on its streams' header clock, {clock['log_minus_clock_s']:.6g} s behind the log clock)"
    return ""


def _most_stale(ep: dict[str, Any]) -> tuple[str, int]:
    return max(
        ((k, v["frames_stale"]) for k, v in ep["streams"].items()), key=lambda kv: kv[1], default=("", 0)
    )


@dataclass
class ConversionSummary:
    """What `convert_bags` made: printed by the CLI (`lines`)."""

    out: Path
    repo_id: str
    episodes: int
    frames: int
    features: dict[str, dict]
    provenance: dict[str, Any]
    seconds: float
    statuses: list[Any] = field(default_factory=list)  # batch.BagStatus of every bag given, in order

    @property
    def failed(self) -> list[Any]:
        """The bags that did not convert (with --skip-failed; otherwise a failure stops the run)."""
        return [s for s in self.statuses if s.status == "failed"]

    def lines(self) -> list[str]:
        out = [
            f"dataset: {self.out} (repo id {self.repo_id}, LeRobot v3.0)",
            f"{self.episodes} episode(s), {self.frames} frames at {self.provenance['fps']} fps, "
            f"converted in {self.seconds:.1f} s",
            "features:",
        ]
        for key, ft in self.features.items():
            if key in LEROBOT_COLUMNS:
                continue
            names = ft.get("names")
            shown = (
                ""
                if names is None or ft["dtype"] in ("video", "image")
                else f"  {list(names)[:NAMES_SHOWN]}{' ...' if len(names) > NAMES_SHOWN else ''}"
            )
            out.append(f"  {key:34s} {ft['dtype']:8s} {tuple(ft['shape'])}{shown}")
        for bag in self.provenance["bags"]:
            for ep in bag["episodes"]:
                worst = _most_stale(ep)
                note = f", most stale: {worst[0]} {worst[1]} frames" if worst[1] else ", no stale frames"
                out.append(
                    f"  {bag['bag']}: {ep['frames']} frames from {ep['start_s']:.3f} s to {ep['end_s']:.3f} s"
                    f"{_clock_words(bag)}{note}"
                )
        from .batch import status_lines

        return out + status_lines(self.statuses)


def card_lines(provenance: dict[str, Any]) -> list[str]:
    """Markdown lines for the dataset card: the tool, the recipe, and per bag its hash, topics, episodes and
    staleness (the whole record is `meta/conversion.json`)."""
    recipe = provenance.get("recipe") or {}
    streams = [s["key"] for s in recipe.get("streams", [])]
    cameras = list(recipe.get("cameras") or {})
    lines = [
        f"Converted from {len(provenance['bags'])} rosbag(s) by {provenance['tool']} at "
        f"{provenance['fps']} fps; the full record is [{CONVERSION_FILE}]({CONVERSION_FILE}).",
        f"Recipe: `{Path(str(provenance.get('recipe_source') or '<memory>')).name}` (copied to "
        f"[{RECIPE_COPY_FILE}]({RECIPE_COPY_FILE})): cameras {', '.join(cameras) or 'none'}; "
        f"streams {', '.join(f'`{k}`' for k in streams) or 'none'}.",
    ]
    for bag in provenance["bags"]:
        topics = ", ".join(f"`{t}`" for t in sorted(bag.get("topics") or {}))
        lines.append(
            f"`{bag['bag']}` (sha256 `{bag['sha256'][:SHA_PREFIX]}`, {bag['size_bytes']} bytes): topics "
            f"{topics or 'none'}"
        )
        for ep in bag["episodes"]:
            worst = _most_stale(ep)
            stale = (
                f"most stale stream `{worst[0]}`: {worst[1]} of {ep['frames']} frames older than its max_age"
                if worst[1]
                else "no stale frames"
            )
            lines.append(
                f"  episode {ep.get('episode_index', '?')}: {ep['frames']} frames, {ep['start_s']:.3f} s to "
                f"{ep['end_s']:.3f} s{_clock_words(bag)}; {stale}"
            )
        missing = bag.get("missing_optional_topics") or []
        if missing:
            lines.append(f"  optional topics absent from this bag: {', '.join(f'`{t}`' for t in missing)}")
    return lines
