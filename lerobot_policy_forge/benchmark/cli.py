"""forge-benchmark: the paper's three tables on ToolHit, through LeRobot's own lerobot-train and lerobot-eval.

    forge-benchmark --dataset data/toolhit --out outputs/benchmark --table all --steps 1500

  main            Tab. 1, 4-to-3: forge, forge_full (System 1 also told x_t and the initial points), fm,
                  fm_xt (FM told x_t), dp, atm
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
Checkpoint choice (--validate-episodes N): every seed's curve checkpoints and its last are also rolled
out N times per setting on the tools the run was trained on, from --validate-seed (new scenes; the test
tools are never looked at), and each row is tested, as the last checkpoint is, at the checkpoint that
succeeded most there: the row's `chosen` rates beside its last-checkpoint ones.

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
import contextlib
import json
import sys
from pathlib import Path

from lerobot_forge.spec import SETTINGS

from .report import print_table, write_report
from .results import hypotheses
from .runner import archive_of, check_dataset, merge_rows, run_table
from .spec import LABELS, TABLES, BenchmarkError, methods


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
    p.add_argument("--methods", default=None,
                   help="comma list: only these rows (default: the table's), merged into the table's JSON "
                        "(a row on other --seeds pooled with its earlier seeds)")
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
    p.add_argument("--keypoint-history", default="absolute", choices=["absolute", "relative", "current"],
                   help="System 2's --policy.keypoint_history (stage 2 takes it from stage 1): absolute points, "
                        "offsets from x_t in motion units, or x_t alone (Eq. 2; docs/policy.md)")
    p.add_argument("--keypoint-shift", type=int, default=8,
                   help="System 2's training augmentation --policy.keypoint_shift_augment: the image and its "
                        "keypoints moved by one random offset of up to N pixels (default 8, measured at 64 px; "
                        "0: off; docs/policy.md)")
    p.add_argument("--keypoint-steps", type=int, default=None,
                   help="System 2's sampling steps --policy.keypoint_inference_steps in the runs that act on its plans "
                        "and in the planner table (default: the policy's, 1; docs/policy.md, 'How System 2 samples')")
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
                   help="comma list of training seeds: every action policy is trained once per seed (run NAME "
                        "for --train-seed, NAME_seedS for the others), rates per seed and pooled (default: --train-seed)")
    p.add_argument("--train-seed", type=int, default=1000,
                   help="System 2's training seed, and the seed whose action-policy runs keep their plain NAME")
    p.add_argument("--curve", default="0.25,0.5",
                   help="learning curve: the fractions of --steps whose checkpoints are evaluated besides the last "
                        "(first seed; --curve-episodes each); '' for none")
    p.add_argument("--curve-episodes", type=int, default=10, help="rollouts per tool x setting at curve checkpoints")
    p.add_argument("--validate-episodes", type=int, default=0,
                   help="checkpoint choice: every seed's curve checkpoints (and its last) rolled out N times per "
                        "training tool x setting (the seen tools for Tab. 1 and 2, never the test tools) from "
                        "--validate-seed; each row is also tested at its best one ('chosen'); 0: off")
    p.add_argument("--validate-seed", type=int, default=2000,
                   help="lerobot-eval --seed of the validation rollouts (the test's is --eval-seed; the builder's >= 100000)")
    p.add_argument("--eval-jobs", type=int, default=2, help="lerobot-eval processes at once")
    p.add_argument("--eval-seed", type=int, default=1000, help="lerobot-eval --seed (builder seeds are >= 100000)")
    p.add_argument("--eval-batch", type=int, default=1,
                   help="lerobot-eval --eval.batch_size: 1 is fastest on a CPU (a batch steps until its last episode "
                        "ends; benchmarks/eval_speed.py)")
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
    for flag in ("seeds", "methods"):  # given but empty (e.g. an unset shell variable): never read as the default
        if getattr(args, flag) is not None and not getattr(args, flag).replace(",", "").strip():
            p.error(f"--{flag} {getattr(args, flag)!r} is empty: name at least one, or leave the flag out for the default")
    try:
        args.seeds = [int(x) for x in (args.seeds or str(args.train_seed)).split(",") if x.strip()]
        args.curve = sorted({float(x) for x in args.curve.split(",") if x.strip()})
    except ValueError:
        p.error("--seeds is a comma list of integers, --curve a comma list of fractions in (0, 1)")
    if not args.seeds or len(set(args.seeds)) < len(args.seeds):
        p.error(f"--seeds {args.seeds}: give distinct integers")
    if args.keypoint_steps is not None and args.keypoint_steps < 1:
        p.error(f"--keypoint-steps {args.keypoint_steps}: integration steps >= 1 (or leave it out: the policy's default)")
    if args.keypoint_steps is None:  # spelled out in every run, so that a change of the policy's default never changes one
        from lerobot_forge.configuration_forge import ForgeConfig

        args.keypoint_steps = ForgeConfig.__dataclass_fields__["keypoint_inference_steps"].default
    if args.keypoint_shift < 0:
        p.error(f"--keypoint-shift {args.keypoint_shift}: a whole number of pixels >= 0 (0: off)")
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
    if args.validate_episodes < 0:
        p.error(f"--validate-episodes {args.validate_episodes}: rollouts per training tool x setting >= 1 (0: off)")
    if args.validate_episodes and not args.curve:
        p.error("--validate-episodes chooses among the --curve checkpoints: give --curve fractions (e.g. 0.25,0.5)")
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
            from .planner import run_planner

            run_planner(args)
        for table, names in args.wanted.items():
            t = run_table(table, names, args)
            args.results_dir.mkdir(parents=True, exist_ok=True)
            path = args.results_dir / f"benchmark_{table}.json"
            if path.exists():
                old = json.loads(path.read_text())
                kept = archive_of(old, t, args.results_dir, table)
                if kept is not None:  # a table of another build is not overwritten: it moves aside, whole
                    kept.write_text(path.read_text())
                    print(f"note: the table trained on build {kept.stem.rsplit('_', 1)[1]} is kept as {kept}", flush=True)
                if set(names) != set(TABLES[table]):  # a subset of rows: keep the others
                    t = merge_rows(old, t, args.out)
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
        from .plots import loss_plot

        logs = [args.out / "logs" / f"{r}.log" for r in ("stage1", "forge")]
        if all(f.exists() for f in logs):  # the training curves of both FORGE stages, beside the success chart
            with contextlib.suppress(ValueError):  # runs shorter than --log-freq log no loss: no curve to draw
                loss_plot(logs, ["stage 1: System 2 (run stage1)", "stage 2: System 1 (run forge)"],
                          args.figure.parent / "loss.png")
        write_report(args.results_dir, args.docs, args.figure)
        print(f"wrote {args.docs} and {args.figure}")
    except BenchmarkError as e:
        sys.exit(f"error: {e}")


if __name__ == "__main__":
    main()
