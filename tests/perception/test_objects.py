"""The object database: the shipped twin file is what the twin generates, it round-trips, and bad files are refused
with one line naming the key."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml

from oneshot_lerobot.perception.errors import ObjectDatabaseError
from oneshot_lerobot.perception.objects import (
    dump_objects,
    load_objects,
    parse_objects,
    save_objects,
    twin_object_database,
)
from tests.perception.conftest import TWIN_OBJECTS


@pytest.fixture(scope="module")
def twin_content():
    return twin_object_database()


def test_shipped_file_is_what_the_default_twin_generates(twin_content):
    shipped = yaml.safe_load(TWIN_OBJECTS.read_text())
    assert shipped == twin_content, (
        "datasets/objects/twin_cell.yaml is stale: regenerate it with "
        "`python -m oneshot_lerobot.perception twin-objects datasets/objects/twin_cell.yaml`")


def test_twin_database_content(twin_content):
    db = parse_objects(twin_content)
    assert db.ids == ("scoop", "source", "target")
    assert db.aruco_dictionary == "DICT_4X4_50"
    scoop, source = db["scoop"], db["source"]
    assert (scoop.object_class, scoop.shape, source.object_class, source.shape) == ("tool", "scoop", "container", "open_box")
    assert scoop.mass == pytest.approx(0.18) and source.mass == pytest.approx(0.4)
    assert set(scoop.states) == {"empty", "filled"} and set(source.states) == {"empty", "filled"}
    assert {mid: o.id for mid, (o, _) in db.marker_table().items()} == {0: "scoop", 3: "scoop", 1: "source",
                                                                          2: "target"}
    assert [m.marker_id for m in scoop.markers] == [0, 3]  # the handle's, and the flag's behind the bowl
    # printed squares: 69 of the 96 texels of a plate 1.4x the nominal size
    assert scoop.markers[0].size == pytest.approx(0.03 * 1.4 * 69 / 96)
    assert source.markers[0].size == pytest.approx(0.045 * 1.4 * 69 / 96)
    assert db.marker_table()[2][0].id == "target"


def test_marker_poses_match_the_rendered_plates(twin_content):
    """Each database marker, put on its object's pose in the compiled twin, sits on its plate's top face centre."""
    import mujoco

    from oneshot_lerobot.twin.config import TwinConfig
    from oneshot_lerobot.twin.scene import MARKER_PLATE_THICKNESS, build_model

    model, index = build_model(TwinConfig(n_balls=1))
    data = mujoco.MjData(model)
    data.qpos[index.hand_qpos] = [0.02, -0.03, 0.2, 0.4, 0.3, -0.2]
    mujoco.mj_forward(model, data)
    db = parse_objects(twin_content)

    def object_pose(oid):
        if oid == "scoop":
            R, p = data.site_xmat[index.tcp_site].reshape(3, 3), data.site_xpos[index.tcp_site]
        else:
            body = index.source_body if oid == "source" else index.target_body
            R, p = data.xmat[body].reshape(3, 3), data.xpos[body]
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, p
        return T

    for obj, m in ((o, m) for o in db for m in o.markers):
        T = object_pose(obj.id) @ m.object_from_marker()
        gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"marker_{m.marker_id}")
        plate_R = data.geom_xmat[gid].reshape(3, 3)
        face = data.geom_xpos[gid] + plate_R[:, 2] * MARKER_PLATE_THICKNESS
        np.testing.assert_allclose(T[:3, :3], plate_R, atol=1e-6)
        # the black square's centre is half a texel left of and above the plate's (the quiet zone's odd texel)
        texel = m.size / 69
        np.testing.assert_allclose(plate_R.T @ (T[:3, 3] - face), [-texel / 2, texel / 2, 0.0], atol=1e-7)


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


def test_a_config_change_reaches_the_database():
    import dataclasses

    from oneshot_lerobot.twin.config import TwinConfig

    base = TwinConfig()
    wide = base.replace(target=dataclasses.replace(base.target, inner_size=(0.16, 0.11, 0.07)))
    content = twin_object_database(wide)
    target = next(o for o in content["objects"] if o["id"] == "target")
    assert target["dimensions"]["inner_length"] == pytest.approx(0.16)
    assert target["markers"][0]["position"][2] == pytest.approx(0.07 + 0.002)
    assert content != twin_object_database(base)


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


def test_file_errors(tmp_path):
    with pytest.raises(ObjectDatabaseError, match="no such object database file"):
        load_objects(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("objects: [\n  - id: a\n")
    with pytest.raises(ObjectDatabaseError, match=r"bad.yaml: not valid YAML \(line"):
        load_objects(bad)
    listed = tmp_path / "list.yaml"
    listed.write_text("- a\n- b\n")
    with pytest.raises(ObjectDatabaseError, match="expected a mapping"):
        load_objects(listed)
    with pytest.raises(ObjectDatabaseError, match="no object 'bowl'"):
        parse_objects(twin_object_database()).select(["bowl"])
