"""The `forge` policy's variants (ATM-style, FM, the oracle, the affordance image), its keypoint
condition switches, history, a stage-2 checkpoint on its own, per-sample losses."""

import pytest
import torch
from test_forge import TINY, batch, features, make, randomise  # noqa: E402  (pytest puts this folder on sys.path)

from lerobot_forge.configuration_forge import ForgeConfig, ForgeConfigError
from lerobot_forge.modeling_forge import ForgePolicy


def test_atm_tracks_only_the_tool_points(tmp_path):
    """ATM-style: System 2 predicts the 5 tool points (no hitting, no target point); System 1 sees
    those tracks and the initial hitting and target points; a forge stage 1 is refused for it."""
    s2 = make("keypoints", variant="atm")
    data = batch()
    s2(data)
    obs = {k: v[:, -1] for k, v in data.items() if k.startswith("observation") and "future" not in k}
    assert s2.predict_keypoints(obs).shape == (4, 8, 5, 2)
    # function-agnostic: moving the hitting and target points leaves the predicted tracks unchanged
    torch.nn.init.normal_(s2.keypoint_flow.velocity.out[1].weight, std=0.1)
    moved = obs["observation.keypoints"].clone()
    moved[:, :2] += 10.0
    torch.manual_seed(0)
    a = s2.predict_keypoints(obs)
    torch.manual_seed(0)
    assert torch.equal(a, s2.predict_keypoints(dict(obs, **{"observation.keypoints": moved})))
    s2.save_pretrained(tmp_path / "atm1")
    s1 = make("actions", variant="atm", keypoint_model_path=str(tmp_path / "atm1"))
    s1(data)
    assert s1.predict_action_chunk(obs).shape == (4, 8, 7)
    make("keypoints").save_pretrained(tmp_path / "forge1")
    with pytest.raises(ValueError, match="stage-1 --policy.variant=forge model"):
        make("actions", variant="atm", keypoint_model_path=str(tmp_path / "forge1"))
    inputs, outputs = features()
    no_env = {k: v for k, v in inputs.items() if k != "observation.environment_state"}
    with pytest.raises(ValueError, match="variant=atm conditions on observation.environment_state"):
        ForgeConfig(stage="actions", variant="atm", keypoint_model_path=str(tmp_path / "atm1"), input_features=no_env,
                    output_features=outputs, **TINY).validate_features()


def test_system1_is_told_x_t_and_the_initial_points_by_default_or_acts_on_the_plan_alone(tmp_path):
    """By default (condition_current_keypoints and condition_initial_points, what scored higher in the benchmark
    at 8000 steps) System 1 is conditioned on [x_t, plan] and the initial hitting and target points: moving x_t
    or the initial points changes the actions; with both false (the plan alone) neither does, and the plan does."""
    gt = make("actions", variant="gt_keypoints")
    assert gt.config.condition_current_keypoints and gt.config.condition_initial_points
    torch.nn.init.normal_(gt.action_flow.velocity.out[1].weight, std=0.1)
    data = batch()
    gt(data)
    obs = {k: v[:, -1] for k, v in data.items() if k.startswith("observation")}

    def chunk(policy, o):
        policy.reset()
        torch.manual_seed(5)
        return policy.predict_action_chunk(o)
    moved = dict(obs, **{"observation.keypoints": obs["observation.keypoints"] + 20.0})
    told = dict(obs, **{"observation.environment_state": obs["observation.environment_state"] + 10.0})
    assert not torch.equal(chunk(gt, obs), chunk(gt, moved))
    assert not torch.equal(chunk(gt, obs), chunk(gt, told))
    plain = make("actions", variant="gt_keypoints", condition_current_keypoints=False, condition_initial_points=False)
    torch.nn.init.normal_(plain.action_flow.velocity.out[1].weight, std=0.1)
    a = chunk(plain, obs)
    assert torch.equal(a, chunk(plain, moved)) and torch.equal(a, chunk(plain, told))
    assert not torch.equal(a, chunk(plain, dict(obs, **{"observation.keypoints_future": obs["observation.keypoints_future"] + 5})))


def test_no_history_trains_on_single_frames():
    """n_obs_steps=1 asks LeRobot for no observation window (faster loading); training on single
    frames equals training on a window of one."""
    policy = make("keypoints", n_obs_steps=1)
    assert policy.config.observation_delta_indices is None
    data = batch(n_obs=1)
    single = {k: (v[:, 0] if k.startswith("observation") else v) for k, v in data.items()}
    torch.manual_seed(0)
    a, _ = policy(data)
    torch.manual_seed(0)
    b, _ = policy(single)
    assert torch.allclose(a, b)


