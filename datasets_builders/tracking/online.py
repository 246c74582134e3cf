"""FORGE's keypoints from a live camera stream: what a robot (or `--env.keypoint_source=tracked`) feeds the policy.

FORGE's observation needs `observation.keypoints` (7 x 2 pixels: hitting point, target point, 5 tool points),
`observation.keypoints_visible` and `observation.environment_state` (the first frame's hitting and target
points) at every step; outside the simulator nothing measures them. `OnlineKeypoints` produces them the
way forge-convert-real does offline, one frame at a time: on the first frame of an episode, the
annotated hitting and target points (clicked by the operator, as for a recording) and a GrabCut tool
mask give the 5 tool points (farthest-point sampling from the hitting point); every later frame, the
converter's default tracker (`forge_datasets.tracking.DEFAULT_TRACKER`; its online loop, e.g.
`OnlineLocal`, is the offline tracker's loop) moves them and template matching keeps the target. Only the
target's template differs from the offline conversion: from the first frame, where offline uses the
recording's median image.

`ForgeOnlineKeypointsStep` is the same as a LeRobot observation processor step (registered as
`forge_online_keypoints`) for a robot observation pipeline (docs/deploy.md). Nothing here imports the
simulator: a robot's machine needs OpenCV and LeRobot only.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from lerobot_forge.spec import ENV_STATE_DIM, N_KEYPOINTS, OBS_ENV_STATE, OBS_KEYPOINTS, OBS_KEYPOINTS_VISIBLE

from . import DEFAULT_TRACKER, MIN_MASK_PIXELS, grabcut_mask, make_tracker, tool_keypoints


class ToolMaskError(ValueError):
    """The first frame's tool mask is a speck (under MIN_MASK_PIXELS): the clicks did not find the tool."""


class OnlineKeypoints:
    """Per episode: `start(frame0, hit_px, target_px)`, then `step(frame)` for every later frame.
    Frames (H, W, 3) uint8 RGB at the policy's image size; points in those pixels (x right, y down)."""

    def __init__(self, tracker=None):
        """tracker: a `forge_datasets.tracking` tracker (default: the converter's default, `DEFAULT_TRACKER`)"""
        self.tracker = tracker or make_tracker(DEFAULT_TRACKER)
        self._lk = None
        self.environment_state = None

    def start(self, frame0: np.ndarray, hit_px, target_px, tool_mask: np.ndarray | None = None,
              tool_points=None) -> dict:
        """tool_points (N, 2): more clicks on the tool (forge-convert-real's annotation `tool_points`), for
        a tool GrabCut does not find from the hitting point alone; tool_mask: the mask itself. Raises
        ToolMaskError, naming the fix, when the mask is a speck (as forge-convert-real refuses one)."""
        hit, target = np.asarray(hit_px, np.float32), np.asarray(target_px, np.float32)
        h, w = frame0.shape[:2]
        for name, p in (("hit", hit), ("target", target)):
            if p.shape != (2,) or not np.all(np.isfinite(p)) or not (0 <= p[0] < w and 0 <= p[1] < h):
                raise ValueError(f"{name} point {p.tolist()} is not a pixel of the {w}x{h} first frame; annotate it "
                                 "on the image the policy sees (x right, y down)")
        extra = None if tool_points is None or len(tool_points) == 0 else np.asarray(tool_points, np.float32).reshape(-1, 2)
        mask = grabcut_mask(frame0, hit, target, extra_foreground=extra) if tool_mask is None else tool_mask.astype(bool)
        if mask.sum() < MIN_MASK_PIXELS:
            raise ToolMaskError(f"the first frame's tool mask has {int(mask.sum())} pixels (under {MIN_MASK_PIXELS}): "
                                "check the hitting point, or give tool_points (more clicks on the tool) or a tool_mask")
        points = np.vstack([hit, target, tool_keypoints(mask, hit)]).astype(np.float32)
        self._lk = self.tracker.online(frame0, points, mask)
        self.environment_state = np.concatenate([hit, target]).astype(np.float32)
        return self._out(self._lk.points, self._lk.visible)

    def step(self, frame: np.ndarray) -> dict:
        if self._lk is None:
            raise RuntimeError("OnlineKeypoints.step before start(): give the episode's first frame and annotation")
        return self._out(*self._lk.step(frame))

    def _out(self, pts, vis) -> dict:
        return {"keypoints": pts.copy(), "keypoints_visible": vis.copy(), "environment_state": self.environment_state.copy()}


