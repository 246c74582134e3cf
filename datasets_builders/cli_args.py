"""Command-line arguments of the dataset commands: `parse_list` (the comma lists of forge-build-sim and
forge-demo) and forge-build-sim's parser and checks (`sim_args`). Light: no simulator, no LeRobot, so
forge-demo and forge-benchmark import it without the builders.
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

from lerobot_forge.spec import SETTINGS, TOOLS

from .dataset_format import BuildError

MAX_SEED_OFFSET = 90_000  # seeds of a tool and setting: 100000 from build_sim.group_seed's base


def parse_list(text: str, valid, kind: str, cast=str) -> list:
    """`text` ('all' or a comma list) -> the items, each in `valid` and given once; BuildError naming --`kind`."""
    if text == "all":
        return list(valid)
    try:
        items = [cast(x.strip()) for x in text.split(",") if x.strip()]
    except ValueError as e:
        raise BuildError(f"--{kind}: could not read {text!r}; give a comma list of {list(valid)} or 'all'") from e
    bad = [x for x in items if x not in valid]
    if bad or not items:
        raise BuildError(f"--{kind}: unknown {bad or text!r}; choose from {list(valid)} or 'all'")
    twice = sorted({x for x in items if items.count(x) > 1}, key=items.index)
    if twice:
        raise BuildError(f"--{kind}: {', '.join(map(str, twice))} given twice; list each once (it would be built twice "
                         "from the same seeds)")
    return items


def sim_parser(description: str, mppi) -> argparse.ArgumentParser:
    """forge-build-sim's parser; `mppi`: the MPPIConfig whose fields are the --mppi-* defaults."""
    p = argparse.ArgumentParser(prog="forge-build-sim", description=description,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tools", default="all", help="'all' or a comma list of tool names")
    p.add_argument("--settings", default="1,2,3", help="comma list of settings (1..3) or 'all'")
    p.add_argument("--episodes", type=int, default=30, help="successful demos per tool and setting")
    p.add_argument("--root", type=Path, required=True, help="dataset folder (must not exist, or be this build's)")
    p.add_argument("--repo-id", required=True, help="USER/NAME of the dataset")
    p.add_argument("--image-size", type=int, default=128, help="agentview image size, pixels")
    p.add_argument("--max-attempts-factor", type=float, default=3.0, help="attempts per demo before giving up")
    p.add_argument("--seed-offset", type=int, default=0,
                   help="start each tool and setting's seeds this far on (e.g. 50000: a held-out evaluation build "
                        "whose episodes no default build holds)")
    p.add_argument("--push-to-hub", action="store_true", help="upload the finished dataset with a dataset card")
    p.add_argument("--private", action="store_true", help="with --push-to-hub: a private repository")
    p.add_argument("--mppi-samples", type=int, default=mppi.samples)
    p.add_argument("--mppi-horizon", type=int, default=mppi.horizon)
    p.add_argument("--mppi-temperature", type=float, default=mppi.temperature)
    p.add_argument("--mppi-noise", type=float, default=mppi.noise)
    p.add_argument("--mppi-threads", type=int, default=mppi.nthread,
                   help="threads for MPPI's batched rollouts (speed only: the demos are the same)")
    p.add_argument("--shards", type=int, default=1,
                   help="plan and write in N shards (blocks of tools) on datatrove, then combine (docs/dataset.md)")
    p.add_argument("--workers", type=int, default=1, help="with --shards: shards run at once (local executor)")
    p.add_argument("--executor", default="local", choices=["local", "slurm"],
                   help="with --shards: datatrove's LocalPipelineExecutor or SlurmPipelineExecutor")
    p.add_argument("--slurm-partition", default=None, help="with --executor slurm: the partition")
    p.add_argument("--slurm-time", default="24:00:00", help="with --executor slurm: each shard's time limit")
    p.add_argument("--verbose", action="store_true", help="the libraries' own logs too (SVT-AV1, torchcodec, datasets)")
    return p


def check_sim_args(args: argparse.Namespace) -> argparse.Namespace:
    """Checks forge-build-sim's arguments (BuildError saying what to change); sets args.tool_list, args.setting_list."""
    args.tool_list = parse_list(args.tools, TOOLS, "tools")
    args.setting_list = parse_list(args.settings, SETTINGS, "settings", cast=int)
    if args.episodes < 1:
        raise BuildError("--episodes must be >= 1")
    if not 16 <= args.image_size <= 2048:
        raise BuildError(f"--image-size {args.image_size}: choose 16..2048 pixels")
    if not (math.isfinite(args.max_attempts_factor) and args.max_attempts_factor >= 1):
        raise BuildError(f"--max-attempts-factor {args.max_attempts_factor}: a finite number >= 1 (attempts per demo)")
    parent = next((d for d in args.root.absolute().parents if d.exists()), None)
    if args.root.exists() and not args.root.is_dir():
        raise BuildError(f"--root {args.root} is a file; choose a folder")
    if parent is None or not os.access(parent, os.W_OK | os.X_OK):
        raise BuildError(f"--root {args.root}: cannot write in {parent}; choose a folder you can write to")
    if "/" not in args.repo_id:
        raise BuildError(f"--repo-id {args.repo_id!r}: use the form USER/NAME")
    if min(args.mppi_samples, args.mppi_horizon) < 1 or args.mppi_temperature <= 0 or args.mppi_noise <= 0:
        raise BuildError("--mppi-samples/--mppi-horizon must be >= 1 and --mppi-temperature/--mppi-noise > 0")
    if not 0 <= args.seed_offset <= MAX_SEED_OFFSET:
        raise BuildError(f"--seed-offset {args.seed_offset}: choose 0..{MAX_SEED_OFFSET} (each tool and setting has "
                         "100000 seeds; the attempts run from the offset on)")
    if args.seed_offset and args.seed_offset < args.max_attempts_factor * args.episodes:
        raise BuildError(f"--seed-offset {args.seed_offset} overlaps the default build's first "
                         f"{int(args.max_attempts_factor * args.episodes)} attempts; choose a larger offset (e.g. 50000)")
    if args.mppi_threads < 1:
        raise BuildError("--mppi-threads must be >= 1")
    if args.shards < 1 or args.workers < 1:
        raise BuildError(f"--shards {args.shards} / --workers {args.workers}: both must be >= 1")
    if args.executor == "slurm" and not args.slurm_partition:
        raise BuildError("--executor slurm needs --slurm-partition (the cluster partition to queue the shards on)")
    return args
