"""Judging the benchmark: success cells from lerobot-eval's eval_info.json, rates with Wilson intervals,
one-sided two-proportion tests, the paper's hypotheses H1-H4, and a table's JSON."""

from __future__ import annotations

import json
from pathlib import Path

from lerobot_forge.spec import UNSEEN_TOOLS

from .seed_stats import cluster_bootstrap
from .spec import BenchmarkError
from .stats import fmt, one_sided_p, rate


def cells(info_file: Path, tool: str) -> list[dict]:
    info = json.loads(info_file.read_text())
    out = []
    for task in info["per_task"]:
        succ = [bool(x) for x in task["metrics"]["successes"]]
        # each rollout's outcome in lerobot-eval's order (episode i of a setting is one scene for every
        # checkpoint and seed evaluated from the same --seed): what the seed-aware test pairs on
        out.append({"tool": task["task_group"], "setting": int(task["task_id"]), "n": len(succ), "successes": sum(succ),
                    "episodes": [int(x) for x in succ]})
    if {c["tool"] for c in out} != {tool}:
        raise BenchmarkError(f"{info_file} holds another tool than {tool}; delete {info_file.parent} and rerun")
    return sorted(out, key=lambda c: c["setting"])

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
    out = {"tools": common, "a": fmt(ka, na), "b": fmt(kb, nb), "p_a_gt_b": one_sided_p(ka, na, kb, nb),
           "p_b_gt_a": one_sided_p(kb, nb, ka, na)}
    if "results" in a and "results" in b:  # the test the verdict rests on (seed_stats.py)
        out["seed_aware"] = cluster_bootstrap(a, b, common)
    return out


def decisive(t: dict, side: str) -> float:
    """The p a verdict reads: the seed-aware test's where it could be run, else the pooled z-test's."""
    sa = t.get("seed_aware") or {}
    return sa[side] if sa.get(side) is not None else t[side]


def verdict(tests: list[dict]) -> str:
    """held: every test's a > b at 0.05, by the seed-aware test where there is one (the pooled z-test
    alone overstates rollouts of few training seeds on shared scenes); contradicted: some b > a likewise."""
    if all(decisive(t, "p_a_gt_b") < 0.05 for t in tests):
        return "held"
    if any(decisive(t, "p_b_gt_a") < 0.05 for t in tests):
        return "contradicted"
    return "not held"


# (table, key, a, b, test, claim): the claims judged by one test, a better than b
ONE_TEST_CLAIMS = [
    ("main", "H3", "forge", "atm", "forge>atm",
     "keypoint trajectories must be function-aware: FORGE beats the ATM-style generic tracks"),
    ("main", "full_condition", "forge_full", "forge", "forge_full>forge",
     "System 1 also told x_t and the initial points beats System 1 on the plan alone (not a paper hypothesis: "
     "decides the default)"),
    ("main", "default_vs_fm", "forge_full", "fm", "forge_full>fm",
     "the policy's default FORGE beats the end-to-end FM (not a paper hypothesis: the FORGE a user gets)"),
    ("main", "plan_vs_xt", "forge_full", "fm_xt", "forge_full>fm_xt",
     "the plan adds to the current keypoints: FORGE's default beats FM told x_t as it is (not a paper hypothesis)"),
    ("tracking", "tracking_cost", "forge", "forge_tracked", "exact>tracked",
     "the simulator's exact keypoints beat the online tracker's (what deployment without the simulator costs; "
     "not a paper hypothesis)"),
]


def h2(m: dict) -> dict:
    """H2 on rows fm, fm_affordance, fm_keypoints (each a summary: per_tool, overall)."""
    tests = [compare(m["fm_keypoints"], m["fm_affordance"]), compare(m["fm_keypoints"], m["fm"])]
    return {"claim": "keypoint trajectories are the best condition: FM + keypoints beats FM + affordance image and FM",
            "tests": {"fm_keypoints>fm_affordance": tests[0], "fm_keypoints>fm": tests[1]}, "verdict": verdict(tests)}


def h4(m: dict) -> dict:
    """H4 on rows forge_1to6, forge_4to3, forge_6to1, each pair compared on the tools both are tested on."""
    tests = [compare(m["forge_4to3"], m["forge_1to6"], list(UNSEEN_TOOLS)), compare(m["forge_6to1"], m["forge_4to3"], ["book"])]
    return {"claim": "success grows with action-labelled tool diversity (compared on the tools both are tested on: "
                     "4-to-3 vs 1-to-6 on scoop, shoe, book; 6-to-1 vs 4-to-3 on book)",
            "tests": {"4to3>1to6": tests[0], "6to1>4to3": tests[1]}, "verdict": verdict(tests)}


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
    if table == "main" and have("forge", "fm") and all("chosen" in m[x] for x in ("forge", "fm")):
        # H1 again, every row at the checkpoint its own validation rollouts (training tools) chose
        tests = {f"forge>{b}": compare(m["forge"]["chosen"], m[b]["chosen"]) for b in ("fm", "dp")
                 if have(b) and "chosen" in m[b]}
        out["H1_chosen"] = {"claim": "H1 with each row tested at the checkpoint chosen on new rollouts of its "
                                     "training tools (--validate-episodes), not at its last"
                                     + ("" if "forge>dp" in tests else " (FM only: DP not validated)"),
                            "tests": tests, "verdict": verdict(list(tests.values())) + ("" if "forge>dp" in tests
                                                                                        else " against FM")}
    for tab, key, a, b, name, claim in ONE_TEST_CLAIMS:
        if table == tab and have(a, b):
            t = compare(m[a], m[b])
            out[key] = {"claim": claim, "tests": {name: t}, "verdict": verdict([t])}
    for tab, key, judge, names in (("representation", "H2", h2, ("fm", "fm_affordance", "fm_keypoints")),
                                   ("diversity", "H4", h4, ("forge_1to6", "forge_4to3", "forge_6to1"))):
        if table == tab and have(*names):
            out[key] = judge(m)
            if all("chosen" in m[x] for x in names):
                # again with every row at the checkpoint its own validation rollouts (training tools) chose
                h = judge({x: m[x]["chosen"] for x in names})
                out[f"{key}_chosen"] = {**h, "claim": h["claim"] + ", each row tested at the checkpoint chosen on "
                                                                   "new rollouts of its training tools (--validate-episodes)"}
    return out
