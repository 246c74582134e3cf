"""The figures in docs/ (README's head too), each from a command, nothing drawn by hand:

    python -m lerobot_policy_forge.apps.figures gallery --out docs/figures/tools.png
    python -m lerobot_policy_forge.apps.figures loss --logs RUN/logs/stage1.log RUN/logs/forge.log \\
        --labels "stage 1 (System 2)" "stage 2 (System 1)" --out docs/figures/loss.png
    python -m lerobot_policy_forge.benchmark.report        # docs/figures/benchmark.png, the success chart

`gallery`: the 7 tools in ToolHit-v0 as the camera sees them (env.render(), 256 px), each with its strikable
boundary (every row of `hitpoints.boundary_table`, where an episode's hitting point is drawn from) in light
red, the episode's designated hitting point (blue ring) and the target (red ring).
`loss`: the training loss of lerobot-train runs, read from their own log lines (`step:N ... loss:X`).
OpenCV draws both (no plotting library among the dependencies).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

from ..benchmark.plots import FONT, loss_plot


def tool_tile(tool: str, size: int = 256, seed: int = 0) -> np.ndarray:
    """RGB (size, size, 3): `tool` at reset, its strikable boundary, hitting point and target drawn."""
    from gym_toolhit import ToolHitEnv
    from gym_toolhit.camera import project
    from gym_toolhit.hitpoints import boundary_table, hit_point_local

    env = ToolHitEnv(tool=tool, setting=1, visualization_height=size, visualization_width=size)
    env.reset(seed=seed)
    frame = env.render()
    d = env.data
    pos, rot = d.xpos[env.tool_body], d.xmat[env.tool_body].reshape(3, 3)
    rows = len(boundary_table(env.spec_tool))
    world = np.stack([pos + rot @ hit_point_local(env.spec_tool, i) for i in range(rows)])
    px, depth = project(env.model, d, env.cam_id, world, size, size)
    overlay = frame.copy()
    for p in px[depth > 0]:
        cv2.circle(overlay, (int(round(p[0])), int(round(p[1]))), 2, (255, 150, 150), -1, cv2.LINE_AA)
    frame = cv2.addWeighted(overlay, 0.8, frame, 0.2, 0)
    # the designated point and target on top again (render() drew them under the boundary dots)
    from gym_toolhit import keypoints as kp
    from gym_toolhit.overlay import draw_overlay

    hit_target, _ = project(env.model, d, env.cam_id, kp.keypoints_world(env)[:2], size, size)
    frame = draw_overlay(frame, hit=hit_target[0], target=hit_target[1])
    env.close()
    cv2.putText(frame, tool, (8, 22), FONT, 0.7, (255, 255, 255), 3, cv2.LINE_AA)
    cv2.putText(frame, tool, (8, 22), FONT, 0.7, (20, 20, 20), 1, cv2.LINE_AA)
    return frame


def gallery(out: Path, size: int = 256) -> Path:
    from gym_toolhit import TOOLS

    tiles = [tool_tile(t, size) for t in TOOLS]
    tiles.append(np.full_like(tiles[0], 255))  # 2 rows of 4
    grid = np.vstack([np.hstack(tiles[:4]), np.hstack(tiles[4:])])
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), grid[..., ::-1])
    return out


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m lerobot_policy_forge.apps.figures", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="figure", required=True)
    g = sub.add_parser("gallery", help="the 7 tools with their hitting regions")
    g.add_argument("--out", type=Path, default=Path("docs/figures/tools.png"))
    g.add_argument("--size", type=int, default=256)
    lo = sub.add_parser("loss", help="training-loss curves from lerobot-train logs")
    lo.add_argument("--logs", type=Path, nargs="+", required=True)
    lo.add_argument("--labels", nargs="+", default=None)
    lo.add_argument("--out", type=Path, default=Path("docs/figures/loss.png"))
    args = p.parse_args(argv)
    if args.figure == "gallery":
        print(f"wrote {gallery(args.out, args.size)}")
        return
    labels = args.labels or [f.stem for f in args.logs]
    if len(labels) != len(args.logs):
        p.error(f"--labels: {len(labels)} labels for {len(args.logs)} --logs")
    missing = [str(f) for f in args.logs if not f.is_file()]
    if missing:
        p.error(f"--logs: no such file {missing}")
    try:
        print(f"wrote {loss_plot(args.logs, labels, args.out)}")
    except ValueError as e:
        sys.exit(f"error: {e}")


if __name__ == "__main__":
    main()
