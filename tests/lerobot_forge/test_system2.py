"""System 2 in displacement coordinates, its motion scale, fresh plans in stage 2, old checkpoints, the planner metric."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from test_forge import REPO, batch, make, randomise  # noqa: E402  (pytest puts this folder on sys.path)

from lerobot_forge.configuration_forge import ForgeConfig, ForgeConfigError
from lerobot_forge.modeling_forge import ForgePolicy, motion_scale_from_dataset

FIXTURE = Path(__file__).parent / "fixtures" / "forge_v1_stage2"


def overfit(coords: str, steps: int = 300, samples: int = 32) -> tuple[float, float]:
    """Trains System 2 on 4 frames whose keypoints all move 1.5 px right and 1 px up per step; returns the
    mean plan's error (ADE, px) and copying x_t's."""
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(0)
    b, size = 4, 32
    kp = torch.rand(b, 7, 2, generator=g) * 20 + 6
    motion = torch.tensor([1.5, -1.0]).view(1, 1, 1, 2) * torch.arange(1, 9.0).view(1, 8, 1, 1)
    future = kp[:, None] + motion
    scale = float((motion / (size / 2)).pow(2).mean().sqrt())
    policy = make("keypoints", keypoint_coords=coords, keypoint_motion_scale=scale, n_obs_steps=1)
    data = {"observation.images.agentview": torch.rand(b, 3, size, size, generator=g), "observation.keypoints": kp,
            "observation.keypoints_future": future, "keypoints_future_is_pad": torch.zeros(b, 8, dtype=torch.bool)}
    opt = torch.optim.Adam(policy.parameters(), lr=3e-3)
    for _ in range(steps):
        loss, _ = policy(data)
        opt.zero_grad()
        loss.backward()
        opt.step()
    policy.eval()
    obs = {k: data[k] for k in ("observation.images.agentview", "observation.keypoints")}
    plans = torch.stack([policy.predict_keypoints(obs) for _ in range(samples)])
    ade = (plans.mean(0) - future).norm(dim=-1).mean().item()
    return ade, (kp[:, None] - future).norm(dim=-1).mean().item()


def test_system2_in_displacement_coordinates_learns_x_t_plus_the_motion():
    """The flow generates (X_{t+1:t+H} - x_t) / sigma: a motion shared by every frame is learned in a few hundred
    steps and sampled back as x_t + motion. In absolute coordinates (what a version-1 System 2 flows) the
    same budget leaves the plan several pixels off, the network still learning to copy x_t."""
    ade, copy = overfit("displacement")
    assert ade < 0.3 * copy, (ade, copy)
    ade_abs, _ = overfit("absolute")
    assert ade_abs > 0.3 * copy, (ade_abs, copy)


def test_the_flow_target_is_the_scaled_displacement():
    policy = make("keypoints", keypoint_motion_scale=0.25)
    flow = policy.keypoint_flow
    current, future = torch.rand(3, 7, 2), torch.rand(3, 8, 7, 2)
    assert torch.allclose(flow.to_flow(future, current), (future - current[:, None]) / 0.25)
    assert torch.allclose(flow.from_flow(flow.to_flow(future, current), current), future, atol=1e-6)
    absolute = make("keypoints", keypoint_coords="absolute").keypoint_flow
    assert torch.equal(absolute.to_flow(future, current), future)


def test_motion_scale_comes_from_the_training_data_and_travels_with_the_checkpoint(tiny_toolhit, tmp_path):
    from lerobot.configs.types import FeatureType
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.utils.feature_utils import dataset_to_policy_features

    from lerobot_forge.configuration_forge import ForgeConfig

    ds = LeRobotDataset(REPO, root=tiny_toolhit)
    frames = ds.hf_dataset.with_format("numpy")
    kp = np.stack(frames["observation.keypoints"]).reshape(-1, 1, 7, 2)
    fut = np.stack(frames["observation.keypoints_future"]).reshape(-1, 8, 7, 2)
    pad = np.stack(frames["keypoints_future_is_pad"]).astype(bool)
    expected = np.sqrt((((fut - kp) / 16.0)[~pad] ** 2).mean())  # 32-px images: half side 16 px
    assert motion_scale_from_dataset(tiny_toolhit) == pytest.approx(expected, rel=1e-5)
    feats = dataset_to_policy_features(ds.meta.features)
    inputs = {k: v for k, v in feats.items() if v.type is not FeatureType.ACTION}
    outputs = {k: v for k, v in feats.items() if v.type is FeatureType.ACTION}
    cfg = ForgeConfig(stage="keypoints", input_features=inputs, output_features=outputs, device="cpu",
                      image_feature_dim=32, keypoint_feature_dim=32, hidden_dim=64, num_blocks=1, time_embed_dim=16)
    with pytest.raises(ValueError, match="needs policy.keypoint_motion_scale"):
        ForgePolicy(cfg)
    stage1 = ForgePolicy(cfg, dataset_meta=ds.meta)
    assert stage1.config.keypoint_motion_scale == pytest.approx(expected, rel=1e-5)
    stage1.save_pretrained(tmp_path / "s1")
    saved = json.loads((tmp_path / "s1" / "config.json").read_text())
    assert saved["keypoint_coords"] == "displacement" and saved["config_version"] == 2
    assert saved["keypoint_motion_scale"] == pytest.approx(expected, rel=1e-5)
    # stage 2 takes System 2's coordinates and scale from the stage-1 checkpoint, whatever its own flags say
    cfg2 = ForgeConfig(stage="actions", keypoint_model_path=str(tmp_path / "s1"), keypoint_coords="absolute",
                       input_features=inputs, output_features=outputs, device="cpu", image_feature_dim=32,
                       keypoint_feature_dim=32, hidden_dim=64, num_blocks=1, time_embed_dim=16)
    stage2 = ForgePolicy(cfg2, dataset_meta=ds.meta)
    assert stage2.config.keypoint_coords == "displacement"
    assert stage2.config.keypoint_motion_scale == pytest.approx(expected, rel=1e-5)


def counted_stage2(tmp_path, method: str, **kw):
    """A stage-2 policy on a random System 2 whose `method` counts the rows it is called with; 4 frames."""
    make("keypoints").save_pretrained(tmp_path / "s2")
    policy = make("actions", keypoint_model_path=str(tmp_path / "s2"), perturb_prob=0.0, **kw)
    torch.nn.init.normal_(policy.keypoint_flow.velocity.out[1].weight, std=0.5)
    rows = []
    wrapped = getattr(policy.keypoint_flow, method)
    setattr(policy.keypoint_flow, method, lambda img, kp: rows.append(len(img)) or wrapped(img, kp))
    return policy, dict(batch(), index=torch.tensor([10, 11, 12, 13])), rows


def test_a_frame_visited_twice_in_stage2_gets_a_fresh_plan_from_one_condition(tmp_path):
    """Stage 2 computes System 2's frozen condition once per frame and samples a new plan at every visit (the
    paper's semantics); a frame whose image changed (augmentation) gets its condition recomputed."""
    policy, data, rows = counted_stage2(tmp_path, "condition")
    assert policy.config.plan_cache_reuse == 0 and policy.config.cache_system2_condition
    plans = []
    for _ in range(3):
        policy(data)
        plans.append(policy.last_keypoint_plan)
    assert rows == [4]  # computed at the first visit only
    assert not torch.equal(plans[0], plans[1]) and not torch.equal(plans[1], plans[2])
    # the cached condition is the one System 2 computes: the plans are its samples (same noise, same plan)
    torch.manual_seed(3)
    cached = policy._sample_plan(data, data["observation.images.agentview"][:, -1],
                                 policy._kp_hist(policy._unflatten(data), training=True), training=True)
    torch.manual_seed(3)
    direct = policy._sample_plan({}, data["observation.images.agentview"][:, -1],
                                 policy._kp_hist(policy._unflatten(data), training=True), training=True)
    assert torch.allclose(cached, direct, atol=1e-5)
    rows.clear()
    order = torch.tensor([2, 3, 0, 1])  # frames 12, 13 as before, then two new ones
    shifted = {k: v[order] for k, v in data.items() if k != "index"}
    policy(dict(shifted, index=torch.tensor([12, 13, 14, 15])))
    assert rows == [2]  # only frames 14, 15 are new
    changed = dict(data, **{"observation.images.agentview": data["observation.images.agentview"] * 0.5})
    policy(changed)
    assert rows == [2, 4]


