"""Running the benchmark: its datasets (the seen split, Tab. 3's subsets), one lerobot-train per run and
one lerobot-eval per tool and checkpoint, all resumable (a finished step is skipped, a killed one resumed
or redone); `run_table` trains and evaluates what a table needs, seed after seed."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

from lerobot_forge.spec import CONFIG_VERSION, OBS_ENV_STATE, OBS_IMAGE, OBS_KEYPOINTS, OBS_KEYPOINTS_FUTURE

from .results import cells, hypotheses, summarise
from .spec import (
    DIVERSITY_SPLITS,
    EVAL_TAGS,
    PAPER,
    BenchmarkError,
    Method,
    Run,
    methods,
    runs,
    seeded,
    seeded_name,
)
from .stats import rate

BIN = Path(sys.executable).parent


# ---------------------------------------------------------------------- datasets
def dataset_of(name: str, args) -> tuple[str, Path]:
    """(repo_id, root) of a training set."""
    from forge_datasets.dataset_format import split_root

    if name == "full":
        return args.repo_id, args.dataset
    if name == "seen":
        return f"{args.repo_id}_seen", split_root(args.dataset, "seen")
    return f"{args.repo_id}_{name}", args.out / "data" / name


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
    from forge_datasets.dataset_format import split_root

    for d in (args.dataset, split_root(args.dataset, "seen")):
        if not (d / "meta" / "info.json").exists():
            raise BenchmarkError(f"{d} is not a LeRobotDataset; build it with forge-build-sim --tools all "
                                 f"--settings 1,2,3 --root {args.dataset}")
    info = json.loads((args.dataset / "meta" / "info.json").read_text())
    needed = [OBS_KEYPOINTS, OBS_KEYPOINTS_FUTURE, OBS_ENV_STATE]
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


def system2_steps(config_json: Path) -> int | None:
    """How a saved policy samples System 2's plans (integration steps), None if it has no System 2."""
    cfg = json.loads(config_json.read_text())
    if cfg.get("type") != "forge" or cfg.get("variant", "forge") not in ("forge", "atm"):
        return None
    return cfg.get("keypoint_inference_steps") or cfg.get("num_inference_steps", 10)


def archive_of(old: dict, new: dict, results_dir: Path, table: str) -> Path | None:
    """Where a table's JSON trained on another build (content hash) than `new` is kept when `new` replaces
    it: `benchmark_{table}_build_{hash8}.json` beside it (the page shows it as that build's table; a file
    kept there before is older than `old`, which replaces it); None when both are of one build or when `old`
    predates the hash."""
    had, has = old.get("dataset", {}).get("sha256"), new.get("dataset", {}).get("sha256")
    if not had or had == has:
        return None
    return Path(results_dir) / f"benchmark_{table}_build_{had[:8]}.json"


def protocol(t: dict) -> tuple:
    """What a row's rates were measured with besides its training seeds: the test and validation rollouts
    (how many, from which seed) and the learning curve's checkpoints."""
    b = t.get("budget", {})
    return (t.get("episodes_per_setting"), t.get("eval_seed"), b.get("validate_episodes"), b.get("validate_seed"),
            b.get("curve_steps"), b.get("curve_episodes"))


def merge_seeds(a: dict, b: dict) -> dict:
    """One method's row from two invocations on disjoint training seeds (same build, budget and protocol):
    the rollouts pooled, the seeds side by side, and the learning curve of the first seed (the one it is
    drawn for); at the chosen checkpoints likewise, with every seed's validation curve and choice."""
    if min(map(int, b["seeds"])) < min(map(int, a["seeds"])):
        a, b = b, a
    by_seed = lambda d: dict(sorted(d.items(), key=lambda kv: int(kv[0])))  # noqa: E731
    row = {**b, **a, **summarise(a["results"] + b["results"]), "seeds": by_seed({**a["seeds"], **b["seeds"]})}
    if "chosen" in a:
        ca, cb = a["chosen"], b["chosen"]
        row["chosen"] = {**ca, **summarise(ca["results"] + cb["results"]),
                         "seeds": by_seed({**ca["seeds"], **cb["seeds"]}),
                         "steps": by_seed({**ca["steps"], **cb["steps"]}),
                         "validation": {**ca["validation"],
                                        "points": by_seed({**ca["validation"]["points"], **cb["validation"]["points"]})}}
    return row


