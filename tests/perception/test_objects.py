"""The object database format: it round-trips, user files in the same format load, and bad files are refused with
one line naming the key. (That the shipped twin file is what the twin generates is tests/twin/test_object_database.)
The twin's database serves as a valid example, read from the shipped file: perception never imports the twin."""

from __future__ import annotations

import copy

import pytest
import yaml

from oneshot_lerobot.perception.errors import ObjectDatabaseError
from oneshot_lerobot.perception.objects import dump_objects, load_objects, parse_objects, save_objects
from tests.perception.conftest import TWIN_OBJECTS


@pytest.fixture(scope="module")
def twin_content():
    return yaml.safe_load(TWIN_OBJECTS.read_text())


def test_round_trip(tmp_path, twin_content):
    db = parse_objects(twin_content)
    path = save_objects(db, tmp_path / "db.yaml", header="a header\nover two lines")
    text = path.read_text()
    assert text.startswith("# a header\n# over two lines\n")
    again = load_objects(path)
    assert again == db
    assert again.to_dict() == twin_content
    assert parse_objects(yaml.safe_load(dump_objects(again))) == db
    assert again.source == str(path)


def test_user_objects_in_the_same_format(tmp_path):
    path = tmp_path / "kitchen.yaml"
    path.write_text(
        "version: 1\n"
        "aruco_dictionary: DICT_4X4_50\n"
        "objects:\n"
        "  - id: ladle\n"
        "    class: tool\n"
        "    shape: cylinder\n"
        "    dimensions: {radius: 0.03, height: 0.25}\n"
        "    mass: 0.2\n"
        "    markers:\n"
        "      - {id: 7, size: 0.02, position: [0, 0, 0.1], quaternion_xyzw: [0, 0, 0, 1]}\n"
        "    states: [empty, filled]\n"
        "  - id: bowl\n"
        "    class: container\n"
        "    shape: open_box\n"
        "    dimensions: {inner_length: 0.2, inner_width: 0.2, inner_height: 0.08, wall: 0.004}\n"
        "    mass: 0.3\n"
        "    markers: []\n"
        "    states: [empty, filled, overflowing]\n")
    db = load_objects(path)
    assert db.ids == ("ladle", "bowl")
    assert db["ladle"].markers[0].marker_id == 7 and db["bowl"].markers == ()
    assert db.select(["bowl"]).ids == ("bowl",)


def _broken(content, edit):
    data = copy.deepcopy(content)
    edit(data)
    return data


def _set(path, value):
    def edit(data):
        node = data
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = value
    return edit


def _delete(path):
    def edit(data):
        node = data
        for k in path[:-1]:
            node = node[k]
        del node[path[-1]]
    return edit


@pytest.mark.parametrize("edit, needle", [
    (_set(["colour"], "red"), "colour: unknown key 'colour'"),
    (_set(["objects", 0, "colour"], "red"), "objects[0] (scoop).colour: unknown key"),
    (_set(["objects", 1, "markers", 0, "side"], 0.1), "objects[1] (source).markers[0].side: unknown key"),
    (_set(["objects", 0, "dimensions", "depth"], 0.1), "objects[0] (scoop).dimensions.depth: unknown dimension"),
    (_delete(["objects", 0, "dimensions", "wall"]), "objects[0] (scoop).dimensions.wall: missing"),
    (_set(["objects", 0, "mass"], "heavy"), "objects[0] (scoop).mass: expected a number > 0 (kg), got 'heavy'"),
    (_set(["objects", 0, "mass"], True), "objects[0] (scoop).mass: expected a number"),
    (_set(["objects", 0, "mass"], -1.0), "objects[0] (scoop).mass"),
    (_set(["objects", 0, "class"], "vegetable"), "objects[0] (scoop).class: 'vegetable' is not one of tool, container"),
    (_set(["objects", 2, "shape"], "bucket"), "objects[2] (target).shape: 'bucket' is not one of"),
    (_set(["objects", 2, "states"], "empty"), "objects[2] (target).states: expected a non-empty list"),
    (_set(["objects", 2, "states"], ["empty", "empty"]), "objects[2] (target).states: duplicate state"),
    (_delete(["objects", 1, "markers"]), "objects[1] (source).markers: missing"),
    (_set(["objects", 1, "markers", 0, "id"], 50), "objects[1] (source).markers[0].id: expected an integer marker id in 0..49"),
    (_set(["objects", 1, "markers", 0, "id"], 0), "objects[1] (source).markers[0].id: marker id 0 is already on object 'scoop'"),
    (_set(["objects", 1, "markers", 0, "size"], "big"), "objects[1] (source).markers[0].size: expected a number > 0 (m)"),
    (_set(["objects", 1, "markers", 0, "position"], [0.0, 1.0]), "objects[1] (source).markers[0].position: expected [x, y, z]"),
    (_set(["objects", 1, "markers", 0, "quaternion_xyzw"], [0, 0, 0, 2]), "quaternion_xyzw: not a unit quaternion"),
    (_set(["objects", 1, "id"], "scoop"), "objects[1].id: duplicate object id 'scoop'"),
    (_set(["objects", 1, "id"], ""), "objects[1].id: expected a non-empty string"),
    (_set(["objects"], []), "objects: expected a non-empty list"),
    (_set(["version"], 2), "version: unsupported version 2"),
    (_set(["aruco_dictionary"], "DICT_9X9_1"), "aruco_dictionary: 'DICT_9X9_1' is not an OpenCV ArUco dictionary"),
])
def test_validation_errors_name_the_key(twin_content, edit, needle):
    with pytest.raises(ObjectDatabaseError) as info:
        parse_objects(_broken(twin_content, edit), source="db.yaml")
    message = str(info.value)
    assert message.startswith("db.yaml: ") and needle in message
    assert "\n" not in message


def test_file_errors(tmp_path, twin_content):
    with pytest.raises(ObjectDatabaseError, match="no such object database file"):
        load_objects(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("objects: [\n  - id: a\n")
    with pytest.raises(ObjectDatabaseError, match=r"bad.yaml: object database is not valid YAML at line \d"):
        load_objects(bad)
    listed = tmp_path / "list.yaml"
    listed.write_text("- a\n- b\n")
    with pytest.raises(ObjectDatabaseError, match="expected a mapping"):
        load_objects(listed)
    with pytest.raises(ObjectDatabaseError, match="no object 'bowl'"):
        parse_objects(twin_content).select(["bowl"])
