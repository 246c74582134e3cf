"""The seed-aware comparison (a cluster bootstrap over training seeds and shared scenes) and the verdicts
that rest on it, on hand-made rows whose answer is known."""

import pytest

from lerobot_policy_forge.benchmark.results import compare, hypotheses, summarise
from lerobot_policy_forge.benchmark.seed_stats import cells_by_seed, cluster_bootstrap

TOOLS = ["scoop", "shoe", "book"]


def row(per_seed: dict[str, list[list[int]]]) -> dict:
    """A table row from each seed's episode outcomes, 9 cells (3 tools x 3 settings) of 0/1 lists."""
    results, seeds = [], {}
    for seed, outcomes in per_seed.items():
        cs = [{"tool": t, "setting": s, "n": len(e), "successes": sum(e), "episodes": e}
              for (t, s), e in zip([(t, s) for t in TOOLS for s in (1, 2, 3)], outcomes, strict=False)]
        results += cs
        seeds[seed] = summarise(cs)["overall"]
    return {**summarise(results), "seeds": seeds}


def outcomes(rate_per_cell: float, n: int = 30, offset: int = 0) -> list[list[int]]:
    k = round(rate_per_cell * n)
    return [[1 if (i + offset) % n < k else 0 for i in range(n)] for _ in range(9)]


def test_one_lucky_seed_convinces_the_pooled_test_but_not_the_seed_aware_one():
    """a: seeds at 0.60, 0.30, 0.30; b: three at 0.33. Pooled over 810 rollouts a's 0.40 beats 0.33;
    with a's seed spread three times the binomial one, three seeds do not show it."""
    a = row({"1": outcomes(0.6), "2": outcomes(0.3), "3": outcomes(0.3)})
    b = row({"1": outcomes(1 / 3, offset=3), "2": outcomes(1 / 3, offset=7), "3": outcomes(1 / 3, offset=11)})
    t = compare(a, b)
    assert t["p_a_gt_b"] < 0.01
    assert t["seed_aware"]["p_a_gt_b"] > 0.05 and t["seed_aware"]["unit"] == "episode"
    h = hypotheses("main", {"forge": a, "fm": b})
    assert h["H1"]["verdict"] == "not held against FM"


def test_consistent_seeds_on_shared_scenes_hold_by_the_seed_aware_test():
    """Every seed of a wins the same 5 of 30 scenes of each cell that b loses, and no other: a paired
    difference of 1/6 on every seed."""
    base = outcomes(0.3)
    better = [[1 if i < 14 else e for i, e in enumerate(cell)] for cell in base]  # 9 of 30 -> 14 of 30
    a = row({"1": better, "2": better, "3": better})
    b = row({"1": base, "2": base, "3": base})
    sa = cluster_bootstrap(a, b, TOOLS)
    assert sa["p_a_gt_b"] < 0.001 and sa["diff"] == pytest.approx(5 / 30)
    assert sa["ci95"][0] > 0
    assert cluster_bootstrap(b, a, TOOLS)["p_a_gt_b"] > 0.99


def test_rows_without_episode_outcomes_are_compared_per_cell_and_other_scenes_are_not_paired():
    a = row({"1": outcomes(0.5), "2": outcomes(0.5)})
    b = row({"1": outcomes(0.2), "2": outcomes(0.2)})
    for c in a["results"] + b["results"]:
        del c["episodes"]
    sa = cluster_bootstrap(a, b, TOOLS)
    assert sa["unit"] == "tool x setting cell" and sa["p_a_gt_b"] < 0.01
    other = row({"1": outcomes(0.2)})
    other["results"] = [{**c, "setting": c["setting"] + 3} for c in other["results"]]
    assert cluster_bootstrap(a, other, TOOLS)["p_a_gt_b"] is None


def test_cells_are_split_by_seed_and_checked_against_each_seeds_totals():
    a = row({"1": outcomes(0.5), "2": outcomes(0.2)})
    split = cells_by_seed(a)
    assert [sum(c["successes"] for c in cs) for cs in split.values()] == [a["seeds"]["1"]["successes"],
                                                                          a["seeds"]["2"]["successes"]]
    a["seeds"] = dict(reversed(list(a["seeds"].items())))  # the order the cells were not written in
    with pytest.raises(ValueError, match="do not sum to its recorded"):
        cells_by_seed(a)
