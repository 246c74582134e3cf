"""A policy refuses an env whose camera image is not the size it was trained on: its keypoints are pixels of
that image, so a 64-px policy on a 128-px env would be told every point at twice its scale."""

import numpy as np
import pytest
import torch
from lerobot.envs.utils import preprocess_observation
from test_forge import TINY, features  # noqa: E402  (pytest puts this folder on sys.path)

from gym_toolhit import ToolHitEnv
from lerobot_forge import ForgeConfig, ForgePolicy


def observation(size: int) -> dict:
    env = ToolHitEnv(tool="scoop", setting=1, observation_height=size, observation_width=size)
    obs, _ = env.reset(seed=0)
    env.close()
    batch = preprocess_observation({k: v for k, v in obs.items() if k in ("pixels", "agent_pos")})
    for key in ("keypoints", "environment_state"):
        batch[f"observation.{key}"] = torch.from_numpy(np.asarray(obs[key], np.float32))[None]
    return batch


def test_a_64_px_policy_refuses_a_128_px_env_and_acts_on_a_64_px_one():
    inputs, outputs = features(size=64)
    policy = ForgePolicy(ForgeConfig(stage="actions", variant="fm", input_features=inputs, output_features=outputs, **TINY))
    policy.eval()
    with pytest.raises(ValueError, match=r"128x128 px but this policy was trained on 64x64 px.*"
                                         r"--env.observation_height=64 --env.observation_width=64"):
        policy.select_action(observation(128))
    policy.reset()
    assert policy.select_action(observation(64)).shape == (1, 7)
