"""forge-benchmark: the paper's three tables on ToolHit, through LeRobot's own lerobot-train and lerobot-eval.

    forge-benchmark --dataset data/toolhit --out outputs/benchmark --table all --steps 1500

  main            Tab. 1, 4-to-3: forge, forge_full (System 1 also told x_t and the initial points), fm, dp, atm
  planner         System 2's plans against copying x_t and constant velocity, on held-out episodes
                  (--planner-dataset), at every checkpoint of the stage-1 run (planner_metric.py)
  representation  Tab. 2: fm, fm_affordance (+ affordance image), fm_keypoints (+ oracle keypoint trajectories)
  diversity       Tab. 3: forge_1to6 (stage 2 on the hammer), forge_4to3 (= main's forge), forge_6to1 (all but the book)
  tracking        not in the paper: main's forge with the simulator's keypoints and with the online tracker's

--dataset is a forge-build-sim --root: DIR (all 7 tools: both stage-1 runs, action-free use) with
DIR_seen beside it (the 4 seen tools: every action policy of Tab. 1 and 2). Tab. 3's training sets
are cut from DIR by LeRobot's own `split_dataset` into OUT/data/. Every training run has its own
LeRobot output_dir (OUT/runs/NAME) and the same budget, --steps at --batch-size (the System 2 runs,
stage 1, --stage1-steps: twice --steps by default, as the paper's 240k vs 120k); every
evaluation is one `lerobot-eval` per tool over the three settings with --episodes-per-setting
rollouts from seed --eval-seed (the builder's seeds are >= 100000: disjoint), in OUT/eval/.

Resumable: a finished run or evaluation is skipped, a killed run continues from its last
checkpoint (`--resume=true`; checkpoints every --save-freq steps), a killed evaluation is redone
(one tool: minutes). Rerunning a finished benchmark only rewrites the tables. Outputs, all under
--out unless told otherwise: OUT/results/benchmark_{main,...}.json, OUT/benchmark.md and
OUT/figures/ (--results-dir, --docs, --figure); training and evaluation logs: OUT/logs/.

Training seeds and learning curves: --seeds trains every action policy once per seed (pooled and
per-seed rates); the first seed's checkpoints at the --curve fractions of --steps are evaluated too
(--curve-episodes rollouts each), and each method gets a verdict, converged or still rising.

The paper's budget, for a machine with a GPU: --preset paper (ResNet18, width 512; 240k steps of
System 2, 120k of each action policy), e.g.
    forge-benchmark --dataset data/toolhit --out outputs/paper --preset paper --table main --seeds 1000,1001,1002
Its time per run from seconds per step measured by benchmarks/training_speed.py --paper (forge-train,
64 px, batch 64) on a 2-core CPU, the only machine measured: stage 1 0.435 s x 240k = 29 h, forge's
stage 2 0.675 s x 120k = 22.5 h, fm 0.537 s x 120k = 17.9 h per run (docs/benchmark.md, "What a budget
costs"); a GPU's time is not estimated (none was available to measure). The cpu preset's benchmark
(--steps 4000, System 2 8000) takes 10 min (stage 1), 8 min (forge), 5 min (fm) per run on that CPU.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from .stats import fmt, one_sided_p, rate

BIN = Path(sys.executable).parent
TOOLS = ["hammer", "tobject", "pickaxe", "mustard", "scoop", "shoe", "book"]
SEEN = ["hammer", "tobject", "pickaxe", "mustard"]
UNSEEN = ["scoop", "shoe", "book"]
SETTINGS = [1, 2, 3]
TABLES = {
    "main": ["forge", "forge_full", "fm", "dp", "atm"],
    "representation": ["fm", "fm_affordance", "fm_keypoints"],
    "diversity": ["forge_1to6", "forge_4to3", "forge_6to1"],
    # not in the paper: the main table's FORGE checkpoint told keypoints from the online tracker a robot runs
    "tracking": ["forge", "forge_tracked"],
}
LABELS = {
    "forge": "FORGE", "forge_full": "FORGE, System 1 also told x_t and the initial points",
    "fm": "FM", "dp": "DP (LeRobot diffusion)",
    "atm": "ATM-style", "fm_affordance": "FM + affordance image", "fm_keypoints": "FM + keypoint trajectories (oracle)",
    "forge_1to6": "FORGE (1-to-6)", "forge_4to3": "FORGE (4-to-3)", "forge_6to1": "FORGE (6-to-1)",
    "forge_tracked": "FORGE, tracked keypoints",
}
# the paper's success rates per tool and average (Tab. 1, 2, 3)
PAPER = {
    "main": {"fm": {"scoop": 0.07, "shoe": 0.03, "book": 0.16, "avg": 0.09},
             "dp": {"scoop": 0.18, "shoe": 0.08, "book": 0.26, "avg": 0.17},
             "atm": {"scoop": 0.12, "shoe": 0.06, "book": 0.06, "avg": 0.08},
             "forge": {"scoop": 0.42, "shoe": 0.23, "book": 0.42, "avg": 0.36}},
    "representation": {"fm": {"scoop": 0.07, "shoe": 0.03, "book": 0.16, "avg": 0.09},
                       "fm_affordance": {"scoop": 0.34, "shoe": 0.11, "book": 0.16, "avg": 0.20},
                       "human_video": {"scoop": 0.26, "shoe": 0.09, "book": 0.23, "avg": 0.19},
                       "fm_keypoints": {"scoop": 0.50, "shoe": 0.31, "book": 0.67, "avg": 0.49}},
    "diversity": {"forge_1to6": {"tobject": 0.26, "pickaxe": 0.34, "mustard": 0.17, "scoop": 0.14, "shoe": 0.10,
                                 "book": 0.23, "avg": 0.21},
                  "forge_4to3": {"scoop": 0.42, "shoe": 0.23, "book": 0.42, "avg": 0.36},
                  "forge_6to1": {"book": 0.52, "avg": 0.52}},
    "tracking": {},
}
# LeRobot's diffusion, sized for a CPU (a 1.5 s step at batch 64 on 2 cores; LeRobot's defaults, a
# 264M-parameter U-Net, take ~18 s): no history (DP's history is images too, each through its ResNet, and
# LeRobot's window decodes each: forge's history 8 is state and keypoints only), the inputs every method gets
# (image, observation.state, observation.environment_state: it reads no other observation feature),
# ResNet18 from scratch (offline) with group norm, U-Net (128, 256, 512), DDIM with 10 steps; random
# crops of 7/8 of the image side in training (112 of 128 px; centre crops in evaluation), as DP does.
# LeRobot's diffusion normalises VISUAL, STATE and ACTION only: observation.environment_state (the initial
# hitting and target points, 0..image side pixels) gets its own MIN_MAX entry, to [-1, 1] as the state.
DP_NORMALIZATION = '--policy.normalization_mapping={"VISUAL": "MEAN_STD", "STATE": "MIN_MAX", "ACTION": "MIN_MAX", "ENV": "MIN_MAX"}'
DP_FLAGS = {
    "cpu": ["--policy.type=diffusion", DP_NORMALIZATION, "--policy.n_obs_steps=1", "--policy.horizon=16",
            "--policy.n_action_steps=8",
            "--policy.down_dims=[128,256,512]", "--policy.vision_backbone=resnet18",
            "--policy.pretrained_backbone_weights=null", "--policy.use_group_norm=true",
            "--policy.noise_scheduler_type=DDIM", "--policy.num_inference_steps=10"],
    "paper": ["--policy.type=diffusion", DP_NORMALIZATION, "--policy.n_obs_steps=2", "--policy.horizon=16",
              "--policy.n_action_steps=8",
              "--policy.pretrained_backbone_weights=null", "--policy.use_group_norm=true",
              "--policy.noise_scheduler_type=DDIM", "--policy.num_inference_steps=10"],
}


# System 1's keypoint condition, spelled out so that a change of the policy's defaults never changes a
# benchmark run: the plan X^_{t+1:t+H} alone (forge's default), or [x_t, plan] and the initial points
PLAN_ONLY = ["--policy.condition_current_keypoints=false", "--policy.condition_initial_points=false"]
FULL_CONDITION = ["--policy.condition_current_keypoints=true", "--policy.condition_initial_points=true"]


class BenchmarkError(RuntimeError):
    """A bad input or a failed run; the message says what to do."""


@dataclass
class Run:
    """One lerobot-train run."""
    name: str
    data: str  # "full", "seen", or a split under OUT/data
    flags: list[str]
    needs: list[str] = field(default_factory=list)  # runs whose checkpoints it reads
    seed: int | None = None  # lerobot-train --seed (None: --seeds' first)


def seeded(run: Run, seed: int, args) -> Run:
    """The run of an action policy trained with another seed: NAME_seedS (the first of --seeds keeps NAME).
    Seeds vary System 1's training (initialisation, batches, perturbations, plan samples); the System 2
    runs it needs (stage1, stage1_atm) are one run each, shared by every seed."""
    if seed == args.seeds[0]:
        return run
    return Run(seeded_name(run.name, seed, args), run.data, run.flags, run.needs, seed)


def seeded_name(name: str, seed: int, args) -> str:
    return name if seed == args.seeds[0] else f"{name}_seed{seed}"


@dataclass
class Method:
    """A row of a table: a trained run, evaluated on `tools`."""
    name: str
    run: str
    tools: list[str]
    env_flags: list[str] = field(default_factory=list)


def methods(out: Path) -> dict[str, Method]:
    others = [t for t in TOOLS if t != "hammer"]
    return {
        "forge": Method("forge", "forge", UNSEEN),
        "forge_full": Method("forge_full", "forge_full", UNSEEN),
        "fm": Method("fm", "fm", UNSEEN), "dp": Method("dp", "dp", UNSEEN), "atm": Method("atm", "atm", UNSEEN),
        "fm_affordance": Method("fm_affordance", "fm_affordance", UNSEEN),
        "fm_keypoints": Method("fm_keypoints", "fm_keypoints", UNSEEN, ["--env.oracle_keypoints=true"]),
        "forge_1to6": Method("forge_1to6", "forge_1to6", others),
        "forge_4to3": Method("forge_4to3", "forge", UNSEEN),
        "forge_6to1": Method("forge_6to1", "forge_6to1", ["book"]),
        "forge_tracked": Method("forge_tracked", "forge", UNSEEN, ["--env.keypoint_source=tracked"]),
    }


def runs(out: Path, preset: str) -> dict[str, Run]:
    from lerobot_forge.presets import train_flags

    def forge(stage: str) -> list[str]:
        own = [f for f in train_flags(preset, stage) if not f.startswith(("--steps", "--policy.scheduler_decay_steps",
                                                                            "--batch_size"))]
        return ["--policy.type=forge", f"--policy.stage={stage}", *own]

    def stage1(name: str) -> str:
        return f"--policy.keypoint_model_path={out / 'runs' / name / 'checkpoints' / 'last' / 'pretrained_model'}"

    s2 = forge("actions")
    return {
        "stage1": Run("stage1", "full", forge("keypoints")),
        "stage1_atm": Run("stage1_atm", "full", [*forge("keypoints"), "--policy.variant=atm"]),
        "forge": Run("forge", "seen", [*s2, stage1("stage1"), *PLAN_ONLY], ["stage1"]),
        "forge_full": Run("forge_full", "seen", [*s2, stage1("stage1"), *FULL_CONDITION], ["stage1"]),
        "fm": Run("fm", "seen", [*s2, "--policy.variant=fm"]),
        "dp": Run("dp", "seen", DP_FLAGS[preset]),
        "atm": Run("atm", "seen", [*s2, "--policy.variant=atm", stage1("stage1_atm")], ["stage1_atm"]),
        "fm_affordance": Run("fm_affordance", "seen", [*s2, "--policy.variant=fm_affordance",
                                                       f"--policy.affordance_dir={out / 'affordance'}"]),
        # FM's inputs (the initial points) and x_t, plus the oracle trajectory
        "fm_keypoints": Run("fm_keypoints", "seen", [*s2, "--policy.variant=gt_keypoints", *FULL_CONDITION]),
        "forge_1to6": Run("forge_1to6", "hammer", [*s2, stage1("stage1")], ["stage1"]),
        "forge_6to1": Run("forge_6to1", "all_but_book", [*s2, stage1("stage1")], ["stage1"]),
    }


# ---------------------------------------------------------------------- datasets
def dataset_of(name: str, args) -> tuple[str, Path]:
    """(repo_id, root) of a training set."""
    from forge_datasets.build_sim import split_root

    if name == "full":
        return args.repo_id, args.dataset
    if name == "seen":
        return f"{args.repo_id}_seen", split_root(args.dataset, "seen")
    return f"{args.repo_id}_{name}", args.out / "data" / name


DIVERSITY_SPLITS = {"hammer": ["hammer"], "all_but_book": [t for t in TOOLS if t != "book"]}


def make_split(name: str, args) -> None:
    """OUT/data/NAME: the episodes of DIVERSITY_SPLITS[name]'s tools, by LeRobot's split_dataset (own stats)."""
    from lerobot.datasets.dataset_tools import split_dataset
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    _, root = dataset_of(name, args)
    if (root / "meta" / "info.json").exists():
        return
    splits = json.loads((args.dataset / "meta" / "toolhit_splits.json").read_text())["episode_ranges_per_tool"]
    present = [t for t in DIVERSITY_SPLITS[name] if t in splits]  # all of them in a full build
    if not present:
        raise BenchmarkError(f"--dataset {args.dataset} has no {DIVERSITY_SPLITS[name]} episodes; build all 7 tools "
                             "(forge-build-sim --tools all)")
    episodes = [i for t in present for i in range(*splits[t])]
    scratch = args.out / "data" / f"{name}.tmp"
    if scratch.exists():
        shutil.rmtree(scratch)
    split_dataset(LeRobotDataset(args.repo_id, root=args.dataset), {name: episodes}, output_dir=scratch)
    root.parent.mkdir(parents=True, exist_ok=True)
    (scratch / name).rename(root)
    shutil.rmtree(scratch)


def check_dataset(args) -> None:
    from forge_datasets.build_sim import split_root

    for d in (args.dataset, split_root(args.dataset, "seen")):
        if not (d / "meta" / "info.json").exists():
            raise BenchmarkError(f"{d} is not a LeRobotDataset; build it with forge-build-sim --tools all "
                                 f"--settings 1,2,3 --root {args.dataset}")
    info = json.loads((args.dataset / "meta" / "info.json").read_text())
    needed = ["observation.keypoints", "observation.keypoints_future", "observation.environment_state"]
    missing = [k for k in needed if k not in info["features"]]
    if missing:
        raise BenchmarkError(f"--dataset {args.dataset} lacks {missing}: rebuild it with this forge-build-sim")
    splits = args.dataset / "meta" / "toolhit_splits.json"
    if not splits.exists():
        raise BenchmarkError(f"--dataset {args.dataset} has no meta/toolhit_splits.json: pass a forge-build-sim --root")


# ---------------------------------------------------------------------- training
def last_step(run_dir: Path) -> int:
    f = run_dir / "checkpoints" / "last" / "training_state" / "training_step.json"
    return json.loads(f.read_text())["step"] if f.exists() else 0


def log_speed(log: Path) -> dict:
    """Mean update and data-loading seconds per step from lerobot-train's own log lines."""
    updt, data = [], []
    if log.exists():
        for m in re.finditer(r"updt_s:([0-9.]+) data_s:([0-9.]+)", log.read_text(errors="replace")):
            updt.append(float(m.group(1)))
            data.append(float(m.group(2)))
    return {"updt_s": sum(updt) / len(updt) if updt else None, "data_s": sum(data) / len(data) if data else None,
            "log_lines": len(updt)}


