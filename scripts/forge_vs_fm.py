"""FORGE against the FM baseline on ToolHit's unseen tools, through LeRobot's own CLIs. Resumable.

    .venv/bin/python scripts/forge_vs_fm.py --data outputs/toolhit --out outputs/forge_vs_fm --steps 1000

Runs, each in its own LeRobot output_dir under --out, with the CPU preset (lerobot_forge/presets.py):
  stage1   lerobot-train --policy.type=forge --policy.stage=keypoints on DATA (all 7 tools, action-free use)
  forge    lerobot-train --policy.stage=actions on DATA_seen (the 4 seen tools, their own statistics),
           System 2 = stage1, frozen
  fm       lerobot-train --policy.variant=fm --policy.stage=actions on DATA_seen: image, state and the
           initial hitting and target points (observation.environment_state), no System 2
The action policies get the same budget (--steps, --batch-size); FORGE's System 2 is trained for
--steps on the action-free data besides, as the paper's stage 1. Then lerobot-eval for forge and fm
on scoop, shoe, book x settings 1-3 x --episodes rollouts (seeds from 1000: disjoint from the
build's), and a table with 95 % Wilson intervals (printed, and written to --results).

A finished run is skipped; a killed one continues from its last checkpoint (`--resume=true`,
checkpoints every --save-freq steps); a finished evaluation is read back. Rerunning a finished
comparison only prints the table.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
BIN = Path(sys.executable).parent
UNSEEN = ("scoop", "shoe", "book")


def train_flags_cpu(stage: str) -> list[str]:
    from lerobot_forge.presets import train_flags

    return [f for f in train_flags("cpu", stage) if not f.startswith(("--steps", "--policy.scheduler_decay_steps",
                                                                        "--batch_size"))]


def last_step(run: Path) -> int:
    f = run / "checkpoints" / "last" / "training_state" / "training_step.json"
    return json.loads(f.read_text())["step"] if f.exists() else 0


def train(name: str, run: Path, args, flags: list[str]) -> None:
    done = last_step(run)
    log = args.out / f"{name}.log"
    if done >= args.steps:
        print(f"{name}: finished ({done} steps)")
        return
    if done > 0:
        print(f"{name}: resuming at step {done} -> {log}", flush=True)
        cmd = [str(BIN / "lerobot-train"),
               f"--config_path={run / 'checkpoints' / 'last' / 'pretrained_model' / 'train_config.json'}", "--resume=true"]
    else:
        if run.exists():
            shutil.rmtree(run)  # killed before its first checkpoint: nothing to keep
        print(f"{name}: training {args.steps} steps -> {log}", flush=True)
        cmd = [str(BIN / "lerobot-train"), *flags, f"--steps={args.steps}", f"--policy.scheduler_decay_steps={args.steps}",
               f"--batch_size={args.batch_size}", f"--save_freq={args.save_freq}", "--log_freq=100",
               "--policy.device=cpu", "--policy.push_to_hub=false", "--wandb.enable=false",
               f"--num_workers={args.num_workers}", f"--seed={args.train_seed}", f"--output_dir={run}"]
    t = time.time()
    with open(log, "a") as f:
        rc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, cwd=ROOT).returncode
    if rc != 0 or last_step(run) < args.steps:
        sys.exit(f"{name}: lerobot-train failed (exit {rc}); see {log}; rerun this command to continue")
    print(f"{name}: done in {time.time() - t:.0f} s", flush=True)


def evaluate(name: str, model: Path, args) -> dict:
    out = args.out / f"eval_{name}"
    info_file = out / "eval_info.json"
    if not info_file.exists():
        if out.exists():
            shutil.rmtree(out)
        log = args.out / f"eval_{name}.log"
        print(f"{name}: lerobot-eval, {len(UNSEEN)} tools x 3 settings x {args.episodes} -> {log}", flush=True)
        t = time.time()
        cmd = [str(BIN / "lerobot-eval"), f"--policy.path={model}", "--policy.device=cpu", "--env.type=toolhit",
               f"--env.tools=[{','.join(UNSEEN)}]", "--env.settings=[1,2,3]", f"--eval.n_episodes={args.episodes}",
               f"--eval.batch_size={args.eval_batch}", "--eval.use_async_envs=false", "--seed=1000",
               f"--output_dir={out}"]
        with open(log, "w") as f:
            rc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, cwd=ROOT).returncode
        if rc != 0:
            sys.exit(f"{name}: lerobot-eval failed (exit {rc}); see {log}")
        print(f"{name}: evaluated in {time.time() - t:.0f} s", flush=True)
    return json.loads(info_file.read_text())


def table(infos: dict[str, dict], args) -> dict:
    from lerobot_policy_forge.stats import fmt, rate

    result = {"steps": args.steps, "batch_size": args.batch_size, "episodes_per_setting": args.episodes,
              "preset": "cpu", "methods": {}}
    lines = [f"| method | {' | '.join(f'{t} S{s}' for t in UNSEEN for s in (1, 2, 3))} | "
             f"{' | '.join(UNSEEN)} | overall (95 % CI) |",
             "|---|" + "---|" * (len(UNSEEN) * 4 + 1)]
    for name, info in infos.items():
        cells, per_tool, total = {}, {}, [0, 0]
        for task in info["per_task"]:
            succ = [bool(x) for x in task["metrics"]["successes"]]
            cells[(task["task_group"], int(task["task_id"]))] = (sum(succ), len(succ))
        row = []
        for t in UNSEEN:
            k = sum(cells[(t, s)][0] for s in (1, 2, 3))
            n = sum(cells[(t, s)][1] for s in (1, 2, 3))
            per_tool[t] = rate(k, n)
            total[0] += k
            total[1] += n
        row = [f"{cells[(t, s)][0] / cells[(t, s)][1]:.2f}" for t in UNSEEN for s in (1, 2, 3)]
        row += [f"{per_tool[t]['rate']:.2f}" for t in UNSEEN]
        lines.append(f"| {name} | {' | '.join(row)} | {fmt(*total)} |")
        result["methods"][name] = {"per_setting": {f"{t}/{s}": rate(*cells[(t, s)]) for t in UNSEEN for s in (1, 2, 3)},
                                   "per_tool": per_tool, "overall": rate(*total)}
    print("\n".join(lines))
    result["table_markdown"] = "\n".join(lines)
    return result


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, required=True, help="forge-build-sim --root (DATA_seen must be beside it)")
    p.add_argument("--repo-id", default="local/toolhit", help="the build's --repo-id")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--save-freq", type=int, default=250)
    p.add_argument("--num-workers", type=int, default=1)
    p.add_argument("--train-seed", type=int, default=1000)
    p.add_argument("--episodes", type=int, default=30, help="rollouts per tool and setting")
    p.add_argument("--eval-batch", type=int, default=10)
    p.add_argument("--results", type=Path, default=ROOT / "benchmarks" / "results" / "forge_vs_fm.json")
    args = p.parse_args()
    from forge_datasets.build_sim import split_root

    seen = split_root(args.data, "seen")
    for d in (args.data, seen):
        if not (d / "meta" / "info.json").exists():
            sys.exit(f"error: {d} is not a LeRobotDataset; build it with forge-build-sim --root {args.data}")
    args.out.mkdir(parents=True, exist_ok=True)
    full = [f"--dataset.repo_id={args.repo_id}", f"--dataset.root={args.data}"]
    seen_ds = [f"--dataset.repo_id={args.repo_id}_seen", f"--dataset.root={seen}"]
    stage1 = args.out / "stage1"
    train("stage1", stage1, args, [*full, "--policy.type=forge", "--policy.stage=keypoints", *train_flags_cpu("keypoints")])
    train("forge", args.out / "forge", args, [
        *seen_ds, "--policy.type=forge", "--policy.stage=actions", *train_flags_cpu("actions"),
        f"--policy.keypoint_model_path={stage1 / 'checkpoints' / 'last' / 'pretrained_model'}"])
    train("fm", args.out / "fm", args, [*seen_ds, "--policy.type=forge", "--policy.stage=actions",
                                        "--policy.variant=fm", *train_flags_cpu("actions")])
    infos = {name: evaluate(name, args.out / name / "checkpoints" / "last" / "pretrained_model", args)
             for name in ("forge", "fm")}
    result = table(infos, args)
    args.results.parent.mkdir(parents=True, exist_ok=True)
    args.results.write_text(json.dumps(result, indent=1))
    print(f"wrote {args.results}")


if __name__ == "__main__":
    main()
