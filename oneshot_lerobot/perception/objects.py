"""The object database: what the robot knows a priori about the objects it may see (the paper's "pre-learnt
database of objects": class, shape, mass, markers, possible states).

One YAML file lists the objects; every key is checked (an unknown key or a wrong type is an `ObjectDatabaseError`
that names the file and the key). The twin's cell ships as package data, `oneshot_lerobot/resources/objects/
twin_cell.yaml` (`resources.TWIN_OBJECTS`; `datasets/objects/twin_cell.yaml` links to it), written by the twin from
its own geometry (`python -m oneshot_lerobot.twin.object_database`): perception only reads databases, it never
imports the twin. Users add their own objects in the same format:

    version: 1
    aruco_dictionary: DICT_4X4_50
    objects:
      - id: source                 # unique name; tracks and skill sequences refer to it
        class: container           # tool | container
        shape: open_box            # scoop | open_box | box | cylinder | sphere
        dimensions: {inner_length: 0.13, inner_width: 0.1, inner_height: 0.06, wall: 0.006}   # m
        mass: 0.4                  # kg, empty
        frame: centre of the inner floor's top face, z up, x along inner_length
        markers:
          - id: 1                  # ArUco id in aruco_dictionary
            size: 0.045            # m, side of the printed black square (outer edge of the black border)
            position: [0.1085, 0.0, 0.062]         # m, centre of the printed face in the object frame
            quaternion_xyzw: [0.0, 0.0, 0.0, 1.0]  # marker orientation in the object frame
        states: [empty, filled]

Marker frame (OpenCV's ArUco convention, checked against the twin's rendered textures by the tests): origin at the
centre of the printed square, x to the right of the printed image, y towards its top, z out of the printed face;
corner 0 (top left of the image) is at (-size/2, +size/2, 0). An object's pose is that of its frame: for a tool the
tool-centre point (the scoop: bowl floor centre, x towards the lip, z out of the bowl), for a container the centre of
its inner floor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..geometry import matrix_from_pose_xyzw
from ..outputs import atomic_output
from ..yaml_files import load_yaml
from .errors import ObjectDatabaseError

DATABASE_VERSION = 1
DEFAULT_DICTIONARY = "DICT_4X4_50"
OBJECT_CLASSES = ("tool", "container")
SHAPES: dict[str, tuple[str, ...]] = {  # shape -> its dimensions (m; *_rad in rad)
    "scoop": ("bowl_length", "bowl_width", "wall_height", "wall", "handle_length", "handle_rise_rad"),
    "open_box": ("inner_length", "inner_width", "inner_height", "wall"),
    "box": ("length", "width", "height"),
    "cylinder": ("radius", "height"),
    "sphere": ("radius",),
}
TOP_KEYS = ("version", "aruco_dictionary", "objects")
OBJECT_KEYS = ("id", "class", "shape", "dimensions", "mass", "frame", "markers", "states")
OBJECT_REQUIRED = ("id", "class", "shape", "dimensions", "mass", "markers", "states")
MARKER_KEYS = ("id", "size", "position", "quaternion_xyzw")
QUAT_NORM_TOLERANCE = 1e-3  # a quaternion further than this from unit length is a typo, not rounding
DECIMALS = 9  # generated numbers are rounded to this many decimals (nm), so the YAML reads cleanly

SCOOP_FRAME = "tcp: centre of the bowl floor's top face, x towards the lip, z out of the bowl"
CONTAINER_FRAME = "centre of the inner floor's top face, z up, x along inner_length"


# ------------------------------------------------------------------------------------------------ model
@dataclass(frozen=True)
class Marker:
    """A fiducial on an object: ArUco id, printed square side (m), pose of the printed face in the object frame."""

    marker_id: int
    size: float
    position: tuple[float, float, float]
    quaternion_xyzw: tuple[float, float, float, float]

    def object_from_marker(self) -> np.ndarray:
        """4x4 transform T_object_marker (marker frame -> object frame)."""
        q = np.asarray(self.quaternion_xyzw, dtype=float)
        return matrix_from_pose_xyzw(np.concatenate([self.position, q / np.linalg.norm(q)]))

    def corners(self) -> np.ndarray:
        """(4, 3) corners in the marker frame in ArUco order (top left, top right, bottom right, bottom left)."""
        h = self.size / 2.0
        return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.marker_id, "size": self.size, "position": list(self.position),
                "quaternion_xyzw": list(self.quaternion_xyzw)}


@dataclass(frozen=True)
class ObjectSpec:
    """One object of the database."""

    id: str
    object_class: str  # tool | container
    shape: str
    dimensions: dict[str, float]
    mass: float
    markers: tuple[Marker, ...]
    states: tuple[str, ...]
    frame: str = ""

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"id": self.id, "class": self.object_class, "shape": self.shape,
                               "dimensions": dict(self.dimensions), "mass": self.mass}
        if self.frame:
            out["frame"] = self.frame
        out["markers"] = [m.to_dict() for m in self.markers]
        out["states"] = list(self.states)
        return out


@dataclass(frozen=True)
class ObjectDatabase:
    """The objects, in file order, with lookups by id and by marker id."""

    objects: tuple[ObjectSpec, ...]
    aruco_dictionary: str = DEFAULT_DICTIONARY
    version: int = DATABASE_VERSION
    source: str = field(default="", compare=False)

    @property
    def ids(self) -> tuple[str, ...]:
        return tuple(o.id for o in self.objects)

    def __getitem__(self, object_id: str) -> ObjectSpec:
        for o in self.objects:
            if o.id == object_id:
                return o
        raise KeyError(f"no object {object_id!r} in the database (it has: {', '.join(self.ids)})")

    def __contains__(self, object_id: object) -> bool:
        return any(o.id == object_id for o in self.objects)

    def __iter__(self):
        return iter(self.objects)

    def __len__(self) -> int:
        return len(self.objects)

    def marker_table(self) -> dict[int, tuple[ObjectSpec, Marker]]:
        """marker id -> (object, marker)."""
        return {m.marker_id: (o, m) for o in self.objects for m in o.markers}

    def select(self, object_ids) -> ObjectDatabase:
        """The database restricted to `object_ids` (in the database's order)."""
        wanted = list(object_ids)
        missing = [i for i in wanted if i not in self]
        if missing:
            raise ObjectDatabaseError(f"{self.source or 'object database'}: no object {missing[0]!r} "
                                      f"(it has: {', '.join(self.ids)})")
        return ObjectDatabase(tuple(o for o in self.objects if o.id in wanted), self.aruco_dictionary, self.version,
                              self.source)

    def to_dict(self) -> dict[str, Any]:
        return {"version": self.version, "aruco_dictionary": self.aruco_dictionary,
                "objects": [o.to_dict() for o in self.objects]}


# ------------------------------------------------------------------------------------------------ parsing
def load_objects(path: str | Path) -> ObjectDatabase:
    """Read and validate an object database YAML file."""
    data = load_yaml(path, what="object database", error=ObjectDatabaseError)
    return parse_objects(data, source=str(path))


def parse_objects(data: Any, *, source: str = "<object database>") -> ObjectDatabase:
    """Validate the content of an object database (the YAML as Python data)."""
    def fail(key: str, what: str) -> ObjectDatabaseError:
        return ObjectDatabaseError(f"{source}: {key}: {what}")

    if not isinstance(data, dict):
        raise ObjectDatabaseError(f"{source}: expected a mapping with keys {', '.join(TOP_KEYS)}, got "
                                  f"{type(data).__name__}")
    _no_unknown(data, TOP_KEYS, "", fail)
    version = data.get("version", DATABASE_VERSION)
    if not _is_int(version) or version != DATABASE_VERSION:
        raise fail("version", f"unsupported version {version!r} (this reader knows version {DATABASE_VERSION})")
    dictionary = data.get("aruco_dictionary", DEFAULT_DICTIONARY)
    if not isinstance(dictionary, str) or not dictionary.startswith("DICT_"):
        raise fail("aruco_dictionary", f"expected an OpenCV ArUco dictionary name such as DICT_4X4_50, got {dictionary!r}")
    n_ids = _dictionary_size(dictionary)
    if n_ids is None:
        raise fail("aruco_dictionary", f"{dictionary!r} is not an OpenCV ArUco dictionary")
    if "objects" not in data:
        raise fail("objects", "missing: list the objects")
    raw_objects = data["objects"]
    if not isinstance(raw_objects, list) or not raw_objects:
        raise fail("objects", "expected a non-empty list of objects")
    objects: list[ObjectSpec] = []
    seen_ids: set[str] = set()
    marker_owner: dict[int, str] = {}
    for i, raw in enumerate(raw_objects):
        obj = _parse_object(raw, f"objects[{i}]", fail, n_ids)
        if obj.id in seen_ids:
            raise fail(f"objects[{i}].id", f"duplicate object id {obj.id!r}")
        seen_ids.add(obj.id)
        for j, m in enumerate(obj.markers):
            if m.marker_id in marker_owner:
                raise fail(f"objects[{i}] ({obj.id}).markers[{j}].id",
                           f"marker id {m.marker_id} is already on object {marker_owner[m.marker_id]!r}")
            marker_owner[m.marker_id] = obj.id
        objects.append(obj)
    return ObjectDatabase(tuple(objects), dictionary, int(version), source)


def _parse_object(raw: Any, key: str, fail, n_ids: int) -> ObjectSpec:
    if not isinstance(raw, dict):
        raise fail(key, f"expected a mapping with keys {', '.join(OBJECT_REQUIRED)}, got {type(raw).__name__}")
    name = raw.get("id")
    if not isinstance(name, str) or not name.strip():
        raise fail(f"{key}.id", f"expected a non-empty string, got {name!r}")
    key = f"{key} ({name})"
    _no_unknown(raw, OBJECT_KEYS, key, fail)
    for k in OBJECT_REQUIRED:
        if k not in raw:
            raise fail(f"{key}.{k}", "missing")
    cls = raw["class"]
    if cls not in OBJECT_CLASSES:
        raise fail(f"{key}.class", f"{cls!r} is not one of {', '.join(OBJECT_CLASSES)}")
    shape = raw["shape"]
    if not isinstance(shape, str) or shape not in SHAPES:
        raise fail(f"{key}.shape", f"{shape!r} is not one of {', '.join(SHAPES)}")
    dims_raw = raw["dimensions"]
    if not isinstance(dims_raw, dict):
        raise fail(f"{key}.dimensions", f"expected a mapping of {', '.join(SHAPES[shape])}, got {type(dims_raw).__name__}")
    _no_unknown(dims_raw, SHAPES[shape], f"{key}.dimensions", fail, what=f"dimension of a {shape}")
    dims: dict[str, float] = {}
    for d in SHAPES[shape]:
        if d not in dims_raw:
            raise fail(f"{key}.dimensions.{d}", f"missing (a {shape} needs {', '.join(SHAPES[shape])})")
        value = dims_raw[d]
        if not _is_number(value) or (not d.endswith("_rad") and not value > 0):
            raise fail(f"{key}.dimensions.{d}", f"expected a number{'' if d.endswith('_rad') else ' > 0 (m)'}, got {value!r}")
        dims[d] = float(value)
    mass = raw["mass"]
    if not _is_number(mass) or not mass > 0:
        raise fail(f"{key}.mass", f"expected a number > 0 (kg), got {mass!r}")
    frame = raw.get("frame", "")
    if not isinstance(frame, str):
        raise fail(f"{key}.frame", f"expected a string describing the object frame, got {frame!r}")
    markers_raw = raw["markers"]
    if not isinstance(markers_raw, list):
        raise fail(f"{key}.markers", f"expected a list of markers, got {type(markers_raw).__name__}")
    markers = tuple(_parse_marker(m, f"{key}.markers[{j}]", fail, n_ids) for j, m in enumerate(markers_raw))
    states = raw["states"]
    if (not isinstance(states, list) or not states or not all(isinstance(s, str) and s for s in states)):
        raise fail(f"{key}.states", f"expected a non-empty list of state names, got {states!r}")
    if len(set(states)) != len(states):
        raise fail(f"{key}.states", f"duplicate state in {states!r}")
    return ObjectSpec(id=name, object_class=cls, shape=shape, dimensions=dims, mass=float(mass), markers=markers,
                      states=tuple(states), frame=frame)


def _parse_marker(raw: Any, key: str, fail, n_ids: int) -> Marker:
    if not isinstance(raw, dict):
        raise fail(key, f"expected a mapping with keys {', '.join(MARKER_KEYS)}, got {type(raw).__name__}")
    _no_unknown(raw, MARKER_KEYS, key, fail)
    for k in MARKER_KEYS:
        if k not in raw:
            raise fail(f"{key}.{k}", "missing")
    mid = raw["id"]
    if not _is_int(mid) or not 0 <= mid < n_ids:
        raise fail(f"{key}.id", f"expected an integer marker id in 0..{n_ids - 1}, got {mid!r}")
    size = raw["size"]
    if not _is_number(size) or not size > 0:
        raise fail(f"{key}.size", f"expected a number > 0 (m), got {size!r}")
    pos = raw["position"]
    if not isinstance(pos, list) or len(pos) != 3 or not all(_is_number(v) for v in pos):
        raise fail(f"{key}.position", f"expected [x, y, z] in m, got {pos!r}")
    quat = raw["quaternion_xyzw"]
    if not isinstance(quat, list) or len(quat) != 4 or not all(_is_number(v) for v in quat):
        raise fail(f"{key}.quaternion_xyzw", f"expected [x, y, z, w], got {quat!r}")
    norm = math.sqrt(sum(float(v) ** 2 for v in quat))
    if abs(norm - 1.0) > QUAT_NORM_TOLERANCE:
        raise fail(f"{key}.quaternion_xyzw", f"not a unit quaternion (norm {norm:.4f}): give [x, y, z, w]")
    return Marker(marker_id=int(mid), size=float(size), position=tuple(float(v) for v in pos),
                  quaternion_xyzw=tuple(float(v) for v in quat))  # as written: used normalized


def _no_unknown(d: dict, allowed, key: str, fail, what: str = "key") -> None:
    for k in d:
        if k not in allowed:
            where = f"{key}.{k}" if key else str(k)
            raise fail(where, f"unknown {what} {k!r} (allowed: {', '.join(allowed)})")


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _dictionary_size(name: str) -> int | None:
    import cv2

    code = getattr(cv2.aruco, name, None)
    if not isinstance(code, int):
        return None
    return int(cv2.aruco.getPredefinedDictionary(code).bytesList.shape[0])


# ------------------------------------------------------------------------------------------------ writing
def dump_objects(content: ObjectDatabase | dict, header: str = "") -> str:
    """YAML text of a database (or its dict content), leaf lists inline, optional comment header."""
    import yaml

    data = content.to_dict() if isinstance(content, ObjectDatabase) else content
    text = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=120)
    if header:
        text = "".join(f"# {line}".rstrip() + "\n" for line in header.splitlines()) + text
    return text


def save_objects(content: ObjectDatabase | dict, path: str | Path, header: str = "") -> Path:
    """Write a database (validated first) to `path`, whole or not at all; a symlink's target is what is replaced
    (`datasets/objects/twin_cell.yaml` stays a link to the shipped file)."""
    data = content.to_dict() if isinstance(content, ObjectDatabase) else content
    parse_objects(data, source=str(path))
    path = Path(path).resolve()
    with atomic_output(path, overwrite=True, what="object database") as staged:
        staged.write_text(dump_objects(data, header))
    return path
