"""LeRobot policy plugin `crobo`: lerobot-train / lerobot-eval import installed packages named
lerobot_policy_*, and importing this one registers `--policy.type=crobo` (CroboConfig). lerobot
then finds CroboPolicy in modeling_crobo and make_crobo_pre_post_processors in processor_crobo
by naming convention."""

from .configuration_crobo import CroboConfig
from .modeling_crobo import CroboPolicy
from .processor_crobo import make_crobo_pre_post_processors

__all__ = ["CroboConfig", "CroboPolicy", "make_crobo_pre_post_processors"]