def curve_steps(steps: int, args) -> list[int]:
    """The checkpoints a learning curve evaluates: --curve's fractions of the budget, and the budget."""
    return sorted({max(1, round(f * steps)) for f in args.curve} | {steps})


def save_freq(steps: int, args) -> int:
    """Checkpoint every --save-freq steps, refined so that every learning-curve step is saved."""
    from math import gcd

    f = min(args.save_freq, steps)
    for s in curve_steps(steps, args):
        f = gcd(f, s)
    return f


def run_steps(name: str, args) -> int:
    """A run's budget: --stage1-steps for the System 2 runs (stage1, stage1_atm), --steps for the rest."""
    return args.stage1_steps if name.startswith("stage1") else args.steps


def train(run: Run, args) -> None:
    run_dir, log = args.out / "runs" / run.name, args.out / "logs" / f"{run.name}.log"
    done, steps = last_step(run_dir), run_steps(run.name, args)
    if done >= steps:
        return
    for need in run.needs:
        if last_step(args.out / "runs" / need) < run_steps(need, args):
            raise BenchmarkError(f"run {run.name} needs {need}, which is not finished")
    if run.data not in ("full", "seen"):
        make_split(run.data, args)
    if run.name == "fm_affordance" and not (args.out / "affordance" / "index.json").exists():
        from forge_datasets.affordance import write_affordance_dir

        write_affordance_dir(args.out / "affordance")
    log.parent.mkdir(parents=True, exist_ok=True)
    if done > 0:
        print(f"  {run.name}: resuming at step {done}/{steps} (log {log})", flush=True)
        cmd = [str(BIN / args.trainer), "--resume=true",
               f"--config_path={run_dir / 'checkpoints' / 'last' / 'pretrained_model' / 'train_config.json'}"]
    else:
        if run_dir.exists():
            shutil.rmtree(run_dir)  # killed before its first checkpoint: nothing to keep
        print(f"  {run.name}: training {steps} steps (log {log})", flush=True)
        repo_id, root = dataset_of(run.data, args)
        sized = [f"--policy.scheduler_decay_steps={steps}"] if "--policy.type=forge" in run.flags else []
        if "--policy.type=diffusion" in run.flags:
            info = json.loads((root / "meta" / "info.json").read_text())
            side = min(info["features"]["observation.images.agentview"]["shape"][:2])
            crop = int(round(side * 7 / 8))
            sized.append(f"--policy.crop_shape=[{crop},{crop}]")
        cmd = [str(BIN / args.trainer), f"--dataset.repo_id={repo_id}", f"--dataset.root={root}", *run.flags,
               *sized, f"--steps={steps}", f"--batch_size={args.batch_size}",
               f"--save_freq={save_freq(steps, args)}", f"--log_freq={args.log_freq}",
               f"--policy.device={args.device}", "--policy.push_to_hub=false", "--wandb.enable=false",
               f"--num_workers={args.num_workers}", f"--seed={run.seed or args.seeds[0]}", f"--output_dir={run_dir}"]
    t = time.time()
    with open(log, "a") as f:
        f.write(f"\n$ {' '.join(cmd)}\n")
        f.flush()
        rc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, cwd=args.out).returncode
    if rc != 0 or last_step(run_dir) < steps:
        raise BenchmarkError(f"{args.trainer} for {run.name} failed (exit {rc}); see the end of {log}; rerun the same "
                             "command to continue from its last checkpoint")
    wall = run_dir / "benchmark_wall_s.json"
    prev = json.loads(wall.read_text())["wall_s"] if wall.exists() else 0.0
    wall.write_text(json.dumps({"wall_s": prev + time.time() - t}))
    print(f"  {run.name}: trained in {time.time() - t:.0f} s", flush=True)


