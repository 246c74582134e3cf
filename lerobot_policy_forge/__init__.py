"""Discovery module of the `lerobot_policy_forge` distribution.

LeRobot's `register_third_party_plugins()` (run by lerobot-train, lerobot-eval, ...) imports every
installed distribution named `lerobot_policy_*` as a module. Importing this one registers:
  * the policy type `forge` (`--policy.type=forge`, package `lerobot_forge`), which needs no MuJoCo;
  * the gym id `gym_toolhit/ToolHit-v0` (package `gym_toolhit`, the repository's envs/) and the
    LeRobot EnvConfig `toolhit` (`--env.type=toolhit`), when MuJoCo imports.
This is the only module that wires the environment and the policy into LeRobot; neither imports the other.
"""

import logging

from forge_datasets.tracking.online import ForgeOnlineKeypointsStep  # noqa: F401  (registers forge_online_keypoints)
from lerobot_forge import ForgeConfig

try:
    import gym_toolhit  # noqa: F401  (registers gym_toolhit/ToolHit-v0)

    from .env_config import ToolHitEnvConfig
except ImportError as err:  # e.g. a real-robot training machine without MuJoCo: the policy still works
    logging.getLogger(__name__).warning("ToolHit-v0 not registered (%s); --policy.type=forge is available", err)
    ToolHitEnvConfig = None

__all__ = ["ForgeConfig", "ToolHitEnvConfig"]