def seeds_mergeable(a: dict, b: dict, old: dict, new: dict) -> str | None:
    """Why two rows of one method cannot be pooled seed by seed (None: they can)."""
    def choice(row: dict) -> dict | None:  # how the row chose its checkpoints, its seeds' curves aside
        return {k: v for k, v in row["chosen"]["validation"].items() if k != "points"} if "chosen" in row else None

    if set(a.get("seeds", {})) & set(b.get("seeds", {})) or not a.get("seeds") or not b.get("seeds"):
        return "training seeds in common"
    if protocol(old) != protocol(new):
        return "other rollouts (test or validation episodes, seeds, or curve checkpoints)"
    if {(c["tool"], c["setting"]) for c in a["results"]} != {(c["tool"], c["setting"]) for c in b["results"]}:
        return "other tools or settings (--eval-settings)"
    if a.get("system2") != b.get("system2"):
        return "another System 2"
    if choice(a) != choice(b):
        return "another checkpoint choice"
    return None


def merge_rows(old: dict, new: dict, out: Path) -> dict:
    """`new`'s rows over `old`'s (a table's JSON) when both were trained on the same build (content hash) at
    the same action-policy budget (steps, batch), preset and config version; else `new` alone, saying which
    rows it drops. A method in both, trained on other seeds with the same rollouts, is pooled seed by seed
    (`merge_seeds`: a later session adds seeds to a row); on the same seeds (a rerun) or another protocol,
    the new row replaces the old, saying so. System 2's settings (--keypoint-history, -shift, -steps) need
    not match across rows: each row that acted on System 2's plans carries its own in `system2`, and an old
    row without it is given its table's (a table's JSON before the field: sampled in 10 steps)."""
    ob, nb = old.get("budget", {}), new["budget"]
    why = None
    if (ob.get("steps"), ob.get("stage1_steps"), ob.get("batch_size"), old.get("preset"), old.get("config_version")) != \
            (nb.get("steps"), nb.get("stage1_steps"), nb.get("batch_size"), new.get("preset"), new.get("config_version")):
        why = "another budget"
    elif old.get("dataset", {}).get("sha256") != new.get("dataset", {}).get("sha256"):
        # the builder's MPPI demonstrations differ in the last bits from one CPU to another (docs/dataset.md):
        # rows trained on another build are not the same data, so they are not set side by side
        why = f"another build (content hash {str(old.get('dataset', {}).get('sha256'))[:8]}, this one " \
              f"{str(new.get('dataset', {}).get('sha256'))[:8]})"
    if why:
        dropped = sorted(set(old.get("methods", {})) - set(new["methods"]))
        if dropped:
            print(f"note: the table's rows {', '.join(dropped)} were trained on {why}: not merged into it", flush=True)
        return new
    all_methods, all_runs = methods(out), runs(out, new.get("preset", "cpu"))
    kept, rows = {}, dict(new["methods"])
    for k, v in old["methods"].items():
        run = all_methods[k].run if k in all_methods else None
        if "system2" not in v and run in all_runs and all_runs[run].needs:
            v = {**v, "system2": {"keypoint_history": ob.get("keypoint_history", "absolute"),
                                  "keypoint_shift": ob.get("keypoint_shift", 0), "stage1_steps": ob.get("stage1_steps"),
                                  "steps": v.get("system2_steps", 10)}}
        if k not in rows:
            kept[k] = v
            continue
        why_not = seeds_mergeable(v, rows[k], old, new)
        if why_not is None:
            rows[k] = merge_seeds(v, rows[k])
            print(f"note: {k}: seeds {', '.join(rows[k]['seeds'])} pooled (the earlier table's and this run's)", flush=True)
        elif dropped := sorted(set(v.get("seeds", {})) - set(rows[k].get("seeds", {}))):
            print(f"note: {k}: the earlier table's seeds {', '.join(dropped)} are replaced (this run has {why_not}); "
                  "rerun them with this run's options to pool them", flush=True)
    # the training record of every row: this invocation's runs over the old table's, except a System 2 run
    # (stage1, stage1_atm: shared by rows) that this --out holds in another version than the one the table
    # recorded (retrained on another machine, or for another table in a shared --out): the old record stays,
    # it is what the kept rows acted on, and this one is added under a name that says which rows it serves
    training, shared = dict(old.get("training", {})), {d for r in all_runs.values() for d in r.needs}
    for r, s in new["training"].items():
        if r in shared and r in training and training[r] != s:
            if s in training.values():  # recorded already, under the label of the rows that first read it
                continue
            users = [k for k in new["methods"] if k in all_methods and r in all_runs[all_methods[k].run].needs]
            label = f"{r} (for {', '.join(users)}, seeds {', '.join(map(str, nb.get('seeds', [])))})"
            print(f"note: this --out's {r} is not the run the table recorded; the table keeps that one's timings and "
                  f"adds this one's as '{label}'", flush=True)
            training[label] = s
        else:
            training[r] = s
    merged = {**new, "methods": {**kept, **rows}, "training": training,
              "evaluation": {**old.get("evaluation", {}), **new.get("evaluation", {})}}
    # the seeds the table's runs were trained on, over every invocation whose rows it holds
    merged["budget"] = {**nb, "seeds": sorted(set(ob.get("seeds", [])) | set(nb.get("seeds", [])))}
    # the wall clock of every row kept, not of this invocation's alone: the old table's intervals and this
    # invocation's (its own runs' alone, not every run of a shared --out); a table written before the
    # intervals were kept has its runs' files read where they are in this --out
    earlier = old.get("wall", {}).get("intervals", []) + new.get("wall", {}).get("intervals", [])
    legacy = set() if old.get("wall", {}).get("intervals") else \
        set(old.get("training", {})) | set(old.get("evaluation", {}))
    merged["wall"] = benchmark_wall(SimpleNamespace(out=out), legacy, earlier)
    return merged


