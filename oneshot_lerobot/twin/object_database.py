"""The twin's object database: what the robot's perception should know about the cell's objects, written by the twin
from its own geometry (the scene builder's marker table), so the shipped file cannot drift from what it renders.

The robot side only reads object databases (`perception.objects`); it never imports the twin. The shipped file is
package data, `oneshot_lerobot/resources/objects/twin_cell.yaml` (`resources.TWIN_OBJECTS`; the checkout's
`datasets/objects/twin_cell.yaml` links to it). Regenerate it after changing the twin's default cell with

    python -m oneshot_lerobot.twin.object_database            # or: ... OUT.yaml for another path

(a test checks that the shipped file is what the default `TwinConfig` generates).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np

from ..geometry import quat_canonical, quat_rotate, wxyz_to_xyzw
from ..perception.objects import (
    CONTAINER_FRAME,
    DATABASE_VERSION,
    DECIMALS,
    SCOOP_FRAME,
    ObjectDatabase,
    parse_objects,
    save_objects,
)

TWIN_HEADER = """Object database of the MuJoCo twin's scooping cell, generated from the default TwinConfig by
oneshot_lerobot.twin.object_database (a test checks that it still matches): do not edit by hand;
regenerate with `python -m oneshot_lerobot.twin.object_database`.
Marker sizes are the printed black squares as the texture draws them (OpenCV's marker image is 69 of 96 texels of the
plate), positions the centre of the printed face (the plate's top surface)."""
CONTAINER_STATES = ("empty", "filled")
TOOL_STATES = ("empty", "filled")


def printed_marker(placement) -> tuple[float, np.ndarray]:
    """(side of the printed black square in m, its centre in the plate's face frame (x right, y up) in m) for a
    `twin.markers.MarkerPlacement`, from how `marker_texture_rgb` lays the marker into its texture: the nominal
    `size` rounds to whole texels and the quiet zone's odd texel goes to the right and bottom."""
    from .markers import MARKER_TEXTURE_PX, QUIET_ZONE_FRACTION

    px = MARKER_TEXTURE_PX
    inner = int(round(px / (1.0 + 2.0 * QUIET_ZONE_FRACTION)))
    lead = (px - inner) // 2  # texels of quiet zone left of (and above) the black square
    texel = placement.plate_size / px
    offset = (lead + inner / 2.0 - px / 2.0) * texel
    return inner * texel, np.array([offset, -offset])  # texture rows run down the face: +y is up


def _rounded(v: float) -> float:
    out = round(float(v), DECIMALS)
    return 0.0 if out == 0 else out  # no "-0.0" in the file


def _marker_entry(placement, frame_origin: np.ndarray) -> dict[str, Any]:
    from .scene import MARKER_PLATE_THICKNESS

    q = np.asarray(placement.quat_wxyz, dtype=float)
    size, centre = printed_marker(placement)
    face = np.asarray(placement.position) + quat_rotate(q, [centre[0], centre[1], MARKER_PLATE_THICKNESS])
    q_xyzw = wxyz_to_xyzw(quat_canonical(q))  # stored x y z w, qw >= 0
    return {"id": int(placement.marker_id), "size": _rounded(size),
            "position": [_rounded(v) for v in face - frame_origin], "quaternion_xyzw": [_rounded(v) for v in q_xyzw]}


def twin_object_database(cfg=None) -> dict[str, Any]:
    """The object database content (YAML-ready dict) of the twin built from `cfg` (default: `TwinConfig()`), read
    from the scene builder's own marker table so that it cannot drift from what the twin renders."""
    from .config import TwinConfig
    from .markers import ARUCO_DICTIONARY
    from .scene import ScoopGeometry, build_model

    cfg = cfg or TwinConfig()
    # the marker table does not depend on the bed: compile with one ball
    _, index = build_model(cfg.replace(n_balls=1, operator="human"))
    tcp = np.asarray(ScoopGeometry.of(cfg.scoop).tcp, dtype=float)
    r = _rounded
    sc = cfg.scoop
    objects: list[dict[str, Any]] = [{
        "id": "scoop",
        "class": "tool",
        "shape": "scoop",
        "dimensions": {"bowl_length": r(sc.bowl_length), "bowl_width": r(sc.bowl_width),
                       "wall_height": r(sc.wall_height), "wall": r(sc.wall), "handle_length": r(sc.handle_length),
                       "handle_rise_rad": r(sc.handle_rise)},
        "mass": r(sc.mass),
        "frame": SCOOP_FRAME,
        "markers": [_marker_entry(p, tcp) for p in index.markers if p.object_name == "scoop"],
        "states": list(TOOL_STATES),
    }]
    for name, box in (("source", cfg.source), ("target", cfg.target)):
        lx, ly, lz = box.inner_size
        objects.append({
            "id": name,
            "class": "container",
            "shape": "open_box",
            "dimensions": {"inner_length": r(lx), "inner_width": r(ly), "inner_height": r(lz), "wall": r(box.wall)},
            "mass": r(box.mass),
            "frame": CONTAINER_FRAME,
            "markers": [_marker_entry(p, np.zeros(3)) for p in index.markers if p.object_name == name],
            "states": list(CONTAINER_STATES),
        })
    return {"version": DATABASE_VERSION, "aruco_dictionary": ARUCO_DICTIONARY, "objects": objects}


def twin_objects(cfg=None) -> ObjectDatabase:
    """`twin_object_database(cfg)`, validated, as an `ObjectDatabase`."""
    return parse_objects(twin_object_database(cfg), source="twin_object_database")


def write_twin_objects(out: str | Path | None = None, cfg=None) -> Path:
    """Write the twin's database (default cell, default path: the shipped `resources.TWIN_OBJECTS`)."""
    from ..resources import TWIN_OBJECTS

    return save_objects(twin_object_database(cfg), TWIN_OBJECTS if out is None else out, TWIN_HEADER)


USAGE = "usage: python -m oneshot_lerobot.twin.object_database [OUT.yaml]  (default: the shipped twin_cell.yaml)"


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) > 1 or any(a.startswith("-") for a in args):
        print(USAGE, file=sys.stderr)
        return 2
    print(f"wrote {write_twin_objects(args[0] if args else None)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
