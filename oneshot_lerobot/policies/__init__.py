"""LeRobot policies of oneshot-lerobot. Importing this package registers them with LeRobot (type "oneshot"), which
is what `--env.discover_packages_path=oneshot_lerobot` relies on: LeRobot imports every top-level subpackage of
the plugin package. `import oneshot_lerobot` alone does not import this (it would load torch and LeRobot)."""

from .oneshot import OneShotConfig, OneShotPolicy, PolicyFolderError, make_oneshot_pre_post_processors

__all__ = ["OneShotConfig", "OneShotPolicy", "PolicyFolderError", "make_oneshot_pre_post_processors"]
