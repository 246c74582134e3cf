"""Hitting points along the tool boundary: how many distinct ones the seeds give, and a picture.

    python benchmarks/hit_points.py      # writes benchmarks/results/hit_points.json, docs/figures/hit_points.png

For every tool x setting: over `--seeds` resets, the number of distinct hitting points (tool frame,
0.1 mm) and of distinct first-frame pixels at 128 x 128 (greedy: a point counts if it is >= 2 px from
every point counted before), and the strike-pitch range. The figure shows each tool (setting 1,
256 px, cropped) with the hitting points of 50 seeds drawn on its first frame, coloured by strike
pitch (blue -60 deg .. red +60 deg).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import imageio.v3 as iio
import numpy as np

from gym_toolhit import SETTINGS, TOOLS, ToolHitEnv
from gym_toolhit.camera import project
from gym_toolhit.hitpoints import MAX_PITCH_DEG, hit_point_local

ROOT = Path(__file__).resolve().parents[1]


def distinct_pixels(px: np.ndarray, min_gap: float = 2.0) -> int:
    kept: list[np.ndarray] = []
    for p in px:
        if all(np.linalg.norm(p - q) >= min_gap for q in kept):
            kept.append(p)
    return len(kept)


def first_frame_pixel(env: ToolHitEnv, index: int) -> np.ndarray:
    d = env.data
    world = d.xpos[env.tool_body] + d.xmat[env.tool_body].reshape(3, 3) @ hit_point_local(env.spec_tool, index)
    return project(env.model, d, env.cam_id, world[None], env.height, env.width)[0][0]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--figure-seeds", type=int, default=50)
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "hit_points.json")
    p.add_argument("--figure", type=Path, default=ROOT / "docs" / "figures" / "hit_points.png")
    args = p.parse_args()
    rows = {}
    for tool in TOOLS:
        for setting in SETTINGS:
            env = ToolHitEnv(tool=tool, setting=setting, obs_type="agent_pos")
            local, px, pitch = [], [], []
            for seed in range(args.seeds):
                obs, info = env.reset(seed=seed)
                local.append(tuple(np.round(info["hit_point_local"], 4)))
                px.append(obs["environment_state"][:2])
                pitch.append(np.rad2deg(info["strike_pitch"]))
            rows[f"{tool}/{setting}"] = {
                "tool": tool, "setting": setting, "seeds": args.seeds, "distinct_points": len(set(local)),
                "distinct_pixels_2px": distinct_pixels(np.array(px)),
                "strike_pitch_deg": [float(min(pitch)), float(max(pitch))],
                "boundary_rows": len(env.hit_table),
            }
            print(f"{tool:8s} S{setting}: {rows[f'{tool}/{setting}']['distinct_points']:2d} distinct points, "
                  f"{rows[f'{tool}/{setting}']['distinct_pixels_2px']:2d} distinct pixels (>= 2 px) over {args.seeds} "
                  f"seeds; pitch {min(pitch):+.0f}..{max(pitch):+.0f} deg")
            env.close()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"max_pitch_deg": MAX_PITCH_DEG, "rows": rows}, indent=1))

    tiles = []
    size = 256
    for tool in TOOLS:
        env = ToolHitEnv(tool=tool, setting=1, observation_height=size, observation_width=size)
        obs, _ = env.reset(seed=0)
        frame = obs["pixels"]["agentview"].copy()
        pts = []
        for seed in range(args.figure_seeds):
            env.reset(seed=seed)
            pts.append((first_frame_pixel(env, env.hit_index), env.hit_pitch))
        env.reset(seed=0)
        ys, xs = np.nonzero(env.tool_mask())
        for (x, y), a in pts:
            t = (np.rad2deg(a) + MAX_PITCH_DEG) / (2 * MAX_PITCH_DEG)
            colour = np.array([255 * t, 40, 255 * (1 - t)], dtype=np.uint8)
            xi, yi = int(x), int(y)
            frame[max(yi - 2, 0): yi + 3, max(xi - 2, 0): xi + 3] = 255
            frame[max(yi - 1, 0): yi + 2, max(xi - 1, 0): xi + 2] = colour
        # a square around the whole tool, scaled to 256 x 256
        half = int(max(np.ptp(xs), np.ptp(ys)) / 2) + 12
        cx, cy = int((xs.min() + xs.max()) / 2), int((ys.min() + ys.max()) / 2)
        x0, y0 = np.clip(cx - half, 0, size - 2 * half), np.clip(cy - half, 0, size - 2 * half)
        tile = frame[y0: y0 + 2 * half, x0: x0 + 2 * half]
        tiles.append(cv2.resize(tile, (256, 256), interpolation=cv2.INTER_NEAREST))
        env.close()
    gap = np.full((256, 6, 3), 255, dtype=np.uint8)
    row = np.concatenate([t for pair in zip(tiles, [gap] * len(tiles), strict=True) for t in pair][:-1], axis=1)
    args.figure.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(args.figure, row)
    print(f"wrote {args.out} and {args.figure} ({', '.join(TOOLS)}, setting 1, {args.figure_seeds} seeds each)")


if __name__ == "__main__":
    main()
