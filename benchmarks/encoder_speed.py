"""What is left of a training step once the data is in memory: the image encoder's update, and the means that
would leave the math alone (memory layout, torch.compile, torch threads), each measured on this machine.

    python benchmarks/encoder_speed.py [--batch 64] [--size 64] [--steps 40] [--rounds 4]
                                       [--json benchmarks/results/encoder_speed.json]

The encoder every cpu-preset method trains (`ImageEncoder`, lerobot_forge/networks.py: 4 strided conv +
GroupNorm + SiLU blocks and a linear projection) on a batch of `--batch` random `--size` px images:
forward, a loss on its features, backward and an AdamW step, timed step by step (the first 3 left out),
in four variants, one after the other in each of `--rounds` rounds (a shared machine drifts; the medians
over rounds are reported): `eager` (what forge-train runs), `channels_last` (weights and input in NHWC),
`compile` (torch.compile of the encoder, default inductor; its slowest first step, the compilation, reported
apart: inductor's on-disk cache makes it short once the same graph has been compiled on this machine) and
`eager, 1 thread` (torch.set_num_threads(1)). Also torch.profiler's split of the eager step by operator
(convolutions forward and backward, the rest). Prints a table and writes JSON (no local paths).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import torch

from lerobot_forge.configuration_forge import ForgeConfig
from lerobot_forge.networks import ImageEncoder
from lerobot_forge.presets import policy_kwargs

PRESET = "cpu"  # the benchmark's conv encoder (the paper preset's ResNet18: training_speed.py --paper)

VARIANTS = ("eager", "channels_last", "compile", "eager, 1 thread")


def timed_steps(cfg: ForgeConfig, variant: str, batch: int, size: int, steps: int) -> dict:
    torch.manual_seed(0)
    enc = ImageEncoder(cfg)
    x = torch.rand(batch, 3, size, size)
    if variant == "channels_last":
        enc, x = enc.to(memory_format=torch.channels_last), x.contiguous(memory_format=torch.channels_last)
    f = torch.compile(enc) if variant == "compile" else enc
    opt = torch.optim.AdamW(enc.parameters(), lr=1e-4)
    threads = torch.get_num_threads()
    if variant == "eager, 1 thread":
        torch.set_num_threads(1)
    try:
        times = []
        for _ in range(steps):
            t = time.perf_counter()
            loss = f(x).square().mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            times.append(time.perf_counter() - t)
    finally:
        torch.set_num_threads(threads)
    return {"step_s": statistics.median(times[3:]), "first_step_s": times[0]}


def op_split(cfg: ForgeConfig, batch: int, size: int, steps: int = 10) -> dict:
    """Share of the eager step's self CPU time: convolution forward, convolution backward, the rest."""
    from torch.profiler import ProfilerActivity, profile

    enc, x = ImageEncoder(cfg), torch.rand(batch, 3, size, size)
    opt = torch.optim.AdamW(enc.parameters(), lr=1e-4)

    def step():
        loss = enc(x).square().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()

    for _ in range(3):
        step()
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(steps):
            step()
    rows = prof.key_averages()
    total = sum(r.self_cpu_time_total for r in rows)
    fwd = sum(r.self_cpu_time_total for r in rows if r.key in ("aten::mkldnn_convolution", "aten::_convolution",
                                                                "aten::thnn_conv2d", "aten::_slow_conv2d_forward"))
    bwd = sum(r.self_cpu_time_total for r in rows if r.key == "aten::convolution_backward")
    return {"conv_forward": fwd / total, "conv_backward": bwd / total, "rest": 1 - (fwd + bwd) / total}


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--size", type=int, default=64, help="image side in px (the benchmark's build: 64)")
    p.add_argument("--steps", type=int, default=40, help="timed steps per variant and round (>= 5)")
    p.add_argument("--rounds", type=int, default=4)
    p.add_argument("--json", type=Path, default=None, help="write the results here")
    a = p.parse_args(argv)
    if a.steps < 5 or a.rounds < 1 or a.batch < 1 or a.size < 16:
        raise SystemExit("error: need --steps >= 5, --rounds >= 1, --batch >= 1 and --size >= 16")
    cfg = ForgeConfig(**policy_kwargs(PRESET))
    per = {v: [] for v in VARIANTS}
    compile_first = []
    for _ in range(a.rounds):
        for v in VARIANTS:
            r = timed_steps(cfg, v, a.batch, a.size, a.steps)
            per[v].append(r["step_s"])
            if v == "compile":
                compile_first.append(r["first_step_s"])
    eager = statistics.median(per["eager"])
    results = {v: {"step_s": statistics.median(s), "rounds_s": s, "speedup_vs_eager": eager / statistics.median(s)}
               for v, s in per.items()}
    results["compile"]["first_step_s"] = max(compile_first)  # the round that compiled (later ones reuse it)
    split = op_split(cfg, a.batch, a.size)
    print(f"ImageEncoder ({PRESET} preset), batch {a.batch}, {a.size} px, {torch.get_num_threads()} threads:")
    print(f"{'variant':<18} {'step (ms)':>10} {'vs eager':>9}")
    for v, r in results.items():
        print(f"{v:<18} {1000 * r['step_s']:>10.1f} {r['speedup_vs_eager']:>8.2f}x")
    print(f"compile's first step (compilation): {results['compile']['first_step_s']:.1f} s")
    print("eager step by operator: " + ", ".join(f"{k} {100 * v:.0f} %" for k, v in split.items()))
    if a.json:
        out = {"command": "python benchmarks/encoder_speed.py " + " ".join(argv if argv is not None else sys.argv[1:]),
               "machine": {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                           "torch": torch.__version__, "threads": torch.get_num_threads()},
               "preset": PRESET, "batch": a.batch, "size": a.size, "steps": a.steps, "rounds": a.rounds,
               "results": results, "eager_op_split": split}
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(out, indent=1) + "\n")
        print(f"wrote {a.json}")


if __name__ == "__main__":
    main()
