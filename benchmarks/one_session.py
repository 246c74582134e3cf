"""The one-session check of Table 1's FORGE and FM rows: wall clock of each part, and the rates beside the committed ones.

    bash benchmarks/one_session.sh outputs/one_session.log        (build + benchmark, stamped)
    python benchmarks/one_session.py --log outputs/one_session.log [--results benchmarks/results/benchmark_main.json]
                                     [--reference FILE] [--json benchmarks/results/one_session.json]

The table into its own files, leaving the committed ones as they are (one_session.sh passes the options after
LOG on; add --steps 4000 --save-freq 1000 for the page's budget until 2026-12-24):
    bash benchmarks/one_session.sh outputs/one_session_8000.log --results-dir outputs/one_session_8000 \
        --docs outputs/one_session_8000/benchmark.md --figure outputs/one_session_8000/benchmark.png
    python benchmarks/one_session.py --log outputs/one_session_8000.log \
        --results outputs/one_session_8000/benchmark_main.json --reference benchmarks/results/benchmark_main.json \
        --json benchmarks/results/one_session_steps8000.json

From LOG's stamps (`START build`, `END build`, `END benchmark`, each with the epoch second): the wall
clock of the dataset build, of `forge-benchmark` and of both; from the benchmark's JSON: the wall clock
of every training run (stage 1, forge and fm per seed) and lerobot-eval's own clock per method (two
evaluations run at once, so their sum is about twice their wall). Against --reference (default: the
results file as committed at the checkout's HEAD, i.e. before the run rewrote it): whether the build
holds the same bytes (content hash) and the rates of every method and seed (and, with --validate-episodes,
at the chosen checkpoints), side by side. Verdict: fits a 3-hour session, and the issue's aim of 2.5 h.
Prints a table and writes JSON (no local paths).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import subprocess
from pathlib import Path

ROW = re.compile(r"^(stage1|forge|fm)(_seed\d+)?$")  # the runs of docs/benchmark.md's command
STAMP = re.compile(r"(START|END) (build|benchmark)(?: rc=(\d+))? (\S+Z) (\d+)")
SESSION_S, AIM_S = 3 * 3600, 2.5 * 3600


def stamps(log: Path) -> dict:
    text = log.read_text(errors="replace")
    found = {f"{m.group(1)} {m.group(2)}": (int(m.group(5)), m.group(4), m.group(3)) for m in STAMP.finditer(text)}
    need = ["START build", "END build", "END benchmark"]
    missing = [k for k in need if k not in found]
    if missing:
        raise SystemExit(f"error: {log} has no {', '.join(missing)} stamp: the run has not finished (or LOG is not "
                         f"benchmarks/one_session.sh's); let it finish, then rerun this")
    machine = re.search(r"^machine (.+)$", text, re.M)
    options = re.search(r"^options ?(.*)$", text, re.M)  # what one_session.sh passed on to the benchmark
    t0, t1, t2 = (found[k][0] for k in need)
    return {"started": found["START build"][1], "finished": found["END benchmark"][1],
            "build_s": t1 - t0, "benchmark_s": t2 - t1, "total_s": t2 - t0,
            "rc": {"build": int(found["END build"][2]), "benchmark": int(found["END benchmark"][2])},
            "machine": machine.group(1) if machine else None, "options": options.group(1).strip() if options else ""}


def this_machine() -> str:
    """As benchmarks/one_session.sh writes it, for a log that lacks the line (summarised on the same machine)."""
    cpu = Path("/proc/cpuinfo")
    model = next((x.split(":", 1)[1].strip() for x in cpu.read_text().splitlines() if x.startswith("model name")),
                 platform.processor()) if cpu.exists() else platform.processor()
    return f"{os.cpu_count()} cores, {model}"


def committed(results: Path) -> dict:
    """The results file as committed at HEAD of the repository holding it, with its path there."""
    top = subprocess.run(["git", "-C", str(results.parent), "rev-parse", "--show-toplevel"], capture_output=True,
                         text=True, check=True).stdout.strip()
    rel = results.resolve().relative_to(Path(top).resolve()).as_posix()
    head = subprocess.run(["git", "-C", top, "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    blob = subprocess.run(["git", "-C", top, "show", f"HEAD:{rel}"], capture_output=True, text=True)
    if blob.returncode != 0:
        raise SystemExit(f"error: {rel} is not committed at HEAD; commit it, or pass --reference with a results "
                         f"file that is")
    return {"commit": head, "file": rel, **json.loads(blob.stdout)}


def rates(table: dict) -> dict:
    def counts(row: dict) -> dict:  # a row's (or its chosen checkpoints') rates as "k/n", pooled and per seed
        frac = lambda r: f"{r['successes']}/{r['n']}"  # noqa: E731
        return {"overall": frac(row["overall"]), "seeds": {s: frac(v) for s, v in row.get("seeds", {}).items()}}

    out = {}
    for name, m in table["methods"].items():
        if not ROW.match(name):
            continue
        out[name] = counts(m)
        if "chosen" in m:  # --validate-episodes: the rates at the checkpoint each seed's validation chose
            out[name]["chosen"] = {**counts(m["chosen"]), "steps": m["chosen"]["steps"]}
    return out


def seed_same(a: dict, b: dict | None, seed: str) -> bool:
    """One training seed of one row (rates()' entries) as the reference has it: its last checkpoint's rate and,
    where both chose checkpoints, the step chosen and the rate there."""
    if b is None or a["seeds"].get(seed) != b["seeds"].get(seed):
        return False
    if "chosen" in a and "chosen" in b:
        return all(a["chosen"][k].get(seed) == b["chosen"][k].get(seed) for k in ("seeds", "steps"))
    return True


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--log", type=Path, required=True, help="benchmarks/one_session.sh's log")
    p.add_argument("--results", type=Path, default=Path("benchmarks/results/benchmark_main.json"))
    p.add_argument("--reference", type=Path, default=None,
                   help="a results file to compare with, as committed at HEAD (default: --results as committed at "
                        "HEAD, i.e. before the run rewrote it); e.g. the kept table of the build this run made")
    p.add_argument("--json", type=Path, default=Path("benchmarks/results/one_session.json"))
    p.add_argument("--note", default="", help="what else ran on the machine meanwhile, for the page")
    args = p.parse_args()
    for f in (args.log, args.results):
        if not f.exists():
            raise SystemExit(f"error: {f} does not exist; run benchmarks/one_session.sh first")
    wall = stamps(args.log)
    wall["machine"] = wall["machine"] or this_machine()
    table = json.loads(args.results.read_text())
    if args.reference and not args.reference.exists():
        raise SystemExit(f"error: --reference {args.reference} does not exist; pass a committed benchmark_main*.json")
    ref = committed(args.reference or args.results)
    runs = {k: round(v["wall_s"]) for k, v in table["training"].items() if ROW.match(k)}
    evals = {k: {"eval_s": round(v["eval_s"]), "rollouts": v["rollouts"]} for k, v in table["evaluation"].items()
             if ROW.match(k)}
    mine, theirs = rates(table), rates(ref)
    same = {name: mine[name] == theirs.get(name) for name in mine}
    seeds_same = {name: {seed: seed_same(mine[name], theirs.get(name), seed) for seed in mine[name]["seeds"]}
                  for name in mine}
    extra = " ".join(f"--{k} {getattr(args, k).as_posix()}" for k in ("results", "reference", "json")
                     if getattr(args, k) and getattr(args, k) != p.get_default(k))
    out = {
        "command": " ".join(x for x in ("bash benchmarks/one_session.sh LOG", wall["options"], "&& python "
                                        "benchmarks/one_session.py --log LOG", extra) if x),
        "json": args.json.as_posix(),
        "python_machine": platform.machine(), **wall, "note": args.note,
        "training_wall_s": runs, "training_total_s": sum(runs.values()),
        "evaluation": evals, "evaluation_clock_total_s": sum(e["eval_s"] for e in evals.values()),
        "dataset_sha256": table["dataset"]["sha256"],
        "dataset_same_as_reference": table["dataset"]["sha256"] == ref["dataset"]["sha256"],
        "reference_commit": ref["commit"], "reference_file": ref["file"],
        "rates": mine, "reference_rates": {k: theirs.get(k) for k in mine}, "rates_same_as_reference": same,
        "seeds_same_as_reference": seeds_same,
        "fits_session_3h": wall["total_s"] <= SESSION_S, "within_aim_2_5h": wall["total_s"] <= AIM_S,
        "budget": table["budget"],
    }
    h = lambda s: f"{s / 3600:.2f} h ({s / 60:.0f} min)"  # noqa: E731
    print(f"build {h(wall['build_s'])}  benchmark {h(wall['benchmark_s'])}  total {h(wall['total_s'])}  "
          f"(rc {wall['rc']['build']}, {wall['rc']['benchmark']})")
    print("training wall: " + ", ".join(f"{k} {v / 60:.1f} min" for k, v in runs.items()))
    print("lerobot-eval clock: " + ", ".join(f"{k} {v['eval_s'] / 60:.1f} min ({v['rollouts']})" for k, v in evals.items()))
    print(f"dataset {'the same bytes as' if out['dataset_same_as_reference'] else 'DIFFERENT from'} the reference build")
    for k in mine:
        print(f"{k:16s} {mine[k]['overall']:>8s} seeds {mine[k]['seeds']}  reference {theirs.get(k)}  "
              f"{'same' if same[k] else 'differs'} (seed by seed: {seeds_same[k]})")
        if "chosen" in mine[k]:
            print(f"{'':16s} chosen {mine[k]['chosen']['overall']} at steps {mine[k]['chosen']['steps']}")
    print(f"fits a 3-hour session: {out['fits_session_3h']}; within 2.5 h: {out['within_aim_2_5h']}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
