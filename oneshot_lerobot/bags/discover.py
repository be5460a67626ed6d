"""Which bags a command line names: a folder of bags stands for the bags inside it.

A lab's recordings live in folders of hundreds of bags. A BAG argument that is a folder but not itself a ROS2 bag
folder (no metadata.yaml) is expanded to the bags directly inside it, sorted by name: ROS1 `.bag` files, ROS2 bag
folders and bare `.mcap` / `.db3` files. Hidden entries (names starting with "."; e.g. the staging folder of a
recording still being written) are not bags.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from .reader import BAG_KINDS, METADATA_FILE, ROS1_SUFFIX, ROS2_FILE_SUFFIXES, BagReadError

BAG_FILE_SUFFIXES = frozenset({ROS1_SUFFIX, *ROS2_FILE_SUFFIXES})


def is_bag(path: Path) -> bool:
    """A ROS1 .bag / bare .mcap / .db3 file, or a ROS2 bag folder; not a hidden entry."""
    if path.name.startswith("."):
        return False
    if path.is_dir():
        return (path / METADATA_FILE).is_file()
    return path.is_file() and path.suffix.lower() in BAG_FILE_SUFFIXES


def expand_bags(paths: Sequence[str | Path]) -> tuple[list[Path], list[str]]:
    """The bags `paths` name, in order (a folder of bags by name), and a line per expanded folder saying how many
    it holds. A folder without bags is refused (one line): it is a mistyped path more often than an empty run."""
    bags: list[Path] = []
    notes: list[str] = []
    for given in paths:
        path = Path(given)
        if path.is_dir() and not (path / METADATA_FILE).is_file():
            found = sorted((p for p in path.iterdir() if is_bag(p)), key=lambda p: p.name)
            if not found:
                raise BagReadError(f"no bags in the folder {path} (looked for {BAG_KINDS} directly inside it)")
            notes.append(f"found {len(found)} bag(s) in {path}")
            bags.extend(found)
        else:
            bags.append(path)
    return bags, notes
