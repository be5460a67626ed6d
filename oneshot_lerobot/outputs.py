"""Outputs that are either whole or absent: the one staging-then-rename helper of the project.

Every artefact a stage writes (a bag, a dataset, a policy folder, an eval run) is built in a hidden temporary
sibling `.<name>.partial-<random>/` and renamed onto its place only when it is complete. A failure, a crash or a
Ctrl-C leaves the old artefact (or nothing) at the output, never a half-written one, and an output that exists is
refused unless the caller says `overwrite`.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from .constants import PARTIAL_INFIX
from .errors import OutputExistsError

PREVIOUS_SUFFIX = ".previous"  # the replaced output, moved into the staging folder and removed with it


def refuse_existing(out: Path, *, overwrite: bool, what: str = "output") -> None:
    """Raise `OutputExistsError` (one line, the flag to pass) when `out` exists and may not be replaced."""
    if Path(out).exists() and not overwrite:
        raise OutputExistsError(f"{what} exists: {out} (pass --overwrite to replace it, or choose another path)")


def _readable_as_umask_allows(path: Path) -> None:
    """mkdtemp makes 0700 folders; a finished output should be as readable as anything else the user makes."""
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(path, (0o777 if path.is_dir() else 0o666) & ~mask)


@contextlib.contextmanager
def atomic_output(out: str | Path, *, overwrite: bool = False, what: str = "output") -> Iterator[Path]:
    """Yield a path, in a hidden staging folder beside `out`, with `out`'s name and not yet existing: create there
    what `out` should be (a file, or a folder: LeRobot's `create` insists on making it itself). On a clean exit it
    replaces `out` in one rename; on any exception (KeyboardInterrupt included) the staging folder is removed and
    `out` is untouched. The staged path must exist at the end."""
    out = Path(out)
    refuse_existing(out, overwrite=overwrite, what=what)
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}{PARTIAL_INFIX}", dir=out.parent))
    staged = staging / out.name
    try:
        yield staged
        if not (staged.exists() or staged.is_symlink()):
            raise RuntimeError(f"atomic_output: nothing was written at {staged} for {out}")
        _readable_as_umask_allows(staged)
        previous = staging / f"{out.name}{PREVIOUS_SUFFIX}"
        if out.exists() or out.is_symlink():
            refuse_existing(out, overwrite=overwrite, what=what)  # appeared while we worked
            os.replace(out, previous)  # aside, not deleted: a failure of the next rename puts it back
        try:
            os.replace(staged, out)
        except BaseException:
            if previous.exists() or previous.is_symlink():
                os.replace(previous, out)
            raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def is_partial(path: Path) -> bool:
    """Whether `path` is a staging folder of `atomic_output` (left by a killed process, safe to delete)."""
    return PARTIAL_INFIX in Path(path).name
