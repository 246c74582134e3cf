"""forge-demo: the README's main job on a small embedded default.

The whole pipeline on a small embedded default, in minutes on a CPU:
1. build ToolHit-v0 for every tool and setting, run the scripted striker from a few seeds, save a
   short video per tool and print the success table;
2. generate a few MPPI demonstrations of two seen tools with forge-build-sim into a local
   LeRobotDataset (resumable: a rerun reuses what is there) and print the per-tool MPPI success;
3. train FORGE's stage 1 (System 2) and stage 2 (System 1) briefly with lerobot-train;
4. evaluate on an unseen tool with lerobot-eval, print its success table, and write the
   keypoint-plan video with forge-visualize;
5. write two scripted episodes as a lab records them (MP4 + npz episode folders, first-frame
   annotations), add FORGE's keypoints with forge-convert-real, and print the tracked keypoints'
   error against the simulator's ground truth.

    forge-demo [--seeds 2] [--out outputs/demo] [--mppi-tools hammer,tobject] [--mppi-episodes 3]
               [--train-steps 200] [--eval-tool scoop] [--eval-episodes 2]
"""

from __future__ import annotations

import argparse
import shutil
import time
from pathlib import Path

import imageio.v2 as imageio
import numpy as np
from tqdm import tqdm

from gym_toolhit import SETTINGS, TOOLS, ToolHitEnv
from gym_toolhit.scripted import run_strike
from lerobot_forge.spec import OBS_KEYPOINTS

from .visualize import quiet_video_encoder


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
    p.add_argument("--mppi-tools", default="hammer,tobject", help="tools for the MPPI dataset step")
    p.add_argument("--mppi-episodes", type=int, default=3, help="MPPI demos per tool (setting 1)")
    p.add_argument("--train-steps", type=int, default=200, help="lerobot-train steps per stage")
    p.add_argument("--eval-tool", default="scoop", help="unseen tool for lerobot-eval")
    p.add_argument("--eval-episodes", type=int, default=2, help="lerobot-eval episodes (setting 1)")
    p.add_argument("--verbose", action="store_true", help="the libraries' own logs too (the CLIs' logs are files)")
    args = p.parse_args(argv)
    from forge_datasets.quiet import quiet

    quiet(args.verbose)
    if args.seeds < 1:
        p.error("--seeds must be >= 1")
    from forge_datasets.build_sim import BuildError, SimBuilder
    from forge_datasets.cli_args import parse_list

    try:
        mppi_tools = parse_list(args.mppi_tools, TOOLS, "mppi-tools")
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
        quiet_video_encoder()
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
    train_and_evaluate(args, root)
    convert_recordings(args.out, args.size)


def _run(cmd: list[str], log: Path) -> None:
    """A LeRobot CLI as a subprocess, its output to a log file; a failure names the log."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    with open(log, "w") as f:
        rc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, env=env).returncode
    if rc != 0:
        sys.exit(f"{Path(cmd[0]).name} failed (exit {rc}); see {log}")


def train_and_evaluate(args, root: Path) -> None:
    import json
    import shutil
    import sys

    from lerobot_forge.presets import train_flags

    from .visualize import run as visualize

    bin_dir = Path(sys.executable).parent
    runs = args.out / "runs"
    if runs.exists():
        shutil.rmtree(runs)  # training outputs are recreated on every demo run
    runs.mkdir(parents=True)
    from forge_datasets.dataset_format import split_root

    data = {"keypoints": ["--dataset.repo_id=local/toolhit_mini", f"--dataset.root={root}"],  # all tools
            "actions": ["--dataset.repo_id=local/toolhit_mini_seen", f"--dataset.root={split_root(root, 'seen')}"]}
    common = ["--policy.type=forge",
              "--policy.device=cpu", "--policy.push_to_hub=false", "--num_workers=0", "--wandb.enable=false",
              *[f for f in train_flags("cpu", "keypoints") if not f.startswith(("--steps", "--batch_size"))],
              f"--steps={args.train_steps}", "--batch_size=16", f"--save_freq={args.train_steps}",
              f"--log_freq={max(1, args.train_steps // 4)}"]
    for stage, extra in (("keypoints", []),
                         ("actions", [f"--policy.keypoint_model_path={runs / 'keypoints/checkpoints/last/pretrained_model'}"])):
        t = time.time()
        print(f"\nlerobot-train --policy.type=forge --policy.stage={stage} ({args.train_steps} steps) ...", flush=True)
        _run([str(bin_dir / "lerobot-train"), *data[stage], *common, f"--policy.stage={stage}", *extra,
              f"--output_dir={runs / stage}"], runs / f"train_{stage}.log")
        print(f"  done in {time.time() - t:.0f} s, log {runs / f'train_{stage}.log'}")
    model = runs / "actions" / "checkpoints" / "last" / "pretrained_model"
    print(f"\nlerobot-eval on the unseen {args.eval_tool} ...", flush=True)
    _run([str(bin_dir / "lerobot-eval"), f"--policy.path={model}", "--policy.device=cpu", "--env.type=toolhit",
          f"--env.tools=[{args.eval_tool}]", "--env.settings=[1]", "--env.observation_height=64",
          "--env.observation_width=64", f"--eval.n_episodes={args.eval_episodes}", "--eval.batch_size=1",
          f"--output_dir={runs / 'eval'}"], runs / "eval.log")
    info = json.loads((runs / "eval" / "eval_info.json").read_text())
    print(f"{'tool':<10}{'setting':>8}{'success':>9}")
    for task in info["per_task"]:
        succ = task["metrics"]["successes"]
        print(f"{task['task_group']:<10}{task['task_id']:>8}{sum(succ) / len(succ):>9.2f}")
    print(f"(a {args.train_steps}-step policy: this shows the pipeline runs, not what FORGE reaches; see docs/policy.md)")
    res = visualize(model, args.eval_tool, 1, 0, args.out / f"keypoint_plan_{args.eval_tool}.mp4", max_steps=100)
    print(f"keypoint-plan video: {res['video']}")


def convert_recordings(out: Path, size: int) -> None:
    """Step 5: forge-convert-real on recordings rendered from ToolHit, scored against the simulator."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from forge_datasets.convert_real import main as convert
    from forge_datasets.export_sim import export, record_episodes, tracking_errors

    episodes = record_episodes(["hammer", "book"], [1], 1, size)  # deterministic: the same on a rerun
    recordings, root = out / "recordings", out / "recordings_forge"
    annotations = recordings.with_name(recordings.name + ".annotations.json")
    if not annotations.exists():
        shutil.rmtree(recordings, ignore_errors=True)
        export("folder", recordings, episodes, tool_clicks=1)
    print("\nforge-convert-real on recorded-style episodes (MP4 + npz, first-frame annotations) ...", flush=True)
    convert(["--input", str(recordings), "--format", "folder", "--annotations", str(annotations),
             "--root", str(root), "--repo-id", "local/recordings_forge"])
    ds = LeRobotDataset("local/recordings_forge", root=root)
    kps = np.stack([np.asarray(k) for k in ds.hf_dataset[OBS_KEYPOINTS]]).reshape(-1, 7, 2)  # stored flat
    ep_index = np.asarray(ds.hf_dataset["episode_index"]).ravel()
    for i, e in enumerate(sorted(episodes, key=lambda e: e.name)):  # folders are read in name order
        errors, _ = tracking_errors(e, kps[ep_index == i])
        print(f"  {e.name}: keypoints vs simulator ground truth: mean {errors.mean():.2f} px, "
              f"p95 {np.percentile(errors, 95):.2f} px ({size} px image)")


if __name__ == "__main__":
    main()
