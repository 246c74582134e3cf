"""Every committed table's verdicts judged again by the current tests (results.hypotheses), its rows untouched.

    python benchmarks/rejudge.py                      # rewrites benchmarks/results/benchmark_*.json in place

A verdict rests on the seed-aware test (lerobot_policy_forge/benchmark/seed_stats.py) with the pooled z-test
printed beside it; a table written before that test existed gets it here from its own rows. Prints every
verdict that changes.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from lerobot_policy_forge.benchmark.results import hypotheses
from lerobot_policy_forge.benchmark.spec import TABLES


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--results-dir", type=Path, default=Path("benchmarks/results"))
    args = p.parse_args()
    for f in sorted(args.results_dir.glob("benchmark_*.json")):
        t = json.loads(f.read_text())
        if t.get("table") not in TABLES or "methods" not in t:
            continue
        new = hypotheses(t["table"], t["methods"])
        for key, h in new.items():
            was = t.get("hypotheses", {}).get(key, {}).get("verdict")
            if was != h["verdict"]:
                print(f"{f.name}: {key} {was or '(new)'} -> {h['verdict']}")
        t["hypotheses"] = new
        f.write_text(json.dumps(t, indent=1))


if __name__ == "__main__":
    main()
