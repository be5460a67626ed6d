"""The one-shot skill policy in LeRobot's layout: configuration_oneshot (the config, registered as "oneshot"),
modeling_oneshot (`OneShotPolicy`), processor_oneshot (`make_oneshot_pre_post_processors`), and policy_folder (the
folder's schema and the Q-table artefact). LeRobot finds the policy class and the processor factory from the
config's module name, as for its own policies.

The names below load on first use: `policy_folder` must stay importable without torch and LeRobot (evaluation reads
folders through it in light processes), and importing it imports this package first.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "OneShotConfig": "configuration_oneshot",
    "OneShotPolicy": "modeling_oneshot",
    "PolicyFolderError": "policy_folder",
    "make_oneshot_pre_post_processors": "processor_oneshot",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
