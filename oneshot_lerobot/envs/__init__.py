"""LeRobot's view of the twin: `OneShotScoopingEnv` (EnvConfig type "oneshot_scooping") and the gymnasium
registration of `oneshot_lerobot/Scooping-v0`. Importing this package imports LeRobot; `lerobot-eval
--env.discover_packages_path=oneshot_lerobot` imports it (LeRobot imports every top-level subpackage of a plugin),
a plain `import oneshot_lerobot` does not."""

from .configs import OneShotScoopingEnv

__all__ = ["OneShotScoopingEnv"]
