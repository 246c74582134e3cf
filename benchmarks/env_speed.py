"""ToolHit-v0 speed: env steps/s with and without the camera, beside raw mj_step of the same model.

    python benchmarks/env_speed.py [--tool hammer] [--steps 400] [--size 128] [--out benchmarks/results/env_speed.json]

Raw mj_step runs the same compiled model for the same 25 physics steps per control step, from the
very states the env stepped from and with the joint targets its IK chose, so the ratio is what the
env adds (IK, contact checks, keypoints, observation) to the same physics.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from gym_toolhit import ToolHitEnv  # noqa: E402


def env_rate(env: ToolHitEnv, steps: int, seed: int = 0, record: list | None = None) -> float:
    """Random actions (gripper closed), as the soak test drives it; `record` collects the controls."""
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    actions = rng.uniform(-1, 1, size=(steps, 7)).astype(np.float32)
    actions[:, 6] = 1.0  # keep the tool in the hand
    elapsed = 0.0  # step time only; resets (segmentation render + grasp settling) are timed apart
    spec = mujoco.mjtState.mjSTATE_INTEGRATION | mujoco.mjtState.mjSTATE_WARMSTART
    state = np.empty(mujoco.mj_stateSize(env.model, spec))
    for a in actions:
        if record is not None:
            mujoco.mj_getState(env.model, env.data, state, spec)
        t = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(a)
        elapsed += time.perf_counter() - t
        if record is not None:
            # the physics state the step started from, with the joint targets the env's IK chose
            record.append((state.copy(), env.data.ctrl.copy()))
        if terminated or truncated:
            seed += 1
            env.reset(seed=seed)
    return steps / elapsed


def reset_rate(env: ToolHitEnv, n: int) -> float:
    t = time.perf_counter()
    for seed in range(n):
        env.reset(seed=seed)
    return n / (time.perf_counter() - t)


def raw_rate(env: ToolHitEnv, recorded: list[tuple[np.ndarray, np.ndarray]]) -> float:
    """mj_step alone on the same model, from exactly the states the env stepped from, with the joint
    targets its IK chose: the same physics (contacts, solver work), without the env around it."""
    m, d = env.model, mujoco.MjData(env.model)
    spec = mujoco.mjtState.mjSTATE_INTEGRATION | mujoco.mjtState.mjSTATE_WARMSTART
    elapsed = 0.0
    for state, ctrl in recorded:
        mujoco.mj_setState(m, d, state, spec)
        d.ctrl[:] = ctrl
        t = time.perf_counter()
        mujoco.mj_step(m, d, env._n_substeps)
        elapsed += time.perf_counter() - t
    return len(recorded) / elapsed


def render_rate(env: ToolHitEnv, frames: int) -> float:
    env.reset(seed=0)
    t = time.perf_counter()
    for _ in range(frames):
        env._render_rgb()
    return frames / (time.perf_counter() - t)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tool", default="hammer")
    p.add_argument("--steps", type=int, default=400)
    p.add_argument("--size", type=int, default=128)
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/env_speed.json"))
    args = p.parse_args()

    no_cam = ToolHitEnv(tool=args.tool, obs_type="agent_pos")
    cam = ToolHitEnv(tool=args.tool, observation_height=args.size, observation_width=args.size)
    full = ToolHitEnv(tool=args.tool, observation_height=args.size, observation_width=args.size, visual_meshes=True)
    env_rate(no_cam, 20), env_rate(cam, 20), render_rate(full, 5)  # warm-up (GL context, caches)
    controls: list[tuple[np.ndarray, np.ndarray]] = []
    no_cam_rate = env_rate(no_cam, args.steps, record=controls)
    res = {
        "tool": args.tool,
        "image": f"{args.size}x{args.size}",
        "physics_steps_per_env_step": no_cam._n_substeps,
        "raw_mj_step_env_steps_per_s": raw_rate(no_cam, controls),
        "env_steps_per_s_no_camera": no_cam_rate,
        "env_steps_per_s_camera": env_rate(cam, args.steps),
        "env_steps_per_s_camera_visual_meshes": env_rate(full, max(50, args.steps // 4)),
        "resets_per_s_camera": reset_rate(cam, 20),
        "render_fps_collision_meshes": render_rate(cam, args.steps),
        "render_fps_visual_meshes": render_rate(full, max(50, args.steps // 4)),
        "machine": f"{platform.machine()} {os.cpu_count()} cores, MUJOCO_GL={os.environ['MUJOCO_GL']}",
        "mujoco": mujoco.__version__,
    }
    res["env_no_camera_vs_raw"] = res["env_steps_per_s_no_camera"] / res["raw_mj_step_env_steps_per_s"]
    for k, v in res.items():
        print(f"{k:40s} {v:.3f}" if isinstance(v, float) else f"{k:40s} {v}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
