"""Record ToolHit-v0 rollouts into a LeRobotDataset v3.

`record_episodes` drives any callable policy `policy(env) -> action` in the environment and writes
each episode with LeRobot's own writer (`LeRobotDataset.create` / `add_frame` / `save_episode` /
`finalize`). The MPPI builder (forge-build-sim) grows on top of this.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
from tqdm import tqdm

from gym_toolhit import ToolHitEnv
from gym_toolhit.toolhit import AGENT_POS_DIM


def toolhit_features(height: int, width: int, use_videos: bool = True) -> dict:
    """LeRobotDataset features of a ToolHit recording (images, state, action)."""
    return {
        "observation.images.agentview": {
            "dtype": "video" if use_videos else "image",
            "shape": (height, width, 3),
            "names": ["height", "width", "channels"],
        },
        "observation.state": {"dtype": "float32", "shape": (AGENT_POS_DIM,), "names": None},
        "action": {"dtype": "float32", "shape": (7,), "names": ["dx", "dy", "dz", "rx", "ry", "rz", "gripper"]},
    }


def record_episodes(
    env: ToolHitEnv,
    policy_factory: Callable[[ToolHitEnv], Callable[[], np.ndarray]],
    repo_id: str,
    root: str | Path,
    seeds: list[int],
    use_videos: bool = True,
    keep: Callable[[dict], bool] = lambda info: bool(info["is_success"]),
    max_steps: int = 200,
):
    """Roll out `policy_factory(env)()` from each seed and save the episodes `keep(info)` accepts.

    Returns the finalized LeRobotDataset."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    if "pixels" not in env.obs_type:
        raise ValueError("record_episodes needs the camera: make the env with obs_type='pixels_agent_pos'")
    root = Path(root)
    if root.exists():
        raise FileExistsError(f"{root} already exists; choose a new --root or delete it")
    ds = LeRobotDataset.create(
        repo_id=repo_id, fps=env.metadata["render_fps"], features=toolhit_features(env.height, env.width, use_videos),
        root=root, robot_type="panda", use_videos=use_videos,
    )
    try:
        for seed in tqdm(seeds, desc=f"{env.tool} setting {env.setting}", unit="ep"):
            obs, info = env.reset(seed=seed)
            policy = policy_factory(env)
            frames = []
            for _ in range(max_steps):
                action = policy()
                frames.append({
                    "observation.images.agentview": obs["pixels"]["agentview"],
                    "observation.state": obs["agent_pos"],
                    "action": np.asarray(action, dtype=np.float32),
                    "task": env.task_description,
                })
                obs, _, terminated, truncated, info = env.step(action)
                if terminated or truncated:
                    break
            if keep(info):
                for frame in frames:
                    ds.add_frame(frame)
                ds.save_episode()
    finally:
        ds.finalize()
    return ds