def test_plan_cache_reuse_still_reuses_each_frames_plan(tmp_path):
    """plan_cache_reuse > 0 (the old shortcut, kept for checkpoints that set it): a frame's sampled plan serves
    it that many more times before it is resampled; only stale frames are sampled."""
    policy, data, calls = counted_stage2(tmp_path, "sample", plan_cache_reuse=2)
    plans = []
    for _ in range(4):
        policy(data)
        plans.append(policy.last_keypoint_plan)
    assert calls == [4, 4]  # fresh, reused twice, then resampled
    assert torch.equal(plans[0], plans[1]) and torch.equal(plans[1], plans[2]) and not torch.equal(plans[2], plans[3])
    policy(dict(data, index=torch.tensor([12, 13, 14, 15])))
    assert calls == [4, 4, 2]  # frames 14, 15 are new


def as_saved(now, saved) -> bool:
    """Equal to a fixture's saved output up to float32 rounding: the fixtures were saved on an Intel CPU, and
    another CPU's vector kernels differ in the last bit (measured on an AMD EPYC: 2.4e-7 in the actions,
    3.8e-6 px in the plans); any change of what the code computes moves them by pixels."""
    return torch.allclose(now, saved, rtol=0, atol=1e-4)


def test_a_version1_checkpoint_loads_and_acts_as_before():
    """tests/lerobot_forge/fixtures/forge_v1_stage2 was saved by the code before displacement coordinates (a
    stage-2 forge, System 2 flowing absolute keypoints, System 1 on the plan alone, plan_cache_reuse 3),
    with its actions and plan for fixed inputs and noise: today's code reproduces them (to float32 rounding)."""
    expected = torch.load(FIXTURE / "expected_outputs.pt")
    assert "config_version" not in json.loads((FIXTURE / "config.json").read_text())
    policy = ForgePolicy.from_pretrained(FIXTURE)
    c = policy.config
    assert (c.keypoint_coords, c.condition_initial_points, c.condition_current_keypoints, c.config_version) == \
        ("absolute", False, False, 1)
    torch.manual_seed(5)
    actions = policy.predict_action_chunk(expected["obs"])
    assert as_saved(actions, expected["actions"])
    assert as_saved(policy.last_keypoint_plan, expected["plan"])
    torch.manual_seed(6)
    assert as_saved(policy.predict_keypoints(expected["obs"]), expected["plan_seed6"])


