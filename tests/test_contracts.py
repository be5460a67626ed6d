"""The contracts' homes: constants equal LeRobot's keys, one error base, whole-or-nothing outputs, one YAML reader,
and shipped resources that a wheel carries."""

from __future__ import annotations

import ast
import importlib
import inspect
import pkgutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

import oneshot_lerobot
from oneshot_lerobot import constants
from oneshot_lerobot.errors import OneShotError, OutputExistsError
from oneshot_lerobot.outputs import atomic_output, is_partial
from oneshot_lerobot.yaml_files import load_yaml, require_mapping
from tests.conftest import REPO_ROOT

PACKAGE_DIR = Path(oneshot_lerobot.__file__).resolve().parent


def test_feature_keys_are_lerobots():
    from lerobot.utils import constants as lr

    assert constants.OBS_STATE == lr.OBS_STATE
    assert constants.ACTION == lr.ACTION
    assert constants.OBS_IMAGES == lr.OBS_IMAGES
    assert constants.REWARD == lr.REWARD
    assert constants.DONE == lr.DONE
    assert constants.image_key("kinect") == f"{lr.OBS_IMAGES}.kinect"


def test_vector_names_match_dims_and_quaternion_order_is_named():
    assert constants.STATE_DIM == len(set(constants.STATE_NAMES)) == 20
    assert constants.ACTION_DIM == len(set(constants.ACTION_NAMES)) == 13
    assert constants.TCP_POSE_NAMES[3:] == ("tcp.qw", "tcp.qx", "tcp.qy", "tcp.qz")  # w first, as geometry.py


def _package_modules() -> list[str]:
    names = []
    for info in pkgutil.walk_packages([str(PACKAGE_DIR)], prefix="oneshot_lerobot."):
        if info.name.endswith("__main__"):
            continue
        names.append(info.name)
    return names


def test_every_error_class_derives_from_the_one_base():
    """Every exception class the package defines is a OneShotError (the CLI's one line, exit 2)."""
    offenders = []
    for path in PACKAGE_DIR.rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef) and (node.name.endswith("Error") or node.name in {"RenderingUnavailable",
                                                                                               "UnreachablePose"}):
                offenders.append((path, node.name))
    assert offenders, "the walk found no error class at all"
    wrong = []
    for path, name in offenders:
        rel = path.relative_to(PACKAGE_DIR.parent).with_suffix("")
        module = ".".join(rel.parts).removesuffix(".__init__")
        cls = getattr(importlib.import_module(module), name)
        if inspect.isclass(cls) and issubclass(cls, BaseException) and not issubclass(cls, OneShotError):
            wrong.append(f"{module}.{name}")
    assert not wrong, f"error classes outside the OneShotError base: {wrong}"


def test_cli_prints_one_line_for_any_oneshot_error(tmp_path):
    suite = tmp_path / "bad.yaml"
    suite.write_text("episodes: [1, 2\n")
    proc = subprocess.run([sys.executable, "-m", "oneshot_lerobot.cli", "eval", "--policy", str(tmp_path),
                           "--suite", str(suite), "--out", str(tmp_path / "o")], capture_output=True, text=True,
                          cwd=REPO_ROOT, timeout=120)
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "bad.yaml" in lines[0] and "line" in lines[0], proc.stderr


def test_atomic_output_is_whole_or_absent(tmp_path):
    out = tmp_path / "result"
    with pytest.raises(RuntimeError, match="boom"):
        with atomic_output(out) as staged:
            staged.mkdir()
            (staged / "half.txt").write_text("half")
            raise RuntimeError("boom")
    assert not out.exists() and list(tmp_path.iterdir()) == []
    with atomic_output(out) as staged:
        staged.mkdir()
        (staged / "whole.txt").write_text("whole")
    assert (out / "whole.txt").read_text() == "whole"
    with pytest.raises(OutputExistsError, match="--overwrite"):
        with atomic_output(out) as staged:
            staged.write_text("never")
    assert (out / "whole.txt").is_file()
    with atomic_output(out, overwrite=True) as staged:  # a folder replaced by a file
        staged.write_text("file now")
    assert out.read_text() == "file now"
    assert not any(is_partial(p) for p in tmp_path.iterdir())


def test_atomic_output_refuses_an_empty_result(tmp_path):
    with pytest.raises(RuntimeError, match="nothing was written"):
        with atomic_output(tmp_path / "x"):
            pass
    assert list(tmp_path.iterdir()) == []


