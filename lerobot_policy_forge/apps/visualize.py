"""forge-visualize: run a `forge` policy in ToolHit-v0 and write an MP4 of its keypoint plans.

    forge-visualize --policy-path outputs/train/stage2/checkpoints/last/pretrained_model \\
        --tool scoop --setting 1 --seed 0 --out outputs/plan_scoop.mp4

Each frame (upscaled 4x) shows the current keypoints (hitting point blue, target red, tool points
green), System 2's latest predicted trajectories for them (thin lines, fading towards the horizon),
and the path the hitting point actually took (yellow). Observations go through the policy's own
saved processors, as in lerobot-eval.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import imageio.v2 as imageio
import numpy as np
import torch

from gym_toolhit.overlay import COLOURS  # (RGB: hitting point, target, tool points; env.render's too)


def quiet_video_encoder() -> None:
    """libx264 prints its statistics through PyAV's log; keep only errors."""
    import av.logging

    av.logging.set_level(av.logging.ERROR)


def draw(frame: np.ndarray, keypoints: np.ndarray, plan: np.ndarray | None, path: list, scale: int = 4,
         tracked: list[int] | None = None) -> np.ndarray:
    """`plan` (H, len(tracked), 2): the predicted tracks of keypoints[tracked] (all 7 by default; the
    5 tool points for the atm variant)."""
    img = cv2.resize(frame, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    s = lambda p: (int(round(p[0] * scale)), int(round(p[1] * scale)))  # noqa: E731  (pixel -> upscaled pixel)
    if plan is not None:
        tracked = tracked if tracked is not None else list(range(plan.shape[1]))
        for j, k in enumerate(tracked):
            pts = [keypoints[k]] + list(plan[:, j])
            for h in range(len(pts) - 1):
                fade = 1.0 - 0.8 * h / len(pts)
                colour = tuple(int(c * fade + 255 * (1 - fade)) for c in COLOURS[k])
                cv2.line(img, s(pts[h]), s(pts[h + 1]), colour, 1, cv2.LINE_AA)
    for a, b in zip(path[:-1], path[1:], strict=False):
        cv2.line(img, s(a), s(b), (255, 220, 0), 2, cv2.LINE_AA)
    for k, p in enumerate(keypoints):
        cv2.circle(img, s(p), 4 if k < 2 else 3, COLOURS[k], -1, cv2.LINE_AA)
    return img


def run(policy_path: Path, tool: str, setting: int, seed: int, out: Path, max_steps: int = 200) -> dict:
    from lerobot.envs.utils import preprocess_observation
    from lerobot.policies.factory import make_pre_post_processors

    from gym_toolhit import ToolHitEnv
    from lerobot_forge.modeling_forge import ForgePolicy

    policy = ForgePolicy.from_pretrained(policy_path)
    policy.eval()
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(policy_path))
    h, w = policy.config.image_size
    tracked = policy.config.track_indices
    env = ToolHitEnv(tool=tool, setting=setting, observation_height=h, observation_width=w)
    obs, info = env.reset(seed=seed)
    policy.reset()
    frames, path, plan = [], [], None
    torch.manual_seed(seed)
    for _ in range(max_steps):
        path.append(obs["keypoints"][0].copy())
        batched = {k: ({c: im[None] for c, im in v.items()} if isinstance(v, dict) else v[None]) for k, v in obs.items()}
        batch = pre(preprocess_observation(batched))  # as one env of lerobot-eval's vector env
        new_chunk = len(policy._action_queue) == 0
        action = post(policy.select_action(batch))
        if new_chunk and policy.last_keypoint_plan is not None:
            plan = policy.last_keypoint_plan[0].cpu().numpy()
        frames.append(draw(obs["pixels"]["agentview"], obs["keypoints"], plan, path, tracked=tracked))
        obs, _, terminated, truncated, info = env.step(action[0].numpy())
        if terminated or truncated:
            break
    frames.append(draw(obs["pixels"]["agentview"], obs["keypoints"], plan, path, tracked=tracked))
    out.parent.mkdir(parents=True, exist_ok=True)
    quiet_video_encoder()
    imageio.mimsave(out, frames, fps=env.metadata["render_fps"], codec="libx264")
    env.close()
    return {"success": bool(info.get("is_success")), "steps": len(frames) - 1, "video": str(out)}


def check_args(p: argparse.ArgumentParser, args) -> None:
    """Every bad input is one line naming the flag, before anything is loaded or written."""
    import json
    import os

    from gym_toolhit import SETTINGS, TOOLS

    cfg_file = args.policy_path / "config.json"
    if not cfg_file.exists():
        p.error(f"--policy-path {args.policy_path} has no config.json: give a checkpoints/.../pretrained_model folder")
    try:
        cfg = json.loads(cfg_file.read_text())
    except json.JSONDecodeError:
        p.error(f"--policy-path {args.policy_path}: config.json is not JSON; is the checkpoint complete?")
    if cfg.get("type") != "forge":
        p.error(f"--policy-path {args.policy_path} is a {cfg.get('type')!r} policy; forge-visualize draws the keypoint "
                "plans of a forge policy")
    if cfg.get("stage") != "actions":
        p.error(f"--policy-path {args.policy_path} is a stage-1 (keypoints) forge model; give the stage-2 (actions) "
                "checkpoint, which acts")
    if not (args.policy_path / "policy_preprocessor.json").exists():
        p.error(f"--policy-path {args.policy_path} has no policy_preprocessor.json: give a lerobot-train checkpoint "
                "folder (checkpoints/.../pretrained_model), which holds the policy's processors")
    if args.tool not in TOOLS:
        p.error(f"--tool {args.tool!r}: choose from {', '.join(TOOLS)}")
    if args.setting not in SETTINGS:
        p.error(f"--setting {args.setting}: choose from {', '.join(map(str, SETTINGS))}")
    if args.steps < 1:
        p.error(f"--steps must be >= 1, got {args.steps}")
    if args.out.suffix.lower() != ".mp4":
        p.error(f"--out {args.out}: the video is an MP4; name it ....mp4")
    parent = next((d for d in [args.out.parent, *args.out.parent.parents] if d.exists()), Path("."))
    if args.out.is_dir() or not parent.is_dir() or not os.access(parent, os.W_OK):
        p.error(f"--out {args.out}: cannot write there ({parent} is not a writable folder); choose another path")


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="forge-visualize", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy-path", type=Path, required=True, help="a forge pretrained_model folder (stage 2)")
    p.add_argument("--tool", default="scoop")
    p.add_argument("--setting", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--out", type=Path, default=Path("outputs/keypoint_plan.mp4"))
    p.add_argument("--verbose", action="store_true", help="the libraries' own logs too")
    args = p.parse_args(argv)
    from forge_datasets.quiet import quiet

    quiet(args.verbose)
    check_args(p, args)
    res = run(args.policy_path, args.tool, args.setting, args.seed, args.out, args.steps)
    print(f"{args.tool} setting {args.setting} seed {args.seed}: success={res['success']} after {res['steps']} steps; "
          f"video {res['video']}")


if __name__ == "__main__":
    main()