def test_affordance_variant(tmp_path):
    """fm_affordance: one image per task string, read once and saved in the checkpoint; refuses a
    missing folder, a batch without task strings and an unknown task with one-line errors."""
    from forge_datasets.affordance import task_string, write_affordance_dir

    aff = write_affordance_dir(tmp_path / "aff", size=32, tools=["book", "scoop"])
    with pytest.raises(ForgeConfigError, match="needs the affordance images: set --policy.affordance_dir"):
        make("actions", variant="fm_affordance")
    with pytest.raises(FileNotFoundError, match="has no index.json"):
        make("actions", variant="fm_affordance", affordance_dir=str(tmp_path))
    policy = make("actions", variant="fm_affordance", affordance_dir=str(aff), affordance_size=16)
    assert policy.config.affordance_tasks == [task_string("book"), task_string("scoop")]
    assert policy.affordance_images.shape == (2, 3, 16, 16) and policy.affordance_images.std() > 0
    data = batch()
    with pytest.raises(KeyError, match="batch has no 'task'"):
        policy(data)
    with pytest.raises(KeyError, match="no affordance image for task 'spoon'"):
        policy(dict(data, task=["spoon"] * 4))
    tasks = [task_string("book"), task_string("scoop")] * 2
    policy(dict(data, task=tasks))
    torch.nn.init.normal_(policy.action_flow.velocity.out[1].weight, std=0.1)
    obs = {k: v[:, -1] for k, v in data.items() if k.startswith("observation") and "future" not in k}

    def chunk(p, t):
        p.reset()
        torch.manual_seed(5)
        return p.predict_action_chunk(dict(obs, task=t))
    assert not torch.equal(chunk(policy, tasks), chunk(policy, tasks[::-1]))  # the image matters
    policy.save_pretrained(tmp_path / "saved")
    import shutil

    shutil.rmtree(aff)  # the checkpoint alone suffices
    loaded = ForgePolicy.from_pretrained(tmp_path / "saved")
    assert torch.equal(loaded.affordance_images, policy.affordance_images)
    assert torch.equal(chunk(loaded, tasks), chunk(policy, tasks))


def test_a_saved_stage2_policy_needs_only_its_own_folder(tmp_path, monkeypatch):
    """System 2's weights live in the stage-2 checkpoint: loading it from elsewhere, with the stage-1
    folder gone, gives the same policy."""
    import shutil

    randomise(make("keypoints")).save_pretrained(tmp_path / "stage1")
    policy = randomise(make("actions", keypoint_model_path=str(tmp_path / "stage1")), seed=1)
    policy.save_pretrained(tmp_path / "stage2")
    shutil.rmtree(tmp_path / "stage1")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    loaded = ForgePolicy.from_pretrained(tmp_path / "stage2")
    for k, v in policy.state_dict().items():
        assert torch.equal(v, loaded.state_dict()[k]), k
    obs = {k: v[:, -1] for k, v in batch().items() if k.startswith("observation") and "future" not in k}
    torch.manual_seed(2)
    a = policy.predict_action_chunk(obs)
    torch.manual_seed(2)
    assert torch.equal(a, loaded.predict_action_chunk(obs))


def test_forward_reduction_none_gives_one_loss_per_sample():
    """LeRobot's per-sample weighting calls forward(batch, reduction="none")."""
    for stage in ("keypoints", "actions"):
        policy = make(stage, variant="forge" if stage == "keypoints" else "fm")
        data = batch()
        torch.manual_seed(0)
        mean, _ = policy(data)
        torch.manual_seed(0)
        per_sample, info = policy(data, reduction="none")
        assert per_sample.shape == (4,) and torch.allclose(per_sample.mean(), mean, atol=1e-6)
        with pytest.raises(ValueError, match="reduction='sum'"):
            policy(data, reduction="sum")
    fm = make("actions", variant="fm")
    with pytest.raises(KeyError, match="variant=fm conditions on observation.environment_state, which this batch lacks"):
        fm({k: v for k, v in batch().items() if k != "observation.environment_state"})


def test_select_action_keeps_the_history_and_predict_action_chunk_leaves_it_alone():
    """LeRobot's contract: only select_action touches the observation queues; a chunk is predicted from
    the window of the last n_obs_steps observations (the first one repeated at an episode's start)."""
    policy = randomise(make("actions", variant="fm"), seed=4)
    data = batch(b=2, n_obs=1, seed=5)
    steps = [{k: v[:, 0] + i for k, v in data.items() if k.startswith("observation") and "future" not in k}
             for i in range(10)]
    policy.reset()
    torch.manual_seed(0)
    policy.predict_action_chunk(steps[0])
    assert all(len(q) == 0 for q in policy._queues.values())
    torch.manual_seed(1)
    first = policy.select_action(steps[0])
    window = {**steps[0], "observation.state": torch.stack([steps[0]["observation.state"]] * 2, 1)}
    torch.manual_seed(1)
    assert torch.equal(first, policy.predict_action_chunk(window)[:, 0])
    for i in range(1, 8):  # the rest of the chunk: no new prediction, the history still advances
        policy.select_action(steps[i])
    torch.manual_seed(2)
    nxt = policy.select_action(steps[8])
    window = {**steps[8], "observation.state": torch.stack([steps[7]["observation.state"], steps[8]["observation.state"]], 1)}
    torch.manual_seed(2)
    assert torch.equal(nxt, policy.predict_action_chunk(window)[:, 0])
