"""Files shipped with the package (package data), found without a checkout: recipes, object databases, suites.

The checkout's `datasets/recipes/`, `datasets/objects/` and `eval/` hold links to these, so the familiar paths work
there too; an installed wheel finds them here. A name (`default`) or a file name (`default.yaml`) picks a shipped
file; anything else is taken as a path.
"""

from __future__ import annotations

from pathlib import Path

RESOURCES = Path(__file__).resolve().parent
RECIPES = RESOURCES / "recipes"
OBJECT_DATABASES = RESOURCES / "objects"
SUITES = RESOURCES / "suites"

TWIN_RECIPE = RECIPES / "twin_kinect.yaml"
TWIN_OBJECTS = OBJECT_DATABASES / "twin_cell.yaml"
DEFAULT_SUITE = SUITES / "default.yaml"
SMOKE_SUITE = SUITES / "smoke.yaml"


def shipped(folder: Path) -> list[str]:
    """File names of the shipped YAML files in `folder`."""
    return sorted(p.name for p in folder.glob("*.yaml"))


def find(name_or_path: str | Path, folder: Path) -> Path:
    """`name_or_path` as given when it exists, else the shipped file of that name (with or without `.yaml`) in
    `folder`; a name that matches nothing comes back as given, for the caller's 'no such file' message."""
    path = Path(name_or_path).expanduser()
    if path.exists():
        return path
    for candidate in (folder / path.name, folder / f"{path.name}.yaml"):
        if candidate.is_file():
            return candidate
    return path
