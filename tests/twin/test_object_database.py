"""The twin's object database: the shipped file is what the default twin generates, its markers sit where the twin
renders them, a config change reaches it, and the regeneration command writes it."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from oneshot_lerobot.perception.objects import load_objects, parse_objects
from oneshot_lerobot.resources import TWIN_OBJECTS
from oneshot_lerobot.twin.object_database import TWIN_HEADER, main, twin_object_database, twin_objects
from tests.conftest import REPO_ROOT


@pytest.fixture(scope="module")
def twin_content():
    return twin_object_database()


def test_shipped_file_is_what_the_default_twin_generates(twin_content):
    shipped = yaml.safe_load(TWIN_OBJECTS.read_text())
    assert shipped == twin_content, (
        f"{TWIN_OBJECTS} is stale: regenerate it with `python -m oneshot_lerobot.twin.object_database`")


def test_checkout_path_links_to_the_shipped_file():
    link = REPO_ROOT / "datasets" / "objects" / "twin_cell.yaml"
    assert link.resolve() == TWIN_OBJECTS.resolve()
    assert load_objects(link) == load_objects(TWIN_OBJECTS)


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


def test_regeneration_command_writes_a_loadable_database(tmp_path, twin_content, capsys):
    out = tmp_path / "objects" / "cell.yaml"
    assert main([str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    text = out.read_text()
    assert text.startswith("# Object database of the MuJoCo twin") and "oneshot_lerobot.twin.object_database" in text
    assert load_objects(out).to_dict() == twin_content
    assert twin_objects() == parse_objects(twin_content)
    assert "python -m oneshot_lerobot.twin.object_database" in TWIN_HEADER
    assert main(["a.yaml", "b.yaml"]) == 2 and not (tmp_path / "a.yaml").exists()


def test_a_symlinked_output_keeps_its_link(tmp_path, twin_content):
    """Regenerating through `datasets/objects/twin_cell.yaml` (a link) rewrites the shipped file, not the link."""
    real = tmp_path / "resources" / "cell.yaml"
    real.parent.mkdir()
    real.write_text("stale")
    link = tmp_path / "cell.yaml"
    link.symlink_to(real)
    assert main([str(link)]) == 0
    assert link.is_symlink() and load_objects(real).to_dict() == twin_content