def _register_step():
    from lerobot.configs.types import FeatureType, PipelineFeatureType, PolicyFeature
    from lerobot.processor.pipeline import ObservationProcessorStep, ProcessorStepRegistry

    @ProcessorStepRegistry.register("forge_online_keypoints")
    @dataclass
    class ForgeOnlineKeypointsStep(ObservationProcessorStep):
        """Adds FORGE's keypoint features to a robot observation from its camera image.

        camera: the observation key of the camera image (H, W, 3) uint8 RGB at the policy's image size (resize
        in the camera config, e.g. width/height 128); hit_px / target_px: the operator's first-frame
        annotation, pixels of that image. The first call after construction or `reset()` starts the
        tracker on that frame; every call writes `observation.keypoints` (14,) flat (x0, y0, x1, y1, ...),
        `observation.keypoints_visible` (7,) and `observation.environment_state` (4,)."""

        camera: str = "front"
        hit_px: list[float] = field(default_factory=list)
        target_px: list[float] = field(default_factory=list)
        tool_points: list[list[float]] = field(default_factory=list)  # more clicks on the tool, if GrabCut misses it

        def __post_init__(self):
            self._tracker = OnlineKeypoints()
            self._started = False

        def reset(self) -> None:
            self._started = False

        def observation(self, observation: dict) -> dict:
            if self.camera not in observation:
                raise KeyError(f"forge_online_keypoints: no camera {self.camera!r} in the observation "
                               f"(keys {sorted(observation)}); set camera to the robot's camera name")
            frame = np.asarray(observation[self.camera])
            if frame.ndim == 3 and frame.shape[0] == 3 and frame.shape[-1] != 3:  # CHW tensor -> HWC
                frame = np.moveaxis(frame, 0, -1)
            if frame.dtype != np.uint8:
                frame = np.clip(frame * 255.0 if frame.max() <= 1.0 else frame, 0, 255).astype(np.uint8)
            if not self._started:
                out = self._tracker.start(frame, self.hit_px, self.target_px, tool_points=self.tool_points)
                self._started = True
            else:
                out = self._tracker.step(frame)
            return {**observation, OBS_KEYPOINTS: out["keypoints"].reshape(-1),
                    OBS_KEYPOINTS_VISIBLE: out["keypoints_visible"],
                    OBS_ENV_STATE: out["environment_state"]}

        def get_config(self) -> dict:
            return {"camera": self.camera, "hit_px": list(self.hit_px), "target_px": list(self.target_px),
                    "tool_points": [list(p) for p in self.tool_points]}

        def transform_features(self, features):
            obs = dict(features.get(PipelineFeatureType.OBSERVATION, {}))
            obs[OBS_KEYPOINTS] = PolicyFeature(type=FeatureType.STATE, shape=(2 * N_KEYPOINTS,))
            obs[OBS_KEYPOINTS_VISIBLE] = PolicyFeature(type=FeatureType.STATE, shape=(N_KEYPOINTS,))
            obs[OBS_ENV_STATE] = PolicyFeature(type=FeatureType.ENV, shape=(ENV_STATE_DIM,))
            return {**features, PipelineFeatureType.OBSERVATION: obs}

    return ForgeOnlineKeypointsStep


ForgeOnlineKeypointsStep = _register_step()


def resize_to(frame: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(H, W, 3) -> (size[0], size[1], 3), area interpolation (what a camera at the policy's size gives)."""
    return frame if frame.shape[:2] == tuple(size) else cv2.resize(frame, (size[1], size[0]), interpolation=cv2.INTER_AREA)
