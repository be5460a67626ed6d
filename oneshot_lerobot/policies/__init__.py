"""LeRobot policies of oneshot-lerobot (type "oneshot").

LeRobot's plugin loading (`--env.discover_packages_path=oneshot_lerobot`) imports every top-level subpackage of the
plugin package, this one among them, and expects the config to be registered by that import. Registering needs
LeRobot (and so torch), which the light readers of `policies.oneshot.policy_folder` must not pay for: the config is
registered here when LeRobot is already loaded (as it is when LeRobot loads the plugin), and in any case as soon as
`OneShotConfig` or `OneShotPolicy` is imported. `import oneshot_lerobot` alone does not import this package.
"""

from __future__ import annotations

import sys
from typing import Any

from . import oneshot

if "lerobot" in sys.modules:  # LeRobot is loading us as a plugin (or a LeRobot process imports us): register now
    from .oneshot import (
        configuration_oneshot,  # noqa: F401  (the "oneshot" config type)
        processor_oneshot,  # noqa: F401  (its pipeline steps, which saved processors name)
    )

__all__ = ["OneShotConfig", "OneShotPolicy", "PolicyFolderError", "make_oneshot_pre_post_processors"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        return getattr(oneshot, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
