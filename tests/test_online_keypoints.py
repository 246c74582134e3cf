"""Keypoints from a live camera stream: the online tracker against the offline one, the LeRobot processor step,
and ToolHit's --env.keypoint_source=tracked."""

import cv2
import numpy as np
import pytest

from forge_datasets.export_sim import record_episodes
from forge_datasets.tracking import (
    TRACKERS,
    OnlineLK,
    OnlineLocal,
    grabcut_mask,
    make_tracker,
    tool_keypoints,
)


@pytest.fixture(scope="module")
def episode():
    return record_episodes(["hammer"], [1], 1, 96, hit_near={"hammer": (-0.05, -0.016)})[0]


def first_frame_points(e):
    f0, hit, tgt = e.frames[0], e.keypoints[0][0], e.keypoints[0][1]
    mask = grabcut_mask(f0, hit, tgt)
    return np.vstack([hit, tgt, tool_keypoints(mask, hit)]), mask


@pytest.mark.parametrize("name", list(TRACKERS))
def test_the_online_tracker_is_the_offline_one_frame_by_frame(name, episode):
    points, mask = first_frame_points(episode)
    tracks, visible = make_tracker(name).track(episode.frames, points, mask)
    median = np.median(np.stack([cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in episode.frames]), axis=0).astype(np.uint8)
    online = make_tracker(name).online(episode.frames[0], points, mask, median)  # the offline target reference
    assert type(online) is {"lk": OnlineLK, "local": OnlineLocal}[name]
    steps = [online.step(f) for f in episode.frames[1:]]
    np.testing.assert_array_equal(np.stack([s[0] for s in steps]), tracks[1:])
    np.testing.assert_array_equal(np.stack([s[1] for s in steps]), visible[1:])


def test_the_processor_step_adds_forges_keypoints_to_a_robot_observation(episode):
    from lerobot.processor.pipeline import ProcessorStepRegistry

    from forge_datasets.tracking.online import ForgeOnlineKeypointsStep, OnlineKeypoints

    assert ProcessorStepRegistry.get("forge_online_keypoints") is ForgeOnlineKeypointsStep
    hit, tgt = episode.keypoints[0][0], episode.keypoints[0][1]
    step = ForgeOnlineKeypointsStep(camera="front", hit_px=hit.tolist(), target_px=tgt.tolist())
    ref = OnlineKeypoints()
    ref_out = [ref.start(episode.frames[0], hit, tgt)] + [ref.step(f) for f in episode.frames[1:]]
    for t, frame in enumerate(episode.frames):
        obs = step.observation({"front": frame, "joint1.pos": 0.0})
        assert obs["joint1.pos"] == 0.0 and obs["front"] is frame
        np.testing.assert_array_equal(obs["observation.keypoints"], ref_out[t]["keypoints"].reshape(-1))
        np.testing.assert_array_equal(obs["observation.environment_state"], np.concatenate([hit, tgt]))
    # the first frame: the annotation and the tool points of the offline conversion's mask
    points, _ = first_frame_points(episode)
    np.testing.assert_allclose(ref_out[0]["keypoints"], points, atol=1e-5)
    # the tracked hitting point follows the simulator's (the tool points are the mask's own, not the simulator's)
    err = np.linalg.norm(np.stack([o["keypoints"][0] for o in ref_out]) - np.asarray(episode.keypoints)[:, 0], axis=-1)
    assert err.max() < 10.0, err
    step.reset()
    again = step.observation({"front": episode.frames[0]})
    np.testing.assert_array_equal(again["observation.keypoints"], ref_out[0]["keypoints"].reshape(-1))
    with pytest.raises(KeyError, match="camera 'front'"):
        ForgeOnlineKeypointsStep(camera="front", hit_px=[1, 1], target_px=[2, 2]).observation({"wrist": frame})
    with pytest.raises(ValueError, match="not a pixel"):
        ForgeOnlineKeypointsStep(camera="front", hit_px=[500, 1], target_px=[2, 2]).observation({"front": frame})


