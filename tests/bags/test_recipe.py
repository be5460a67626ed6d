"""Recipes: the shipped ones parse; unknown keys and wrong types are errors that name the key."""

import pytest
import yaml

from oneshot_lerobot.bags.recipe import RecipeError, load_recipe, parse_recipe
from tests.conftest import REPO_ROOT

TWIN = REPO_ROOT / "datasets" / "recipes" / "twin_kinect.yaml"


def _base():
    return yaml.safe_load(TWIN.read_text())


def test_shipped_twin_recipe_parses_and_round_trips():
    r = load_recipe(TWIN)
    assert r.fps == 30 and r.cameras[0].name == "kinect" and r.cameras[0].depth.topic == "/camera/depth/image_raw"
    keys = {s.key for s in r.streams}
    assert {"observation.wrench", "observation.state", "ground_truth.phase", "ground_truth.source_pose"} <= keys
    again = parse_recipe(yaml.safe_load(r.to_yaml()), "again")
    assert again.streams == r.streams and again.cameras == r.cameras


@pytest.mark.parametrize(
    "mutate, fragment",
    [
        (lambda d: d.update(fsp=30), "recipe: unknown key 'fsp'"),
        (lambda d: d.update(fps="thirty"), "fps: expected a positive integer"),
        (lambda d: d["streams"][0].update(topik="/x"), "streams[0] (observation.wrench): unknown key 'topik'"),
        (lambda d: d["streams"][0].update(max_age="soon"), "max_age: expected a number"),
        (lambda d: d["streams"][0].update(stamp="receive"), "stamp: 'receive' is not one of header, log"),
        (lambda d: d["streams"][0].update(required="yes"), "required: expected true or false"),
        (lambda d: d["streams"][0].update(key="wrench"), "start it with 'observation.'"),
        (lambda d: d["streams"][0].update(key="observation/wrench"), "may not contain '/'"),
        (lambda d: d["cameras"]["kinect"].update(rbg="/x"), "cameras.kinect: unknown key 'rbg'"),
        (lambda d: d["episodes"].update(split="halves"), "episodes.split: 'halves' is not one of"),
        (lambda d: d.pop("task"), "missing key 'task'"),
        (lambda d: d["streams"].append(dict(d["streams"][0])), "defined twice"),
    ],
)
def test_bad_recipes_name_the_key(mutate, fragment):
    data = _base()
    mutate(data)
    with pytest.raises(RecipeError) as err:
        parse_recipe(data, "r.yaml")
    assert fragment in str(err.value)
    assert str(err.value).startswith("r.yaml: ")


def test_unparsable_yaml_names_the_line(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("fps: 30\ntask: [unclosed\n")
    with pytest.raises(RecipeError, match=r"bad.yaml: recipe is not valid YAML at line \d+"):
        load_recipe(p)


def test_missing_recipe_file(tmp_path):
    with pytest.raises(RecipeError, match="no such recipe file"):
        load_recipe(tmp_path / "nope.yaml")
