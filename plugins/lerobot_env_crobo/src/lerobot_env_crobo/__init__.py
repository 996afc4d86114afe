"""LeRobot env plugin for crobo's simulated suites: lerobot-train / lerobot-eval import installed
distributions named lerobot_env_*, and importing this one registers `--env.type=crobo_kitchen`
(CroboKitchenEnvConfig) and `--env.type=crobo_dmc` (CroboDMCEnvConfig) with LeRobot, and their
gymnasium ids lerobot_env_crobo/CroboKitchen-v0 and lerobot_env_crobo/CroboDMC-v0. No simulator
is loaded at import."""

try:
    import lerobot  # noqa: F401
except ModuleNotFoundError as err:
    raise ModuleNotFoundError(
        "lerobot_env_crobo is a LeRobot plugin and LeRobot is not installed: "
        "pip install 'lerobot==0.6.1' (or bash scripts/setup_lerobot_env.sh)"
    ) from err

import gymnasium as gym

from .configs import DMC_ID, KITCHEN_ID, CroboDMCEnvConfig, CroboKitchenEnvConfig

# register() twice warns; an import through another path (forkserver workers) must not.
for _id, _entry in (
    (KITCHEN_ID, "lerobot_env_crobo.kitchen:CroboKitchenEnv"),
    (DMC_ID, "lerobot_env_crobo.dmc:CroboDMCEnv"),
):
    if _id not in gym.registry:
        gym.register(id=_id, entry_point=_entry)

__all__ = ["CroboKitchenEnvConfig", "CroboDMCEnvConfig", "KITCHEN_ID", "DMC_ID"]
