"""MPPIPlanner.snapshot / restore: an MPPI episode continued from a saved state, as benchmarks/planner_floor.py
branches it (the expert's own spread of futures from one state)."""

import numpy as np
import pytest

from forge_datasets.mppi import MPPIConfig, MPPIPlanner
from gym_toolhit import ToolHitEnv
from gym_toolhit.state import restore, snapshot


@pytest.fixture(scope="module")
def episode():
    """20 MPPI steps of book setting 1, with the env's and the planner's snapshot before every action."""
    env = ToolHitEnv(tool="book", setting=1, obs_type="agent_pos", observation_height=64, observation_width=64,
                     render_mode=None)
    planner = MPPIPlanner(env, MPPIConfig(nthread=1))
    planner.rng = np.random.default_rng(7)
    obs, _ = env.reset(seed=7)
    planner.reset_episode()
    snaps, actions, kps = [], [], [obs["keypoints"].copy()]
    for _ in range(20):
        snaps.append((snapshot(env), planner.snapshot()))
        actions.append(planner.act())
        obs, *_ = env.step(actions[-1])
        kps.append(obs["keypoints"].copy())
    yield env, planner, snaps, np.stack(actions), np.stack(kps)
    planner.close()
    env.close()


def continue_from(env, planner, snap, steps, rng=None):
    restore(env, snap[0])
    planner.restore(snap[1], rng)
    acts, kps = [], []
    for _ in range(steps):
        acts.append(planner.act())
        obs, *_ = env.step(acts[-1])
        kps.append(obs["keypoints"].copy())
    return np.stack(acts), np.stack(kps)


def test_a_restored_planner_continues_the_episode_bit_for_bit(episode):
    env, planner, snaps, actions, kps = episode
    for t in (1, 9):  # twice, so the first continuation's leftovers must not leak into the second
        acts, points = continue_from(env, planner, snaps[t], 8)
        assert np.array_equal(acts, actions[t:t + 8])
        assert np.array_equal(points, kps[t + 1:t + 9])


def test_other_random_draws_give_another_future_and_the_warm_start_sequence_is_part_of_the_state(episode):
    env, planner, snaps, actions, kps = episode
    acts, points = continue_from(env, planner, snaps[5], 8, np.random.default_rng(123))
    assert not np.array_equal(acts, actions[5:13]) and not np.allclose(points, kps[6:14], atol=1e-3)
    # the same draws without MPPI's warm-start sequence (the nominal): another action at once
    state = {**snaps[5][1], "nominal": np.zeros_like(snaps[5][1]["nominal"])}
    acts, _ = continue_from(env, planner, (snaps[5][0], state), 1)
    assert not np.array_equal(acts[0], actions[5])
