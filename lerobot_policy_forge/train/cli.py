"""forge-train: LeRobot's `lerobot-train`, unchanged, with the training dataset held in memory.

    forge-train --dataset.repo_id=local/toolhit --dataset.root=DIR --policy.type=forge ...  (lerobot-train's flags)

Every flag, the loop, the checkpoints and their resume are lerobot-train's; the one difference is where a
sample comes from: `InMemoryLeRobotDataset` decodes every frame once at start and answers each sample by
tensor indexing (docs/policy.md, "Training speed", has the measured gain). With data in memory a
DataLoader worker only costs a core, so `--num_workers` defaults to 0 here (lerobot-train's is 4).
"""

from __future__ import annotations

import sys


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

    argv = list(sys.argv[1:] if argv is None else argv)
    if not any(a.startswith("--num_workers") for a in argv):
        argv.append("--num_workers=0")
    # LeRobot builds the training dataset inside train() with no hook for another dataset class; the
    # factory it calls is replaced for this process only, the rest of lerobot-train runs as shipped
    lerobot_train.make_train_eval_datasets = in_memory(lerobot_train.make_train_eval_datasets)
    sys.argv = [sys.argv[0], *argv]
    lerobot_train.main()


if __name__ == "__main__":
    main()
