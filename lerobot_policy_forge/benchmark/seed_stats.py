"""A comparison that treats training seeds and shared scenes as what they are: a cluster bootstrap.

A table's rollouts are not independent coins: every training seed of every row is rolled out on the same
scenes (lerobot-eval from one --seed: episode i of a tool x setting is one scene for all of them), and
seeds of one method differ by more than binomial noise. The pooled two-proportion z-test (stats.py)
ignores both. Here the difference of two rows' success rates is bootstrapped at both levels: the scenes
are resampled with replacement (one draw shared by both rows: the comparison stays paired on scenes)
and each row's training seeds are resampled with replacement, independently. The one-sided p is the
share of replicates in which row a does not beat row b. A scene is one rollout where the cells carry
their episodes' outcomes (`episodes`, recorded since the field exists), else a tool x setting cell,
whose rate then stands for its rollouts (coarser: the test is only more cautious). A row with one
training seed contributes no seed spread of its own (none was measured): `seeds_a`, `seeds_b` say so.
"""

from __future__ import annotations

import numpy as np

N_BOOT = 20_000
RNG_SEED = 0  # the bootstrap's own draws are fixed: a table's verdicts are the same every time it is written


def cells_by_seed(row: dict) -> dict[str, list[dict]]:
    """A row's cells split by training seed: `results` holds them seed after seed in the order of `seeds`
    (runner.run_table, merge_seeds), checked against each seed's own totals."""
    seeds = list(row.get("seeds") or {"all": None})
    results = row["results"]
    if len(results) % len(seeds):
        raise ValueError(f"{len(results)} cells do not split into {len(seeds)} seeds")
    size = len(results) // len(seeds)
    out = {s: results[i * size:(i + 1) * size] for i, s in enumerate(seeds)}
    for s, cs in out.items():
        total = (row.get("seeds") or {}).get(s)
        if total is not None and (sum(c["successes"] for c in cs), sum(c["n"] for c in cs)) != (total["successes"], total["n"]):
            raise ValueError(f"seed {s}'s cells do not sum to its recorded {total['successes']}/{total['n']}")
    return out


def scene_matrix(by_seed: dict[str, list[dict]], tools: list[str]) -> tuple[list[tuple], np.ndarray, bool]:
    """(scene keys, (seeds, scenes) success matrix, per-episode?) over `tools`: per episode when every cell
    carries its outcomes, else per cell (the cell's rate)."""
    per_episode = all("episodes" in c for cs in by_seed.values() for c in cs if c["tool"] in tools)
    rows, keys = [], None
    for cs in by_seed.values():
        scene = {}
        for c in cs:
            if c["tool"] not in tools:
                continue
            if per_episode:
                scene.update({(c["tool"], c["setting"], i): float(x) for i, x in enumerate(c["episodes"])})
            else:
                scene[(c["tool"], c["setting"])] = c["successes"] / c["n"]
        keys = keys or sorted(scene)
        if sorted(scene) != keys:
            raise ValueError("the seeds of one row were rolled out on other scenes")
        rows.append([scene[k] for k in keys])
    return keys, np.array(rows), per_episode


def cluster_bootstrap(a: dict, b: dict, tools: list[str], n_boot: int = N_BOOT, seed: int = RNG_SEED) -> dict:
    """Row a better than row b on `tools`? Rows as in a table's JSON (results, seeds). Returns the observed
    difference of mean rates, its 95 % bootstrap interval and the one-sided p (None when the two rows were
    not rolled out on the same scenes: no paired test exists then)."""
    sa, sb = cells_by_seed(a), cells_by_seed(b)
    ka, ya, ea = scene_matrix(sa, tools)
    kb, yb, eb = scene_matrix(sb, tools)
    if ea != eb:  # one row has per-episode outcomes, the other not: compare both per cell
        ka, ya, _ = scene_matrix({s: [{k: v for k, v in c.items() if k != "episodes"} for c in cs] for s, cs in sa.items()}, tools)
        kb, yb, _ = scene_matrix({s: [{k: v for k, v in c.items() if k != "episodes"} for c in cs] for s, cs in sb.items()}, tools)
    unit = "episode" if ea and eb else "tool x setting cell"
    base = {"test": "cluster bootstrap over training seeds and shared scenes", "unit": unit,
            "seeds_a": len(sa), "seeds_b": len(sb), "n_boot": n_boot}
    if ka != kb:
        return {**base, "diff": None, "ci95": None, "p_a_gt_b": None, "p_b_gt_a": None,
                "note": "the rows were rolled out on other scenes"}
    rng = np.random.default_rng(seed)
    n = len(ka)
    w = rng.multinomial(n, np.full(n, 1.0 / n), size=n_boot) / n  # (B, scenes): scene weights, shared
    ua = rng.multinomial(len(sa), np.full(len(sa), 1.0 / len(sa)), size=n_boot) / len(sa)  # (B, seeds of a)
    ub = rng.multinomial(len(sb), np.full(len(sb), 1.0 / len(sb)), size=n_boot) / len(sb)
    diff = np.einsum("bs,sj,bj->b", ua, ya, w) - np.einsum("bs,sj,bj->b", ub, yb, w)
    observed = float(ya.mean() - yb.mean())
    return {**base, "diff": observed, "ci95": [float(np.quantile(diff, 0.025)), float(np.quantile(diff, 0.975))],
            "p_a_gt_b": float((1 + np.sum(diff <= 0)) / (n_boot + 1)),
            "p_b_gt_a": float((1 + np.sum(diff >= 0)) / (n_boot + 1))}