def test_planner_metric_errors_and_baselines():
    from lerobot_policy_forge.benchmark.planner_metric import baselines, errors, summarise

    # one frame moving 1 px/step in x: constant velocity is exact, copying x_t is h px off at step h
    cur = np.zeros((1, 7, 2), np.float32)
    future = np.stack([cur[0] + np.array([h, 0.0], np.float32) for h in range(1, 9)])[None]
    frames = {"hist": cur[:, None], "previous": cur - np.array([1.0, 0.0], np.float32), "future": future}
    plans = baselines(frames, list(range(7)))
    pad = np.zeros((1, 8), bool)
    assert errors(plans["constant_velocity"], future, pad)["ade"][0] == pytest.approx(0.0)
    copy = errors(plans["copy"], future, pad)
    assert copy["ade"][0] == pytest.approx(4.5) and copy["fde"][0] == pytest.approx(8.0) and copy["hit"][0] == pytest.approx(4.5)
    pad[0, 4:] = True  # past the episode's end: not counted, and no FDE
    padded = errors(plans["copy"], future, pad)
    assert padded["ade"][0] == pytest.approx(2.5) and np.isnan(padded["fde"][0])
    table = summarise({"copy": copy}, ["scoop"])
    assert table["copy"]["unseen"]["ade"] == pytest.approx(4.5) and "seen" not in table["copy"]


def test_the_history_read_by_index_is_lerobots_window(tiny_toolhit):
    """history_from_index: the state and keypoint windows the policy builds from the dataset's table are the
    ones LeRobot's own delta-timestamp window loads (episode start padded by its first frame), the state
    normalised as LeRobot's normaliser does; LeRobot is asked for no observation window."""
    from lerobot.configs.types import FeatureType
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot.utils.feature_utils import dataset_to_policy_features

    from lerobot_forge.configuration_forge import ForgeConfig

    meta = LeRobotDataset(REPO, root=tiny_toolhit).meta
    feats = dataset_to_policy_features(meta.features)
    inputs = {k: v for k, v in feats.items() if v.type is not FeatureType.ACTION}
    outputs = {k: v for k, v in feats.items() if v.type is FeatureType.ACTION}
    cfg = ForgeConfig(stage="keypoints", input_features=inputs, output_features=outputs, device="cpu", n_obs_steps=4,
                      image_feature_dim=32, keypoint_feature_dim=32, hidden_dim=64, num_blocks=1, time_embed_dim=16)
    assert cfg.observation_delta_indices is None
    policy = ForgePolicy(cfg, dataset_meta=meta)
    pre, _ = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    window = [i / meta.fps for i in range(-3, 1)]
    windowed = LeRobotDataset(REPO, root=tiny_toolhit,
                              delta_timestamps={"observation.keypoints": window, "observation.state": window})
    plain = LeRobotDataset(REPO, root=tiny_toolhit)
    first = meta.episodes["dataset_from_index"][1]  # the second episode's first frames: padded windows
    rows = [0, 2, 5, first, first + 1, len(plain) - 1]
    one = pre(torch.utils.data.default_collate([plain[i] for i in rows]))
    ref = pre(torch.utils.data.default_collate([windowed[i] for i in rows]))
    batch = policy._unflatten(one)
    kp = policy._history(batch, "observation.keypoints", 3, training=True)
    assert torch.allclose(kp, ref["observation.keypoints"].view(len(rows), 4, 7, 2))
    state = policy._history(batch, "observation.state", 2, training=True)
    assert torch.allclose(state, ref["observation.state"], atol=1e-5)
    assert not torch.equal(state[:, 0], state[:, -1])  # a real history, not the current frame repeated
    with pytest.raises(ValueError, match="disagrees with the batch's own current frame"):
        policy._history(dict(batch, index=batch["index"].flip(0)), "observation.keypoints", 3, training=True)


