"""The `forge` policy (FORGE: Functional Reasoning and Grounded Execution) for LeRobot.

Imports only LeRobot and torch: it trains on any LeRobotDataset with the keypoint features
(`observation.keypoints`, `observation.keypoints_future`), no MuJoCo needed.
"""

from .configuration_forge import ForgeConfig

__all__ = ["ForgeConfig"]
