"""Discovery module of the `lerobot_policy_forge` distribution.

LeRobot's `register_third_party_plugins()` (run by lerobot-train, lerobot-eval, ...) imports every
installed distribution named `lerobot_policy_*` as a module. Importing this one registers:
  * the gym id `gym_toolhit/ToolHit-v0` (package `gym_toolhit`, the repository's envs/),
  * the LeRobot EnvConfig `toolhit` (`--env.type=toolhit`),
  * the policy type `forge` (`--policy.type=forge`, package `lerobot_forge`).
This is the only module that wires the environment into LeRobot; the environment itself does not
import LeRobot.
"""

import gym_toolhit  # noqa: F401  (registers gym_toolhit/ToolHit-v0)

from lerobot_forge import ForgeConfig

from .env_config import ToolHitEnvConfig

__all__ = ["ForgeConfig", "ToolHitEnvConfig"]
