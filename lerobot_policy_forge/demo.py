"""forge-demo: the README's main job on a small embedded default.

The pipeline so far, on a small embedded default:
1. build ToolHit-v0 for every tool and setting, run the scripted striker from a few seeds, save a
   short video per tool and print the success table;
2. generate a few MPPI demonstrations of two tools with forge-build-sim into a local
   LeRobotDataset (resumable: a rerun reuses what is there) and print the per-tool MPPI success.

    forge-demo [--seeds 2] [--out outputs/demo] [--size 128] [--mppi-tools hammer,book] [--mppi-episodes 2]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import imageio.v2 as imageio
import numpy as np
from tqdm import tqdm

from gym_toolhit import SETTINGS, TOOLS, ToolHitEnv
from gym_toolhit.scripted import run_strike


def draw_keypoints(frame: np.ndarray, keypoints: np.ndarray, visible: np.ndarray) -> np.ndarray:
    """Hitting point blue, target point red, tool keypoints green (3x3 px dots)."""
    out = frame.copy()
    colours = [(30, 60, 255), (255, 40, 40)] + [(40, 220, 60)] * 5
    h, w = out.shape[:2]
    for (x, y), v, c in zip(keypoints, visible, colours, strict=True):
        if v:
            xi, yi = int(x), int(y)
            out[max(0, yi - 1) : min(h, yi + 2), max(0, xi - 1) : min(w, xi + 2)] = c
    return out


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=2, help="scripted strikes per tool and setting")
    p.add_argument("--out", type=Path, default=Path("outputs/demo"), help="where the videos go")
    p.add_argument("--size", type=int, default=128, help="agentview image size, pixels")
    p.add_argument("--mppi-tools", default="hammer,book", help="tools for the MPPI dataset step")
    p.add_argument("--mppi-episodes", type=int, default=2, help="MPPI demos per tool (setting 1)")
    args = p.parse_args(argv)
    if args.seeds < 1:
        p.error("--seeds must be >= 1")
    from forge_datasets.build_sim import BuildError, SimBuilder, _parse_list

    try:
        mppi_tools = _parse_list(args.mppi_tools, TOOLS, "mppi-tools")
    except BuildError as e:
        p.error(str(e))
    args.out.mkdir(parents=True, exist_ok=True)

    table: dict[str, list[float]] = {}
    start = time.time()
    for tool in tqdm(TOOLS, desc="tools"):
        table[tool] = []
        video = []
        for setting in SETTINGS:
            env = ToolHitEnv(tool=tool, setting=setting, observation_height=args.size, observation_width=args.size)
            wins = 0
            for seed in range(args.seeds):
                obs, _ = env.reset(seed=seed)
                frames = [draw_keypoints(obs["pixels"]["agentview"], obs["keypoints"], obs["keypoints_visible"])]
                info = run_strike(env)
                wins += int(info["is_success"])
                if seed == 0:
                    video += frames + info["frames"]
            table[tool].append(wins / args.seeds)
            env.close()
        path = args.out / f"strike_{tool}.mp4"
        imageio.mimsave(path, video, fps=20, codec="libx264")

    print(f"\nScripted strike success ({args.seeds} seeds per cell, {time.time() - start:.0f} s), videos in {args.out}/")
    print(f"{'tool':<10}" + "".join(f"  S0{s}" for s in SETTINGS) + "   avg")
    for tool, row in table.items():
        print(f"{tool:<10}" + "".join(f"  {v:.2f}" for v in row) + f"  {np.mean(row):.2f}")
    print(f"{'overall':<10}" + " " * (6 * len(SETTINGS)) + f"  {np.mean(list(table.values())):.2f}")

    root = args.out / "toolhit_mini"
    builder = SimBuilder(mppi_tools, [1], args.mppi_episodes, root, "local/toolhit_mini", image_size=64)
    if builder.check_outputs():
        print(f"\n{root} is already complete (delete it and {builder.work} to rebuild)")
    else:
        stats = builder.plan()
        builder.assemble()
        print("\nMPPI demonstrations (setting 1): kept / attempts")
        for (tool, _), st in stats.items():
            print(f"{tool:<10}  {st['kept']}/{st['attempts']} = {st['success_rate']:.0%}, "
                  f"{st['seconds'] / max(st['kept'], 1):.1f} s per demo")
    print(f"LeRobotDataset: LeRobotDataset('local/toolhit_mini', root='{root}')")


if __name__ == "__main__":
    main()
