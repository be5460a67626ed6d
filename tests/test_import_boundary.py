"""The robot side never imports the twin, and importing it changes no environment variable.

The robot side (perception, pik, skills, policies, learn, geometry, constants) must run on the real cell, where
there is no MuJoCo: the twin is the robot's stand-in, reached through the gymnasium env. The first test reads the
source (ast, every import statement, those inside functions included, relative imports resolved) and names each
offending `file:line`; the second imports every robot-side module in a fresh process.
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import oneshot_lerobot
from tests.conftest import REPO_ROOT

PACKAGE = "oneshot_lerobot"
PACKAGE_DIR = Path(oneshot_lerobot.__file__).resolve().parent
ROBOT_SIDE = ("perception", "pik", "skills", "policies", "learn", "learning", "geometry", "constants", "rft")
TWIN = f"{PACKAGE}.twin"
ENV_SETTERS = ("setdefault", "update", "putenv", "__setitem__")  # ways code writes os.environ


def robot_side_files() -> list[Path]:
    files = []
    for name in ROBOT_SIDE:
        path = PACKAGE_DIR / name
        files += sorted(path.rglob("*.py")) if path.is_dir() else [path.with_suffix(".py")]
    return files


def module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE_DIR.parent).with_suffix("")
    return ".".join(rel.parts).removesuffix(".__init__")


def imported_modules(path: Path, text: str | None = None) -> list[tuple[int, str]]:
    """(line, absolute module) of every import in the file (or in `text` read as that file); `from X import a`
    yields X and X.a (a may be a module)."""
    tree = ast.parse(path.read_text() if text is None else text, filename=str(path))
    package = module_name(path) if path.name == "__init__.py" else module_name(path).rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[: len(parts) - (node.level - 1)])
                module = f"{base}.{node.module}" if node.module else base
            else:
                module = node.module or ""
            found.append((node.lineno, module))
            found += [(node.lineno, f"{module}.{alias.name}") for alias in node.names]
        elif (isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) == "import_module"
              and node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
            found.append((node.lineno, node.args[0].value))
    return found


def test_the_walk_resolves_relative_and_nested_imports():
    """The resolver itself, on text read as if it were skills/library.py: relative imports inside a function, one
    and two levels up, `from .. import twin`, and a dynamic import_module."""
    text = ("import numpy\n"
            "def f():\n"
            "    from ..twin.control import quat_mul\n"
            "    from .. import twin\n"
            "    from .poses import sample\n"
            "    importlib.import_module('oneshot_lerobot.twin.env')\n")
    found = imported_modules(PACKAGE_DIR / "skills" / "library.py", text)
    assert (3, f"{TWIN}.control") in found and (4, TWIN) in found and (6, f"{TWIN}.env") in found
    assert (5, f"{PACKAGE}.skills.poses") in found and (1, "numpy") in found
    init = imported_modules(PACKAGE_DIR / "skills" / "__init__.py", "from .runtime import SkillRuntime\n")
    assert (1, f"{PACKAGE}.skills.runtime") in init  # a package's __init__ is its own package


def test_the_robot_side_never_imports_the_twin():
    files = robot_side_files()
    assert len(files) > 20, "the walk found too few robot-side files"
    offenders = []
    for path in files:
        for line, module in imported_modules(path):
            if module == TWIN or module.startswith(TWIN + "."):
                offenders.append(f"{path.relative_to(REPO_ROOT)}:{line} imports {module}")
    assert not offenders, "the robot side imports the twin:\n" + "\n".join(sorted(set(offenders)))


def test_the_robot_side_writes_no_environment_variable_in_its_source():
    """`os.environ[...] = ...`, `os.environ.setdefault/update`, `os.putenv` anywhere in robot-side code (at import or
    at call time: e.g. forcing HF_HUB_OFFLINE would silently make a hub pull offline; the CLI decides that)."""
    offenders = []
    for path in robot_side_files():
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            target = None
            if isinstance(node, (ast.Assign, ast.AugAssign)):
                targets = node.targets if isinstance(node, ast.Assign) else [node.target]
                target = next((t for t in targets if isinstance(t, ast.Subscript) and _is_environ(t.value)), None)
            elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
                if node.func.attr in ENV_SETTERS and _is_environ(node.func.value):
                    target = node
                elif node.func.attr == "putenv":
                    target = node
            if target is not None:
                offenders.append(f"{path.relative_to(REPO_ROOT)}:{node.lineno}")
    assert not offenders, "robot-side code sets environment variables at " + ", ".join(offenders)


def _is_environ(node: ast.AST) -> bool:
    return isinstance(node, ast.Attribute) and node.attr == "environ" or isinstance(node, ast.Name) and node.id == "environ"


def test_importing_the_robot_side_sets_no_environment_variable_and_loads_no_twin():
    """What third-party libraries do on import (torch sets TORCHINDUCTOR_CACHE_DIR) is theirs: every non-package
    module the robot side names is imported first, then the environment is compared around our own imports."""
    files = robot_side_files()
    modules = [module_name(p) for p in files]
    third_party = sorted({m for p in files for _, m in imported_modules(p) if m and m.split(".")[0] != PACKAGE})
    code = ("import contextlib, importlib, json, os, sys, warnings\n"
            "warnings.simplefilter('ignore')\n"
            f"for name in {third_party!r}:\n"
            "    with contextlib.suppress(Exception):\n"
            "        importlib.import_module(name)\n"
            "before = dict(os.environ)\n"
            f"for name in {modules!r}:\n"
            "    importlib.import_module(name)\n"
            "after = dict(os.environ)\n"
            "changed = sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k))\n"
            f"twin = sorted(m for m in sys.modules if m == {TWIN!r} or m.startswith({TWIN + '.'!r}))\n"
            "print(json.dumps({'changed': changed, 'twin': twin, 'mujoco': 'mujoco' in sys.modules}))\n")
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "HF_HUB_OFFLINE", "PYOPENGL_PLATFORM")}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO_ROOT, env=env,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["changed"] == [], f"importing the robot side set {result['changed']}"
    assert result["twin"] == [] and not result["mujoco"], f"importing the robot side loaded {result}"
