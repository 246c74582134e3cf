"""ToolHit-v0 over all 7 tools x 3 settings, in the way Gymnasium-Robotics tests its envs: the gym API,
determinism and pickling, observations, keypoints, input checks and rendering. Hitting points and
strikes: test_toolhit_strikes.py; the kinematics and the shared constants: test_kinematics.py."""

import pickle

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import gym_toolhit
from gym_toolhit import ENV_ID, SETTINGS, TOOLS, ToolHitEnv
from gym_toolhit.camera import project
from gym_toolhit.hitpoints import boundary_table
from gym_toolhit.tools import TOOL_SPECS
from lerobot_forge.keypoint_sampling import farthest_point_sampling
from lerobot_forge.spec import HORIZON

VARIANTS = [(t, s) for t in TOOLS for s in SETTINGS]
SMALL = {"observation_height": 64, "observation_width": 64}


def assert_obs_equal(a, b):
    np.testing.assert_array_equal(a["agent_pos"], b["agent_pos"])
    np.testing.assert_array_equal(a["environment_state"], b["environment_state"])
    np.testing.assert_array_equal(a["keypoints"], b["keypoints"])
    np.testing.assert_array_equal(a["keypoints_visible"], b["keypoints_visible"])
    if "pixels" in a:
        np.testing.assert_array_equal(a["pixels"]["agentview"], b["pixels"]["agentview"])


def rollout(env, seed, n=6):
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [obs]
    for _ in range(n):
        obs, _, terminated, _, _ = env.step(env.action_space.sample())
        out.append(obs)
        if terminated:  # a random gripper command can drop the tool
            break
    return out


@pytest.mark.parametrize("tool,setting", VARIANTS)
def test_check_env_determinism_pickle_render(tool, setting):
    env = gym.make(ENV_ID, tool=tool, setting=setting, disable_env_checker=True, **SMALL)
    check_env(env.unwrapped, skip_render_check=False)

    # two envs with the same seed give identical observations; re-seeding reproduces
    other = gym.make(ENV_ID, tool=tool, setting=setting, disable_env_checker=True, **SMALL)
    first, second = rollout(env, seed=3), rollout(other, seed=3)
    for a, b in zip(first, second, strict=True):
        assert_obs_equal(a, b)
    for a, b in zip(rollout(env, seed=3), first, strict=True):
        assert_obs_equal(a, b)

    # a pickled env continues exactly like the original (mid-episode: the rollout may have ended)
    env.reset(seed=5)
    action = np.array([0.3] * 6 + [1.0], dtype=np.float32)  # gripper closed: the tool stays held
    env.step(action)
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(3):
        a, *_ = env.step(action)
        b, *_ = clone.step(action)
        assert_obs_equal(a, b)

    frame = env.render()  # what lerobot-eval records: the visualization size (256 by default), points drawn
    assert frame.shape == (256, 256, 3) and frame.dtype == np.uint8 and frame.std() > 5
    assert env.unwrapped.metadata["render_fps"] == 20
    env.close(), other.close(), clone.close()


@pytest.mark.parametrize("tool", TOOLS)
def test_observation_contents(tool):
    env = ToolHitEnv(tool=tool, setting=1)
    obs, info = env.reset(seed=0)
    assert obs["pixels"]["agentview"].shape == (128, 128, 3)
    assert obs["agent_pos"].shape == (23,) and obs["keypoints"].shape == (7, 2)
    assert obs["keypoints_visible"][1] == 1.0, "the target point is in view at reset"
    assert obs["keypoints_visible"][2:].sum() == 5, "FPS keypoints are picked on the visible mask"
    assert 0 <= info["hit_index"] < len(boundary_table(TOOL_SPECS[tool]))
    np.testing.assert_allclose(obs["environment_state"], obs["keypoints"][:2].ravel())  # first frame
    assert "the " + TOOL_SPECS[tool].description in env.task_description
    # the 5 tool keypoints lie on the tool's segmentation mask (paper: SAM2 mask + FPS), spread out
    seg = env._render_buffer("segmentation")
    mask = np.isin(seg[..., 0], env.tool_geoms) & (seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM)
    px = obs["keypoints"][2:].astype(int)
    assert mask[px[:, 1], px[:, 0]].all()
    gaps = np.linalg.norm(px[:, None] - px[None], axis=-1)[np.triu_indices(5, 1)]
    assert gaps.min() >= 2
    env.close()


