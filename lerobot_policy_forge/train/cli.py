"""forge-train: LeRobot's `lerobot-train`, unchanged, with the training dataset held in memory.

    forge-train --dataset.repo_id=local/toolhit --dataset.root=DIR --policy.type=forge ...  (lerobot-train's flags)

Every flag, the loop, the checkpoints and their resume are lerobot-train's; the one difference is where a
sample comes from: `InMemoryLeRobotDataset` decodes every frame once at start and answers each sample by
tensor indexing (docs/policy.md, "Training speed", has the measured gain). With data in memory a
DataLoader worker only costs a core, so `--num_workers` defaults to 0 here (lerobot-train's is 4).

A killed run continues with the same command plus `--resume=true`: forge-train finds the run's last
checkpoint in its --output_dir and hands lerobot-train the `--config_path` it wants for that.
"""

from __future__ import annotations

import sys
from pathlib import Path


def flag(argv: list[str], name: str) -> str | None:
    """The value of --name=VALUE or --name VALUE in argv (the last one given), else None."""
    value = None
    for i, a in enumerate(argv):
        if a.startswith(f"--{name}="):
            value = a.split("=", 1)[1]
        elif a == f"--{name}" and i + 1 < len(argv):
            value = argv[i + 1]
    return value


def resumed(argv: list[str]) -> list[str]:
    """argv for lerobot-train: unchanged for a new run; for an --output_dir that holds a stopped run, with
    --resume=true, that run's saved config (the flags it was started with) and the overrides lerobot-train
    takes on a resume; without --resume=true a one-line refusal that says what to add."""
    out, resume = flag(argv, "output_dir"), (flag(argv, "resume") or "false").lower() in ("true", "1", "yes")
    if out is None or flag(argv, "config_path") is not None or not Path(out).exists():
        return argv
    saved = Path(out) / "checkpoints" / "last" / "pretrained_model" / "train_config.json"
    if not saved.exists():
        raise SystemExit(f"forge-train: --output_dir {out} exists but holds no checkpoint (a run stopped before its "
                         "first save?): remove it, or choose another --output_dir")
    step = (Path(out) / "checkpoints" / "last").resolve().name
    if not resume:
        raise SystemExit(f"forge-train: --output_dir {out} holds a run stopped at step {step.lstrip('0') or 0}: add "
                         "--resume=true to continue it, or choose another --output_dir")
    keep = [a for a in argv if a.split("=", 1)[0] in ("--steps", "--num_workers", "--save_freq", "--log_freq")]
    print(f"forge-train: resuming {out} from step {step.lstrip('0') or 0} with the flags it was started with "
          f"({saved})", flush=True)
    return ["--resume=true", f"--config_path={saved}", *keep]


def in_memory(make_train_eval_datasets):
    """Wrap LeRobot's dataset factory so that both datasets it returns are held in memory."""
    from .memory import InMemoryLeRobotDataset

    def make(cfg):
        if cfg.dataset.streaming:
            raise SystemExit("forge-train: --dataset.streaming=true streams from the Hub, nothing to hold in memory: "
                             "use lerobot-train")
        train, evaluation = make_train_eval_datasets(cfg)
        return InMemoryLeRobotDataset(train), (InMemoryLeRobotDataset(evaluation) if evaluation is not None else None)

    return make


def main(argv: list[str] | None = None) -> None:
    import lerobot.scripts.lerobot_train as lerobot_train

    argv = resumed(list(sys.argv[1:] if argv is None else argv))
    steps = flag(argv, "steps")
    if steps is not None and (not steps.lstrip("-").isdigit() or int(steps) < 1):
        # lerobot-train would train nothing and exit 0 (--steps=-1) or divide by zero (--steps=0)
        raise SystemExit(f"forge-train: --steps={steps}: the number of updates, a whole number >= 1")
    if not any(a.startswith("--num_workers") for a in argv):
        argv.append("--num_workers=0")
    # LeRobot builds the training dataset inside train() with no hook for another dataset class; the
    # factory it calls is replaced for this process only, the rest of lerobot-train runs as shipped
    lerobot_train.make_train_eval_datasets = in_memory(lerobot_train.make_train_eval_datasets)
    sys.argv = [sys.argv[0], *argv]
    lerobot_train.main()


if __name__ == "__main__":
    main()