def test_tracked_keypoint_source_feeds_the_tracker_not_the_simulator():
    from lerobot_policy_forge.env_config import ToolHitEnvConfig, make_toolhit

    env = make_toolhit("scoop", 1, True, keypoint_source="tracked", observation_height=96, observation_width=96)
    exact = make_toolhit("scoop", 1, True, observation_height=96, observation_width=96)
    a, _ = env.reset(seed=4)
    b, _ = exact.reset(seed=4)
    np.testing.assert_array_equal(a["keypoints"][:4], b["keypoints"][:4])  # first frame: the annotation
    np.testing.assert_array_equal(a["environment_state"], b["environment_state"])
    action = np.array([0.0, 0.0, 0.6, 0.0, 0.0, 0.0, 1.0], np.float32)  # lift: the tool moves in the image
    diffs = []
    for _ in range(6):
        a, *_ = env.step(action)
        b, *_ = exact.step(action)
        diffs.append(np.abs(a["keypoints"] - b["keypoints"]).max())
    assert max(diffs) > 0 and max(diffs) < 10  # tracked: close to the truth, but not it
    with pytest.raises(ValueError, match="keypoint_source"):
        ToolHitEnvConfig(keypoint_source="tracked", obs_type="agent_pos")
    env.close(), exact.close()


def test_a_first_frame_grabcut_finds_no_tool_in_gets_the_tool_points_as_clicks():
    """scoop, setting 1, 64 px, the third seedless reset after seed 1029 (lerobot-eval's autoreset draws such
    resets): the hitting point starts 1.4 px from the occluded target, and GrabCut from those two clicks keeps
    a 4-pixel speck, too few for 5 tool points. The online step refuses it naming the fix; the tracked env
    gives the simulator's tool points as the operator's extra clicks and goes on."""
    import gymnasium as gym

    from forge_datasets.tracking import MIN_MASK_PIXELS
    from forge_datasets.tracking.online import OnlineKeypoints, ToolMaskError
    from lerobot_policy_forge.env_config import make_toolhit

    def fourth_reset(env):
        env.reset(seed=1029)
        for _ in range(2):
            env.reset()
        return env.reset()[0]

    raw = gym.make("gym_toolhit/ToolHit-v0", tool="scoop", setting=1, observation_height=64, observation_width=64)
    obs = fourth_reset(raw)
    frame, kp = obs["pixels"]["agentview"], obs["keypoints"]
    assert grabcut_mask(frame, kp[0], kp[1]).sum() < MIN_MASK_PIXELS  # the premise: this reset is the speck case
    with pytest.raises(ToolMaskError, match="tool_points"):
        OnlineKeypoints().start(frame, kp[0], kp[1])
    out = OnlineKeypoints().start(frame, kp[0], kp[1], tool_points=kp[2:])
    assert len(np.unique(out["keypoints"][2:], axis=0)) == 5
    tracked = make_toolhit("scoop", 1, True, keypoint_source="tracked", observation_height=64, observation_width=64)
    a = fourth_reset(tracked)
    assert tracked.get_wrapper_attr("extra_clicks") == 1
    np.testing.assert_array_equal(a["keypoints"][:4], kp[:2].reshape(-1))  # the annotation, unchanged
    raw.close(), tracked.close()


def test_where_grabcut_keeps_a_speck_even_with_the_clicks_the_tracked_env_gives_the_tool_mask(monkeypatch):
    """GrabCut made to find nothing but the hitting point: the tracked env's last resort is the simulator's own
    tool mask (a recording's annotation mask file), and the 5 tool points lie on it."""
    import forge_datasets.tracking.online as online
    from lerobot_policy_forge.env_config import make_toolhit

    def speck(image, hit_px, target_px, **_):
        m = np.zeros(image.shape[:2], bool)
        m[int(hit_px[1]), int(hit_px[0])] = True
        return m
    monkeypatch.setattr(online, "grabcut_mask", speck)
    env = make_toolhit("scoop", 1, True, keypoint_source="tracked", observation_height=64, observation_width=64)
    obs, _ = env.reset(seed=4)
    assert (env.get_wrapper_attr("extra_clicks"), env.get_wrapper_attr("given_masks")) == (0, 1)
    mask = env.unwrapped.tool_mask()
    tool = obs["keypoints"].reshape(-1, 2)[2:]
    assert all(mask[int(y), int(x)] for x, y in tool)
    env.close()


def test_the_target_search_stays_on_the_image_when_the_point_left_it():
    from forge_datasets.tracking import TargetMatcher

    gray = np.zeros((32, 32), np.uint8)
    gray[10:14, 20:24] = 255
    m = TargetMatcher(gray, np.array([21.5, 11.5]), 32)
    for last in ([-40.0, 5.0], [90.0, 90.0], [31.9, -0.1]):  # a point tracked off the image, e.g. at 32 px
        pos, vis = m(gray, np.array(last))
        assert pos.shape == (2,) and vis in (0.0, 1.0)
    pos, vis = m(gray, np.array([21.5, 11.5]))
    assert vis == 1.0 and np.allclose(pos, [21.5, 11.5], atol=0.5)