# ---------------------------------------------------------------------- evaluation
EVAL_TAGS = {"--env.oracle_keypoints=true": "_oracle", "--env.keypoint_source=tracked": "_tracked"}


def eval_dir(method: Method, tool: str, args, run: str | None = None, step: int | None = None) -> Path:
    tag = (run or method.run) + "".join(EVAL_TAGS[f] for f in method.env_flags) + (f"@{step}" if step else "")
    return args.out / "eval" / tag / tool


def evaluate(method: Method, tool: str, args, run: str | None = None, step: int | None = None,
             episodes: int | None = None) -> Path:
    """lerobot-eval of run `run` (default: the method's) at checkpoint `step` (default: its last) on `tool`."""
    out = eval_dir(method, tool, args, run, step)
    info = out / "eval_info.json"
    if info.exists():
        return info
    if out.exists():
        shutil.rmtree(out)  # a killed evaluation: redo it
    checkpoint = f"{step:06d}" if step else "last"
    model = args.out / "runs" / (run or method.run) / "checkpoints" / checkpoint / "pretrained_model"
    log = args.out / "logs" / f"eval_{out.parent.name}_{tool}.log"
    n = episodes or args.episodes_per_setting
    shape = json.loads((model / "config.json").read_text())["input_features"]["observation.images.agentview"]["shape"]
    # as trained; the videos lerobot-eval writes at the same size (rendering them at 256 px was a third of a rollout)
    size = [f"--env.observation_height={shape[1]}", f"--env.observation_width={shape[2]}",
            f"--env.visualization_height={shape[1]}", f"--env.visualization_width={shape[2]}"]
    cmd = [str(BIN / "lerobot-eval"), f"--policy.path={model}", f"--policy.device={args.device}", "--env.type=toolhit",
           *size,
           f"--env.tools=[{tool}]", f"--env.settings=[{','.join(map(str, args.eval_settings))}]", *method.env_flags,
           f"--eval.n_episodes={n}", f"--eval.batch_size={min(args.eval_batch, n)}", "--eval.use_async_envs=false",
           f"--seed={args.eval_seed}", f"--output_dir={out}"]
    t = time.time()
    with open(log, "w") as f:
        f.write(f"$ {' '.join(cmd)}\n")
        f.flush()
        rc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, cwd=args.out).returncode
    if rc != 0 or not info.exists():
        raise BenchmarkError(f"lerobot-eval of {method.name} on {tool} failed (exit {rc}); see the end of {log}")
    print(f"  {method.name}: evaluated {out.parent.name} on {tool} in {time.time() - t:.0f} s", flush=True)
    return info


