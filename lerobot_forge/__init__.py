"""The `forge` policy (FORGE: Functional Reasoning and Grounded Execution) for LeRobot.

Imports only LeRobot and torch: it trains on any LeRobotDataset with the keypoint features
(`observation.keypoints`, `observation.keypoints_future`), no MuJoCo needed. `lerobot_forge.spec`
(the paper's constants, standard library only) is what the env and the builders import from here;
`ForgeConfig` is loaded on first use so that reading the constants does not import LeRobot.
"""


def __getattr__(name: str):
    if name == "ForgeConfig":
        from .configuration_forge import ForgeConfig

        return ForgeConfig
    raise AttributeError(f"module 'lerobot_forge' has no attribute {name!r}")


__all__ = ["ForgeConfig"]
