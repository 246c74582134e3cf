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

COLOURS = [(30, 60, 255), (255, 40, 40)] + [(40, 220, 60)] * 5  # RGB: hitting point, target, tool points


def quiet_video_encoder() -> None:
    """libx264 prints its statistics through PyAV's log; keep only errors."""
    import av.logging

    av.logging.set_level(av.logging.ERROR)


def draw(frame: np.ndarray, keypoints: np.ndarray, plan: np.ndarray | None, path: list, scale: int = 4) -> np.ndarray:
    img = cv2.resize(frame, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    s = lambda p: (int(round(p[0] * scale)), int(round(p[1] * scale)))  # noqa: E731  (pixel -> upscaled pixel)
    if plan is not None:
        for k in range(plan.shape[1]):
            pts = [keypoints[k]] + list(plan[:, k])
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
        frames.append(draw(obs["pixels"]["agentview"], obs["keypoints"], plan, path))
        obs, _, terminated, truncated, info = env.step(action[0].numpy())
        if terminated or truncated:
            break
    frames.append(draw(obs["pixels"]["agentview"], obs["keypoints"], plan, path))
    out.parent.mkdir(parents=True, exist_ok=True)
    quiet_video_encoder()
    imageio.mimsave(out, frames, fps=env.metadata["render_fps"], codec="libx264")
    env.close()
    return {"success": bool(info.get("is_success")), "steps": len(frames) - 1, "video": str(out)}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="forge-visualize", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy-path", type=Path, required=True, help="a forge pretrained_model folder (stage 2)")
    p.add_argument("--tool", default="scoop")
    p.add_argument("--setting", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--out", type=Path, default=Path("outputs/keypoint_plan.mp4"))
    args = p.parse_args(argv)
    if not (args.policy_path / "config.json").exists():
        p.error(f"--policy-path {args.policy_path} has no config.json: give a checkpoints/.../pretrained_model folder")
    res = run(args.policy_path, args.tool, args.setting, args.seed, args.out, args.steps)
    print(f"{args.tool} setting {args.setting} seed {args.seed}: success={res['success']} after {res['steps']} steps; "
          f"video {res['video']}")


if __name__ == "__main__":
    main()