def cells(info_file: Path, tool: str) -> list[dict]:
    info = json.loads(info_file.read_text())
    out = []
    for task in info["per_task"]:
        succ = [bool(x) for x in task["metrics"]["successes"]]
        out.append({"tool": task["task_group"], "setting": int(task["task_id"]), "n": len(succ), "successes": sum(succ)})
    if {c["tool"] for c in out} != {tool}:
        raise BenchmarkError(f"{info_file} holds another tool than {tool}; delete {info_file.parent} and rerun")
    return sorted(out, key=lambda c: c["setting"])


# ---------------------------------------------------------------------- tables
def summarise(results: list[dict]) -> dict:
    per_tool = {}
    for t in dict.fromkeys(c["tool"] for c in results):
        mine = [c for c in results if c["tool"] == t]
        per_tool[t] = rate(sum(c["successes"] for c in mine), sum(c["n"] for c in mine))
    return {"results": results, "per_tool": per_tool,
            "overall": rate(sum(c["successes"] for c in results), sum(c["n"] for c in results))}


def compare(a: dict, b: dict, tools: list[str] | None = None) -> dict:
    """a better than b? one-sided two-proportion z-test on the tools both were tested on (or `tools`)."""
    common = tools or [t for t in a["per_tool"] if t in b["per_tool"]]
    ka, na = sum(a["per_tool"][t]["successes"] for t in common), sum(a["per_tool"][t]["n"] for t in common)
    kb, nb = sum(b["per_tool"][t]["successes"] for t in common), sum(b["per_tool"][t]["n"] for t in common)
    return {"tools": common, "a": fmt(ka, na), "b": fmt(kb, nb), "p_a_gt_b": one_sided_p(ka, na, kb, nb),
            "p_b_gt_a": one_sided_p(kb, nb, ka, na)}


