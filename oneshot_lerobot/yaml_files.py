"""The one reader of the project's YAML files (recipes, object databases, eval suites): one wording for a file that
is missing, not YAML, not text or not a mapping, and for keys nobody knows. Each format keeps its own schema and
error class (all `OneShotError`s): this module only says what every format would say alike.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from .errors import ConfigFileError


def load_yaml(path: str | Path, *, what: str, error: type[Exception] = ConfigFileError, hint: str = "") -> Any:
    """The parsed content of the YAML file `path` (None for an empty file).

    `what` names the format in messages ("recipe", "eval suite"); `error` is the format's error class; `hint`
    says where valid files are (e.g. "shipped recipes: twin_kinect.yaml")."""
    import yaml

    p = Path(path)
    tail = f" ({hint})" if hint else ""
    if not p.is_file():
        raise error(f"{p} does not exist: no such {what} file{tail}")
    try:
        return yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise error(f"{p}: {what} is not valid YAML{line}: {problem}; fix the file") from None
    except UnicodeDecodeError:
        raise error(f"{p}: {what} is not a text file: pass a YAML {what}") from None


def require_mapping(data: Any, *, where: str, what: str, known: Iterable[str] = (),
                    error: type[Exception] = ConfigFileError) -> Mapping[str, Any]:
    """`data` as a mapping (None: empty), refusing other types and, when `known` is given, unknown keys (a typo
    would otherwise be silently ignored)."""
    known = tuple(known)
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        keys = f" of {', '.join(known)}" if known else ""
        raise error(f"{where}: {what} must be a mapping{keys}, got {type(data).__name__}")
    if known:
        reject_unknown_keys(data, known, where=where, error=error)
    return data


def reject_unknown_keys(data: Mapping[str, Any], known: Iterable[str], *, where: str,
                        error: type[Exception] = ConfigFileError) -> None:
    """Refuse keys of `data` that are not in `known`, naming them and the known ones."""
    known = tuple(known)
    unknown = sorted(str(k) for k in data if k not in known)
    if unknown:
        raise error(f"{where}: unknown key(s) {', '.join(unknown)}; known: {', '.join(known)}")
