"""forge-build-sim --shards N: the same build, planned and written in N shards on datatrove, then combined.

    forge-build-sim --tools all --settings 1,2,3 --episodes 30 --root data/toolhit --repo-id USER/toolhit \\
        --shards 7 --workers 2 --mppi-threads 1                      # LocalPipelineExecutor on this machine
    ... --shards 7 --executor slurm --slurm-partition cpu             # SlurmPipelineExecutor: one job per shard

A shard is a contiguous block of tools of the serial order (each with all its settings): shard k plans
and writes its tools' episodes with the serial builder into DIR.shards/shard_k (its own resumable
`.build` of MPPI attempts beside it; the seeds are the serial build's, `group_seed`). The builder is an
argument (`SimBuilder.shard` makes each shard's): this module never imports build_sim, whose `main`
dispatches here for `--shards`. datatrove runs the shards (LeRobot's own engine for porting large
datasets: `LocalPipelineExecutor` here, `SlurmPipelineExecutor` on a cluster) and records finished ones
in DIR.shards/logs, so a rerun after a kill redoes only the unfinished shards, and those from their last
kept attempt. Then LeRobot's `aggregate_datasets` joins the shards in order into DIR, and the serial
builder's own finish step writes FORGE's meta files (`toolhit_episodes.jsonl`, `toolhit_splits.json`)
and the DIR_seen / DIR_unseen splits: the result equals the serial build episode for episode
(tests/datasets_builders/test_sharded.py). Shards that overlap (a tool in two of them, a seed twice)
are refused.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from .dataset_format import BuildError, write_json_atomic


def shard_tools(tools: list[str], shards: int) -> list[list[str]]:
    """Contiguous blocks of `tools` (the serial order), as even as possible; at most one shard per tool."""
    n = max(1, min(shards, len(tools)))
    size, extra = divmod(len(tools), n)
    out, start = [], 0
    for k in range(n):
        end = start + size + (k < extra)
        out.append(list(tools[start:end]))
        start = end
    return out


def shard_root(root: Path, k: int) -> Path:
    return Path(root).with_name(Path(root).name + ".shards") / f"shard_{k:03d}"


def build_shard(builder, shards: int, k: int, verbose: bool = False) -> Path:
    """Plans and writes shard k of `builder`'s build: `builder.shard(tools, root)`, the serial builder on the
    shard's tools into its own folder, without split datasets (this module never imports the builder)."""
    from .quiet import quiet

    quiet(verbose)
    b = builder.shard(shard_tools(builder.tools, shards)[k], shard_root(builder.root, k))
    if not b.check_outputs():
        b.plan()
        b.assemble()
    return b.root


def _datatrove_step(builder, shards: int, verbose: bool):
    from datatrove.pipeline.base import PipelineStep

    class BuildShard(PipelineStep):
        """One datatrove task = one shard of forge-build-sim (rank = shard index)."""

        name = "forge-build-sim shard"
        type = "ToolHit"

        def run(self, data=None, rank: int = 0, world_size: int = 1):
            build_shard(builder, shards, rank, verbose)
            yield from data or []

    return BuildShard()


