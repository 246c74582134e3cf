"""Saving and restoring a ToolHit episode mid-way (what pickling a `ToolHitEnv` does, e.g. for
LeRobot's AsyncVectorEnv): the constructor's arguments, the MuJoCo state (with the solver's warm
start, so the copy steps bit-identically) and the episode's counters and random generator."""

from __future__ import annotations

import mujoco

_DATA_FIELDS = ("qpos", "qvel", "act", "ctrl", "mocap_pos", "mocap_quat", "qacc_warmstart")


def snapshot(env) -> dict:
    """A picklable dict of everything `restore` needs to continue `env`'s episode exactly."""
    d = env.data
    return {
        "kwargs": env._init_kwargs,
        "time": d.time, **{key: getattr(d, key).copy() for key in _DATA_FIELDS},
        "hit_index": env.hit_index, "tool_keypoints_local": env.tool_keypoints_local.copy(),
        "env_state": env._env_state.copy(),
        "steps": env._steps, "no_grip_steps": env._no_grip_steps, "terminated": env._terminated,
        "np_random": env._np_random,
    }


def restore(env, state: dict) -> None:
    """Put a `snapshot` back into `env`, an env constructed with the snapshot's kwargs."""
    env.hit_index = state["hit_index"]
    env._set_hit_site()
    d = env.data
    d.time = state["time"]
    for key in _DATA_FIELDS:
        getattr(d, key)[:] = state[key]
    mujoco.mj_forward(env.model, d)
    d.qacc_warmstart[:] = state["qacc_warmstart"]  # mj_forward rewrote it
    env.tool_keypoints_local = state["tool_keypoints_local"]
    env._env_state = state["env_state"]
    env._steps, env._no_grip_steps = state["steps"], state["no_grip_steps"]
    env._terminated = state.get("terminated", False)
    env._np_random = state["np_random"]