def test_keypoints_stay_pixels_when_lerobot_normalises_every_input():
    """lerobot-train starting from a checkpoint (--resume) rebuilds the normaliser over every input feature with
    the policy's normalization_mapping: the keypoint features are typed ENV (no entry), so they stay pixels
    while the state is standardised. (As STATE they were standardised and read as pixels after a resume.)"""
    from lerobot.configs.types import FeatureType
    from lerobot.processor import NormalizerProcessorStep

    policy = make("actions", variant="fm")
    feats = policy.config.input_features
    assert feats["observation.keypoints"].type is FeatureType.ENV
    assert feats["observation.keypoints_future"].type is FeatureType.ENV
    stats = {k: {"mean": torch.full(f.shape, 10.0), "std": torch.full(f.shape, 2.0)} for k, f in feats.items()
             if f.type is not FeatureType.VISUAL}
    norm = NormalizerProcessorStep(features={**feats, **policy.config.output_features},
                                   norm_map=policy.config.normalization_mapping, stats=stats)
    kp = torch.rand(1, 7, 2) * 32
    out = norm({"observation": {"observation.keypoints": kp, "observation.state": torch.full((1, 23), 12.0)}})
    assert torch.equal(out["observation"]["observation.keypoints"], kp)
    assert torch.allclose(out["observation"]["observation.state"], torch.ones(1, 23))


def test_system2_reads_its_history_relative_to_x_t():
    """keypoint_history="relative": E_kp reads the earlier steps as offsets from x_t in motion units,
    then x_t; moving every keypoint of the history by the same amount changes only the x_t part."""
    flow = make("keypoints", n_obs_steps=3, keypoint_motion_scale=0.25, keypoint_history="relative").keypoint_flow
    hist = torch.rand(2, 3, 7, 2)
    inp = flow.kp_input(hist).view(2, 3, 7, 2)
    assert torch.allclose(inp[:, :2], (hist[:, :2] - hist[:, 2:]) / 0.25) and torch.equal(inp[:, 2], hist[:, 2])
    moved = flow.kp_input(hist + 0.3).view(2, 3, 7, 2)
    assert torch.allclose(moved[:, :2], inp[:, :2], atol=1e-6) and not torch.allclose(moved[:, 2], inp[:, 2])
    absolute = make("keypoints", n_obs_steps=3, keypoint_history="absolute").keypoint_flow
    assert torch.equal(absolute.kp_input(hist), hist.flatten(1))


def test_system2_with_the_current_keypoints_alone_ignores_the_earlier_steps():
    """keypoint_history="current" (Eq. 2 as written): E_kp reads x_t only, so earlier steps change nothing
    of the plan, while System 1 keeps its history."""
    policy = randomise(make("keypoints", n_obs_steps=3, keypoint_motion_scale=0.25, keypoint_history="current"))
    flow = policy.keypoint_flow
    assert flow.kp_encoder[0].in_features == 7 * 2
    hist, image = torch.rand(2, 3, 7, 2), torch.rand(2, 3, 32, 32)
    other = hist.clone()
    other[:, :2] += 0.4  # another motion so far, the same x_t
    g = lambda: torch.Generator().manual_seed(0)  # noqa: E731
    plan = flow.sample_from(flow.condition(image, hist), hist[:, -1], g())
    assert torch.equal(plan, flow.sample_from(flow.condition(image, other), other[:, -1], g()))
    moved = hist.clone()
    moved[:, -1] += 0.1
    assert not torch.allclose(plan, flow.sample_from(flow.condition(image, moved), moved[:, -1], g()))


