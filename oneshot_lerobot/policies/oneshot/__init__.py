"""The one-shot skill policy in LeRobot's layout: configuration_oneshot (the config, registered as "oneshot"),
modeling_oneshot (`OneShotPolicy`), processor_oneshot (`make_oneshot_pre_post_processors`). LeRobot finds the
policy class and the processor factory from the config's module name, as for its own policies."""

from .configuration_oneshot import OneShotConfig
from .modeling_oneshot import OneShotPolicy, PolicyFolderError
from .processor_oneshot import make_oneshot_pre_post_processors

__all__ = ["OneShotConfig", "OneShotPolicy", "PolicyFolderError", "make_oneshot_pre_post_processors"]