def check_keypoint_history(run: Run, run_dir: Path, args) -> None:
    """A System 2 run already in OUT (finished or resumed) is reused: refuse it when it was trained with
    another --keypoint-history or --keypoint-shift than asked for, rather than report its plans under the
    wrong label."""
    saved = run_dir / "checkpoints" / "last" / "pretrained_model" / "config.json"
    asked_steps = next((int(f.split("=", 1)[1]) for f in run.flags if f.startswith("--policy.keypoint_inference_steps=")), None)
    if asked_steps is not None and saved.exists():  # a run acting on System 2's plans, sampled another way
        had = system2_steps(saved)
        if had is not None and had != asked_steps:
            raise BenchmarkError(f"run {run.name} in {run_dir} samples System 2's plans in {had} steps, this "
                                 f"benchmark asks for --keypoint-steps {asked_steps}: use another --out (or delete {run_dir})")
    if run.name.startswith("stage1") and saved.exists():
        cfg = json.loads(saved.read_text())
        # absent: saved before the field, trained as its default
        for flag, field, default, asked in (("--keypoint-history", "keypoint_history", "absolute", args.keypoint_history),
                                            ("--keypoint-shift", "keypoint_shift_augment", 0, args.keypoint_shift)):
            had = cfg.get(field, default)
            if had != asked:
                raise BenchmarkError(f"run {run.name} in {run_dir} was trained with {flag} {had}, this benchmark "
                                     f"asks for {asked}: use another --out (or delete {run_dir})")


def check_seed(run: Run, run_dir: Path, args) -> None:
    """A run already in OUT (finished or resumed) is reused: refuse it when lerobot-train trained it with
    another seed than this benchmark asks of that run, rather than report one seed's rates as another's."""
    saved = run_dir / "checkpoints" / "last" / "pretrained_model" / "train_config.json"
    if not saved.exists():
        return
    had, asked = json.loads(saved.read_text()).get("seed"), run.seed if run.seed is not None else args.train_seed
    if had is not None and had != asked:
        raise BenchmarkError(f"run {run.name} in {run_dir} was trained with seed {had}, this benchmark asks for "
                             f"{asked} (--seeds, --train-seed): use another --out (or delete {run_dir})")


def train(run: Run, args) -> None:
    run_dir, log = args.out / "runs" / run.name, args.out / "logs" / f"{run.name}.log"
    done, steps = last_step(run_dir), run_steps(run.name, args)
    check_keypoint_history(run, run_dir, args)
    check_seed(run, run_dir, args)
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
            side = min(info["features"][OBS_IMAGE]["shape"][:2])
            crop = int(round(side * 7 / 8))
            sized.append(f"--policy.crop_shape=[{crop},{crop}]")
        cmd = [str(BIN / args.trainer), f"--dataset.repo_id={repo_id}", f"--dataset.root={root}", *run.flags,
               *sized, f"--steps={steps}", f"--batch_size={args.batch_size}",
               f"--save_freq={save_freq(steps, args)}", f"--log_freq={args.log_freq}",
               f"--policy.device={args.device}", "--policy.push_to_hub=false", "--wandb.enable=false",
               f"--num_workers={args.num_workers}", f"--seed={run.seed if run.seed is not None else args.train_seed}", f"--output_dir={run_dir}"]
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


