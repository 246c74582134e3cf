"""ToolHit's control, physics and task constants, and the checks of ToolHitEnv's arguments."""

from __future__ import annotations

from typing import Any

import numpy as np

from lerobot_forge.spec import SETTINGS, TOOLS

from .scoring import RULES


def default_config() -> dict[str, Any]:
    """Control, physics and task constants (units in the keys' comments)."""
    return {
        "ctrl_dt": 0.05,  # s, 20 Hz as robomimic
        "sim_dt": 0.002,  # s, MuJoCo timestep (xmls/scene.xml)
        "episode_length": 200,  # control steps (10 s)
        "action_scale": {"pos": 0.05, "rot": 0.5},  # m and rad per step at |action| = 1 (OSC_POSE output_max)
        "ik_damping": 0.05,  # damped least squares lambda
        "ik_nullspace_gain": 0.2,  # pull towards the setting's start posture in the Jacobian null space
        # m, in the tool's x-z plane: contacts this close to the designated hitting point are its part's (a
        # flat face centred on the 5 cm cube touches its top within 3.5 cm)
        "success_radius": 0.04,
        "over_cube_margin": 0.01,  # m: at a strike the hitting point is over the cube's top face, +- this
        "strike_speed": 0.05,  # m/s, the hitting point must move down at least this fast at contact
        "top_face_tolerance": 0.005,  # m, the contact must lie this close to the cube's top face
        "drop_steps": 3,  # control steps without finger contact before the tool counts as dropped
        "substep_checks": 5,  # contact checks per control step (every 5 physics steps)
        "start_clearance": 0.12,  # m, lowest tool point above the table at reset
        "target_region": {"x": (0.42, 0.62), "y": (-0.2, 0.2)},  # m, target cube centre on the table
        "target_half_size": 0.025,  # m
    }


def check_args(tool, setting, obs_type, render_mode, observation_height, observation_width,
               visualization_height, visualization_width, success_rule) -> None:
    """ValueError, naming the valid choices, for a ToolHitEnv argument out of its range."""
    if not isinstance(tool, str) or tool not in TOOLS:
        raise ValueError(f"unknown tool {tool!r}: choose one of {', '.join(TOOLS)}")
    if isinstance(setting, bool) or not isinstance(setting, (int, np.integer)) or setting not in SETTINGS:
        raise ValueError(f"unknown setting {setting!r}: choose one of {', '.join(map(str, SETTINGS))}")
    if obs_type not in ("pixels_agent_pos", "agent_pos"):
        raise ValueError(f"unknown obs_type {obs_type!r}: choose 'pixels_agent_pos' or 'agent_pos'")
    if render_mode not in (None, "rgb_array"):
        raise ValueError(f"unknown render_mode {render_mode!r}: ToolHit renders only 'rgb_array'")
    if observation_height < 16 or observation_width < 16:
        raise ValueError("observation_height and observation_width must be >= 16 pixels")
    if visualization_height < 16 or visualization_width < 16:
        raise ValueError("visualization_height and visualization_width must be >= 16 pixels")
    if success_rule not in RULES:
        raise ValueError(f"unknown success_rule {success_rule!r}: choose one of {', '.join(RULES)} "
                         "('strict' is the paper's scoring)")
