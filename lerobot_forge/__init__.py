"""The `forge` policy (FORGE: Functional Reasoning and Grounded Execution) for LeRobot.

Imports only LeRobot and torch: it trains on any LeRobotDataset with the keypoint features
(`observation.keypoints`, `observation.keypoints_future`), no MuJoCo needed. `lerobot_forge.spec`
(the paper's constants, standard library only) is what the env and the builders import from here;
`ForgeConfig`, `ForgePolicy` and `make_forge_pre_post_processors` (LeRobot's three names for a policy
type) are loaded on first use, so that reading the constants does not import LeRobot:

    from lerobot_forge import ForgeConfig, ForgePolicy, make_forge_pre_post_processors
"""

from importlib import import_module

_LAZY = {"ForgeConfig": "configuration_forge", "ForgePolicy": "modeling_forge",
         "make_forge_pre_post_processors": "processor_forge"}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'lerobot_forge' has no attribute {name!r}")


__all__ = list(_LAZY)
