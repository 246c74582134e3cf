"""The benchmark's design as data: its tables and their rows (methods), the training runs behind them
(flags, datasets, what each run needs), the paper's numbers to compare with, and the baselines' flags.
`runner.py` executes it, `results.py` judges it, `report.py` writes it down, `cli.py` is forge-benchmark."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from lerobot_forge.spec import TOOLS, UNSEEN_TOOLS

TABLES = {
    "main": ["forge", "forge_full", "fm", "fm_xt", "dp", "atm"],
    "representation": ["fm", "fm_affordance", "fm_keypoints"],
    "diversity": ["forge_1to6", "forge_4to3", "forge_6to1"],
    # not in the paper: the main table's FORGE checkpoint told keypoints from the online tracker a robot runs
    "tracking": ["forge", "forge_tracked"],
}
LABELS = {
    "forge": "FORGE", "forge_full": "FORGE, System 1 also told x_t and the initial points",
    "fm": "FM", "fm_xt": "FM + x_t", "dp": "DP (LeRobot diffusion)",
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
# benchmark run: the plan X^_{t+1:t+H} alone (the default before 2026-12-24), or [x_t, plan] and the
# initial points (the default since)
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
    seed: int | None = None  # lerobot-train --seed (None: --train-seed)


def seeded(run: Run, seed: int, args) -> Run:
    """The run of an action policy trained with `seed`: NAME for --train-seed (1000 unless given), NAME_seedS
    for every other seed, whichever of --seeds comes first, so that a run's name means one seed in every
    invocation on one OUT (a later session's --seeds 1001,1002 beside an earlier --seeds 1000). Seeds vary
    System 1's training (initialisation, batches, perturbations, plan samples); the System 2 runs it needs
    (stage1, stage1_atm) are one run each, trained with --train-seed and shared by every seed."""
    return Run(seeded_name(run.name, seed, args), run.data, run.flags, run.needs, seed)


def seeded_name(name: str, seed: int, args) -> str:
    return name if seed == args.train_seed else f"{name}_seed{seed}"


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
        "forge": Method("forge", "forge", list(UNSEEN_TOOLS)),
        "forge_full": Method("forge_full", "forge_full", list(UNSEEN_TOOLS)),
        "fm": Method("fm", "fm", list(UNSEEN_TOOLS)), "fm_xt": Method("fm_xt", "fm_xt", list(UNSEEN_TOOLS)),
        "dp": Method("dp", "dp", list(UNSEEN_TOOLS)), "atm": Method("atm", "atm", list(UNSEEN_TOOLS)),
        "fm_affordance": Method("fm_affordance", "fm_affordance", list(UNSEEN_TOOLS)),
        "fm_keypoints": Method("fm_keypoints", "fm_keypoints", list(UNSEEN_TOOLS), ["--env.oracle_keypoints=true"]),
        "forge_1to6": Method("forge_1to6", "forge_1to6", others),
        "forge_4to3": Method("forge_4to3", "forge", list(UNSEEN_TOOLS)),
        "forge_6to1": Method("forge_6to1", "forge_6to1", ["book"]),
        "forge_tracked": Method("forge_tracked", "forge", list(UNSEEN_TOOLS), ["--env.keypoint_source=tracked"]),
    }


def runs(out: Path, preset: str, keypoint_history: str = "absolute", keypoint_shift: int = 0,
         keypoint_steps: int | None = None) -> dict[str, Run]:
    """Every training run; `keypoint_history`, `keypoint_shift` and `keypoint_steps` are System 2's
    (forge-benchmark --keypoint-history, --keypoint-shift, --keypoint-steps): stage 2 takes the first from
    its stage 1, the second is stage-1 training alone, the third how the runs acting on System 2's plans
    sample them (None: the policy's default)."""
    from lerobot_forge.presets import train_flags

    def forge(stage: str) -> list[str]:
        own = [f for f in train_flags(preset, stage) if not f.startswith(("--steps", "--policy.scheduler_decay_steps",
                                                                            "--batch_size"))]
        return ["--policy.type=forge", f"--policy.stage={stage}", *own]

    def stage1(name: str) -> str:
        return f"--policy.keypoint_model_path={out / 'runs' / name / 'checkpoints' / 'last' / 'pretrained_model'}"

    s2 = forge("actions")
    # the runs that act on System 2's plans (stage 2 of forge and atm) sample them with `keypoint_steps`
    plans = [] if keypoint_steps is None else [f"--policy.keypoint_inference_steps={keypoint_steps}"]
    s1 = [*forge("keypoints"), f"--policy.keypoint_history={keypoint_history}",
          f"--policy.keypoint_shift_augment={keypoint_shift}"]
    return {
        "stage1": Run("stage1", "full", s1),
        "stage1_atm": Run("stage1_atm", "full", [*s1, "--policy.variant=atm"]),
        "forge": Run("forge", "seen", [*s2, *plans, stage1("stage1"), *PLAN_ONLY], ["stage1"]),
        "forge_full": Run("forge_full", "seen", [*s2, *plans, stage1("stage1"), *FULL_CONDITION], ["stage1"]),
        "fm": Run("fm", "seen", [*s2, "--policy.variant=fm"]),
        # FM told the current keypoints as forge_full's System 1 is: what the plan adds beyond x_t
        "fm_xt": Run("fm_xt", "seen", [*s2, "--policy.variant=fm", "--policy.fm_current_keypoints=true"]),
        "dp": Run("dp", "seen", DP_FLAGS[preset]),
        "atm": Run("atm", "seen", [*s2, *plans, "--policy.variant=atm", stage1("stage1_atm")], ["stage1_atm"]),
        "fm_affordance": Run("fm_affordance", "seen", [*s2, "--policy.variant=fm_affordance",
                                                       f"--policy.affordance_dir={out / 'affordance'}"]),
        # FM's inputs (the initial points) and x_t, plus the oracle trajectory
        "fm_keypoints": Run("fm_keypoints", "seen", [*s2, "--policy.variant=gt_keypoints", *FULL_CONDITION]),
        "forge_1to6": Run("forge_1to6", "hammer", [*s2, *plans, stage1("stage1"), *PLAN_ONLY], ["stage1"]),
        "forge_6to1": Run("forge_6to1", "all_but_book", [*s2, *plans, stage1("stage1"), *PLAN_ONLY], ["stage1"]),
    }


DIVERSITY_SPLITS = {"hammer": ["hammer"], "all_but_book": [t for t in TOOLS if t != "book"]}

EVAL_TAGS = {"--env.oracle_keypoints=true": "_oracle", "--env.keypoint_source=tracked": "_tracked"}

