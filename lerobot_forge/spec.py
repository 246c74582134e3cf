"""FORGE's task as data: the one owner of every constant the paper fixes (Sec. 4.1, Appx. A).

The env (`gym_toolhit`), the dataset builders (`forge_datasets`), the policy (`lerobot_forge`) and the
benchmark all import these names from here; none keeps a copy (tests/test_layout.py fails if one
appears). Standard library only, so a real-robot machine without MuJoCo reads it too.
"""

from __future__ import annotations

# ---------------------------------------------------------------- the benchmark
TOOLS = ("hammer", "tobject", "pickaxe", "mustard", "scoop", "shoe", "book")
SEEN_TOOLS = ("hammer", "tobject", "pickaxe", "mustard")  # System 1 (action) training tools, Sec. 4.1
UNSEEN_TOOLS = ("scoop", "shoe", "book")  # held out from action training (Sec. 4.1)
SETTINGS = (1, 2, 3)  # the three grasp / start poses of every tool (Appx. A)
# the words of a tool in its task string ("... hitting point of the claw hammer.")
TOOL_DESCRIPTIONS = {"hammer": "claw hammer", "tobject": "T-shaped object", "pickaxe": "pickaxe",
                     "mustard": "mustard bottle", "scoop": "scoop", "shoe": "shoe", "book": "book"}


def task_description(tool: str) -> str:
    """The task string of a ToolHit episode with `tool` (the env's and the datasets' `task`)."""
    return f"Strike the red target cube with the marked hitting point of the {TOOL_DESCRIPTIONS[tool]}."


# ---------------------------------------------------------------- keypoints
N_TOOL_KEYPOINTS = 5  # farthest-point samples on the tool mask (Appx. A.1)
KEYPOINT_NAMES = ("hit", "target") + tuple(f"tool{i}" for i in range(N_TOOL_KEYPOINTS))
N_KEYPOINTS = len(KEYPOINT_NAMES)  # K = 7
HIT, TARGET = 0, 1  # their rows in a (K, 2) keypoint array
HORIZON = 8  # H: future keypoint frames System 2 predicts (and every dataset stores)

# ---------------------------------------------------------------- features (LeRobotDataset keys)
OBS_IMAGE = "observation.images.agentview"
OBS_STATE = "observation.state"
OBS_KEYPOINTS = "observation.keypoints"  # (2K,) flat [hit_x, hit_y, target_x, target_y, tool0_x, ...], pixels
OBS_KEYPOINTS_VISIBLE = "observation.keypoints_visible"  # (K,)
OBS_KEYPOINTS_FUTURE = "observation.keypoints_future"  # (H * K * 2,): point k at t+1+h at [2Kh + 2k]
OBS_ENV_STATE = "observation.environment_state"  # [hit_x, hit_y, target_x, target_y] of the first frame
KEYPOINTS_FUTURE_IS_PAD = "keypoints_future_is_pad"  # (H,) training mask, never normalised
ENV_STATE_NAMES = ("hit_x", "hit_y", "target_x", "target_y")
ENV_STATE_DIM = len(ENV_STATE_NAMES)
# observation.state: the Panda's proprioception, the same 23 numbers in sim and on the real robot
STATE_NAMES = tuple([f"joint{i}_pos" for i in range(1, 8)] + [f"joint{i}_vel" for i in range(1, 8)]
                    + ["grip_x", "grip_y", "grip_z", "grip_qw", "grip_qx", "grip_qy", "grip_qz",
                       "finger_left", "finger_right"])
AGENT_POS_DIM = len(STATE_NAMES)
# action: robomimic OSC_POSE deltas at 20 Hz, gripper -1 open / +1 closed
ACTION_NAMES = ("dx", "dy", "dz", "rx", "ry", "rz", "gripper")

# ---------------------------------------------------------------- format versions
# meta/info.json's "forge_build_format" of a dataset
SIM_BUILD_FORMAT = 2  # forge-build-sim: 2 = boundary hitting points, strict scoring, flat keypoints, splits
REAL_BUILD_FORMAT = 1  # forge-convert-real
CONFIG_VERSION = 2  # a forge config.json's config_version; 1 (no such key): before displacement coordinates

PAPER_URL = "https://chuhaozhou99.github.io/FORGE/"
