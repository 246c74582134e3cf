"""gym_toolhit.kinematics (rotations, orientation error, damped-least-squares IK) and the env's use of
lerobot_forge.spec's constants (one owner, no copies)."""

import mujoco
import numpy as np
import pytest

import gym_toolhit
import lerobot_forge.keypoint_sampling
from gym_toolhit import ToolHitEnv, camera, keypoints, overlay, toolhit, tools
from gym_toolhit.kinematics import (
    axis_angle_matrix,
    dls_joint_targets,
    rot_y,
    rot_z,
    rotation_error,
    solve_ik,
    strike_rotation,
)
from lerobot_forge import spec


def test_rotations_and_rotation_error():
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    np.testing.assert_allclose(rot_z(0.7), axis_angle_matrix(np.array([0.0, 0.0, 1.0]), 0.7), atol=1e-15)
    np.testing.assert_allclose(rot_y(-0.4), axis_angle_matrix(np.array([0.0, 2.0, 0.0]), -0.4), atol=1e-15)
    current = rot_z(0.2) @ rot_y(0.9)
    goal = axis_angle_matrix(axis, 0.6) @ current
    np.testing.assert_allclose(rotation_error(goal, current.ravel()), 0.6 * axis, atol=1e-12)  # world frame
    np.testing.assert_allclose(rotation_error(current, current.ravel()), 0.0, atol=1e-15)


def test_strike_rotation_turns_the_strike_direction_down_about_the_grip_axis():
    r_tool = rot_z(0.8) @ rot_y(0.25)  # its y (the finger axis) horizontal, as in the hand
    r_site = rot_z(0.8) @ np.diag([1.0, -1.0, -1.0])
    pitch = 0.4
    r_new = strike_rotation(r_site, r_tool, pitch)
    tool_new = r_new @ r_site.T @ r_tool  # the tool turned with the hand
    np.testing.assert_allclose(tool_new @ [np.sin(pitch), 0.0, -np.cos(pitch)], [0.0, 0.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(tool_new[:, 1], r_tool[:, 1], atol=1e-12)  # about the finger axis only


def test_ik_reaches_a_pose_and_one_dls_step_tracks_a_twist():
    env = ToolHitEnv(tool="hammer", setting=2, obs_type="agent_pos")
    m, arm = env.model, (env.grip_site, env.arm_qadr, env.arm_dofadr, env.arm_range)
    d = mujoco.MjData(m)
    d.qpos[env.arm_qadr] = env._start_q
    mujoco.mj_forward(m, d)
    pos, rot = d.site_xpos[env.grip_site] + [0.03, -0.02, 0.05], d.site_xmat[env.grip_site].reshape(3, 3)
    q = solve_ik(m, *arm, pos, rot, env._start_q.copy())
    d.qpos[env.arm_qadr] = q
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.site_xpos[env.grip_site], pos, atol=1e-4)
    with pytest.raises(RuntimeError, match="IK did not reach the far pose"):
        solve_ik(m, *arm, pos + [3.0, 0.0, 0.0], rot, env._start_q.copy(), goal_name="the far pose")

    # at the rest posture a zero twist holds it; a small twist is what the joint targets move the site by
    d.qpos[env.arm_qadr] = env._start_q
    mujoco.mj_forward(m, d)
    hold = dls_joint_targets(m, d, *arm, np.zeros(3), np.zeros(3), env._start_q, 0.05, 0.2)
    np.testing.assert_allclose(hold, env._start_q, atol=1e-12)
    twist = np.array([0.01, -0.005, 0.008, 0.02, 0.0, -0.01])
    dq = dls_joint_targets(m, d, *arm, twist[:3], twist[3:], env._start_q, 0.05, 0.2) - env._start_q
    jac_p, jac_r = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jac_p, jac_r, env.grip_site)
    np.testing.assert_allclose(np.vstack([jac_p, jac_r])[:, env.arm_dofadr] @ dq, twist, atol=2e-3)


def test_the_env_takes_its_constants_from_lerobot_forge_spec():
    assert gym_toolhit.TOOLS is spec.TOOLS and gym_toolhit.SETTINGS is spec.SETTINGS
    assert toolhit.STATE_NAMES is spec.STATE_NAMES
    assert tools.task_description is spec.task_description
    assert {t: s.description for t, s in gym_toolhit.TOOL_SPECS.items()} == spec.TOOL_DESCRIPTIONS
    assert keypoints.farthest_point_sampling is lerobot_forge.keypoint_sampling.farthest_point_sampling
    assert not hasattr(camera, "farthest_point_sampling")
    assert len(overlay.COLOURS) == spec.N_KEYPOINTS
    env = ToolHitEnv(tool="shoe", setting=3, obs_type="agent_pos")
    space = env.observation_space
    assert space["agent_pos"].shape == (spec.AGENT_POS_DIM,) and space["keypoints"].shape == (spec.N_KEYPOINTS, 2)
    assert space["environment_state"].shape == (spec.ENV_STATE_DIM,)
    assert env.task_description == spec.task_description("shoe")
    assert env.action_space.shape == (len(spec.ACTION_NAMES),)
