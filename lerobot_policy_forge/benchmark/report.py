"""docs/benchmark.md and docs/figures/benchmark.png from benchmarks/results/benchmark_*.json.

Written by `forge-benchmark` after every table (and by `python -m lerobot_policy_forge.benchmark.report`):
nothing on the page is typed by hand but the prose; every number comes from the JSON files.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from lerobot_forge.spec import SETTINGS

from .spec import LABELS, TABLES
from .stats import fmt, one_sided_p, rate, sign_test_p

TITLES = {"main": "Table 1: unseen-tool success, 4-to-3 (hammer, tobject, pickaxe, mustard -> scoop, shoe, book)",
          "representation": "Table 2: the condition of the execution policy (FM + ...), unseen tools",
          "diversity": "Table 3: action-labelled tool diversity (stage 2 on 1, 4 or 6 tools)",
          "tracking": "Deployment check (not in the paper): FORGE with the simulator's keypoints vs the online tracker's"}

PLANNER_INTRO = """How good are the plans FORGE acts on? `forge-benchmark --table planner --planner-dataset DIR`
measures System 2 (run `stage1`) at every checkpoint it saved, on held-out episodes of all 7 tools
x 3 settings (`forge-build-sim --seed-offset 50000`: seeds no training build holds): the pixel error
of its plans against the recorded keypoints over t+1..t+8 (ADE), at t+8 (FDE) and of the hitting
point alone, for one sample and for the mean of the samples, against copying x_t (standing still),
constant velocity from the history (x_{t-1} -> x_t, continued) and a linear least-squares fit of
the next 8 displacements on the history's displacements (fitted on the training build: how much of
the future the keypoint history alone predicts, with no image). Seen: hammer, tobject, pickaxe,
mustard; unseen: scoop, shoe, book (System 2 trains on all 7 tools' action-free data, as the paper's
stage 1; the episodes here are new). The paper's System 2 is judged by one sample (FORGE acts on one).
Every checkpoint is also measured on as many frames of the episodes it trained on: a planner far
better there than on new episodes has memorised its training set.
"""

INTRO = """# Benchmark: the paper's three tables on ToolHit

```bash
forge-build-sim --tools all --settings 1,2,3 --episodes 10 --image-size 64 --root data/toolhit64 --repo-id local/toolhit64
forge-benchmark --dataset data/toolhit64 --out outputs/benchmark --table main --methods forge,fm \\
    --steps 8000 --seeds 1000,1001,1002 --episodes-per-setting 30 --save-freq 2000 \\
    --validate-episodes 10 --results-dir benchmarks/results --docs docs/benchmark.md --figure docs/figures/benchmark.png
```