def verdict(tests: list[dict]) -> str:
    if all(t["p_a_gt_b"] < 0.05 for t in tests):
        return "held"
    if any(t["p_b_gt_a"] < 0.05 for t in tests):
        return "contradicted"
    return "not held"


def hypotheses(table: str, m: dict) -> dict:
    """The paper's H1-H4 judged on our numbers (one-sided two-proportion z-tests at 0.05)."""
    out = {}

    def have(*names):
        return all(n in m for n in names)
    if table == "main" and have("forge", "fm"):  # judged on FM alone until DP has run (said in the claim)
        tests = {"forge>fm": compare(m["forge"], m["fm"])}
        if have("dp"):
            tests["forge>dp"] = compare(m["forge"], m["dp"])
        out["H1"] = {"claim": "functional generalization needs an intermediate representation: FORGE beats the "
                              "end-to-end FM and DP on unseen tools" + ("" if have("dp") else " (DP not run yet: FM only)"),
                     "tests": tests, "verdict": verdict(list(tests.values())) + ("" if have("dp") else " against FM")}
    if table == "main" and have("forge", "atm"):
        t = compare(m["forge"], m["atm"])
        out["H3"] = {"claim": "keypoint trajectories must be function-aware: FORGE beats the ATM-style generic tracks",
                     "tests": {"forge>atm": t}, "verdict": verdict([t])}
    if table == "main" and have("forge", "forge_full"):
        t = compare(m["forge_full"], m["forge"])
        out["full_condition"] = {"claim": "System 1 also told x_t and the initial points beats System 1 on the plan "
                                          "alone (not a paper hypothesis: decides the default)",
                                 "tests": {"forge_full>forge": t}, "verdict": verdict([t])}
    if table == "representation" and have("fm", "fm_affordance", "fm_keypoints"):
        tests = [compare(m["fm_keypoints"], m["fm_affordance"]), compare(m["fm_keypoints"], m["fm"])]
        out["H2"] = {"claim": "keypoint trajectories are the best condition: FM + keypoints beats FM + affordance "
                              "image and FM", "tests": {"fm_keypoints>fm_affordance": tests[0], "fm_keypoints>fm": tests[1]},
                     "verdict": verdict(tests)}
    if table == "tracking" and have("forge", "forge_tracked"):
        t = compare(m["forge"], m["forge_tracked"])
        out["tracking_cost"] = {"claim": "the simulator's exact keypoints beat the online tracker's (what deployment "
                                         "without the simulator costs; not a paper hypothesis)",
                                "tests": {"exact>tracked": t}, "verdict": verdict([t])}
    if table == "diversity" and have("forge_1to6", "forge_4to3", "forge_6to1"):
        tests = [compare(m["forge_4to3"], m["forge_1to6"], UNSEEN), compare(m["forge_6to1"], m["forge_4to3"], ["book"])]
        out["H4"] = {"claim": "success grows with action-labelled tool diversity (compared on the tools both are "
                              "tested on: 4-to-3 vs 1-to-6 on scoop, shoe, book; 6-to-1 vs 4-to-3 on book)",
                     "tests": {"4to3>1to6": tests[0], "6to1>4to3": tests[1]}, "verdict": verdict(tests)}
    return out


def budget(args) -> dict:
    return {"steps": args.steps, "stage1_steps": args.stage1_steps, "batch_size": args.batch_size,
            "seeds": args.seeds, "curve_steps": curve_steps(args.steps, args), "curve_episodes": args.curve_episodes,
            "trainer": args.trainer, "eval_jobs": args.eval_jobs,
            "note": "every action policy trains --steps at --batch-size; FORGE's and ATM-style's System 2 "
                    "(stage 1) --stage1-steps on the action-free data besides"}


def build_table(table: str, names: list[str], args, evaluated: dict[str, dict]) -> dict:
    ms = {n: evaluated[n] for n in names if n in evaluated}
    speed = {}
    own = {seeded_name(methods(args.out)[n].run, s, args) for n in names for s in args.seeds}
    for r in sorted(own | ({"stage1", "stage1_atm"} if table == "main" else set())):
        run_dir = args.out / "runs" / r
        if (run_dir / "benchmark_wall_s.json").exists():
            speed[r] = {**log_speed(args.out / "logs" / f"{r}.log"),
                        "wall_s": json.loads((run_dir / "benchmark_wall_s.json").read_text())["wall_s"]}
    from forge_datasets.build_sim import split_root

    info = json.loads((args.dataset / "meta" / "info.json").read_text())
    seen = json.loads((split_root(args.dataset, "seen") / "meta" / "info.json").read_text())
    episodes = [json.loads(x) for x in (args.dataset / "meta" / "toolhit_episodes.jsonl").read_text().splitlines()
                if x.strip()] if (args.dataset / "meta" / "toolhit_episodes.jsonl").exists() else []
    per_group = sorted({sum(1 for e in episodes if (e["tool"], e["setting"]) == g)
                        for g in {(e["tool"], e["setting"]) for e in episodes}})
    dataset = {"root": str(args.dataset), "repo_id": args.repo_id, "episodes": info["total_episodes"],
               "frames": info["total_frames"], "seen_episodes": seen["total_episodes"],
               "episodes_per_tool_setting": per_group[0] if len(per_group) == 1 else per_group}
    from lerobot_forge.configuration_forge import CONFIG_VERSION

    return {"table": table, "preset": args.preset, "config_version": CONFIG_VERSION, "dataset": dataset,
            "budget": budget(args),
            "episodes_per_setting": args.episodes_per_setting, "eval_seed": args.eval_seed,
            "methods": ms, "missing": [n for n in names if n not in ms], "paper": PAPER[table],
            "hypotheses": hypotheses(table, ms), "training": speed}


