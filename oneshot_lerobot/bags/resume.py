"""`convert --resume`: a run that was cut off goes on.

The dataset at --out knows its bags by sha256 (`meta/conversion.json`): those are not converted again, the others
are converted and merged after the existing episodes into a new staging dataset that replaces --out in one rename
(so a resume cut off in turn leaves the previous dataset as it was). The recipe must be the one the dataset was made
with (open category vocabularies may grow: new strings get new indices, old ones keep theirs).

Exact image statistics need the accumulated histograms, not LeRobot's averaged quantiles: every conversion keeps
them beside its provenance in `STATS_STATE_FILE`, and a resume adds the new bags' to them.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..constants import CONVERSION_FILE, OBS_DEPTH
from ..dataset_io.writing import ImageStats
from .checks import open_categories
from .depth import DEPTH_ENCODING, DepthHistogram, is_packed_depth
from .episode_writer import ConversionError
from .recipe import Recipe

STATS_STATE_FILE = "meta/conversion_stats.npz"  # exact RGB/depth histograms of every bag in the dataset
UNCOMPARED_RECIPE_KEYS = ("msg_definitions",)  # where definitions live on this machine is not part of the recipe


@dataclass
class ExistingDataset:
    """A dataset `convert` made earlier, as a resume needs it."""

    root: Path
    provenance: dict[str, Any]
    info: dict[str, Any]
    depth: dict[str, DepthHistogram] | None = None  # None: made before the histograms were kept
    images: dict[str, ImageStats] | None = None
    vocabularies: dict[str, list[str]] = field(default_factory=dict)

    @property
    def shas(self) -> set[str]:
        return {b["sha256"] for b in self.provenance["bags"]}


def _comparable(recipe: dict[str, Any], open_keys: set[str]) -> dict[str, Any]:
    out = {k: v for k, v in recipe.items() if k not in UNCOMPARED_RECIPE_KEYS}
    out["streams"] = [{k: v for k, v in s.items() if not (s["key"] in open_keys and k == "categories")}
                      for s in recipe.get("streams", [])]
    return out


def load_existing(out: Path, recipe: Recipe) -> ExistingDataset:
    """The dataset at `out`, refused (one line) if `convert` did not make it or made it with another recipe."""
    conversion = out / CONVERSION_FILE
    if not conversion.is_file():
        raise ConversionError(f"--resume: {out} is not a dataset made by `oneshot convert` (no {CONVERSION_FILE}); "
                              "choose another --out, or pass --overwrite to replace it")
    provenance = json.loads(conversion.read_text())
    open_keys = {s.key for s in open_categories(recipe)}
    old, new = _comparable(provenance["recipe"], open_keys), _comparable(recipe.to_dict(), open_keys)
    if old != new:
        differ = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
        raise ConversionError(f"--resume: the recipe differs from the one {out} was converted with (in "
                              f"{', '.join(differ)}); use that recipe, convert into another --out, or pass "
                              "--overwrite to replace it")
    info = json.loads((out / "meta" / "info.json").read_text())
    depth, images = load_stats_state(out)
    vocab = {k: list(v) for k, v in (provenance.get("categories") or {}).items() if k in open_keys}
    return ExistingDataset(out, provenance, info, depth, images, vocab)


def refuse_older_depth_format(existing: ExistingDataset) -> None:
    """A dataset whose depth is stored in an earlier format (the 16-bit PNG) cannot take new episodes: LeRobot
    merges only datasets with identical features, and the new bags' depth is packed RGB (`bags/depth.py`)."""
    out = existing.root
    for key, feature in existing.info.get("features", {}).items():
        if key.startswith(f"{OBS_DEPTH}.") and not is_packed_depth(feature):
            found = (feature.get("info") or {}).get("encoding", "unknown")
            raise ConversionError(f"--resume: {out} stores {key} in an earlier depth format ({found!r}, not "
                                  f"{DEPTH_ENCODING!r}); convert all its bags again with --overwrite, or into another "
                                  "--out")


def save_stats_state(root: Path, depth: dict[str, DepthHistogram], images: dict[str, ImageStats]) -> None:
    """The histograms behind the dataset's exact statistics, for a later resume to add to."""
    arrays: dict[str, np.ndarray] = {}
    for key, h in depth.items():
        arrays[f"depth/{key}/counts"] = h.counts
        arrays[f"depth/{key}/meta"] = np.array([h.frames, h.lo, h.hi], dtype=np.int64)
    for key, s in images.items():
        arrays[f"rgb/{key}/counts"] = s.counts
        arrays[f"rgb/{key}/meta"] = np.array([s.frames], dtype=np.int64)
    with (root / STATS_STATE_FILE).open("wb") as fh:
        np.savez_compressed(fh, **arrays)


def load_stats_state(root: Path) -> tuple[dict[str, DepthHistogram] | None, dict[str, ImageStats] | None]:
    path = root / STATS_STATE_FILE
    if not path.is_file():
        return None, None
    depth: dict[str, DepthHistogram] = {}
    images: dict[str, ImageStats] = {}
    with np.load(path) as z:
        for name in z.files:
            kind, key, part = name.split("/")
            if part != "counts":
                continue
            meta = z[f"{kind}/{key}/meta"]
            if kind == "depth":
                h = DepthHistogram()
                h.counts[:] = z[name]
                h.frames, h.lo, h.hi = (int(v) for v in meta)
                depth[key] = h
            else:
                s = ImageStats(z[name].shape[0])
                s.counts[:] = z[name]
                s.frames = int(meta[0])
                images[key] = s
    return depth, images