def test_yaml_reader_names_file_and_line(tmp_path):
    bad = tmp_path / "r.yaml"
    bad.write_text("a: 1\nb: [2\n")
    with pytest.raises(OneShotError, match=r"r\.yaml.*line \d"):
        load_yaml(bad, what="recipe")
    with pytest.raises(OneShotError, match="no such recipe file"):
        load_yaml(tmp_path / "missing.yaml", what="recipe")
    (tmp_path / "bin.yaml").write_bytes(b"\xff\xfe\x00bad")
    with pytest.raises(OneShotError, match="not a text file"):
        load_yaml(tmp_path / "bin.yaml", what="recipe")
    with pytest.raises(OneShotError, match="unknown key.*epsiodes"):
        require_mapping({"epsiodes": 3}, where="s.yaml", what="suite", known=("episodes",))
    with pytest.raises(OneShotError, match="must be a mapping"):
        require_mapping([1], where="s.yaml", what="suite")


def test_importing_the_package_sets_no_environment_variable():
    code = ("import os, pkgutil, importlib, json; before = dict(os.environ)\n"
            "import oneshot_lerobot as p\n"
            "for m in pkgutil.walk_packages(p.__path__, 'oneshot_lerobot.'):\n"
            "    if not m.name.endswith('__main__'): importlib.import_module(m.name)\n"
            "after = dict(os.environ)\n"
            "print(json.dumps(sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k))))")
    env = {k: v for k, v in __import__("os").environ.items() if k not in ("MUJOCO_GL", "HF_HUB_OFFLINE")}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO_ROOT, env=env,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    changed = __import__("json").loads(proc.stdout.strip().splitlines()[-1])
    ours = [k for k in changed if k in ("MUJOCO_GL", "HF_HUB_OFFLINE", "SVT_LOG", "PYOPENGL_PLATFORM")]
    assert not ours, f"importing the library set {ours}"


def test_shipped_resources_travel_in_the_wheel(tmp_path):
    """A wheel install finds the recipe, the object database and the suites without a checkout."""
    from oneshot_lerobot import resources

    for path in (resources.TWIN_RECIPE, resources.TWIN_OBJECTS, resources.DEFAULT_SUITE, resources.SMOKE_SUITE):
        assert path.is_file() and PACKAGE_DIR in path.parents
    import shutil

    source = tmp_path / "src"  # a copy: setuptools builds in the source tree (build/, egg-info)
    source.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO_ROOT / name, source / name)
    shutil.copytree(PACKAGE_DIR, source / "oneshot_lerobot", ignore=shutil.ignore_patterns("__pycache__"))
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                           "-w", str(tmp_path), str(source)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    wheel = next(tmp_path.glob("oneshot_lerobot-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    for path in (resources.TWIN_RECIPE, resources.TWIN_OBJECTS, resources.DEFAULT_SUITE):
        assert str(path.relative_to(PACKAGE_DIR.parent)) in names
    assert "oneshot_lerobot/pik/skill_examples.csv" in names


def test_suite_found_by_name_and_checkout_links_point_at_the_package():
    from oneshot_lerobot import resources

    assert resources.find("smoke", resources.SUITES) == resources.SMOKE_SUITE
    assert resources.find("default.yaml", resources.SUITES) == resources.DEFAULT_SUITE
    assert (REPO_ROOT / "eval" / "default.yaml").resolve() == resources.DEFAULT_SUITE
    assert (REPO_ROOT / "datasets" / "recipes" / "twin_kinect.yaml").resolve() == resources.TWIN_RECIPE
    assert (REPO_ROOT / "datasets" / "objects" / "twin_cell.yaml").resolve() == resources.TWIN_OBJECTS


def test_ruff_is_clean():
    """The lint config of pyproject.toml (LeRobot's rule families) passes over the tree."""
    proc = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", "."], capture_output=True, text=True,
                          cwd=REPO_ROOT, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-1000:]


def _constraints() -> dict[str, str]:
    from packaging.utils import canonicalize_name

    pins = {}
    for line in (REPO_ROOT / "constraints.txt").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, _, version = line.partition("==")
            assert version, f"constraints.txt: {line!r} is not a pin (name==version)"
            pins[canonicalize_name(name)] = version
    return pins


def test_constraints_pin_every_dependency_within_pyprojects_bounds_and_as_installed():
    """setup.sh installs with constraints.txt so that every checkout resolves the same tree (the figures repeat):
    each requirement of pyproject.toml (test extra included) is pinned there, inside pyproject's own bounds, and the
    environment the tests run in is the pinned one."""
    import tomllib
    from importlib.metadata import version

    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    project = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["project"]
    pins = _constraints()
    requirements = [Requirement(r) for r in project["dependencies"] + project["optional-dependencies"]["test"]]
    for req in requirements:
        name = canonicalize_name(req.name)
        assert name in pins, f"{req.name} (pyproject.toml) has no pin in constraints.txt: regenerate it"
        assert req.specifier.contains(pins[name], prereleases=True), f"{req.name}=={pins[name]} outside {req}"
        assert version(req.name) == pins[name], f"installed {req.name} {version(req.name)} is not the pinned one"
    assert "constraints.txt" in (REPO_ROOT / "scripts" / "setup.sh").read_text()