def run_table(table: str, names: list[str], args) -> dict:
    """Train and evaluate what `table` needs (resumable), one seed after the other (each seed's runs, then
    their evaluations, --eval-jobs at a time), so that a session cut short leaves whole seeds; returns the table."""
    from concurrent.futures import ThreadPoolExecutor

    all_runs, all_methods = runs(args.out, args.preset), methods(args.out)
    print(f"{table}: {args.steps} steps x batch {args.batch_size} per action policy (System 2 runs "
          f"{args.stage1_steps}), seeds {','.join(map(str, args.seeds))}, trainer {args.trainer}", flush=True)
    cells_of: dict[str, dict[int, list]] = {n: {} for n in names}
    curves: dict[str, dict[int, list]] = {n: {} for n in names}
    evaluation: dict[str, dict] = {}  # run -> lerobot-eval's own seconds, rollouts
    for seed in args.seeds:
        needed: list[Run] = []
        for n in names:
            r = all_runs[all_methods[n].run]
            for dep in [all_runs[d] for d in r.needs] + [seeded(r, seed, args)]:
                if dep.name not in [x.name for x in needed]:
                    needed.append(dep)
        for r in needed:
            train(r, args)
        jobs = []  # (method, tool, run, step, episodes)
        for n in names:
            m = all_methods[n]
            run = seeded(all_runs[m.run], seed, args).name
            jobs += [(n, tool, run, None, None) for tool in m.tools]
            if seed == args.seeds[0]:  # the learning curve: the first seed's earlier checkpoints
                for step in curve_steps(args.steps, args)[:-1]:
                    jobs += [(n, tool, run, step, args.curve_episodes) for tool in m.tools]
        with ThreadPoolExecutor(args.eval_jobs) as pool:
            done = list(pool.map(lambda j: evaluate(all_methods[j[0]], j[1], args, j[2], j[3], j[4]), jobs))
        for (n, tool, run, step, _), info in zip(jobs, done):
            e = evaluation.setdefault(run, {"eval_s": 0.0, "rollouts": 0, "lerobot_eval_calls": 0})
            overall = json.loads(info.read_text())["overall"]
            e["eval_s"] += overall.get("eval_s", 0.0)
            e["rollouts"] += overall["n_episodes"]
            e["lerobot_eval_calls"] += 1
            if step is None:
                cells_of[n].setdefault(seed, []).extend(cells(info, tool))
            if seed == args.seeds[0]:
                curves[n].setdefault(step or args.steps, []).extend(cells(info, tool))
    evaluated = {}
    for n in names:
        pooled = [c for seed in args.seeds for c in cells_of[n][seed]]
        evaluated[n] = summarise(pooled)
        evaluated[n]["seeds"] = {str(seed): summarise(cells_of[n][seed])["overall"] for seed in args.seeds}
        run = all_runs[all_methods[n].run].name
        from .curves import learning_curve

        evaluated[n]["curve"] = learning_curve(curves[n], args.out / "logs" / f"{run}.log")
    t = build_table(table, names, args, evaluated)
    t["evaluation"] = evaluation
    t["wall"] = benchmark_wall(args, set(evaluation) | set(t["training"]))
    return t


def benchmark_wall(args, run_names: set[str]) -> dict:
    """The benchmark's wall clock, from its files: the first log line of its runs' training to the last
    evaluation written (so a resumed or re-printed benchmark reports the time its work took)."""
    from datetime import datetime

    starts = []
    for r in run_names:
        log = args.out / "logs" / f"{r}.log"
        m = re.search(r"INFO (\d{4}-\d\d-\d\d \d\d:\d\d:\d\d)", log.read_text(errors="replace")) if log.exists() else None
        if m:
            starts.append(datetime.strptime(m.group(1), "%Y-%m-%d %H:%M:%S").timestamp())
    ends = [f.stat().st_mtime for r in run_names for f in (args.out / "eval").glob(f"{r}*/*/eval_info.json")]
    if not starts or not ends:
        return {}
    return {"wall_s": max(ends) - min(starts), "note": "first training log line to the last evaluation written"}