def test_keypoints_track_the_tool_body():
    env = ToolHitEnv(tool="hammer", setting=1, obs_type="agent_pos")
    env.reset(seed=1)
    local = env.tool_keypoints_local.copy()
    for _ in range(10):
        env.step(np.array([0.6, -0.4, 0.5, 0.2, 0.0, -0.3, 1.0], dtype=np.float32))
    d = env.data
    world = d.xpos[env.tool_body] + local @ d.xmat[env.tool_body].reshape(3, 3).T
    np.testing.assert_allclose(env.keypoints_world()[2:], world, atol=1e-12)
    px, _ = project(env.model, d, env.cam_id, world, env.height, env.width)
    np.testing.assert_allclose(env._get_obs()["keypoints"][2:], px, atol=1e-4)


def test_projection_lands_on_expected_pixels():
    env = ToolHitEnv(tool="book", setting=1, observation_height=96, observation_width=128)
    env.reset(seed=0)
    m, d, cam = env.model, env.data, env.cam_id
    # a point on the optical axis lands on the image centre; one offset along the camera's x axis
    # by its depth * tan(half horizontal fov) lands on the right edge
    axis = -d.cam_xmat[cam].reshape(3, 3)[:, 2]
    right = d.cam_xmat[cam].reshape(3, 3)[:, 0]
    p_centre = d.cam_xpos[cam] + 0.8 * axis
    f = 0.5 * 96 / np.tan(np.deg2rad(m.cam_fovy[cam]) / 2)
    p_edge = p_centre + right * 0.8 * (64 / f)
    px, depth = project(m, d, cam, np.stack([p_centre, p_edge]), 96, 128)
    np.testing.assert_allclose(px, [[64, 48], [128, 48]], atol=1e-9)
    np.testing.assert_allclose(depth, [0.8, 0.8])
    # the rendered target cube's top face is centred where the target keypoint projects
    seg = env._render_buffer("segmentation")
    ys, xs = np.nonzero((seg[..., 0] == env.target_geom) & (seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM))
    corners = env.data.mocap_pos[env.target_mocap] + 0.025 * np.array(
        [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
    )
    cpx, _ = project(m, d, cam, corners, 96, 128)
    # every rendered cube pixel lies inside the projected cube's bounding box (1 px of rasterisation)
    assert xs.min() + 0.5 >= cpx[:, 0].min() - 1 and xs.max() + 0.5 <= cpx[:, 0].max() + 1
    assert ys.min() + 0.5 >= cpx[:, 1].min() - 1 and ys.max() + 0.5 <= cpx[:, 1].max() + 1
    env.close()


def test_farthest_point_sampling():
    pts = np.array([[0, 0], [1, 0], [10, 0], [10, 10], [0, 10], [5, 5]], dtype=float)
    idx = farthest_point_sampling(pts, seed=np.array([0.0, 0.0]), n=3)
    assert idx[0] == 3  # farthest from the hitting point first
    assert set(idx[1:]) == {2, 4}
    with pytest.raises(ValueError, match="at least 9"):
        farthest_point_sampling(pts, np.zeros(2), 9)


def test_environment_state_is_the_first_frame_and_constant():
    env = ToolHitEnv(tool="scoop", setting=2, obs_type="agent_pos")
    obs, _ = env.reset(seed=7)
    first = obs["environment_state"].copy()
    np.testing.assert_allclose(first[:2], obs["keypoints"][0]) and np.testing.assert_allclose(first[2:], obs["keypoints"][1])
    moved = False
    for _ in range(15):
        obs, *_ = env.step(np.array([0.5, 0.3, 0.6, 0.1, 0.0, 0.0, 1.0], dtype=np.float32))
        np.testing.assert_array_equal(obs["environment_state"], first)
        moved |= np.linalg.norm(obs["keypoints"][0] - first[:2]) > 3
    assert moved, "the current hitting point moved while environment_state stayed"
    obs, _ = env.reset(seed=8)
    assert not np.array_equal(obs["environment_state"], first)


def test_bad_inputs_give_clear_errors():
    with pytest.raises(ValueError, match="unknown tool 'wrench'.*hammer, tobject, pickaxe, mustard, scoop, shoe, book"):
        gym.make(ENV_ID, tool="wrench")
    with pytest.raises(ValueError, match="unknown setting 4.*1, 2, 3"):
        gym.make(ENV_ID, tool="book", setting=4)
    env = ToolHitEnv(tool="book", setting=1, obs_type="agent_pos")
    env.reset(seed=0)
    qpos = env.data.qpos.copy()
    with pytest.raises(ValueError, match="NaN or inf"):
        env.step(np.array([np.nan, 0, 0, 0, 0, 0, 1.0]))
    with pytest.raises(ValueError, match="NaN or inf"):
        env.step(np.array([0, np.inf, 0, 0, 0, 0, 1.0]))
    np.testing.assert_array_equal(env.data.qpos, qpos)  # nothing was integrated
    with pytest.raises(ValueError, match=r"shape \(7,\)"):
        env.step(np.zeros(6))
    for setting in (True, 1.0):
        with pytest.raises(ValueError, match="unknown setting"):
            ToolHitEnv(tool="book", setting=setting)
    with pytest.raises(ValueError, match="unknown success_rule"):
        ToolHitEnv(tool="book", success_rule="loose")
    for bad in (-1, 10**6, True):
        with pytest.raises(ValueError, match=r"options\['hit_index'\]"):
            env.reset(seed=0, options={"hit_index": bad})
    for bad in ([np.nan, 0.0], [2.0, 0.0], [0.5]):
        with pytest.raises(ValueError, match=r"options\['target_xy'\].*target region"):
            env.reset(seed=0, options={"target_xy": bad})


def test_out_of_range_actions_are_clipped():
    a, b = (ToolHitEnv(tool="scoop", setting=2, obs_type="agent_pos") for _ in range(2))
    a.reset(seed=4), b.reset(seed=4)
    big = np.array([5.0, -3.0, 2.0, 0.0, 9.0, 0.0, 4.0])
    oa, *_ = a.step(big)
    ob, *_ = b.step(np.clip(big, -1, 1))
    assert_obs_equal(oa, ob)


def test_reset_samples_target_and_hitting_point_from_the_seed():
    env = ToolHitEnv(tool="book", setting=3, obs_type="agent_pos")
    targets, hits = set(), set()
    for seed in range(12):
        _, info = env.reset(seed=seed)
        targets.add(tuple(np.round(info["target_pos"], 4)))
        hits.add(info["hit_index"])
        x, y, _ = info["target_pos"]
        assert 0.42 <= x <= 0.62 and -0.2 <= y <= 0.2
    assert len(targets) == 12 and len(hits) >= 10


def test_registered_with_time_limit():
    env = gym.make(ENV_ID, tool="shoe", setting=1, obs_type="agent_pos", max_episode_steps=3)
    env.reset(seed=0)
    for _i in range(3):
        *_, terminated, truncated, _ = env.step(np.zeros(7, dtype=np.float32) + [0, 0, 0, 0, 0, 0, 1])
    assert truncated and not terminated
    assert gym.spec(ENV_ID).max_episode_steps == gym_toolhit.default_config()["episode_length"]


@pytest.mark.parametrize("tool", TOOLS)
def test_tool_specs_fit_the_panda_hand(tool):
    spec = TOOL_SPECS[tool]
    assert 0.005 < spec.grip_half_width <= 0.04, "the Franka hand opens 8 cm"
    assert 0.05 <= spec.mass <= 0.6
    env = ToolHitEnv(tool=tool, setting=1, obs_type="agent_pos")
    env.reset(seed=0)
    fingers = env.data.qpos[env.finger_qadr]
    np.testing.assert_allclose(fingers, spec.grip_half_width, atol=0.004)  # squeezing the grasp region
    assert env._tool_touches_fingers()


def test_render_at_the_observation_size_reuses_the_observation_frame_of_the_same_state_only():
    from gym_toolhit.rendering import new_renderer

    env = ToolHitEnv(tool="hammer", setting=1, observation_height=64, observation_width=64,
                     visualization_height=64, visualization_width=64)
    env.reset(seed=1)
    action = np.zeros(7, dtype=np.float32)
    action[[0, 6]] = 0.5, 1.0
    obs, *_ = env.step(action)

    def fresh() -> np.ndarray:  # the camera rendered by a renderer of its own
        r = new_renderer(env.model, 64, 64)
        r.update_scene(env.data, camera=env.cam_id, scene_option=env._scene_option)
        frame = r.render().copy()
        r.close()
        return frame

    # the observation is what a second renderer gives, so the visualization may reuse it
    np.testing.assert_array_equal(obs["pixels"]["agentview"], fresh())
    np.testing.assert_array_equal(env._camera.vis_rgb(env.data), obs["pixels"]["agentview"])
    frame = env.render()
    assert env._camera._vis is None  # no second render, no second renderer
    env._camera._last = None  # forget the frame: render() renders the visualization itself, to the same image
    np.testing.assert_array_equal(env.render(), frame)
    # a state no observation has seen is rendered anew, not served from the last frame
    env.step(action)
    mujoco.mj_step(env.model, env.data, 200)
    mujoco.mj_forward(env.model, env.data)
    moved = fresh()
    assert not np.array_equal(moved, env._last_frame)
    np.testing.assert_array_equal(env._camera.vis_rgb(env.data), moved)
    env.close()


def test_render_is_visualization_sized_with_the_points_drawn():
    from gym_toolhit import keypoints as K  # noqa: N812
    from gym_toolhit.camera import project
    from gym_toolhit.overlay import HIT, to_visualization_pixels

    env = ToolHitEnv(tool="scoop", setting=2, observation_height=96, observation_width=128,
                     visualization_height=240, visualization_width=320)
    obs, _ = env.reset(seed=3)
    frame = env.render()
    assert frame.shape == (240, 320, 3) and obs["pixels"]["agentview"].shape == (96, 128, 3)
    # the observation's keypoints, carried to the visualization image, are where the camera sees the points
    px, _ = project(env.model, env.data, env.cam_id, K.keypoints_world(env)[:2], 240, 320)
    np.testing.assert_allclose(to_visualization_pixels(obs["keypoints"][:2], (96, 128), (240, 320)), px, atol=1e-3)
    # a blue ring around the hitting point: some pixel on it has the hitting-point colour
    x, y = np.round(px[0]).astype(int)
    r = max(3, 240 // 48)
    ring = frame[y - r - 1 : y + r + 2, x - r - 1 : x + r + 2].reshape(-1, 3).astype(int)
    assert np.min(np.abs(ring - np.array(HIT)).sum(axis=1)) < 60
    # nothing is drawn into the observation: the image a policy sees matches a plain render
    np.testing.assert_array_equal(obs["pixels"]["agentview"], env._render_rgb())
    # a plan is drawn where it is, and cleared again
    plain = env.render()
    env.set_plan(np.stack([obs["keypoints"] + [2.0 * h, 0.0] for h in range(HORIZON)]))
    planned = env.render()
    assert (np.abs(planned.astype(int) - plain).sum(axis=2) > 0).sum() > 50
    env.set_plan(None)
    np.testing.assert_array_equal(env.render(), plain)
    env.close()
    with pytest.raises(ValueError, match="visualization_height"):
        ToolHitEnv(tool="scoop", visualization_height=8)