def test_a_checkpoint_saved_before_the_relative_history_reads_absolute_points():
    """fixtures/forge_v2_stage1: a version-2 System 2 with history 3 saved by the code before keypoint_history
    (its config.json has no such key), with its plan for fixed inputs and noise: it loads as "absolute" and
    plans exactly as before."""
    fixture = Path(__file__).parent / "fixtures" / "forge_v2_stage1"
    assert "keypoint_history" not in json.loads((fixture / "config.json").read_text())
    expected = torch.load(fixture / "expected_outputs.pt")
    policy = ForgePolicy.from_pretrained(fixture)
    assert policy.config.keypoint_history == "absolute"
    assert "keypoint_inference_steps" not in json.loads((fixture / "config.json").read_text())
    assert policy.keypoint_flow.inference_steps == policy.config.num_inference_steps == 10
    torch.manual_seed(7)
    assert as_saved(policy.predict_keypoints(expected["obs"]), expected["plan_seed7"])
    policy.config.keypoint_history = "relative"  # the same weights reading the other input: another plan
    torch.manual_seed(7)
    assert not torch.allclose(policy.predict_keypoints(expected["obs"]), expected["plan_seed7"])


def test_a_checkpoint_saved_without_system1s_condition_flags_acts_on_the_plan_alone(tmp_path):
    """New runs tell System 1 x_t and the initial points (the defaults since 2026-12-24, docs/policy.md); a
    config.json without those keys was saved by code that had only the plan alone, and loads so."""
    import shutil

    assert ForgeConfig().condition_current_keypoints and ForgeConfig().condition_initial_points
    folder = tmp_path / "old"
    shutil.copytree(Path(__file__).parent / "fixtures" / "forge_v2_stage1", folder)
    raw = json.loads((folder / "config.json").read_text())
    for key in ("condition_current_keypoints", "condition_initial_points"):
        raw.pop(key)
    (folder / "config.json").write_text(json.dumps(raw))
    c = ForgePolicy.from_pretrained(folder).config
    assert (c.condition_current_keypoints, c.condition_initial_points) == (False, False)
    raw.update(condition_current_keypoints=True, condition_initial_points=False)  # a key saved is kept as saved
    (folder / "config.json").write_text(json.dumps(raw))
    c = ForgePolicy.from_pretrained(folder).config
    assert (c.condition_current_keypoints, c.condition_initial_points) == (True, False)


def test_system2_integrates_its_own_step_count_and_one_step_is_x0_plus_the_velocity(tmp_path):
    """--policy.keypoint_inference_steps sets System 2's ODE steps alone (System 1 keeps num_inference_steps);
    one Euler step is x_0 + v(x_0, 0 | condition), the network's estimate of the conditional mean plan."""
    make("keypoints").save_pretrained(tmp_path / "s2")
    policy = randomise(make("actions", keypoint_model_path=str(tmp_path / "s2"), num_inference_steps=10,
                            keypoint_inference_steps=1))
    policy.eval()
    flow, calls, actions = policy.keypoint_flow, [], []
    velocity = flow.velocity
    velocity.register_forward_hook(lambda m, inputs, out: calls.append(float(inputs[1][0])))
    policy.action_flow.velocity.register_forward_hook(lambda m, inputs, out: actions.append(1))
    b = batch(b=3, n_obs=2)
    image, hist = b["observation.images.agentview"][:, -1], policy._norm_kp(b["observation.keypoints"])
    cond = flow.condition(image, hist)
    torch.manual_seed(3)
    plan = flow.sample_from(cond, hist[:, -1])
    assert calls == [0.0]
    torch.manual_seed(3)
    x0 = torch.randn(3, *flow.sample_shape)
    expected = flow.from_flow(x0 + velocity(x0, torch.zeros(3), cond), hist[:, -1])
    assert torch.allclose(plan, expected, atol=1e-6) and not torch.allclose(plan, flow.from_flow(x0, hist[:, -1]))
    calls.clear()
    policy.config.keypoint_inference_steps = None  # unset: System 1's count, what older checkpoints used
    flow.sample_from(cond, hist[:, -1])
    assert len(calls) == 10
    policy.config.keypoint_inference_steps = 1
    calls.clear()
    policy.predict_action_chunk(b)
    assert len(calls) == 1 and len(actions) == 10
    assert ForgeConfig().keypoint_inference_steps == 1  # the default for new runs (docs/policy.md)
    with pytest.raises(ForgeConfigError, match="keypoint_inference_steps must be >= 1"):
        make("keypoints", keypoint_inference_steps=0)
