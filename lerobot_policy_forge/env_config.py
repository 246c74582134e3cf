"""`--env.type=toolhit`: ToolHit-v0 as a LeRobot EnvConfig.

    lerobot-eval --policy.path=... --env.type=toolhit --env.tools='[scoop,shoe,book]' --env.settings='[1,2,3]'

creates one task group per tool and one task per setting (task_id = the setting number), so
eval_info.json's per_task / per_group / overall are the rows of the paper's Table 1. Keypoints reach
LeRobot flat, (14,), as the datasets store them (`FlatKeypoints`): every policy's normaliser sees the
shapes it was trained with.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial
from typing import Literal, get_args

import gymnasium as gym
import numpy as np
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE

from gym_toolhit import ENV_ID
from gym_toolhit.scoring import RULES
from lerobot_forge.spec import (
    AGENT_POS_DIM,
    ENV_STATE_DIM,
    HORIZON,
    N_KEYPOINTS,
    OBS_KEYPOINTS,
    OBS_KEYPOINTS_FUTURE,
    OBS_KEYPOINTS_VISIBLE,
    SETTINGS,
    TOOLS,
    UNSEEN_TOOLS,
)

ToolName = Literal[TOOLS]  # draccus's choices for --env.tools, from the one list (lerobot_forge.spec)
SettingNumber = Literal[SETTINGS]
assert get_args(ToolName) == TOOLS and get_args(SettingNumber) == SETTINGS


class FlatKeypoints(gym.ObservationWrapper):
    """`keypoints` (7, 2) -> (14,) [hit_x, hit_y, target_x, target_y, tool0_x, ...], the datasets' layout."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        spaces = dict(env.observation_space.spaces)
        spaces["keypoints"] = gym.spaces.Box(-np.inf, np.inf, shape=(2 * N_KEYPOINTS,), dtype=np.float32)
        self.observation_space = gym.spaces.Dict(spaces)

    def observation(self, observation: dict) -> dict:
        return {**observation, "keypoints": observation["keypoints"].reshape(-1)}


def nearest_progress(track: np.ndarray, current: np.ndarray, previous: int = -1, tol_px: float = 0.25) -> int:
    """The frame j of a keypoint track (T, 7, 2) nearest the current keypoints (7, 2): the smallest mean
    distance of the moving points (all but the target, index 1). Frames within tol_px of the best (a
    tool at rest) are ties, broken toward previous + 1, the next place after the last one."""
    moving = [i for i in range(track.shape[1]) if i != 1]
    d = np.linalg.norm(track[:, moving] - current[None, moving], axis=-1).mean(-1)
    ties = np.flatnonzero(d <= d.min() + tol_px)
    return int(ties[np.argmin(np.abs(ties - (previous + 1)))])