def leaving_and_returning(shift: int, size=128, seed=0):
    """A textured rigid 'tool' that moves up out of the image, `shift` px to the right out there, and straight back, over
    a smooth background with a static textured target -> frames (T, H, W, 3) uint8, the true hitting point (T, 2)
    (the tool's bottom-left corner), the target point, the first frame's tool mask."""
    rng = np.random.default_rng(seed)
    tool = cv2.resize(rng.integers(0, 256, (10, 15), dtype=np.uint8), (30, 20), interpolation=cv2.INTER_NEAREST)
    yy, xx = np.mgrid[0:size, 0:size]
    background = (90 + 60 * np.sin(xx / 23.0) * np.cos(yy / 31.0)).astype(np.uint8)
    background[90:106, 40:56] = cv2.resize(rng.integers(0, 256, (4, 4), dtype=np.uint8), (16, 16), interpolation=cv2.INTER_NEAREST)
    path = [(50, 40 - 3 * t) for t in range(22)] + [(50 + round(t * shift / 8), -26) for t in range(1, 9)]
    path += [(50 + shift, -26 + 3 * t) for t in range(1, 17)]
    path += [(50 + shift, 22)] * 10
    frames, hits = [], []
    for x, y in path:
        f = background.copy()
        y0, y1 = max(y, 0), min(y + 20, size)
        if y1 > y0:
            f[y0:y1, x : x + 30] = tool[y0 - y : y1 - y]
        frames.append(np.repeat(f[..., None], 3, axis=2))
        hits.append((x + 0.5, y + 19.5))
    mask = np.zeros((size, size), bool)
    mask[40:60, 50:80] = True
    return np.stack(frames), np.array(hits, np.float32), np.array([48.5, 98.5], np.float32), mask


@pytest.mark.parametrize("shift,k", [(16, 1), (44, 1), (44, 3)])  # k: the same scene at k x 128 px (searched at 128)
def test_a_tool_that_leaves_the_image_is_found_again_when_it_returns(shift, k):
    from forge_datasets.tracking import LocalRigidTracker

    frames, hits, target, mask = leaving_and_returning(shift)
    if k > 1:
        frames = np.stack([cv2.resize(f, None, fx=k, fy=k, interpolation=cv2.INTER_LINEAR) for f in frames])
        mask = np.kron(mask, np.ones((k, k), bool))
        hits, target = hits * k, target * k
    points = np.vstack([hits[0], target, tool_keypoints(mask, hits[0])]).astype(np.float32)
    tracks, visible = make_tracker("local").track(frames, points, mask)
    err = np.linalg.norm(tracks[:, 0] - hits, axis=-1) / k  # in pixels of the 128-px image
    assert err[:15].max() < 1.5, err[:15]  # tracked on the way out
    assert not visible[22:30, 0].any()  # out of the image: not visible
    assert err[-10:].max() < 1.5 and visible[-10:, 0].all(), err[-10:]  # found again, `shift` px from where it left
    assert np.abs(tracks[:, 1] - target).max() < 0.5 * k  # the static target stays put
    # without either the hitting point goes back to where it was in frame 0 (the background there stays put)
    old, old_visible = LocalRigidTracker(reacquire=False, redetect=False).track(frames, points, mask)
    assert np.linalg.norm(old[-10:, 0] - hits[-10:], axis=-1).min() / k > 10 and old_visible[22:30, 0].all()
    # near where it left, the lost points are picked up again; far from it, only the template search finds it
    near, _ = LocalRigidTracker(redetect=False).track(frames, points, mask)
    found_near = np.linalg.norm(near[-10:, 0] - hits[-10:], axis=-1).max() / k < 1.5
    assert found_near == (shift < 32)


def test_the_frames_kept_for_re_acquisition_are_bounded(monkeypatch):
    import forge_datasets.tracking.rigid as rigid

    frames, hits, target, mask = leaving_and_returning(16)
    points = np.vstack([hits[0], target, tool_keypoints(mask, hits[0])]).astype(np.float32)
    online = make_tracker("local").online(frames[0], points, mask)
    kept = [len(online.frames) for _ in (online.step(f) for f in frames[1:])]
    assert max(kept) > 3  # unbounded, more frames than the bound below
    monkeypatch.setattr(rigid, "REF_FRAMES_BYTES", 3 * frames[0][..., 0].nbytes)
    online = make_tracker("local").online(frames[0], points, mask)
    for f in frames[1:]:
        online.step(f)
        assert len(online.frames) <= 3 and all(t in online.frames for t in online.ref_t[~online.alive & online.carrier])