def run_shards(builder, shards: int, executor: str = "local", workers: int = 1, slurm: dict | None = None,
               verbose: bool = False) -> list[Path]:
    """Runs every shard of `builder`'s build on datatrove (each task a shard; finished tasks are skipped on a rerun)."""
    try:
        import datatrove  # noqa: F401
    except ImportError:
        raise BuildError("--shards needs datatrove: pip install 'lerobot_policy_forge[scale]' (or pip install "
                         "datatrove)") from None
    n = len(shard_tools(builder.tools, shards))
    if not verbose:  # datatrove logs every task's pipeline and stats through loguru: warnings only
        import sys

        from loguru import logger

        logger.remove()
        logger.add(sys.stderr, level="WARNING")
    logs = Path(builder.root).with_name(Path(builder.root).name + ".shards") / "logs"
    step = _datatrove_step(builder, shards, verbose)
    if executor == "local":
        from datatrove.executor import LocalPipelineExecutor

        ex = LocalPipelineExecutor(pipeline=[step], tasks=n, workers=workers, logging_dir=str(logs),
                                   start_method="spawn")
    elif executor == "slurm":
        from datatrove.executor import SlurmPipelineExecutor

        ex = SlurmPipelineExecutor(pipeline=[step], tasks=n, logging_dir=str(logs), job_name="forge-build-sim",
                                   **(slurm or {}))
    else:
        raise BuildError(f"--executor {executor!r}: choose local or slurm")
    ex.run()
    roots = [shard_root(builder.root, k) for k in range(n)]
    unfinished = [str(r) for r in roots if not (r / "meta" / "info.json").exists()]
    if unfinished:
        raise BuildError(f"shards {unfinished} did not finish (see {logs}); rerun the same command to continue them")
    return roots


def combine(shards: list[Path], builder) -> None:
    """Joins finished shards, in order, into builder.root with LeRobot's aggregate_datasets and the serial
    builder's finish step (FORGE's meta files and the split datasets). Overlapping shards are refused."""
    from lerobot.datasets.aggregate import aggregate_datasets

    from .quiet import progress_bars_off

    tables, seen_groups, seen_seeds = [], {}, {}
    for k, s in enumerate(shards):
        rows = [json.loads(x) for x in (Path(s) / "meta" / "toolhit_episodes.jsonl").read_text().splitlines() if x]
        for g in sorted({(r["tool"], r["setting"]) for r in rows}):
            if g in seen_groups:
                raise BuildError(f"shards {shards[seen_groups[g]]} and {s} both hold {g[0]} setting {g[1]}: "
                                 "overlapping shards; combine each tool and setting from one shard only")
            seen_groups[g] = k
        for r in rows:
            if r["seed"] in seen_seeds:
                raise BuildError(f"seed {r['seed']} appears twice ({shards[seen_seeds[r['seed']]]}, {s}): "
                                 "overlapping shards")
            seen_seeds[r["seed"]] = k
        tables.append(rows)
    infos = [json.loads((Path(s) / "meta" / "info.json").read_text()) for s in shards]
    if any(i["features"] != infos[0]["features"] or i["fps"] != infos[0]["fps"] for i in infos):
        raise BuildError("the shards have different features or fps (another --image-size?); rebuild them alike")
    builder.clear_stale()
    builder.work.mkdir(parents=True, exist_ok=True)
    mp = builder.work / "manifest.json"
    write_json_atomic(mp, {**builder.manifest, "complete": False, "shards": [str(s) for s in shards]})
    with progress_bars_off():
        aggregate_datasets([builder.repo_id] * len(shards), builder.repo_id, roots=[Path(s) for s in shards],
                           aggr_root=builder.tmp)
    episodes_meta, ranges = [], {}
    for rows in tables:
        for r in rows:
            if r["tool"] not in ranges:
                ranges[r["tool"]] = [len(episodes_meta), len(episodes_meta)]
            episodes_meta.append(r | {"episode_index": len(episodes_meta)})
            ranges[r["tool"]][1] = len(episodes_meta)
    builder.finish(episodes_meta, ranges)


def build_sharded(builder, shards: int, executor: str = "local", workers: int = 1, slurm: dict | None = None,
                  verbose: bool = False, keep_shards: bool = False) -> None:
    """The whole sharded build of `builder` (a build_sim.SimBuilder, or anything with its tools, root, work, tmp,
    repo_id, manifest, shard(), clear_stale() and finish()): shards on datatrove, then combine."""
    roots = run_shards(builder, shards, executor, workers, slurm, verbose)
    combine(roots, builder)
    if not keep_shards:
        shutil.rmtree(Path(builder.root).with_name(Path(builder.root).name + ".shards"))