class OracleKeypoints(gym.Wrapper):
    """Adds `keypoints_future` (H * 7 * 2,), the paper's pre-extracted keypoint trajectories (Tab. 2): at
    every seeded reset an MPPI demonstration is planned from the same seed in a camera-off copy of the
    env (forge-build-sim's planner and settings). Each step is told that demonstration's keypoints
    after the place j along it nearest the current keypoints (j+1 .. j+H, its last frame repeated past
    its end; `progress`): indexed by where the policy is, not by elapsed time, so a policy that lags
    is told the future of the state it is in. An oracle for the representation ablation, not a
    deployable input. An unseeded reset (a vector env's autoreset, whose episode lerobot-eval
    discards) gets no plan: the current keypoints, repeated."""

    def __init__(self, env: gym.Env, horizon: int = HORIZON):
        super().__init__(env)
        self.horizon = horizon
        spaces = dict(env.observation_space.spaces)
        spaces["keypoints_future"] = gym.spaces.Box(-np.inf, np.inf, shape=(horizon * N_KEYPOINTS * 2,), dtype=np.float32)
        self.observation_space = gym.spaces.Dict(spaces)
        self._track: np.ndarray | None = None  # (T + 1, 7, 2) the demonstration's keypoints, pixels
        self._t = 0  # steps since the reset
        self._j = -1  # the place along the demonstration the policy is at (nearest_progress)

    def _plan(self, seed: int) -> np.ndarray:
        from forge_datasets.mppi import plan_episode

        u = self.env.unwrapped
        twin = type(u)(tool=u.tool, setting=u.setting, obs_type="agent_pos", observation_height=u.height,
                       observation_width=u.width, success_rule=u.judge.rule)
        rec = plan_episode(twin, seed)
        obs, _ = twin.reset(seed=seed)  # replay for the keypoints: ~1 % of the planning's time
        track = [obs["keypoints"]]
        for a in rec["actions"]:
            obs, *_ = twin.step(np.asarray(a, dtype=np.float32))
            track.append(obs["keypoints"])
        twin.close()
        return np.asarray(track, dtype=np.float32)

    def _with_future(self, obs: dict) -> dict:
        if self._track is None:
            future = np.repeat(np.asarray(obs["keypoints"], np.float32).reshape(1, -1), self.horizon, axis=0)
        else:
            self._j = nearest_progress(self._track, np.asarray(obs["keypoints"], np.float32).reshape(-1, 2), self._j)
            idx = np.minimum(self._j + 1 + np.arange(self.horizon), len(self._track) - 1)
            future = self._track[idx].reshape(self.horizon, -1)
        return {**obs, "keypoints_future": future.reshape(-1)}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        chosen = sorted(set(options or {}) & {"hit_index", "target_xy"})  # ToolHit's own episode choices
        if chosen:
            raise ValueError(f"--env.oracle_keypoints plans its demonstration from the seed alone; reset options "
                             f"{chosen} would give the policy another episode's keypoints")
        obs, info = self.env.reset(seed=seed, options=options)
        self._track = self._plan(seed) if seed is not None else None
        self._t, self._j = 0, -1  # before the first place: the reset frame is the tie-break's choice
        return self._with_future(obs), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._t += 1
        return self._with_future(obs), reward, terminated, truncated, info