def table_markdown(t: dict) -> str:
    tools = list(dict.fromkeys(c["tool"] for m in t["methods"].values() for c in m["results"]))
    head = ["method"] + [f"{tool} S{s}" for tool in tools for s in SETTINGS] + [f"{tool}" for tool in tools] + \
        ["overall (95 % CI)", "per training seed", "learning curve", "paper"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, m in t["methods"].items():
        by = {(c["tool"], c["setting"]): c for c in m["results"]}
        row = [LABELS.get(name, name)]
        row += [f"{by[(tool, s)]['successes'] / by[(tool, s)]['n']:.2f}" if (tool, s) in by else "--"
                for tool in tools for s in SETTINGS]
        row += [f"{m['per_tool'][tool]['rate']:.2f}" if tool in m["per_tool"] else "--" for tool in tools]
        o = m["overall"]
        row.append(fmt(o["successes"], o["n"]))
        seeds = m.get("seeds", {})
        row.append(", ".join(f"{v['successes']}/{v['n']}" for v in seeds.values()) if len(seeds) > 1 else "one seed")
        curve = m.get("curve", {})
        row.append(" -> ".join(f"{p['rate']:.2f}" for p in curve.get("points", [])) + f" ({curve['verdict']})"
                   if curve.get("points") else "--")
        row.append(f"{t['paper'][name]['avg']:.2f}" if name in t["paper"] else "--")
        lines.append("| " + " | ".join(row) + " |")
    if t["table"] == "representation":
        lines.append("| FM + human video prompts | " + " | ".join(["--"] * (len(head) - 5)) + " | -- | -- |" +
                     " | not reproducible: no human videos | 0.19 |")
    return "\n".join(lines)


def print_table(t: dict) -> None:
    print(f"\n{t['table']} ({t['preset']} preset, {t['budget']['steps']} steps x batch {t['budget']['batch_size']}, "
          f"{t['episodes_per_setting']} episodes per tool x setting)")
    print(table_markdown(t))
    for h, v in t["hypotheses"].items():
        print(f"{h}: {v['verdict']} ({'; '.join(f'{k}: {x['a']} vs {x['b']}, p={x['p_a_gt_b']:.3f}' for k, x in v['tests'].items())})")
    if t["missing"]:
        print(f"not run: {', '.join(t['missing'])}")


# ---------------------------------------------------------------------- CLI
def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dataset", type=Path, required=True, help="forge-build-sim --root (DIR_seen beside it)")
    p.add_argument("--repo-id", default=None, help="the build's --repo-id (default: read from DIR/meta)")
    p.add_argument("--out", type=Path, required=True, help="runs, evaluations and logs (outside the repo)")
    p.add_argument("--table", default="main", choices=[*TABLES, "planner", "all"],
                   help="a table, 'planner' (System 2's plans; needs --planner-dataset) or 'all' (planner included "
                        "when --planner-dataset is given)")
    p.add_argument("--preset", default="cpu", choices=["cpu", "paper"])
    p.add_argument("--methods", default=None, help="comma list: only these rows (default: the table's)")
    p.add_argument("--episodes-per-setting", type=int, default=30)
    p.add_argument("--steps", type=int, default=None,
                   help="every action policy's steps (default: the preset's stage-2 steps)")
    p.add_argument("--stage1-steps", type=int, default=None,
                   help="System 2's steps (runs stage1, stage1_atm; default: twice --steps, as the paper's 240k vs 120k)")
    p.add_argument("--planner-dataset", type=Path, default=None,
                   help="--table planner: a forge-build-sim root of held-out episodes, all 7 tools (e.g. built with "
                        "--seed-offset 50000)")
    p.add_argument("--planner-stride", type=int, default=2, help="--table planner: every N-th frame is measured")
    p.add_argument("--planner-samples", type=int, default=8, help="--table planner: System 2 samples per frame")
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--save-freq", type=int, default=250, help="checkpoint every N steps (a kill loses < N steps)")
    p.add_argument("--log-freq", type=int, default=50)
    p.add_argument("--trainer", default="forge-train", choices=["forge-train", "lerobot-train"],
                   help="forge-train: lerobot-train with the dataset held in memory (same loop and flags; "
                        "docs/policy.md, 'Training speed'); lerobot-train: LeRobot's, decoding video every sample")
    p.add_argument("--num-workers", type=int, default=None,
                   help="loader workers (default: 0 with forge-train, 1 with lerobot-train)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--seeds", default=None,
                   help="comma list of training seeds: every action policy is trained once per seed (runs NAME, "
                        "NAME_seedS), rates per seed and pooled (default: --train-seed)")
    p.add_argument("--train-seed", type=int, default=1000)
    p.add_argument("--curve", default="0.25,0.5",
                   help="learning curve: the fractions of --steps whose checkpoints are evaluated besides the last "
                        "(first seed; --curve-episodes each); '' for none")
    p.add_argument("--curve-episodes", type=int, default=10, help="rollouts per tool x setting at curve checkpoints")
    p.add_argument("--eval-jobs", type=int, default=2, help="lerobot-eval processes at once")
    p.add_argument("--eval-seed", type=int, default=1000, help="lerobot-eval --seed (builder seeds are >= 100000)")
    p.add_argument("--eval-batch", type=int, default=10, help="lerobot-eval --eval.batch_size")
    p.add_argument("--eval-settings", default="1,2,3", help="settings evaluated (all three for results)")
    # where the tables go: under --out by default, never beside the installed package (this repository's
    # pages are written with --results-dir benchmarks/results --docs docs/benchmark.md --figure docs/figures/benchmark.png)
    p.add_argument("--results-dir", type=Path, default=None, help="the tables' JSON (default: OUT/results)")
    p.add_argument("--docs", type=Path, default=None, help="the Markdown page (default: OUT/benchmark.md)")
    p.add_argument("--figure", type=Path, default=None,
                   help="the success chart; the other figures beside it (default: OUT/figures/benchmark.png)")
    args = p.parse_args(argv)
    args.results_dir = args.results_dir or args.out / "results"
    args.docs = args.docs or args.out / "benchmark.md"
    args.figure = args.figure or args.out / "figures" / "benchmark.png"
    # absolute: lerobot-train and lerobot-eval run in --out, not in the caller's folder
    for name in ("dataset", "out", "results_dir", "docs", "figure", "planner_dataset"):
        if getattr(args, name) is not None:
            setattr(args, name, getattr(args, name).absolute())
    from lerobot_forge.presets import PRESETS

    try:
        args.eval_settings = sorted({int(x) for x in args.eval_settings.split(",") if x.strip()})
    except ValueError:
        p.error(f"--eval-settings {args.eval_settings!r}: a comma list of settings 1, 2, 3")
    if not args.eval_settings or any(s not in SETTINGS for s in args.eval_settings):
        p.error(f"--eval-settings: choose from {SETTINGS}")
    try:
        args.seeds = [int(x) for x in (args.seeds or str(args.train_seed)).split(",") if x.strip()]
        args.curve = sorted({float(x) for x in args.curve.split(",") if x.strip()})
    except ValueError:
        p.error("--seeds is a comma list of integers, --curve a comma list of fractions in (0, 1)")
    if not args.seeds or len(set(args.seeds)) < len(args.seeds):
        p.error(f"--seeds {args.seeds}: give distinct integers")
    if any(not 0 < f < 1 for f in args.curve):
        p.error(f"--curve {args.curve}: fractions of --steps in (0, 1) (the last checkpoint is always evaluated)")
    if args.num_workers is None:
        args.num_workers = 0 if args.trainer == "forge-train" else 1
    args.steps = args.steps if args.steps is not None else int(PRESETS[args.preset]["steps.actions"])
    args.stage1_steps = args.stage1_steps if args.stage1_steps is not None else 2 * args.steps
    for name in ("steps", "stage1_steps", "batch_size", "episodes_per_setting", "save_freq", "log_freq", "eval_batch",
                 "planner_stride", "planner_samples", "curve_episodes", "eval_jobs"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.num_workers < 0:
        p.error(f"--num-workers must be >= 0, got {args.num_workers}")
    if args.table == "planner" and args.planner_dataset is None:
        p.error("--table planner needs --planner-dataset: a held-out build, e.g. forge-build-sim --tools all "
                "--settings 1,2,3 --episodes 2 --seed-offset 50000 --root data/toolhit_eval")
    if args.planner_dataset is not None and not (args.planner_dataset / "meta" / "info.json").exists():
        p.error(f"--planner-dataset {args.planner_dataset} is not a LeRobotDataset (no meta/info.json); build it "
                "with forge-build-sim --seed-offset 50000")
    args.planner = args.table == "planner" or (args.table == "all" and args.planner_dataset is not None)
    tables = list(TABLES) if args.table == "all" else [] if args.table == "planner" else [args.table]
    wanted = {t: TABLES[t] for t in tables}
    if args.methods:
        chosen = [m.strip() for m in args.methods.split(",") if m.strip()]
        valid = sorted({m for t in tables for m in TABLES[t]})
        bad = [m for m in chosen if m not in valid]
        if bad or not chosen:
            p.error(f"--methods: {bad or chosen} not in --table {args.table}; choose from {','.join(valid)}")
        if len(set(chosen)) < len(chosen):
            p.error("--methods names a method twice")
        wanted = {t: [m for m in ms if m in chosen] for t, ms in wanted.items()}
        wanted = {t: ms for t, ms in wanted.items() if ms}
    args.wanted = wanted
    return args


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    try:
        check_dataset(args)
        if args.repo_id is None:
            splits = json.loads((args.dataset / "meta" / "toolhit_splits.json").read_text())
            seen = splits.get("split_datasets", {}).get("seen", {}).get("repo_id")
            args.repo_id = seen.removesuffix("_seen") if seen else f"local/{args.dataset.name}"
        args.out.mkdir(parents=True, exist_ok=True)
        if args.planner:
            from .planner_report import run_planner

            run_planner(args)
        for table, names in args.wanted.items():
            t = run_table(table, names, args)
            args.results_dir.mkdir(parents=True, exist_ok=True)
            path = args.results_dir / f"benchmark_{table}.json"
            if path.exists() and set(names) != set(TABLES[table]):  # a subset of rows: keep the others
                old = json.loads(path.read_text())
                ob = old.get("budget", {})
                same = (ob.get("steps"), ob.get("stage1_steps"), old.get("preset"), old.get("config_version")) == \
                    (args.steps, args.stage1_steps, args.preset, t["config_version"])
                if same:
                    t["methods"] = {**{k: v for k, v in old["methods"].items() if k not in t["methods"]},
                                    **t["methods"]}
                    t["training"] = {**old.get("training", {}), **t["training"]}
                    t["evaluation"] = {**old.get("evaluation", {}), **t.get("evaluation", {})}
            t["methods"] = {n: t["methods"][n] for n in TABLES[table] if n in t["methods"]}  # the table's order
            t["missing"] = [n for n in TABLES[table] if n not in t["methods"]]
            t["hypotheses"] = hypotheses(table, t["methods"])
            path.write_text(json.dumps(t, indent=1))
            with_curve = {n: m for n, m in t["methods"].items() if len(m.get("curve", {}).get("points", [])) > 1}
            if with_curve:
                from .curves import curve_plot

                logs = {n: args.out / "logs" / f"{methods(args.out)[n].run}.log" for n in with_curve}
                curve_plot(with_curve, LABELS, logs, args.figure.parent / f"curves_{table}.png")
            print_table(t)
            print(f"wrote {path}")
        from .benchmark_report import write_report
        from .figures import loss_plot

        logs = [args.out / "logs" / f"{r}.log" for r in ("stage1", "forge")]
        if all(f.exists() for f in logs):  # the training curves of both FORGE stages, beside the success chart
            try:
                loss_plot(logs, ["stage 1: System 2 (run stage1)", "stage 2: System 1 (run forge)"],
                          args.figure.parent / "loss.png")
            except ValueError:  # runs shorter than --log-freq log no loss: no curve to draw
                pass
        write_report(args.results_dir, args.docs, args.figure)
        print(f"wrote {args.docs} and {args.figure}")
    except BenchmarkError as e:
        sys.exit(f"error: {e}")


if __name__ == "__main__":
    main()
