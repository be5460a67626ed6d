"""Small helpers more than one stage uses: JSON encoding of numpy values, and a progress bar that can be off."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def json_default(o: Any) -> Any:
    """`json.dumps(default=...)` for numpy scalars and arrays and paths; anything else is an error."""
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o).__name__)


def json_default_lenient(o: Any) -> Any:
    """`json_default`, writing anything else as its string (for human-facing reports)."""
    try:
        return json_default(o)
    except TypeError:
        return str(o)


class NullProgress:
    """Stands in for a tqdm bar when progress is off."""

    def update(self, n: float = 1) -> None:
        pass

    def close(self) -> None:
        pass