class TrackedKeypoints(gym.Wrapper):
    """`--env.keypoint_source=tracked`: the policy is told keypoints from the online tracker a robot would run
    (`forge_datasets.tracking.online.OnlineKeypoints`) on the camera image, not the simulator's. Only
    the first frame's hitting and target points come from the simulator, as an operator's annotation
    would; the tool points come from a GrabCut mask of that frame (forge-convert-real --mask grabcut). Where
    GrabCut finds only a speck from those two clicks (a thin tool part at 64 px), the simulator's 5 tool
    points are given as more clicks on the tool, what an operator does for a recording (`tool_points`,
    docs/real_data.md), and where even then it keeps a speck, the simulator's tool mask (a recording's
    annotation mask file); `self.extra_clicks` and `self.given_masks` count those episodes. Goes inside
    FlatKeypoints (it writes (7, 2) keypoints)."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        if "pixels" not in env.unwrapped.obs_type:
            raise ValueError("env.keypoint_source=tracked tracks the camera image: use obs_type pixels_agent_pos")
        from forge_datasets.tracking.online import OnlineKeypoints

        self.tracker = OnlineKeypoints()
        self.extra_clicks = 0  # episodes whose first frame needed the tool points as clicks
        self.given_masks = 0  # ... and those where even then GrabCut kept a speck: the simulator's tool mask

    def _tracked(self, obs: dict, out: dict) -> dict:
        return {**obs, "keypoints": out["keypoints"], "keypoints_visible": out["keypoints_visible"]}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        from forge_datasets.tracking.online import ToolMaskError

        kp, frame = obs["keypoints"], obs["pixels"]["agentview"]  # the first frame's hitting and target points: the annotation
        try:
            out = self.tracker.start(frame, kp[0], kp[1])
        except ToolMaskError:
            h, w = frame.shape[:2]
            pts, vis = kp[2:], np.asarray(obs["keypoints_visible"])[2:] > 0.5
            inside = vis & (pts[:, 0] >= 0) & (pts[:, 0] < w) & (pts[:, 1] >= 0) & (pts[:, 1] < h)
            try:
                out = self.tracker.start(frame, kp[0], kp[1], tool_points=pts[inside])
                self.extra_clicks += 1
            except ToolMaskError:  # GrabCut keeps the hitting point's speck even so: the operator's mask file
                out = self.tracker.start(frame, kp[0], kp[1], tool_mask=self.env.unwrapped.tool_mask())
                self.given_masks += 1
        return self._tracked(obs, out), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self._tracked(obs, self.tracker.step(obs["pixels"]["agentview"])), reward, terminated, truncated, info


KEYPOINT_SOURCES = ("exact", "tracked")


def make_toolhit(tool: str, setting: int, disable_env_checker: bool, oracle_keypoints: bool = False,
                 keypoint_source: str = "exact", **kwargs) -> gym.Env:
    import gym_toolhit  # noqa: F401  (registers the id in spawned workers too)

    env = gym.make(ENV_ID, disable_env_checker=disable_env_checker, tool=tool, setting=setting, **kwargs)
    if keypoint_source == "tracked":
        env = TrackedKeypoints(env)
    env = FlatKeypoints(env)
    return OracleKeypoints(env) if oracle_keypoints else env


@EnvConfig.register_subclass("toolhit")
@dataclass
class ToolHitEnvConfig(EnvConfig):
    task: str | None = "ToolHit-v0"  # gym task name in the gym_toolhit namespace
    fps: int = 20  # control frequency, Hz
    episode_length: int = 200  # control steps per episode (10 s)
    # Literal types: a bad --env.tools / --env.settings value fails in draccus's parsing with a last line
    # naming the valid values (a ValueError in __post_init__ would end in draccus's "Couldn't instantiate")
    tools: list[ToolName] = field(default_factory=lambda: list(UNSEEN_TOOLS))  # one task group each
    settings: list[SettingNumber] = field(default_factory=lambda: list(SETTINGS))  # one task each, 1..3
    obs_type: str = "pixels_agent_pos"  # or "agent_pos" (no camera image)
    observation_height: int = 128  # agentview image, pixels
    observation_width: int = 128  # agentview image, pixels
    render_mode: str = "rgb_array"
    # env.render(), what lerobot-eval's videos record: this size, with the hitting point and target drawn
    visualization_width: int = 256
    visualization_height: int = 256
    visual_meshes: bool = False  # render the Panda's full visual meshes (slower) instead of its collision meshes
    success_rule: str = "strict"  # the paper's scoring; "any_contact" is looser (docs/env.md), not for results
    # add observation.keypoints_future from an MPPI demonstration planned from each episode's seed
    # (OracleKeypoints): the oracle input of --policy.variant=gt_keypoints, for the representation ablation
    oracle_keypoints: bool = False
    # where observation.keypoints come from: "exact" (the simulator's projection) or "tracked" (the online
    # tracker a robot runs, started from the first frame's hitting and target points; docs/deploy.md)
    keypoint_source: Literal["exact", "tracked"] = "exact"
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(
        default_factory=lambda: {
            ACTION: ACTION,
            "agent_pos": OBS_STATE,
            "environment_state": OBS_ENV_STATE,  # first-frame hitting and target points: every method's input
            "keypoints": OBS_KEYPOINTS,
            "keypoints_visible": OBS_KEYPOINTS_VISIBLE,
            "keypoints_future": OBS_KEYPOINTS_FUTURE,
            "pixels/agentview": f"{OBS_IMAGES}.agentview",
        }
    )

    def __post_init__(self):
        bad_tools = [t for t in self.tools if t not in TOOLS]
        if bad_tools or not self.tools:
            raise ValueError(f"env.tools: unknown tool(s) {bad_tools or '[]'}; choose from {list(TOOLS)}")
        bad_settings = [s for s in self.settings if s not in SETTINGS]
        if bad_settings or not self.settings:
            raise ValueError(f"env.settings: unknown setting(s) {bad_settings or '[]'}; choose from {list(SETTINGS)}")
        if self.obs_type not in ("pixels_agent_pos", "agent_pos"):
            raise ValueError(f"env.obs_type: {self.obs_type!r}; choose 'pixels_agent_pos' or 'agent_pos'")
        if min(self.visualization_width, self.visualization_height) < 16:
            raise ValueError("env.visualization_width/height must be >= 16 pixels (the recorded videos' size)")
        if self.keypoint_source not in KEYPOINT_SOURCES:
            raise ValueError(f"env.keypoint_source: {self.keypoint_source!r}; choose one of {list(KEYPOINT_SOURCES)}")
        if self.keypoint_source == "tracked" and "pixels" not in self.obs_type:
            raise ValueError("env.keypoint_source=tracked tracks the camera image: keep env.obs_type=pixels_agent_pos")
        if self.episode_length < 1:
            raise ValueError(f"env.episode_length must be >= 1, got {self.episode_length}")
        if self.success_rule not in RULES:
            raise ValueError(f"env.success_rule: {self.success_rule!r}; choose one of {list(RULES)} ('strict' is the paper's)")
        self.features = {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(7,)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(AGENT_POS_DIM,)),
            "environment_state": PolicyFeature(type=FeatureType.ENV, shape=(ENV_STATE_DIM,)),
            "keypoints": PolicyFeature(type=FeatureType.STATE, shape=(2 * N_KEYPOINTS,)),
            "keypoints_visible": PolicyFeature(type=FeatureType.STATE, shape=(N_KEYPOINTS,)),
        }
        if self.oracle_keypoints:
            self.features["keypoints_future"] = PolicyFeature(type=FeatureType.STATE, shape=(HORIZON * 2 * N_KEYPOINTS,))
        if "pixels" in self.obs_type:
            self.features["pixels/agentview"] = PolicyFeature(
                type=FeatureType.VISUAL, shape=(self.observation_height, self.observation_width, 3)
            )

    @property
    def gym_kwargs(self) -> dict:
        return {
            "obs_type": self.obs_type,
            "render_mode": self.render_mode,
            "observation_height": self.observation_height,
            "observation_width": self.observation_width,
            "visualization_height": self.visualization_height,
            "visualization_width": self.visualization_width,
            "visual_meshes": self.visual_meshes,
            "success_rule": self.success_rule,
            "max_episode_steps": self.episode_length,  # consumed by gym.make (TimeLimit)
            "oracle_keypoints": self.oracle_keypoints,  # consumed by make_toolhit
            "keypoint_source": self.keypoint_source,  # consumed by make_toolhit
        }

    def create_envs(self, n_envs: int, use_async_envs: bool = False) -> dict[str, dict[int, gym.vector.VectorEnv]]:
        """{tool: {setting: VectorEnv of n_envs}}, the paper's Table 1 layout.

        Asynchronous envs are created lazily, one task's workers at a time (LeRobot's own
        `_LazyAsyncVectorEnv`, as for LIBERO and Meta-World): 9 tasks x n_envs MuJoCo workers at once
        would not fit in memory."""
        from lerobot.envs.utils import _LazyAsyncVectorEnv

        is_async = use_async_envs and n_envs > 1
        spaces = None
        out: dict[str, dict[int, gym.vector.VectorEnv]] = {}
        for tool in self.tools:
            out[tool] = {}
            for setting in self.settings:
                fns = [partial(make_toolhit, tool, setting, self.disable_env_checker, **self.gym_kwargs)
                       for _ in range(n_envs)]
                if is_async:
                    vec = _LazyAsyncVectorEnv(fns, *(spaces or (None, None, None)))
                    spaces = (vec.observation_space, vec.action_space, vec.metadata)
                else:
                    vec = gym.vector.SyncVectorEnv(fns, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
                out[tool][setting] = vec
        return out
