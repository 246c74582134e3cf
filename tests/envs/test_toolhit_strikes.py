"""ToolHit-v0's hitting points and strikes over the 7 tools x 3 settings: boundary points that are
lowest at their strike pitch, sampled per episode; the scripted striker succeeds with the designated
point and fails with another part, a miss, a drop or a release (the paper's strict scoring)."""

import numpy as np
import pytest

from gym_toolhit import SETTINGS, TOOLS, ToolHitEnv
from gym_toolhit.hitpoints import MAX_PITCH_DEG, boundary_table, hit_point_local
from gym_toolhit.scripted import far_hit_index, run_strike
from gym_toolhit.tools import TOOL_SPECS

VARIANTS = [(t, s) for t in TOOLS for s in SETTINGS]


def _tool_points(spec, step=0.002):
    """Dense x-z points of the tool's silhouette (every geom's outline, sampled every `step` m)."""
    from gym_toolhit.hitpoints import geom_outline

    out = []
    for g in spec.geoms:
        poly = geom_outline(g)
        for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
            n = max(2, int(np.linalg.norm(b - a) / step))
            out.append(a + np.linspace(0, 1, n)[:, None] * (b - a))
    return np.concatenate(out)


@pytest.mark.parametrize("tool", TOOLS)
def test_boundary_hitting_points_are_lowest_at_their_strike_pitch(tool):
    """Every row of the table is a real surface point that its pitch makes the lowest of the tool,
    within the pitch limit and below the fingers."""
    spec = TOOL_SPECS[tool]
    table = boundary_table(spec)
    pts = _tool_points(spec)
    for x, z, pitch, w in table[:: max(1, len(table) // 60)]:
        heights = -np.sin(pitch) * pts[:, 0] + np.cos(pitch) * pts[:, 1]
        h = -np.sin(pitch) * x + np.cos(pitch) * z
        assert h <= heights.min() + 1e-6
        assert np.min(np.linalg.norm(pts - [x, z], axis=1)) < 2e-3, "on the tool's outline, not in the air"
        assert abs(pitch) <= np.deg2rad(MAX_PITCH_DEG) + 1e-9 and h <= -0.03 and w > 0


@pytest.mark.parametrize("tool,setting", VARIANTS)
def test_hitting_points_are_sampled_along_the_boundary(tool, setting):
    """Continuous hitting points: 20 seeds give many different points (a corner can come up more than
    once: all its strike pitches share it), with different first-frame pixels, and the env's hitting
    point is the sampled one."""
    env = ToolHitEnv(tool=tool, setting=setting, obs_type="agent_pos")
    local, pixels = [], []
    for seed in range(20):
        obs, info = env.reset(seed=seed)
        local.append(info["hit_point_local"])
        pixels.append(obs["environment_state"][:2])
        d = env.data
        world = d.xpos[env.tool_body] + d.xmat[env.tool_body].reshape(3, 3) @ hit_point_local(env.spec_tool, env.hit_index)
        np.testing.assert_allclose(env.hit_point_world(), world, atol=1e-9)
    distinct = {tuple(np.round(p, 4)) for p in local}
    assert len(distinct) >= 10
    px = np.array(pixels)
    assert np.ptp(px, axis=0).max() >= 4, "the points spread over the tool in the image"
    env.close()


@pytest.mark.parametrize("tool,setting", VARIANTS)
def test_scripted_strike_with_designated_point_succeeds(tool, setting):
    env = ToolHitEnv(tool=tool, setting=setting, obs_type="agent_pos")
    env.reset(seed=11)
    info = run_strike(env)
    assert info["is_success"] and not info["tool_dropped"]


@pytest.mark.parametrize("tool", TOOLS)
def test_strike_with_another_part_or_a_miss_fails(tool):
    env = ToolHitEnv(tool=tool, setting=1, obs_type="agent_pos")
    for seed in range(40):  # a designated point with a boundary point >= 6 cm away
        env.reset(seed=seed)
        other = far_hit_index(env)
        if other is not None:
            break
    info = run_strike(env, max_steps=120, use_hit_index=other)
    assert not info["is_success"]
    assert info["wrong_part_contact"], "the other part touched the cube first: the episode ends as a failure"
    assert info["steps"] < 120, "terminated at the wrong-part contact"

    env.reset(seed=seed)
    info = run_strike(env, max_steps=80, target_offset=(-0.1, 0.0))  # beside the cube, across the tool
    assert not info["is_success"] and not info["any_wrong_part_contact"]


def test_wrong_part_first_then_designated_point_is_a_failure():
    """Strike with another part, then with the designated point. The looser non-default rule scores
    the episode a success; the paper's rule ended it at the first contact by the other part."""
    from gym_toolhit.scripted import ScriptedStriker

    results = {}
    for rule in ("any_contact", "strict"):
        env = ToolHitEnv(tool="shoe", setting=1, obs_type="agent_pos", success_rule=rule)
        env.reset(seed=3)
        policy, switched, info = ScriptedStriker(env, use_hit_index=far_hit_index(env)), False, {}
        for _ in range(250):
            _, _, terminated, _, info = env.step(policy())
            if info["wrong_part_contact"] and not switched:  # the other part touched: now the designated one
                policy, switched = ScriptedStriker(env), True
            if terminated:
                break
        results[rule] = (switched, info["is_success"], terminated)
    assert results["any_contact"] == (True, True, True)
    assert results["strict"] == (True, False, True)


def test_drop_then_land_on_the_cube_is_a_failure():
    """The tool is released straight above the cube, designated point first: it lands on the cube,
    but it is not held, so it is no success (the old rule scored it one)."""
    for seed in range(20):
        env = ToolHitEnv(tool="book", setting=1, obs_type="agent_pos")
        env.reset(seed=seed)
        if abs(env.hit_pitch) < 1e-6:  # a flat-face point, which lands face down
            break
    xy = env.hit_point_world()[:2]
    env.reset(seed=seed, options={"target_xy": xy})
    landed = False
    for _ in range(40):
        _, reward, terminated, _, info = env.step(np.array([0, 0, 0, 0, 0, 0, -1.0], dtype=np.float32))
        landed |= bool(strict_touch(env))
        assert not info["is_success"] and reward == 0.0
        if terminated:
            break
    assert terminated and (info["tool_dropped"] or info["wrong_part_contact"])
    # with the hold condition off, the same release would have been scored
    loose = ToolHitEnv(tool="book", setting=1, obs_type="agent_pos", success_rule="any_contact")
    loose.reset(seed=seed, options={"target_xy": xy})
    scored = False
    for _ in range(40):
        _, _, terminated, _, info = loose.step(np.array([0, 0, 0, 0, 0, 0, -1.0], dtype=np.float32))
        scored |= info["is_success"]
        if terminated:
            break
    assert landed or scored, "the released tool reached the cube"


def strict_touch(env) -> bool:
    d = env.data
    g = d.contact.geom[: d.ncon]
    return bool(((np.isin(g[:, 0], env.tool_geoms) & (g[:, 1] == env.target_geom))
                 | (np.isin(g[:, 1], env.tool_geoms) & (g[:, 0] == env.target_geom))).any())


def test_opening_the_gripper_drops_the_tool():
    env = ToolHitEnv(tool="hammer", setting=1, obs_type="agent_pos")
    env.reset(seed=0)
    for _ in range(30):
        _, reward, terminated, truncated, info = env.step(np.array([0, 0, 0, 0, 0, 0, -1.0], dtype=np.float32))
        if terminated:
            break
    assert terminated and info["tool_dropped"] and not info["is_success"] and reward == 0.0
    with pytest.raises(RuntimeError, match=r"the episode has terminated .* call reset\(\) before step\(\)"):
        env.step(np.zeros(7, dtype=np.float32))
    env.reset(seed=1)
    env.step(np.zeros(7, dtype=np.float32))  # a new episode steps again