def eval_dir(method: Method, tool: str, args, run: str | None = None, step: int | None = None,
             kind: str = "test") -> Path:
    """OUT/eval/TAG/TOOL: TAG is the run, its env flags and the checkpoint (`@STEP`; none: the last); a
    validation rollout set (kind "val": the run's training tools, --validate-seed) adds `_val`, the test
    rollouts at a checkpoint chosen on them (kind "chosen": --episodes-per-setting, --eval-seed) `_chosen`."""
    tag = (run or method.run) + "".join(EVAL_TAGS[f] for f in method.env_flags) + (f"@{step}" if step else "")
    return args.out / "eval" / (tag + {"test": "", "val": "_val", "chosen": "_chosen"}[kind]) / tool


def validation_tools(run: Run) -> list[str]:
    """Where a run's checkpoint is chosen: new rollouts of the tools its actions were trained on (never the
    tools it is tested on)."""
    from lerobot_forge.spec import SEEN_TOOLS, TOOLS

    if run.data == "seen":
        return list(SEEN_TOOLS)
    return list(DIVERSITY_SPLITS.get(run.data, TOOLS))


def eval_command(model: Path, tool: str, episodes: int, seed: int, out: Path, settings: list[int], batch: int,
                 device: str = "cpu", env_flags: tuple[str, ...] | list[str] = ()) -> list[str]:
    """The lerobot-eval command line of checkpoint `model` on `tool`: `episodes` rollouts per setting from
    `seed`, `batch` envs stepped together (benchmarks/eval_speed.py times it)."""
    shape = json.loads((model / "config.json").read_text())["input_features"][OBS_IMAGE]["shape"]
    # as trained; the videos lerobot-eval writes at the same size (rendering them at 256 px was a third of a
    # rollout; at the observation size env.render() reuses the observation's frame)
    size = [f"--env.observation_height={shape[1]}", f"--env.observation_width={shape[2]}",
            f"--env.visualization_height={shape[1]}", f"--env.visualization_width={shape[2]}"]
    return [str(BIN / "lerobot-eval"), f"--policy.path={model}", f"--policy.device={device}", "--env.type=toolhit",
            *size, f"--env.tools=[{tool}]", f"--env.settings=[{','.join(map(str, settings))}]", *env_flags,
            f"--eval.n_episodes={episodes}", f"--eval.batch_size={min(batch, episodes)}",
            "--eval.use_async_envs=false", f"--seed={seed}", f"--output_dir={out}"]