drives LeRobot's own training loop and `lerobot-eval` (no forked loops) for every row of the
paper's Tables 1-3 on ToolHit-v0 (strict scoring, docs/env.md), then writes the tables' JSON
(`benchmark_{main,representation,diversity,planner}.json`), a page like this one and its figures:
under `--out` by default, here into this repository's `benchmarks/results/` and `docs/`. `--dataset` is a `forge-build-sim --tools all --settings 1,2,3` root
(`DIR_seen` beside it holds the 4 seen tools). Training runs through `forge-train`
(`--trainer`, default): `lerobot-train` itself, unchanged, with the training set held in memory
(docs/policy.md, "Training speed"; the same for every method). Every action policy is trained once
per `--seeds` seed (run `NAME` for `--train-seed`, 1000, and `NAME_seedS` for the others, in every
invocation; System 2, run `stage1`, is one run shared by the seeds, trained with `--train-seed`) and evaluated at its last checkpoint with `--episodes-per-setting` rollouts per tool x
setting; the first seed's run also at the `--curve` fractions of its budget (1/4 and 1/2 by default,
`--curve-episodes` 10 rollouts each): the learning curve. Every run has its own LeRobot `output_dir`
under `--out/runs/`; a finished run is skipped, a killed one continues with `--resume=true` from its
last checkpoint (`--save-freq`), a killed evaluation is redone for that tool only, and rerunning a
finished benchmark only rewrites the tables. Other options: `--table
main|representation|diversity|tracking|planner|all`, `--methods` (a subset of rows, merged into the
table's JSON when the action policies' budget and the build match; a row that acted on System 2's plans
names the System 2 it had; a row run again on other `--seeds` with the same rollouts is pooled with its
earlier seeds, so that later sessions add seeds; a table of another build is kept as `benchmark_TABLE_build_HASH.json`), `--preset cpu|paper`, `--stage1-steps` (System 2's, twice
`--steps` by default as the paper's 240k vs 120k), `--planner-dataset` (held-out episodes for the
planner table), `--keypoint-history`, `--keypoint-shift` and `--keypoint-steps` (System 2's history
input, training augmentation, default 8 px, and sampling steps, default the policy's 1; docs/policy.md), `--batch-size`, `--eval-seed` (1000; the builder's seeds are >= 100000, so
evaluation never replays a training episode), `--eval-jobs` (lerobot-eval processes at once, 2),
`--eval-batch` (lerobot-eval's envs stepped together, 1: the fastest on a CPU, docs/policy.md "Evaluation speed"),
`--validate-episodes N` (checkpoint choice: every seed's curve checkpoints and its last also rolled out N
times per setting on new scenes of the tools it trained on, from `--validate-seed` 2000, and the row tested,
as the last is, at the best of them: its `chosen` rates; the test tools are never looked at), `--device`.

## The methods

All get the same inputs as FORGE, as the paper states (Sec. 4.1): the camera image, the 23-D
`observation.state` and the initial hitting and target points (`observation.environment_state`);
all train for the same `--steps` at the same `--batch-size` on the same episodes.

| key | what it is |
|---|---|
| `forge` | FORGE: System 2 (`--policy.stage=keypoints`, displacement coordinates, history 8) on all 7 tools' action-free keypoints (run `stage1`, `--stage1-steps`), frozen; System 1 on the 4 seen tools conditioned on System 2's plan X^_{t+1:t+8} (one Euler step from fresh noise at every visit, perturbed 1-5 px with p = 0.5) alone (`--policy.condition_current_keypoints=false --policy.condition_initial_points=false`: the policy's default until 2026-12-24, and the row H1 and H3 are judged on) |
| `forge_full` | the same System 2, System 1 also told the current keypoints x_t (the plan then enters as its motion from x_t: Eq. 5's X_{t:t+H}) and the initial hitting and target points that the baselines are told (`--policy.condition_current_keypoints=true --policy.condition_initial_points=true`): the policy's default since 2026-12-24, chosen on Table 1's 8000-step rows (docs/policy.md, "System 1's default condition") |
| `fm` | `--policy.variant=fm`: System 1's network end to end, conditioned on the initial hitting and target points |
| `fm_xt` | `fm` also told the current keypoints x_t (`--policy.fm_current_keypoints=true`), as `forge_full`'s System 1 is: the control that separates the plan from x_t |
| `dp` | LeRobot's own `diffusion`, CPU-sized: no history, ResNet18 from scratch with group norm, U-Net (128, 256, 512), horizon 16 / 8 actions, DDIM 10 steps, the initial points normalised MIN_MAX as the state (an `ENV` entry: LeRobot's diffusion has none and would feed raw pixels; the `cpu` entry of `DP_FLAGS` in `lerobot_policy_forge/benchmark/spec.py`) |
| `atm` | ATM-style (`--policy.variant=atm`): a track predictor (run `stage1_atm`) trained on the same action-free data to predict the future tracks of the 5 tool points only, from the image and those points; System 1 conditioned on the predicted tracks and the initial hitting and target points |
| `fm_affordance` | `fm` plus the tool's affordance image (side view, hitting region red, grasp green; `python -m forge_datasets.affordance`) through its own image encoder, a time-invariant condition (Appx. A) |
| `fm_keypoints` | System 1 conditioned on pre-extracted keypoint trajectories (`--policy.variant=gt_keypoints`), with x_t and the initial points as `forge`: in training the demonstration's own future keypoints, perturbed as FORGE's plans are; in evaluation those of an MPPI demonstration planned from the same test seed, from the place along it nearest the current keypoints (`--env.oracle_keypoints=true`: a policy that lags is told the future of the state it is in, not of elapsed time) |
| `forge_1to6`, `forge_6to1` | FORGE with System 1 on the hammer only (tested on the other 6) or on all but the book (tested on the book); the same System 2 (`stage1`) |
| `forge_tracked` | the FORGE row's checkpoint (the main table's FORGE run, trained at the table's budget) evaluated with `--env.keypoint_source=tracked`: keypoints from the online tracker a robot runs (docs/deploy.md: `OnlineKeypoints` with the converter's default tracker), only the first frame's hitting and target points from the simulator (and its 5 tool points as more clicks on the tool where GrabCut from those two finds only a speck; its tool mask where even then it does) |

**How `atm` departs from ATM** (Wen et al. 2023): ATM's track transformer is pretrained on
LIBERO-90 videos with CoTracker tracks of a random grid of 32 points and conditioned on language;
ours is FORGE's own flow-matching System 2 network trained on ToolHit's action-free data (all 7
tools), and its points are the 5 tool points (tool mask + farthest-point sampling), none of which is
the hitting or the target point. It keeps what the paper's comparison tests: keypoint tracks that
carry no functional meaning, against FORGE's hitting and target points. Its System 1 is told the
initial hitting and target points as every baseline is.

**Departures from the paper.** The CPU preset (`--preset cpu`: a small conv encoder, 4M
parameters, the paper's history 8 of state and keypoints; DP without history, since its history
is images that LeRobot decodes and DP encodes one by one) and a budget of a few thousand steps
instead of 240k + 120k at ResNet18 width, so the absolute rates are not the paper's. Training seeds
(`--seeds`) vary System 1's training (initialisation, batches, perturbations, plan samples); FORGE's
System 2 is one stage-1 run shared by them. The benchmark's 64-px build has 10 demonstrations per
tool x setting (210), a third of the paper's 630. The affordance images are drawn from the tools' geometry,
not hand-annotated photographs, and show the whole strikable boundary (each episode's designated
point is the `environment_state` every method gets). Human video prompts cannot be reproduced (no
human videos). The oracle keypoints of `fm_keypoints` are an MPPI demonstration's from the test
seed (the paper's "pre-extracted" trajectories); a policy that drifts from it keeps being told it
(from the nearest place along it). System 2 flows displacements from x_t, (X - x_t) / sigma
(sigma from the training data), rather than absolute keypoints: the same Eq. 2 in shifted, scaled
coordinates (docs/policy.md). Stage 2 samples a fresh plan at every visit of a frame, as the
paper does; System 2's frozen condition of a frame is computed once (nothing in the math changes).
Both FORGE's and LeRobot's diffusion schedulers warm the learning rate up linearly over 500 steps:
with `--steps 500` every method trains its whole run in warm-up (the same for all, but far from
converged), so a run at that budget compares methods early in training, not trained policies.

**Hypotheses.** Each comparison is tested one-sided at 0.05 in two ways, both printed: the pooled
two-proportion z-test, which counts every rollout as an independent coin, and the **seed-aware** test
that decides: a cluster bootstrap over the rows' training seeds with the evaluation scenes resampled and
kept paired (every seed of every row is rolled out on the same scenes; `lerobot_policy_forge/benchmark/seed_stats.py`).
A hypothesis is *held* when every comparison it needs is significant by the seed-aware test in the
paper's direction, *contradicted* when one is significant the other way, *not held* otherwise.
"""


def table_markdown(t: dict) -> str:
    tools = list(dict.fromkeys(c["tool"] for m in t["methods"].values() for c in m["results"]))
    head = ["method"] + [f"{tool} S{s}" for tool in tools for s in SETTINGS] + [f"{tool}" for tool in tools] + \
        ["overall (95 % CI)", "per training seed", "learning curve", "paper"]
    s2 = {name: m.get("system2") or budget_system2(t, name) for name, m in t["methods"].items()}
    with_s2 = any(s2.values())
    if with_s2:  # which System 2 each row acted on (how trained, how sampled): rows may differ
        head.insert(-1, "System 2 it acted on")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, m in t["methods"].items():
        by: dict[tuple, dict] = {}  # a cell per (tool, setting), pooled over the training seeds' cells
        for cell in m["results"]:
            b = by.setdefault((cell["tool"], cell["setting"]), {"successes": 0, "n": 0})
            b["successes"] += cell["successes"]
            b["n"] += cell["n"]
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
        if with_s2:
            row.append(system2_label(s2[name]) if s2[name] else "--")
        row.append(f"{t['paper'][name]['avg']:.2f}" if name in t["paper"] else "--")
        lines.append("| " + " | ".join(row) + " |")
    if t["table"] == "representation":
        lines.append("| FM + human video prompts | " + " | ".join(["--"] * (len(head) - 5)) + " | -- | -- |" +
                     " | not reproducible: no human videos | 0.19 |")
    return "\n".join(lines)


def budget_system2(t: dict, name: str) -> dict | None:
    """The System 2 a row of a table's JSON acted on when the row does not say (written before rows carried
    `system2`): its table's budget, sampled in 10 steps as the code then did; None for a row without one."""
    from .spec import methods, runs

    method = methods(Path(".")).get(name)
    run = method.run if method else None
    if run is None or not runs(Path("."), t.get("preset", "cpu"))[run].needs or "stage1_steps" not in t.get("budget", {}):
        return None
    b = t["budget"]
    return {"keypoint_history": b.get("keypoint_history", "absolute"), "keypoint_shift": b.get("keypoint_shift", 0),
            "stage1_steps": b["stage1_steps"], "steps": t["methods"][name].get("system2_steps", 10)}


def variant_markdown(main: dict, variant: dict, source: str, base: str = "Table 1") -> str:
    """A FORGE row retrained on another System 2 at the main table's budget, seed by seed beside the main
    table's FORGE and FM of the same seeds (one-sided two-proportion z-tests). `main` is the table of the
    variant's own build; `base` names it in the column heads."""
    v = variant["methods"].get("forge")
    if v is None or main["budget"].get("steps") != variant["budget"].get("steps"):
        return ""
    b = variant["budget"]
    label = system2_label(v.get("system2") or budget_system2(variant, "forge"))
    old_label = system2_label(main["methods"]["forge"].get("system2") or budget_system2(main, "forge")) \
        if "forge" in main["methods"] else "--"
    seeds = ",".join(map(str, b["seeds"]))
    lines = [f"### FORGE on another System 2 ({source})\n",
             f"`forge-benchmark --table main --methods forge --seeds {seeds} --steps {b['steps']} --keypoint-shift "
             f"{b.get('keypoint_shift', 0)} --keypoint-steps {b.get('keypoint_steps')}`: the FORGE row retrained at the "
             f"table's budget on System 2 {label}, on the same build, against that table's FORGE ({old_label}) "
             "and FM of the same training seeds, 30 rollouts per unseen tool x setting; p: one-sided two-proportion "
             "z-test that this row is higher.\n",
             f"| seed | FORGE, this System 2 | FORGE, {base} | p | FM, {base} | p |", "|---|---|---|---|---|---|"]
    for seed, r in v.get("seeds", {}).items():
        cells = [f"{seed}", fmt(r["successes"], r["n"])]
        for other in ("forge", "fm"):
            o = main["methods"].get(other, {}).get("seeds", {}).get(seed)
            cells += [fmt(o["successes"], o["n"]), p_text(one_sided_p(r['successes'], r['n'], o['successes'], o['n']))] \
                if o else ["--", "--"]
        lines.append("| " + " | ".join(cells) + " |")
    seeds_of = v.get("seeds", {})
    if len(seeds_of) > 1:  # the seeds pooled, against the same seeds of the other rows (where all are there)
        k, n = sum(r["successes"] for r in seeds_of.values()), sum(r["n"] for r in seeds_of.values())
        cells = ["all (pooled)", fmt(k, n)]
        for other in ("forge", "fm"):
            o = [main["methods"].get(other, {}).get("seeds", {}).get(seed) for seed in seeds_of]
            if all(o):
                ok, on = sum(x["successes"] for x in o), sum(x["n"] for x in o)
                cells += [fmt(ok, on), p_text(one_sided_p(k, n, ok, on))]
            else:
                cells += ["--", "--"]
        lines.append("| " + " | ".join(cells) + " |")
    curve = v.get("curve", {})
    if curve.get("points"):
        lines.append("\nLearning curve (first seed): " + ", ".join(
            f"{p['step']}: {p['successes']}/{p['n']}" for p in curve["points"]) + f" ({curve['verdict']}).")
    return "\n".join(lines) + "\n"


def dataset_line(t: dict) -> str:
    """A table's training build in one sentence: repo id, size, content hash and, where the build recorded
    it, the MuJoCo release and CPU it was made with."""
    d = t["dataset"]
    w = d.get("built_with")
    return (f"Dataset: `{d['repo_id']}`, {d['episodes']} MPPI demonstrations, {d['frames']} frames, content hash "
            f"{build_hash(t)}" + (f", built with MuJoCo {w['mujoco']} on {w['cpu'].get('model name', w['machine'])}"
                                   if w else "") + ".\n")


def chosen_markdown(t: dict, source: str, main: dict | None = None, own_file: bool = True) -> str:
    """The rows of a table run with --validate-episodes, each at the checkpoint its validation rollouts (new
    scenes of its training tools) chose and at its last, seed by seed; `main`: Table 1 of the same build,
    whose last-checkpoint rows of the same seeds these should equal (the benchmark is deterministic on one
    machine: a mismatch says so). `own_file`: the rows are a file of their own, not the table on the page
    above (whose dataset, H1 and curves the page already shows)."""
    rows = {n: m for n, m in t["methods"].items() if "chosen" in m}
    if not rows:
        return ""
    any_row = next(iter(rows.values()))["chosen"]
    v, b = any_row["validation"], t["budget"]
    # one command per set of training seeds: rows pooled over later sessions need not share the table's seeds
    by_seeds: dict[str, list[str]] = {}
    for n, m in rows.items():
        by_seeds.setdefault(",".join(m.get("seeds") or map(str, b["seeds"])), []).append(n)
    commands = " and ".join(f"`forge-benchmark --table {t['table']} --methods {','.join(ms)} --seeds {ss} "
                            f"--steps {b['steps']} --validate-episodes {v['episodes_per_setting']}`"
                            for ss, ms in by_seeds.items())
    # Table 3's rows train on 1, 4 or 6 tools: each is validated on its own
    tools = {n: ", ".join(m["chosen"]["validation"]["tools"]) for n, m in rows.items()}
    tools_said = (next(iter(tools.values())) if len(set(tools.values())) == 1
                  else "per row: " + "; ".join(f"{LABELS.get(n, n)} {ts}" for n, ts in tools.items()))
    lines = [f"### Checkpoints chosen on the training tools ({source})\n",
             f"{commands}: every seed's run rolled out at "
             f"its checkpoints {', '.join(map(str, b['curve_steps']))} on new scenes of the tools it was trained on "
             f"({tools_said}; {v['episodes_per_setting']} rollouts per tool x setting from seed {v['seed']}; "
             "the test tools never looked at), then tested on the unseen tools, as its last checkpoint is "
             f"({t['episodes_per_setting']} rollouts per tool x setting from seed {t['eval_seed']}), at the checkpoint "
             "that succeeded most there (ties: the later). Early stopping on validation rollouts, the choice a "
             "reviewer accepts; choosing on the test tools' curve would not be.\n",
             *([dataset_line(t)] if main is None and t.get("dataset") and own_file else []),
             "| method | seed | validation success per checkpoint | chosen | unseen tools, chosen checkpoint | unseen tools, last checkpoint |",
             "|---|---|---|---|---|---|"]
    for n, m in rows.items():
        c = m["chosen"]
        for seed, pts in c["validation"]["points"].items():
            last = m["seeds"][seed]
            same = main["methods"].get(n, {}).get("seeds", {}).get(seed) if main else None
            note = "" if same is None else (" (= Table 1's)" if (same["successes"], same["n"]) == (last["successes"], last["n"])
                                            else f" (Table 1's: {same['successes']}/{same['n']})")
            lines.append(f"| {LABELS.get(n, n)} | {seed} | " + ", ".join(f"{p['step']}: {p['successes']}/{p['n']}" for p in pts)
                         + f" | {c['steps'][seed]} | {fmt(c['seeds'][seed]['successes'], c['seeds'][seed]['n'])} | "
                         + fmt(last["successes"], last["n"]) + note + " |")
        if len(c["seeds"]) > 1:
            lines.append(f"| {LABELS.get(n, n)} | pooled | | | {fmt(c['overall']['successes'], c['overall']['n'])} | "
                         f"{fmt(m['overall']['successes'], m['overall']['n'])} |")
    # at the chosen checkpoints always; at the last ones only where the page above does not judge them already
    for key, where in (("H1_chosen", "the chosen checkpoints"), ("H1", "the last checkpoints"),
                       ("H3", "the last checkpoints"), ("H2_chosen", "the chosen checkpoints"),
                       ("H4_chosen", "the chosen checkpoints")):
        h = t.get("hypotheses", {}).get(key) if own_file or key.endswith("_chosen") else None
        if h:
            tests = tests_text(h)
            lines.append(f"\n**{key.split('_')[0]} at {where}**: **{h['verdict']}**. {tests}.")
    if own_file:  # the test tools' own curve (first seed), which the choice never looked at
        lines.append("\nUnseen-tool learning curves (first seed): " + "; ".join(
            f"{LABELS.get(n, n)} " + ", ".join(f"{p['step']}: {p['successes']}/{p['n']}" for p in m["curve"]["points"])
            + f" ({m['curve']['verdict']})" for n, m in rows.items() if m.get("curve", {}).get("points")) + ".\n")
        lines += cost_markdown(t)  # what the file's runs took, so a budget can be sized to a session
    return "\n".join(lines) + "\n"


def cost_markdown(t: dict) -> list[str]:
    """What a table cost on the machine that ran it: each training run's mean seconds per step and wall clock,
    the evaluations' rollouts and clock, and the wall clock of the whole (its training and evaluation
    intervals: time spent in it, not the hours between the sessions it was pooled over)."""
    out: list[str] = []
    if t.get("training"):
        out.append("Training, from lerobot-train's logs (mean seconds per step: update, data loading; wall "
                   "clock of the whole run):\n")
        out.append("| run | updt_s | data_s | wall |\n|---|---|---|---|")
        for r, s in t["training"].items():
            u = f"{s['updt_s']:.3f}" if s.get("updt_s") is not None else "--"
            d = f"{s['data_s']:.3f}" if s.get("data_s") is not None else "--"
            w = f"{s['wall_s'] / 60:.1f} min" if s.get("wall_s") is not None else "--"
            out.append(f"| {r} | {u} | {d} | {w} |")
        out.append("")
    if t.get("evaluation"):
        ev = t["evaluation"]
        total = sum(e["eval_s"] for e in ev.values())
        wall, whole = t.get("wall") or {}, ""
        if wall.get("wall_s"):
            span = f"; first start to last end {wall['span_s'] / 60:.0f} min" if "span_s" in wall else ""
            whole = (f" The whole table took {wall['wall_s'] / 60:.0f} min of wall clock on this machine "
                     f"({wall['note']}{span}).")
        out.append(f"Evaluation: {sum(e['rollouts'] for e in ev.values())} rollouts in "
                   f"{sum(e['lerobot_eval_calls'] for e in ev.values())} lerobot-eval calls, {total / 60:.0f} min of "
                   f"lerobot-eval's own clock ({t['budget'].get('eval_jobs', 2)} at a time).{whole}\n")
    return out


def system2_label(s2: dict) -> str:
    """A row's System 2: how it was trained (history input, shift augmentation, steps) and sampled."""
    history = "" if s2.get("keypoint_history", "absolute") == "absolute" else f"{s2['keypoint_history']} history, "
    steps = s2.get("steps", 10)
    return (f"{history}shift {s2.get('keypoint_shift', 0)} px, {s2.get('stage1_steps')} steps; "
            f"sampled in {steps} step{'s' if steps != 1 else ''}")


def print_table(t: dict) -> None:
    print(f"\n{t['table']} ({t['preset']} preset, {t['budget']['steps']} steps x batch {t['budget']['batch_size']}, "
          f"{t['episodes_per_setting']} episodes per tool x setting)")
    print(table_markdown(t))
    for h, v in t["hypotheses"].items():
        print(f"{h}: {v['verdict']} ({tests_text(v)})")
    if t["missing"]:
        print(f"not run: {', '.join(t['missing'])}")


def build_hash(t: dict) -> str | None:
    """A table's training build by its content hash, short (the same command builds other demonstrations
    on another CPU: docs/dataset.md); None for a JSON written before the hash was recorded."""
    sha = t.get("dataset", {}).get("sha256")
    return f"`{sha[:8]}`" if sha else None


def p_text(p: float) -> str:
    """A p-value as the page prints it: three decimals, and "< 0.001" rather than a p of 0.000."""
    return "< 0.001" if p < 0.0005 else f"{p:.3f}"


def p_clause(p: float) -> str:
    """"p = 0.013", "p < 0.001"."""
    text = p_text(p)
    return f"p {text}" if text.startswith("<") else f"p = {text}"


def p_pair(x: dict) -> str:
    """A test's one-sided p: the pooled z-test's, and beside it the seed-aware one the verdict reads."""
    sa = x.get("seed_aware") or {}
    if sa.get("p_a_gt_b") is None:
        return p_clause(x["p_a_gt_b"])
    return f"pooled {p_clause(x['p_a_gt_b'])}; seed-aware {p_clause(sa['p_a_gt_b'])}"


def tests_text(h: dict) -> str:
    """A hypothesis' tests in one line: each comparison's rates and one-sided p."""
    return "; ".join(f"{k}: {x['a']} vs {x['b']} ({p_pair(x)})" for k, x in h["tests"].items())


def hypotheses_markdown(t: dict) -> list[str]:
    """A table's hypothesis verdicts, a bullet each, with the tests behind them."""
    out = []
    for h, v in t["hypotheses"].items():
        tests = tests_text(v)
        out.append(f"- **{h}** ({v['claim']}): **{v['verdict']}**. {tests}.")
    return out


def build_table_markdown(label: str, f: Path, t: dict) -> str:
    """A table kept as `benchmark_TABLE_build_HASH.json` (forge-benchmark moved it aside when a table of another
    build replaced it): its rows and verdicts under a heading of their own, never beside the other build's."""
    b, d = t["budget"], t.get("dataset", {})
    return "\n".join([
        f"### {label} on build {build_hash(t)} (benchmarks/results/{f.name})\n",
        f"The same table on another build (`{d.get('repo_id')}`, {d.get('episodes')} demonstrations, "
        f"{d.get('frames')} frames, content hash {build_hash(t)}), {b['steps']} steps x batch "
        f"{b['batch_size']} per run (System 2: {b.get('stage1_steps')} steps), "
        f"{t['episodes_per_setting']} rollouts per tool x setting from seed {t['eval_seed']}: "
        "its rows are not comparable with the table above, trained on other demonstrations.\n",
        table_markdown(t) + "\n", *hypotheses_markdown(t), ""])


def other_builds_markdown(main: dict, results_dir: Path) -> str:
    """Table 1's companions in RESULTS_DIR: FORGE rows retrained on another System 2
    (`benchmark_main_*.json`), each beside the table of its own build, and Table 1 as it was run on other
    builds (`benchmark_main_build_HASH.json`: forge-benchmark keeps a table there when rows of another
    build replace it). Rows of two builds are never set side by side: the same command builds other
    demonstrations on another CPU (docs/dataset.md)."""
    files = sorted(Path(results_dir).glob("benchmark_main_*.json"))
    builds = {f: json.loads(f.read_text()) for f in files if f.stem.startswith("benchmark_main_build_")}
    variants = {f: json.loads(f.read_text()) for f in files if f not in builds}

    def variants_of(table: dict, base: str) -> list[str]:
        return [(chosen_markdown(v, f"benchmarks/results/{f.name}", table)
                 if any("chosen" in m for m in v["methods"].values())
                 else variant_markdown(table, v, f"benchmarks/results/{f.name}", base))
                for f, v in variants.items() if build_hash(v) == build_hash(table)]

    parts = variants_of(main, "Table 1")
    for f, t in builds.items():
        parts.append(build_table_markdown("Table 1", f, t))
        parts += variants_of(t, f"build {build_hash(t).strip('`')}")
    known = {build_hash(x) for x in [main, *builds.values()]}
    # a table run with checkpoint choice holds its own last-checkpoint rows: it reads on its own, whatever its build
    alone = {f: v for f, v in variants.items() if build_hash(v) not in known and any("chosen" in m for m in v["methods"].values())}
    for f, v in alone.items():
        parts.append(chosen_markdown(v, f"benchmarks/results/{f.name}, build {build_hash(v) or 'not recorded'}: no "
                                        "Table 1 of that build here, its rows are compared with each other only"))
    lost = [f.name for f, v in variants.items() if build_hash(v) not in known and f not in alone]
    if lost:
        parts.append(f"Not shown (no Table 1 of their build here): {', '.join(lost)}.\n")
    return "\n".join(parts)


def across_builds(tables: list[tuple[Path, dict]], steps: int) -> list[dict]:
    """Every build of Table 1 among TABLES (`main_tables`' files) with FORGE and FM trained on two or more common
    seeds at STEPS, one entry per build (its first file in that order): the file, the table and those seeds."""
    found, seen = [], set()
    for f, t in tables:
        m, h = t.get("methods", {}), build_hash(t)
        if not {"forge", "fm"} <= set(m) or t["budget"]["steps"] != steps or h is None or h in seen:
            continue
        seeds = sorted(set(m["forge"].get("seeds", {})) & set(m["fm"].get("seeds", {})))
        if len(seeds) >= 2:
            seen.add(h)
            found.append({"file": f.name, "table": t, "seeds": seeds})
    return found


def across_builds_markdown(results_dir: Path, main: dict) -> str:
    """H1's FM half build by build, and over all builds: pooled rollouts, and a sign test on the training
    runs (one FORGE-minus-FM difference per build and seed), which counts the spread between runs and
    builds that the rollout-level z-test leaves out; at every budget two builds or more reached, the main
    table's first."""
    page, tables = main["budget"]["steps"], main_tables(results_dir)  # the files read once for every budget
    budgets = sorted({t["budget"]["steps"] for _, t in tables} | {page}, key=lambda b: (b != page, b))
    return "\n".join(x for x in (across_builds_budget_markdown(tables, main, b, page) for b in budgets) if x)


def across_builds_budget_markdown(tables: list[tuple[Path, dict]], main: dict, steps: int, page: int) -> str:
    found = across_builds(tables, steps)
    if len(found) < 2:
        return ""
    lines = [f"### H1 across builds: FORGE against FM, {steps} steps"
             + ("" if steps == page else f" (not this table's budget, {page})") + "\n",
             "The same command builds other demonstrations on another CPU (docs/dataset.md), so each build is "
             "another draw of the training data; every build here with FORGE and FM trained on the same seeds at "
             f"this budget, {main.get('episodes_per_setting', 30)} rollouts per unseen tool x setting per seed, at the "
             "last checkpoint (and at the one chosen on the training tools where the run chose: "
             "`--validate-episodes`). p: one-sided "
             "two-proportion z-test that FORGE is higher.\n",
             "| build | file | FORGE's System 2 | FORGE, last | FM, last | FORGE - FM | p | per seed, FORGE - FM "
             "(successes) | FORGE, chosen | p (vs FM chosen) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    diffs, sums = [], []
    for e in found:
        t, seeds = e["table"], e["seeds"]
        per_seed = {x: [t["methods"][x]["seeds"][s] for s in seeds] for x in ("forge", "fm")}
        (kf, nf), (km, nm) = ((sum(r["successes"] for r in rs), sum(r["n"] for r in rs)) for rs in per_seed.values())
        sums.append((kf, nf, km, nm))
        d = [a["successes"] - b["successes"] for a, b in zip(per_seed["forge"], per_seed["fm"], strict=True)]
        diffs += d
        s2 = t["methods"]["forge"].get("system2") or budget_system2(t, "forge")
        cf, cm = (t["methods"][x].get("chosen", {}).get("overall") for x in ("forge", "fm"))
        chosen = "-- | --"
        if cf and cm:
            chosen = f"{fmt(cf['successes'], cf['n'])} | {p_text(one_sided_p(cf['successes'], cf['n'], cm['successes'], cm['n']))}"
        lines.append(f"| {build_hash(t)} | {e['file']} | {system2_label(s2) if s2 else 'not recorded'} | "
                     f"{fmt(kf, nf)} | {fmt(km, nm)} | {kf / nf - km / nm:+.3f} | {p_text(one_sided_p(kf, nf, km, nm))} | "
                     f"{', '.join(f'{x:+d}' for x in d)} | {chosen} |")
    wins, losses = sum(x > 0 for x in diffs), sum(x < 0 for x in diffs)
    kf, nf, km, nm = (sum(column) for column in zip(*sums, strict=True))
    lines.append(f"\nOver the {len(found)} builds, last checkpoints: FORGE {fmt(kf, nf)} against FM {fmt(km, nm)} "
                 f"({p_clause(one_sided_p(kf, nf, km, nm))}, rollouts pooled); FORGE ahead in {wins} of the "
                 f"{len(diffs)} training runs (build x seed), behind in {losses}"
                 + (f", level in {len(diffs) - wins - losses}" if len(diffs) - wins - losses else "")
                 + f" (sign test {p_clause(sign_test_p(wins, losses))}). The builds' System 2 and checkpoint "
                 "choice differ as the columns say: a build's row reads against its own FM only.\n")
    return "\n".join(lines)


def main_tables(results_dir: Path) -> list[tuple[Path, dict]]:
    """Table 1's files in RESULTS_DIR in the page's order of precedence: `benchmark_main.json`, the tables kept as
    `benchmark_main_build_HASH.json`, then the other `benchmark_main_*.json` by name."""
    rest = sorted(Path(results_dir).glob("benchmark_main_*.json"),
                  key=lambda f: (not f.name.startswith("benchmark_main_build_"), f.name))
    return [(f, json.loads(f.read_text())) for f in [Path(results_dir) / "benchmark_main.json", *rest] if f.exists()]


def across_budgets(results_dir: Path) -> dict[str, dict[str, dict[int, dict]]]:
    """Build -> method -> training steps -> {file, row}: each method's row at every budget it was trained at on
    a build (its first file in `main_tables`' order), for the builds where some method has two budgets or more."""
    found: dict[str, dict[str, dict[int, dict]]] = {}
    for f, t in main_tables(results_dir):
        h = build_hash(t)
        if h is None:
            continue
        for m, row in t.get("methods", {}).items():
            if row.get("seeds"):
                found.setdefault(h, {}).setdefault(m, {}).setdefault(t["budget"]["steps"], {"file": f.name, "row": row})
    return {h: ms for h, ms in found.items() if any(len(by) > 1 for by in ms.values())}


def on_seeds(row: dict, seeds: list[str]) -> dict:
    """A row's rate at its last checkpoints pooled over some of its training seeds ({successes, n, rate, ci95})."""
    per = row["seeds"]
    return rate(sum(per[s]["successes"] for s in seeds), sum(per[s]["n"] for s in seeds))


def across_budgets_markdown(results_dir: Path) -> str:
    """Each method's unseen-tool rate at every budget it was trained at on one build, and whether more steps
    changed it: consecutive budgets compared on their common training seeds, *flat* when the two rates lie
    inside each other's 95 % interval (the learning curve's test, across runs instead of within one); then
    FORGE at each of its budgets against every other method at each of its budgets (the same budget's row
    among them)."""
    from .curves import inside_each_other

    parts = []
    for h, ms in across_budgets(results_dir).items():
        lines = [f"### Across budgets: build {h}, unseen tools by training steps\n",
                 "Every method's rows of this build at each budget it was trained at (one file per budget, the "
                 "first in the page's order), at the last checkpoint and, where the run chose, at the checkpoint "
                 "chosen on new scenes of its training tools; validation pooled over the seeds, per checkpoint.\n",
                 "| method | steps | file | seeds | unseen, last | unseen, chosen (step per seed) | validation, the seeds pooled |",
                 "|---|---|---|---|---|---|---|"]
        for m, by in ms.items():
            for steps, e in sorted(by.items()):
                r, seeds = e["row"], list(e["row"]["seeds"])
                o, c = r["overall"], r.get("chosen")
                chosen = (f"{fmt(c['overall']['successes'], c['overall']['n'])} "
                          f"({', '.join(str(c['steps'][s]) for s in seeds)})") if c else "--"
                val = "--"
                if c:
                    pts = {}
                    for s in seeds:
                        for x in c["validation"]["points"][s]:
                            k, n = pts.get(x["step"], (0, 0))
                            pts[x["step"]] = (k + x["successes"], n + x["n"])
                    val = ", ".join(f"{st}: {k}/{n}" for st, (k, n) in sorted(pts.items()))
                lines.append(f"| {LABELS.get(m, m)} | {steps} | {e['file']} | {', '.join(seeds)} | "
                             f"{fmt(o['successes'], o['n'])} | {chosen} | {val} |")
        lines.append("")
        for m, by in ms.items():
            if len(by) < 2:
                continue
            steps = sorted(by)
            said, moves = [], []  # moves: per pair of budgets, None (not judged), "flat", "rose" or "fell"
            for a, b in zip(steps, steps[1:], strict=False):
                ra, rb = by[a]["row"], by[b]["row"]
                common = [s for s in ra["seeds"] if s in rb["seeds"]]
                if not common:
                    said.append(f"{a} -> {b}: no training seed in common")
                    moves.append(None)
                    continue
                x, y = on_seeds(ra, common), on_seeds(rb, common)
                moves.append("flat" if inside_each_other(x, y) else "rose" if y["rate"] > x["rate"] else "fell")
                said.append(f"{a} -> {b} steps (seed{'s' if len(common) > 1 else ''} {', '.join(common)}): "
                            f"{x['successes']}/{x['n']} -> {y['successes']}/{y['n']}, "
                            + ("inside each other's 95 % interval" if moves[-1] == "flat" else
                               ("higher" if moves[-1] == "rose" else "lower") + " beyond it"))
            # as the learning curve's rule reads its last two points: the last two budgets decide
            if moves[-1] is None:
                verdict = "not judged (no training seed in common at its last two budgets)"
            elif moves[-1] == "flat":
                verdict = ("flat across budgets" if all(x == "flat" for x in moves)
                           else f"flat between its last two budgets ({steps[-2]} and {steps[-1]} steps), not before them")
            else:
                verdict = "still rising with the budget" if moves[-1] == "rose" else "fell with the budget"
            lines.append(f"- **{LABELS.get(m, m)}**, last checkpoints, budget to budget: {'; '.join(said)}: **{verdict}**.")
        # FORGE's two conditions: the plan alone (`forge`) and the policy's default since 2026-12-24 (`forge_full`)
        leads = [(lead, s, e) for lead in ("forge", "forge_full") for s, e in sorted(ms.get(lead, {}).items())]
        for lead, f_steps, fe in leads:
            fr = fe["row"]
            refs = ([("the checkpoints chosen on the training tools", fr["chosen"])] if "chosen" in fr else []) \
                + [("the last checkpoints", fr)]
            for which, ref in refs:
                k, n = ref["overall"]["successes"], ref["overall"]["n"]
                against = []
                for m, by in ms.items():
                    if m == lead:
                        continue
                    for steps, e in sorted(by.items()):
                        vs = [("", e["row"]["overall"])] + ([("chosen ", e["row"]["chosen"]["overall"])]
                                                            if "chosen" in e["row"] else [])
                        against.append(f"{LABELS.get(m, m)} at {steps} steps " + ", ".join(
                            f"{w}{o['successes']}/{o['n']} ({p_clause(one_sided_p(k, n, o['successes'], o['n']))})"
                            for w, o in vs))
                if against:
                    lines.append(f"- {LABELS.get(lead, lead)} at {f_steps} steps, {which}, {k}/{n}, against each other "
                                 "row at its last checkpoints and at its chosen ones (one-sided two-proportion z-test "
                                 f"that it is higher, all of each row's seeds): {'; '.join(against)}.")
        parts.append("\n".join(lines) + "\n")
    return "\n".join(parts)


def planner_variants(tables: list[dict]) -> str:
    """System 2 trained other ways (benchmark_planner_*.json beside benchmark_planner.json, e.g. from
    forge-benchmark --table planner --keypoint-history relative --results-dir ...), side by side at their
    last checkpoint: one sample on the unseen tools against copying x_t."""
    if len(tables) < 2:
        return ""
    lines = ["System 2 variants, last checkpoint, unseen tools (one sample; ratio to copying x_t; the last column: ADE "
             "with the images shuffled across frames over ADE with each frame's own, where measured):\n",
             "| build | keypoint history | shift augmentation (px) | stage-1 steps | sampling steps | ADE px | ratio | hitting point px | ratio | plans (<= 0.7x)? | shuffled image |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for t in tables:
        last, v = t["curve"][-1], t["verdict"]
        one = last["one_sample"]["unseen"]
        lines.append(f"| {build_hash(t) or 'not recorded'} | {t['budget'].get('keypoint_history', 'absolute')} | {t['budget'].get('keypoint_shift', 0)} | "
                     f"{last['step']} | {last.get('system2_steps', 10)} | {one['ade']:.2f} | "
                     f"{v['ade_ratio']:.2f} | {one['hit']:.2f} | {v['hit_ratio']:.2f} | {'yes' if v['plans'] else 'no'} | "
                     + (f"{v['image_ratio']:.2f}x |" if "image_ratio" in v else "-- |"))
    return "\n".join(lines) + "\n"


def floor_markdown(f: dict) -> str:
    """benchmarks/planner_floor.py's JSON: the expert's own spread of futures, the floor under a planner's error."""
    s = f["summary"]
    groups = [g for g in ("seen", "unseen") if s.get(g, {}).get("frames")]
    if not groups:
        return ""
    lines = ["**How low can a plan's error go?** The demonstrations come from MPPI, a sampling planner: from one "
             "state, another run of it with other random draws moves the tool otherwise, so the recorded future is "
             "one draw. `benchmarks/planner_floor.py` restores the simulator and the planner (its stage, warm start "
             "and generator) at held-out frames, replays the recorded future bit for bit (replay check: "
             f"{max(e['replay_max_abs_px'] for e in f['episodes']):.3g} px), and re-runs MPPI 8 steps with fresh draws: "
             "the error left to a planner that knows the full state, far more than System 2's image and history "
             f"(`{f['command']}`; {sum(s[g]['episodes'] for g in groups)} episodes):\n",
             "| tools | frames | copying x_t ADE / hit | one expert re-run ADE / hit (x copy) | mean of the re-runs ADE / hit (x copy) |",
             "|---|---|---|---|---|"]
    for g in groups:
        x = s[g]
        lines.append(f"| {g} | {x['frames']} | {x['copy']['ade']:.2f} / {x['copy']['hit']:.2f} | "
                     f"{x['oracle_sample']['ade']:.2f} / {x['oracle_sample']['hit']:.2f} "
                     f"({x['oracle_sample']['ade_ratio_to_copy']:.2f}x / {x['oracle_sample']['hit_ratio_to_copy']:.2f}x) | "
                     f"{x['oracle_mean']['ade']:.2f} / {x['oracle_mean']['hit']:.2f} "
                     f"({x['oracle_mean']['ade_ratio_to_copy']:.2f}x / {x['oracle_mean']['hit_ratio_to_copy']:.2f}x) |")
    lines.append("\nA planner that samples the expert's own distribution given the full state scores the middle "
                 "column; one that sees less (System 2 sees an image and 8 frames of keypoints) can only do worse "
                 "in expectation; the mean of the re-runs estimates the best point prediction given the full state.\n")
    return "\n".join(lines)


def one_session_markdown(o: dict, page_steps: int | None = None) -> str:
    """benchmarks/one_session.py's JSON: did the page's two commands fit one session? PAGE_STEPS, the budget the
    page's commands give now: a run without options at another budget ran them as they read then."""
    h = lambda sec: f"{sec / 3600:.2f} h"  # noqa: E731
    train = ", ".join(f"{k} {v / 60:.0f}" for k, v in o["training_wall_s"].items())
    same = all(o["rates_same_as_reference"].values())
    by_seed = o.get("seeds_same_as_reference")  # {row: {seed: same}}, from a one_session.py that records it
    seeds = sorted({s for row in (by_seed or {}).values() for s in row})
    alike = [s for s in seeds if all(row.get(s) for row in by_seed.values())]
    unlike = [s for s in seeds if s not in alike]
    which = ""
    if by_seed and not same:
        which = f" on seed{'s' * (len(unlike) > 1)} {', '.join(unlike)}" + (f", the same on {', '.join(alike)}" if alike else "")
    note = f"; {o['note']}" if o.get("note") else ""
    b = o.get("budget", {})
    picked = {k: v["chosen"] for k, v in o["rates"].items() if v.get("chosen")}
    chosen = ("; at the checkpoints validation chose: " + ", ".join(
        f"{k} {c['overall']} (steps {', '.join(str(x) for x in c['steps'].values())})" for k, c in picked.items())
        if picked else "")
    where = f" (`{o['reference_file']}`)" if o.get("reference_file") else ""
    choice = (f"with checkpoint choice (`--validate-episodes {b['validate_episodes']}`)" if b.get("validate_episodes")
              else "without checkpoint choice (no `--validate-episodes`, the page's command when it ran)")
    then = not o.get("options") and page_steps is not None and b.get("steps") != page_steps
    options = (f" with `{o['options']}` after them" if o.get("options") else
               f" as they read when it ran (`--steps {b.get('steps')}`)" if then else "")
    script = o.get("command", "").split(" && ")[0] or "bash benchmarks/one_session.sh LOG"
    summary = o.get("command", "").split(" && ")[-1] if o.get("options") else "python benchmarks/one_session.py --log LOG"
    return (f"**One session{f' at {b['steps']} steps' if o.get('options') or then else ''}.** The two commands at "
            f"the top of this page{options}, run from a fresh checkout by "
            f"`{script}` ({o['machine']}; {o['started']} to {o['finished']}{note}), "
            f"{b.get('steps', '?')} steps, seeds {', '.join(map(str, b.get('seeds', [])))}, {choice}: "
            f"the build {h(o['build_s'])}, the benchmark {h(o['benchmark_s'])} (training runs, min: {train}; "
            f"{o['evaluation_clock_total_s'] / 60:.0f} min of lerobot-eval's clock, 2 at a time), "
            f"**{h(o['total_s'])} in all**: {'within' if o['within_aim_2_5h'] else 'over'} the aim of 2.5 h, "
            f"{'inside' if o['fits_session_3h'] else 'outside'} a 3-hour session. The build (content hash "
            f"`{o['dataset_sha256'][:8]}`) "
            f"{'held the same bytes as' if o['dataset_same_as_reference'] else 'differed from'} the one committed "
            f"at {o['reference_commit'][:7]}{where}; the rates {'were the same' if same else 'differed'}{which} "
            f"({', '.join(f'{k} {v['overall']}' for k, v in o['rates'].items())}; committed then: "
            f"{', '.join(f'{k} {v['overall']}' for k, v in o['reference_rates'].items() if v)}){chosen}. "
            f"`{summary}` writes `{o.get('json', 'benchmarks/results/one_session.json')}`.\n")


def write_report(results_dir: Path, docs: Path, figure: Path) -> None:
    tables = {}
    for name in TABLES:
        f = Path(results_dir) / f"benchmark_{name}.json"
        if f.exists():
            tables[name] = json.loads(f.read_text())
    parts = [INTRO]
    planner = Path(results_dir) / "benchmark_planner.json"
    if planner.exists():
        from .planner import planner_markdown

        p = json.loads(planner.read_text())
        b = p["budget"]
        parts.append("## System 2: does it plan? (held-out episodes)\n")
        parts.append(PLANNER_INTRO)
        steps = p["curve"][-1].get("system2_steps", 10) if p.get("curve") else 10
        parts.append(f"`forge-benchmark --table planner`, {p['preset']} preset, stage 1 {b['stage1_steps']} steps x batch "
                     f"{b['batch_size']}, shift augmentation {b.get('keypoint_shift', 0)} px, plans sampled in {steps} ODE "
                     f"step{'s' if steps != 1 else ''} (docs/policy.md, \"How System 2 samples\")"
                     + (f"; training build `{p['dataset']['repo_id']}`, content hash {build_hash(p)}" if build_hash(p) else "")
                     + ".\n")
        parts.append(planner_markdown(p) + "\n")
        parts.append("![System 2's plan error against training step](figures/planner.png)\n")
        parts.append(planner_variants([p, *[json.loads(v.read_text()) for v in
                                            sorted(Path(results_dir).glob("benchmark_planner_*.json"))]]))
    floor = Path(results_dir) / "planner_floor.json"
    if floor.exists():
        parts.append(floor_markdown(json.loads(floor.read_text())))
    for name in TABLES:
        parts.append(f"## {TITLES[name]}\n")
        t = tables.get(name)
        if t is None or not t["methods"]:
            parts.append(f"Not run yet: `forge-benchmark --table {name}`.\n")
            continue
        if t.get("dataset"):
            d = t["dataset"]
            parts.append(f"Dataset: `{d['repo_id']}`, {d['episodes']} MPPI demonstrations ({d['episodes_per_tool_setting']} "
                         f"per tool x setting, {d['frames']} frames" + (f", content hash {build_hash(t)}" if build_hash(t) else "")
                         + "), stage 2 and the baselines on the "
                         f"{d['seen_episodes']} of the seen tools.\n")
        s1 = t["budget"].get("stage1_steps")
        parts.append(f"`forge-benchmark --table {name}`, {t['preset']} preset, {t['budget']['steps']} steps x batch "
                     f"{t['budget']['batch_size']} per run" + (f" (System 2: {s1} steps)" if s1 else "") + ", "
                     f"{t['episodes_per_setting']} rollouts per tool x setting "
                     f"from seed {t['eval_seed']}; success rates, overall with its 95 % Wilson interval; `paper` is "
                     f"the paper's average.\n")
        if t.get("config_version") is None:
            parts.append("*Run with the code before config version 2 (System 2 on absolute keypoints, System 1 on "
                         "the plan alone, history 1, plans reused 3 times): not comparable with the tables run "
                         "since; rerun it with this code.*\n")
        parts.append(table_markdown(t) + "\n")
        if t["missing"]:
            parts.append(f"Rows not run yet: {', '.join(LABELS.get(m, m) for m in t['missing'])}.\n")
        parts += hypotheses_markdown(t)
        if name == "main" and "full_condition" in t["hypotheses"]:
            parts.append("- System 1's default condition was chosen between the `forge` and `forge_full` rows on "
                         "Table 1's rollouts (the plan alone at 4000 steps, the fuller condition at 8000; "
                         "docs/policy.md): a comparison of the chosen row with another is optimistic until it is rerun "
                         "with other training and evaluation seeds.")
        if t["hypotheses"]:
            parts.append("")
        curved = {m: r["curve"] for m, r in t["methods"].items() if len(r.get("curve", {}).get("points", [])) > 1}
        if curved:
            b = t["budget"]
            parts.append(f"**Learning curves** (first seed; checkpoints at steps {', '.join(map(str, b['curve_steps']))}, "
                         f"{b['curve_episodes']} rollouts per tool x setting before the last): *converged* when the "
                         "last two points lie inside each other's 95 % interval and the mean loss of the run's last "
                         "fifth fell less than 5 % from the fifth before (`lerobot_policy_forge/benchmark/curves.py`).\n")
            parts.append("| method | success at each checkpoint | loss, last two fifths | verdict |\n|---|---|---|---|")
            for m, c in curved.items():
                pts = ", ".join(f"{p['step']}: {p['successes']}/{p['n']} = {p['rate']:.2f}" for p in c["points"])
                lo = c["loss"]
                loss = (f"{lo['loss_before']:.3f} -> {lo['loss_last']:.3f} ({100 * lo['relative_fall']:.1f} %)"
                        if lo.get("flattened") is not None else lo.get("why", "--"))
                parts.append(f"| {LABELS.get(m, m)} | {pts} | {loss} | {c['verdict']} |")
            parts.append(f"\n![success against training step, beside the training loss](figures/curves_{name}.png)\n")
        parts += cost_markdown(t)
        parts.append(chosen_markdown(t, "this table", own_file=False))
        if name != "main":  # the table as it was run on other builds (Table 1's are shown with its variants below)
            parts += [build_table_markdown(TITLES[name].split(":")[0], f, json.loads(f.read_text()))
                      for f in sorted(Path(results_dir).glob(f"benchmark_{name}_build_*.json"))]
        if name == "main":
            parts.append(across_builds_markdown(results_dir, t))
            parts.append(other_builds_markdown(t, results_dir))
        if name == "main":  # one_session*.json: timed runs of the page's commands, the one at its budget first
            timed = [json.loads(f.read_text()) for f in sorted(Path(results_dir).glob("one_session*.json"))]
            for session in sorted(timed, key=lambda o: o.get("budget", {}).get("steps") != t["budget"]["steps"]):
                parts.append(one_session_markdown(session, t["budget"]["steps"]))
        if name == "main":
            parts.append(across_budgets_markdown(results_dir))
    speed = Path(results_dir) / "training_speed.json"
    if speed.exists():
        parts.append(budget_markdown(json.loads(speed.read_text()), tables.get("main")))
    parts.append(f"![success rates with 95 % intervals](figures/{Path(figure).name})\n")
    loss = Path(figure).parent / "loss.png"
    if loss.exists():
        parts.append("Training loss of FORGE's two stages in this benchmark run (lerobot-train's own log lines; "
                     "`forge-benchmark` draws it with `python -m lerobot_policy_forge.apps.figures loss`):\n")
        parts.append(f"![training loss](figures/{loss.name})\n")
    Path(docs).parent.mkdir(parents=True, exist_ok=True)
    Path(docs).write_text("\n".join(parts))
    chart(tables, figure)


def budget_markdown(speed: dict, main: dict | None) -> str:
    """What a budget costs: measured seconds per step (benchmarks/training_speed.py) times the steps."""
    from lerobot_forge.presets import PRESETS

    lines = ["## What a budget costs\n",
             f"Measured by `{speed['command']}` ({speed['machine']}, {speed['image_size']} px, batch "
             f"{speed['batch_size']}, forge-train); the time of a run is its steps times the measured seconds per step "
             "(update + data wait), start-up and checkpoints aside.\n",
             "| preset | run | s per step, this machine | steps | estimated run |", "|---|---|---|---|---|"]
    for preset, by in speed["results"].items():
        steps = {"stage1": int(PRESETS[preset]["steps.keypoints"]), "forge": int(PRESETS[preset]["steps.actions"]),
                 "fm": int(PRESETS[preset]["steps.actions"]), "dp": int(PRESETS[preset]["steps.actions"])}
        if preset == "cpu" and main:  # the benchmark's own budget
            b = main["budget"]
            steps = {"stage1": b["stage1_steps"], "forge": b["steps"], "fm": b["steps"], "dp": b["steps"]}
        for run, r in by.items():
            x = r.get("after") or r.get("before")
            hours = x["step_s"] * steps[run] / 3600
            lines.append(f"| {preset} | {run} | {x['step_s']:.3f} | {steps[run]} | "
                         + (f"{hours:.1f} h" if hours >= 1 else f"{hours * 60:.0f} min") + " |")
    lines.append("\nThe paper preset (`--preset paper`: ResNet18, width 512, 240k + 120k steps) is the budget a "
                 "user with one GPU should run: `forge-benchmark --dataset data/toolhit --preset paper --out "
                 "outputs/benchmark_paper --table main --seeds 1000,1001,1002`. Its times above are this CPU's; no "
                 "GPU was available to measure one, so a GPU's time is not estimated here.\n")
    return "\n".join(lines)


def chart(tables: dict, figure: Path) -> None:
    """Bars of overall success with 95 % Wilson intervals, one panel per table, the paper's average as a tick."""
    import cv2

    panels = [(n, t) for n, t in tables.items() if t["methods"]]
    w_bar, gap, h, top, bottom, left = 46, 18, 300, 40, 110, 50
    widths = [len(t["methods"]) * (w_bar + gap) + gap for _, t in panels]
    img = np.full((h + top + bottom, max(left + sum(widths) + 20 * len(widths), 560), 3), 255, np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX
    if not panels:
        cv2.putText(img, "no table run yet: forge-benchmark --table all", (left, top + h // 2), font, 0.6, (0, 0, 0), 1,
                    cv2.LINE_AA)

    def y_of(rate: float) -> int:
        return int(top + h * (1 - rate))
    for r in np.arange(0, 1.01, 0.2):
        cv2.line(img, (left - 5, y_of(r)), (img.shape[1] - 10, y_of(r)), (225, 225, 225), 1)
        cv2.putText(img, f"{r:.1f}", (5, y_of(r) + 4), font, 0.4, (80, 80, 80), 1, cv2.LINE_AA)
    x0 = left
    for (name, t), width in zip(panels, widths, strict=True):
        cv2.putText(img, name, (x0 + 4, 20), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
        for i, (m, res) in enumerate(t["methods"].items()):
            x = x0 + gap + i * (w_bar + gap)
            o = res["overall"]
            cv2.rectangle(img, (x, y_of(o["rate"])), (x + w_bar, y_of(0)), (200, 140, 60), -1)
            lo, hi = o["ci95"]
            cx = x + w_bar // 2
            cv2.line(img, (cx, y_of(lo)), (cx, y_of(hi)), (0, 0, 0), 2)
            for yy in (y_of(lo), y_of(hi)):
                cv2.line(img, (cx - 6, yy), (cx + 6, yy), (0, 0, 0), 2)
            if m in t["paper"]:
                yp = y_of(t["paper"][m]["avg"])
                cv2.line(img, (x - 3, yp), (x + w_bar + 3, yp), (30, 30, 220), 2)
            cv2.putText(img, f"{o['rate']:.2f}", (x + 4, y_of(o["rate"]) - 6), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
            label = m.replace("forge_", "f_").replace("fm_", "fm+")
            (tw, _), _ = cv2.getTextSize(label, font, 0.4, 1)
            cv2.putText(img, label, (cx - tw // 2, y_of(0) + 18), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        x0 += width + 20
    cv2.putText(img, "bars: our overall success, black: 95 % Wilson interval, red tick: the paper", (left, h + top + 60),
                font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    Path(figure).parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(figure), img)  # colours above are BGR, OpenCV's order


if __name__ == "__main__":
    import argparse

    # relative to the current folder (run from the repository's root to rewrite its page), never the package's
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--results-dir", type=Path, default=Path("benchmarks") / "results")
    p.add_argument("--docs", type=Path, default=Path("docs") / "benchmark.md")
    p.add_argument("--figure", type=Path, default=Path("docs") / "figures" / "benchmark.png")
    a = p.parse_args()
    write_report(a.results_dir, a.docs, a.figure)
    print(f"wrote {a.docs} and {a.figure}")
