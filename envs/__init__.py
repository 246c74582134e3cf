"""ToolHit-v0: the FORGE hitting benchmark in MuJoCo (installed as the gym namespace `gym_toolhit`).

    import gymnasium as gym, gym_toolhit
    env = gym.make("gym_toolhit/ToolHit-v0", tool="book", setting=2)
"""

from gymnasium.envs.registration import register, registry

from lerobot_forge.spec import SETTINGS, TOOLS

from .config import default_config
from .toolhit import ToolHitEnv
from .tools import TOOL_SPECS

ENV_ID = "gym_toolhit/ToolHit-v0"

if ENV_ID not in registry:
    register(
        id=ENV_ID,
        entry_point="gym_toolhit.toolhit:ToolHitEnv",
        max_episode_steps=default_config()["episode_length"],
        kwargs={"tool": "hammer", "setting": 1},
    )

__all__ = ["ENV_ID", "SETTINGS", "TOOLS", "TOOL_SPECS", "ToolHitEnv", "default_config"]