def eval_environment(jobs: int) -> dict[str, str]:
    """The environment of one of `jobs` lerobot-eval processes run at once: torch's threads a share of the
    cores (OMP_NUM_THREADS, unless set), as two processes of two threads each on 2 cores wait on each
    other's spinning threads (a rollout 1.6-2.8x slower measured; docs/policy.md "Evaluation speed")."""
    share = str(max(1, (os.cpu_count() or 1) // max(1, jobs)))
    return {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS") or share}


def evaluate(method: Method, tool: str, args, run: str | None = None, step: int | None = None,
             episodes: int | None = None, kind: str = "test") -> Path:
    """lerobot-eval of run `run` (default: the method's) at checkpoint `step` (default: its last) on `tool`;
    kind "val" rolls out from --validate-seed (checkpoint choice), the others from --eval-seed."""
    out = eval_dir(method, tool, args, run, step, kind)
    info = out / "eval_info.json"
    if info.exists():
        return info
    if out.exists():
        shutil.rmtree(out)  # a killed evaluation: redo it
    checkpoint = f"{step:06d}" if step else "last"
    model = args.out / "runs" / (run or method.run) / "checkpoints" / checkpoint / "pretrained_model"
    log = args.out / "logs" / f"eval_{out.parent.name}_{tool}.log"
    n = episodes or args.episodes_per_setting
    seed = args.validate_seed if kind == "val" else args.eval_seed
    cmd = eval_command(model, tool, n, seed, out, args.eval_settings, args.eval_batch, args.device, method.env_flags)
    t = time.time()
    with open(log, "w") as f:
        f.write(f"$ {' '.join(cmd)}\n")
        f.flush()
        rc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, cwd=args.out,
                            env=eval_environment(args.eval_jobs)).returncode
    if rc != 0 or not info.exists():
        raise BenchmarkError(f"lerobot-eval of {method.name} on {tool} failed (exit {rc}); see the end of {log}")
    print(f"  {method.name}: evaluated {out.parent.name} on {tool} in {time.time() - t:.0f} s", flush=True)
    return info


def budget(args) -> dict:
    return {"steps": args.steps, "stage1_steps": args.stage1_steps, "batch_size": args.batch_size,
            "seeds": args.seeds, "curve_steps": curve_steps(args.steps, args), "curve_episodes": args.curve_episodes,
            "trainer": args.trainer, "eval_jobs": args.eval_jobs, "keypoint_history": args.keypoint_history,
            "validate_episodes": args.validate_episodes, "validate_seed": args.validate_seed,
            "keypoint_shift": args.keypoint_shift, "keypoint_steps": args.keypoint_steps,
            "note": "every action policy trains --steps at --batch-size; FORGE's and ATM-style's System 2 "
                    "(stage 1) --stage1-steps on the action-free data besides"}

def table_runs(names: list[str], args) -> set[str]:
    """The training runs the rows `names` use: each seed's own run and the System 2 runs it reads (stage1,
    stage1_atm), no other run of a shared --out (Table 3's, or a System 2 no row of this invocation acts on),
    so that rows merged into a table bring the timings of their own runs alone."""
    all_runs, all_methods = runs(args.out, args.preset, args.keypoint_history, args.keypoint_shift,
                                 args.keypoint_steps), methods(args.out)
    used = set()
    for n in names:
        run = all_runs[all_methods[n].run]
        used |= set(run.needs) | {seeded_name(run.name, s, args) for s in args.seeds}
    return used


def build_table(table: str, names: list[str], args, evaluated: dict[str, dict]) -> dict:
    ms = {n: evaluated[n] for n in names if n in evaluated}
    speed = {}
    for r in sorted(table_runs(names, args)):
        run_dir = args.out / "runs" / r
        if (run_dir / "benchmark_wall_s.json").exists():
            speed[r] = {**log_speed(args.out / "logs" / f"{r}.log"),
                        "wall_s": json.loads((run_dir / "benchmark_wall_s.json").read_text())["wall_s"]}
    from forge_datasets.dataset_format import dataset_identity, split_root

    seen = json.loads((split_root(args.dataset, "seen") / "meta" / "info.json").read_text())
    episodes = [json.loads(x) for x in (args.dataset / "meta" / "toolhit_episodes.jsonl").read_text().splitlines()
                if x.strip()] if (args.dataset / "meta" / "toolhit_episodes.jsonl").exists() else []
    per_group = sorted({sum(1 for e in episodes if (e["tool"], e["setting"]) == g)
                        for g in {(e["tool"], e["setting"]) for e in episodes}})
    # the dataset by repo id, size and content hash, never by a local path (meaningless on another machine)
    dataset = {**dataset_identity(args.dataset, args.repo_id), "seen_episodes": seen["total_episodes"],
               "episodes_per_tool_setting": per_group[0] if len(per_group) == 1 else per_group}
    return {"table": table, "preset": args.preset, "config_version": CONFIG_VERSION, "dataset": dataset,
            "budget": budget(args),
            "episodes_per_setting": args.episodes_per_setting, "eval_seed": args.eval_seed,
            "methods": ms, "missing": [n for n in names if n not in ms], "paper": PAPER[table],
            "hypotheses": hypotheses(table, ms), "training": speed}

def choose_checkpoint(points: dict[int, list[dict]]) -> int:
    """The step whose validation rollouts succeeded most (points: step -> cells, all of one size); ties go
    to the later checkpoint, so that a run is stopped early only where its own validation says so."""
    return max(points, key=lambda s: (sum(c["successes"] for c in points[s]), s))


def chosen_row(val: dict[int, dict[int, list]], chosen: dict[int, tuple[int, list]], tools: list[str], args) -> dict:
    """A row's rates at the checkpoint chosen on its validation rollouts, seed by seed and pooled, with the
    validation curve behind each choice."""
    pooled = [c for seed in args.seeds for c in chosen[seed][1]]
    return {**summarise(pooled),
            "seeds": {str(seed): summarise(chosen[seed][1])["overall"] for seed in args.seeds},
            "steps": {str(seed): chosen[seed][0] for seed in args.seeds},
            "validation": {"tools": tools, "episodes_per_setting": args.validate_episodes, "seed": args.validate_seed,
                           "settings": args.eval_settings,
                           "points": {str(seed): [{"step": step, **rate(sum(c["successes"] for c in cs),
                                                                      sum(c["n"] for c in cs))}
                                                  for step, cs in sorted(val[seed].items())] for seed in args.seeds}},
            "rule": "the checkpoint (of the curve's) with the most successes on new rollouts of the run's training "
                    "tools (ties: the later), then tested as the last is"}


def run_table(table: str, names: list[str], args) -> dict:
    """Train and evaluate what `table` needs (resumable), one seed after the other (each seed's runs, then
    their evaluations, --eval-jobs at a time), so that a session cut short leaves whole seeds; returns the table."""
    from concurrent.futures import ThreadPoolExecutor

    all_runs, all_methods = runs(args.out, args.preset, args.keypoint_history, args.keypoint_shift,
                                      args.keypoint_steps), methods(args.out)
    print(f"{table}: {args.steps} steps x batch {args.batch_size} per action policy (System 2 runs "
          f"{args.stage1_steps}), seeds {','.join(map(str, args.seeds))}, trainer {args.trainer}", flush=True)
    cells_of: dict[str, dict[int, list]] = {n: {} for n in names}
    curves: dict[str, dict[int, list]] = {n: {} for n in names}
    val: dict[str, dict[int, dict[int, list]]] = {n: {} for n in names}  # method -> seed -> step -> cells
    chosen: dict[str, dict[int, tuple[int, list]]] = {n: {} for n in names}  # method -> seed -> (step, test cells)
    evaluation: dict[str, dict] = {}  # run -> lerobot-eval's own seconds, rollouts
    eval_files: list[Path] = []  # every eval_info.json this invocation's rows read, for the wall clock

    def run_jobs(jobs: list[tuple]) -> list[Path]:
        """jobs: (method, tool, run, step, episodes, kind), --eval-jobs at a time; their clock counted."""
        with ThreadPoolExecutor(args.eval_jobs) as pool:
            done = list(pool.map(lambda j: evaluate(all_methods[j[0]], j[1], args, *j[2:]), jobs))
        eval_files.extend(done)
        for (_, _, run, *_), info in zip(jobs, done, strict=False):
            e = evaluation.setdefault(run, {"eval_s": 0.0, "rollouts": 0, "lerobot_eval_calls": 0})
            overall = json.loads(info.read_text())["overall"]
            e["eval_s"] += overall.get("eval_s", 0.0)
            e["rollouts"] += overall["n_episodes"]
            e["lerobot_eval_calls"] += 1
        return done

    for seed in args.seeds:
        needed: list[Run] = []
        for n in names:
            r = all_runs[all_methods[n].run]
            for dep in [all_runs[d] for d in r.needs] + [seeded(r, seed, args)]:
                if dep.name not in [x.name for x in needed]:
                    needed.append(dep)
        for r in needed:
            train(r, args)
        jobs = []  # (method, tool, run, step, episodes, kind)
        for n in names:
            m = all_methods[n]
            run = seeded(all_runs[m.run], seed, args)
            jobs += [(n, tool, run.name, None, None, "test") for tool in m.tools]
            if seed == args.seeds[0]:  # the learning curve: the first seed's earlier checkpoints
                for step in curve_steps(args.steps, args)[:-1]:
                    jobs += [(n, tool, run.name, step, args.curve_episodes, "test") for tool in m.tools]
            if args.validate_episodes:  # every seed's curve checkpoints on new rollouts of its training tools
                for step in curve_steps(args.steps, args):
                    jobs += [(n, tool, run.name, None if step == args.steps else step, args.validate_episodes, "val")
                             for tool in validation_tools(run)]
        for (n, tool, _run, step, _, kind), info in zip(jobs, run_jobs(jobs), strict=False):
            if kind == "val":
                val[n].setdefault(seed, {}).setdefault(step or args.steps, []).extend(cells(info, tool))
                continue
            if step is None:
                cells_of[n].setdefault(seed, []).extend(cells(info, tool))
            if seed == args.seeds[0]:
                curves[n].setdefault(step or args.steps, []).extend(cells(info, tool))
        if args.validate_episodes:  # the test rollouts at each run's chosen checkpoint, where it is not the last
            picks = {n: choose_checkpoint(val[n][seed]) for n in names}
            jobs = [(n, tool, seeded(all_runs[all_methods[n].run], seed, args).name, picks[n], None, "chosen")
                    for n in names if picks[n] != args.steps for tool in all_methods[n].tools]
            for n in names:
                chosen[n][seed] = (picks[n], [] if picks[n] != args.steps else list(cells_of[n][seed]))
            for (n, tool, *_), info in zip(jobs, run_jobs(jobs), strict=False):
                chosen[n][seed][1].extend(cells(info, tool))
    evaluated = {}
    for n in names:
        pooled = [c for seed in args.seeds for c in cells_of[n][seed]]
        evaluated[n] = summarise(pooled)
        evaluated[n]["seeds"] = {str(seed): summarise(cells_of[n][seed])["overall"] for seed in args.seeds}
        run = all_runs[all_methods[n].run]
        saved = args.out / "runs" / run.name / "checkpoints" / "last" / "pretrained_model" / "config.json"
        if saved.exists() and system2_steps(saved) is not None:  # the System 2 whose plans this row acted on
            evaluated[n]["system2"] = {"keypoint_history": args.keypoint_history, "keypoint_shift": args.keypoint_shift,
                                       "stage1_steps": args.stage1_steps, "steps": system2_steps(saved)}
        from .curves import learning_curve

        evaluated[n]["curve"] = learning_curve(curves[n], args.out / "logs" / f"{run.name}.log")
        if args.validate_episodes:
            evaluated[n]["chosen"] = chosen_row(val[n], chosen[n], validation_tools(run), args)
    t = build_table(table, names, args, evaluated)
    t["evaluation"] = evaluation
    t["wall"] = benchmark_wall(args, set(t["training"]), eval_files=eval_files)
    return t


def benchmark_wall(args, run_names: set[str], earlier: list | tuple = (), eval_files: list[Path] | None = None) -> dict:
    """The benchmark's wall clock, from its files: the union of its runs' training intervals (each run's
    benchmark_wall_s.json, ending when it was written) and its evaluations' (lerobot-eval's own clock,
    ending when eval_info.json was written), so that a run reused from an earlier session, or the hours
    between two sessions, are not counted as time this table took; `span_s`: first start to last end.
    The intervals are kept (`intervals`), so that a table merged from several invocations (`earlier`: the
    intervals of the rows it keeps) counts the time of all of them, once. `eval_files`: the evaluations to
    count (None: every evaluation of `run_names` in OUT, at any checkpoint, with any env tag)."""
    spans = [tuple(s) for s in earlier]
    if eval_files is None:
        tag = {r: re.compile(rf"{re.escape(r)}({'|'.join(map(re.escape, EVAL_TAGS.values()))})*(@\d+)?(_val|_chosen)?")
               for r in run_names}  # run forge's evaluations, not forge_full's or forge_seed1001's
        eval_files = [f for f in (args.out / "eval").glob("*/*/eval_info.json")
                      if any(t.fullmatch(f.parent.parent.name) for t in tag.values())]
    for r in run_names:
        wall = args.out / "runs" / r / "benchmark_wall_s.json"
        if wall.exists():
            end = wall.stat().st_mtime
            spans.append((end - json.loads(wall.read_text())["wall_s"], end))
    for f in sorted(set(eval_files)):  # a checkpoint evaluated twice in one invocation counts once
        end = f.stat().st_mtime
        spans.append((end - json.loads(f.read_text())["overall"].get("eval_s", 0.0), end))
    if not spans:
        return {}
    union: list[list[float]] = []
    for a, b in sorted(spans):
        if union and a <= union[-1][1]:
            union[-1][1] = max(union[-1][1], b)
        else:
            union.append([a, b])
    return {"wall_s": sum(b - a for a, b in union), "span_s": union[-1][1] - union[0][0],
            "note": "the union of its training and evaluation intervals: time spent in it, not the hours "
                    "between sessions",
            "intervals": [[round(a, 1), round(b, 1)] for a, b in union]}
