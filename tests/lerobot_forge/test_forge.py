"""The `forge` policy: shapes, learning, save/load, frozen System 2, LeRobot's CLIs, bad inputs."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from lerobot.configs.types import FeatureType, PolicyFeature

from lerobot_forge.configuration_forge import ForgeConfig, ForgeConfigError
from lerobot_forge.modeling_forge import ForgePolicy

BIN = Path(sys.executable).parent
REPO = "local/toolhit_tiny"
TINY = {"image_feature_dim": 32, "keypoint_feature_dim": 32, "hidden_dim": 64, "num_blocks": 1, "time_embed_dim": 16,
            "n_obs_steps": 2, "device": "cpu", "keypoint_motion_scale": 0.1}


def features(k=7, h=8, size=32):
    inputs = {
        "observation.images.agentview": PolicyFeature(FeatureType.VISUAL, (3, size, size)),
        "observation.state": PolicyFeature(FeatureType.STATE, (23,)),
        "observation.keypoints": PolicyFeature(FeatureType.STATE, (k, 2)),
        "observation.keypoints_future": PolicyFeature(FeatureType.STATE, (h, k, 2)),
        "observation.environment_state": PolicyFeature(FeatureType.ENV, (4,)),
    }
    return inputs, {"action": PolicyFeature(FeatureType.ACTION, (7,))}


def make(stage="keypoints", **kw):
    inputs, outputs = features()
    cfg = ForgeConfig(stage=stage, input_features=inputs, output_features=outputs, **{**TINY, **kw})
    return ForgePolicy(cfg)


def randomise(policy, seed=0):
    """Random output layers for both flows: VelocityMLP starts at zero (an untrained policy returns its
    starting noise whatever its weights and inputs), so a test comparing two policies' outputs must
    randomise them first or it cannot fail."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for flow in (policy.keypoint_flow, policy.action_flow):
            if flow is not None:
                out = flow.velocity.out[1]
                out.weight.copy_(torch.randn(out.weight.shape, generator=g) * 0.3)
                out.bias.copy_(torch.randn(out.bias.shape, generator=g) * 0.1)
    return policy


def batch(b=4, n_obs=2, size=32, seed=0):
    g = torch.Generator().manual_seed(seed)
    kp = torch.rand(b, n_obs, 7, 2, generator=g) * size
    return {
        "observation.images.agentview": torch.rand(b, n_obs, 3, size, size, generator=g),
        "observation.state": torch.randn(b, n_obs, 23, generator=g),
        "observation.keypoints": kp,
        "observation.keypoints_future": kp[:, -1:, None].repeat(1, n_obs, 8, 1, 1) + torch.arange(8.0).view(1, 1, 8, 1, 1),
        "observation.environment_state": kp[:, :1, :2].flatten(2).repeat(1, n_obs, 1),  # first-frame hit, target
        "keypoints_future_is_pad": torch.zeros(b, 8, dtype=torch.bool),
        "action": torch.randn(b, 8, 7, generator=g),
        "action_is_pad": torch.zeros(b, 8, dtype=torch.bool),
    }


def test_shapes_and_masks(tmp_path):
    s2 = make("keypoints")
    data = batch()
    loss, info = s2(data)
    assert loss.ndim == 0 and "loss_keypoints" in info
    plan = s2.predict_keypoints({k: v[:, -1] for k, v in data.items() if k.startswith("observation")})
    assert plan.shape == (4, 8, 7, 2)
    # padded future steps do not count: changing them leaves the loss unchanged
    padded = dict(data, keypoints_future_is_pad=torch.tensor([[False] * 5 + [True] * 3] * 4))
    torch.manual_seed(0)
    a, _ = s2(padded)
    changed = dict(padded, **{"observation.keypoints_future": padded["observation.keypoints_future"].clone()})
    changed["observation.keypoints_future"][:, :, 5:] += 50.0
    torch.manual_seed(0)
    b, _ = s2(changed)
    assert torch.allclose(a, b)

    s2.save_pretrained(tmp_path / "s2")
    s1 = make("actions", keypoint_model_path=str(tmp_path / "s2"))
    loss, info = s1(data)
    assert "loss_actions" in info
    obs = {k: v[:, -1] for k, v in data.items() if k.startswith("observation") and "future" not in k}
    chunk = s1.predict_action_chunk(obs)
    assert chunk.shape == (4, 8, 7) and s1.last_keypoint_plan.shape == (4, 8, 7, 2)
    s1.reset()
    actions = [s1.select_action(obs) for _ in range(9)]  # one chunk of 8 queued, then a new one
    assert all(a.shape == (4, 7) for a in actions)


def test_variants_are_switches_of_the_same_policy(tmp_path):
    fm = make("actions", variant="fm")
    assert fm.keypoint_flow is None
    data = batch()
    fm(data)
    obs = {k: v[:, -1] for k, v in data.items() if k.startswith("observation") and "future" not in k}
    assert fm.predict_action_chunk(obs).shape == (4, 8, 7)
    # FM conditions on the initial hitting and target points (environment_state), as the paper gives
    # every baseline, not on the simulator's current points (random output weights: the velocity
    # network's last layer starts at zero, which would ignore any condition)
    torch.nn.init.normal_(fm.action_flow.velocity.out[1].weight, std=0.1)

    def chunk(o):
        fm.reset()
        torch.manual_seed(5)
        return fm.predict_action_chunk(o)
    moved_now = dict(obs, **{"observation.keypoints": obs["observation.keypoints"] + 20.0})
    assert torch.equal(chunk(obs), chunk(moved_now))
    moved_initial = dict(obs, **{"observation.environment_state": obs["observation.environment_state"] + 20.0})
    assert not torch.equal(chunk(obs), chunk(moved_initial))
    inputs, outputs = features()
    no_env = {k: v for k, v in inputs.items() if k != "observation.environment_state"}
    with pytest.raises(ValueError, match="variant=fm conditions on observation.environment_state"):
        ForgePolicy(ForgeConfig(stage="actions", variant="fm", input_features=no_env, output_features=outputs, **TINY))
    gt = make("actions", variant="gt_keypoints")
    gt(data)
    with pytest.raises(KeyError, match="needs observation.keypoints_future"):
        gt.predict_action_chunk(obs)


def test_flat_keypoints_as_stored_equal_the_reshaped_ones(tmp_path):
    """Datasets store keypoints flat and named ((14,), (112,)); the policy reshapes them: the same
    loss and the same actions as the (7, 2) layout."""
    s2 = randomise(make("keypoints"))
    s2.save_pretrained(tmp_path / "s2")
    flat_in, outputs = features()
    flat_in["observation.keypoints"] = PolicyFeature(FeatureType.STATE, (14,))
    flat_in["observation.keypoints_future"] = PolicyFeature(FeatureType.STATE, (112,))
    flat = ForgePolicy(ForgeConfig(stage="actions", input_features=flat_in, output_features=outputs,
                                   keypoint_model_path=str(tmp_path / "s2"), **TINY))
    randomise(flat, seed=1)
    nested = make("actions", keypoint_model_path=str(tmp_path / "s2"))
    nested.load_state_dict(flat.state_dict())
    data = batch(seed=2)
    flat_data = dict(data, **{"observation.keypoints": data["observation.keypoints"].flatten(2),
                              "observation.keypoints_future": data["observation.keypoints_future"].flatten(2)})
    torch.manual_seed(1)
    a, _ = flat(flat_data)
    torch.manual_seed(1)
    b, _ = nested(data)
    assert torch.allclose(a, b)
    obs = {k: v[:, -1] for k, v in flat_data.items() if k.startswith("observation") and "future" not in k}
    torch.manual_seed(3)
    ca = flat.predict_action_chunk(obs)
    torch.manual_seed(3)
    cb = nested.predict_action_chunk(dict(obs, **{"observation.keypoints": obs["observation.keypoints"].view(4, 7, 2)}))
    assert torch.equal(ca, cb)


def test_paper_preset_decays_each_stage_over_its_own_steps():
    from lerobot_forge.presets import train_flags

    assert {"--steps=240000", "--policy.scheduler_decay_steps=240000"} <= set(train_flags("paper", "keypoints"))
    assert {"--steps=120000", "--policy.scheduler_decay_steps=120000"} <= set(train_flags("paper", "actions"))
    cfg = ForgeConfig(scheduler_decay_steps=240000)
    assert cfg.get_scheduler_preset().num_decay_steps == 240000


def test_loss_falls_on_a_tiny_dataset(tiny_toolhit):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.utils.feature_utils import dataset_to_policy_features

    torch.manual_seed(0)
    meta_features = dataset_to_policy_features(LeRobotDataset(REPO, root=tiny_toolhit).meta.features)
    inputs = {k: v for k, v in meta_features.items() if v.type is not FeatureType.ACTION}
    cfg = ForgeConfig(stage="keypoints", input_features=inputs, output_features={}, **TINY)
    assert cfg.observation_delta_indices is None  # the history comes from the dataset's table by index
    ds = LeRobotDataset(REPO, root=tiny_toolhit)
    policy = ForgePolicy(cfg, dataset_meta=ds.meta)
    opt = torch.optim.AdamW(policy.parameters(), lr=2e-3)
    loader = torch.utils.data.DataLoader(ds, batch_size=16, shuffle=True, drop_last=True)
    losses = []
    for _ in range(20):
        for b in loader:
            loss, _ = policy(b)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(loss.item())
    first, last = sum(losses[:5]) / 5, sum(losses[-5:]) / 5
    # the flow-matching loss has a floor (the noise's variance); a 25 % drop shows it learns
    assert last < 0.75 * first, (first, last)


def test_save_load_gives_identical_actions(tmp_path):
    s2 = randomise(make("keypoints"))
    s2.save_pretrained(tmp_path / "s2")
    policy = randomise(make("actions", keypoint_model_path=str(tmp_path / "s2")), seed=1)
    policy.save_pretrained(tmp_path / "s1")
    loaded = ForgePolicy.from_pretrained(tmp_path / "s1")
    data = batch(seed=3)
    obs = {k: v[:, -1] for k, v in data.items() if k.startswith("observation") and "future" not in k}
    torch.manual_seed(7)
    a = policy.predict_action_chunk(obs)
    policy.reset()
    torch.manual_seed(7)
    b = loaded.predict_action_chunk(obs)
    assert torch.equal(a, b)


def test_model_card_of_a_saved_and_a_pushed_policy(tmp_path):
    from lerobot.configs.default import DatasetConfig
    from lerobot.configs.train import TrainPipelineConfig

    policy = make("actions", variant="fm")
    policy.save_pretrained(tmp_path / "s1")
    card = (tmp_path / "s1" / "README.md").read_text()
    assert "stage 2: System 1, actions" in card and "variant `fm`" in card and "not recorded" in card
    # what LeRobot's push_model_to_hub writes: its own card context (budget) through FORGE's template
    cfg = TrainPipelineConfig(dataset=DatasetConfig(repo_id="user/toolhit_seen"), policy=policy.config, steps=1234,
                              batch_size=64)
    pushed = policy.generate_model_card("user/toolhit_seen", "forge", None, ["tool-use"], cfg=cfg).content
    assert "datasets: user/toolhit_seen" in pushed and "1234 steps at batch 64" in pushed
    assert "- forge" in pushed and "license: apache-2.0" in pushed


def test_bad_inputs_name_the_flag_to_fix(tmp_path):
    inputs, outputs = features()
    no_kp = {k: v for k, v in inputs.items() if "keypoints" not in k}
    with pytest.raises(ValueError, match="no observation.keypoints: build it with forge-build-sim"):
        ForgePolicy(ForgeConfig(stage="keypoints", input_features=no_kp, output_features=outputs, **TINY))
    with pytest.raises(ForgeConfigError, match="--policy.keypoint_model_path"):
        ForgeConfig(stage="actions")
    bad_k, _ = features(k=5)
    with pytest.raises(ValueError, match="--policy.num_keypoints=5"):
        ForgePolicy(ForgeConfig(stage="keypoints", input_features=bad_k, output_features=outputs, **TINY))
    bad_h, _ = features(h=6)
    with pytest.raises(ValueError, match="--policy.horizon=6"):
        ForgePolicy(ForgeConfig(stage="keypoints", input_features=bad_h, output_features=outputs, **TINY))
    with pytest.raises(FileNotFoundError, match="keypoint_model_path=.*has no config.json"):
        make("actions", keypoint_model_path=str(tmp_path / "nothing"))
    s2 = make("keypoints", n_obs_steps=3)
    s2.save_pretrained(tmp_path / "s2")
    with pytest.raises(ValueError, match="set --policy.n_obs_steps=3"):
        make("actions", keypoint_model_path=str(tmp_path / "s2"))
    with pytest.raises(ForgeConfigError, match="policy.stage='bogus'"):
        ForgeConfig(stage="bogus")


def test_policy_imports_without_mujoco_and_is_discovered():
    code = (
        "import sys\n"
        "sys.modules['mujoco'] = None  # any import of mujoco now fails\n"
        "import lerobot_forge.modeling_forge, lerobot_forge.processor_forge\n"
        "assert 'gym_toolhit' not in sys.modules\n"
        "from lerobot.configs.policies import PreTrainedConfig\n"
        "assert 'forge' in PreTrainedConfig.get_known_choices()\n"
        "from lerobot.policies.factory import get_policy_class\n"
        "assert get_policy_class('forge').__name__ == 'ForgePolicy'\n"
        "print('ok')\n"
    )
    python_ok(code)
    fresh = (
        "from lerobot.configs.policies import PreTrainedConfig\n"
        "assert 'forge' not in PreTrainedConfig.get_known_choices()\n"
        "from lerobot.utils.import_utils import register_third_party_plugins\n"
        "register_third_party_plugins()\n"
        "assert 'forge' in PreTrainedConfig.get_known_choices()\n"
        "print('ok')\n"
    )
    python_ok(fresh)
    # without MuJoCo, LeRobot's discovery still registers the policy (and says why the env is missing)
    python_ok("import sys; sys.modules['mujoco'] = None\n" + fresh)


def python_ok(code: str) -> None:
    """Run `code` in a fresh interpreter; it must print 'ok'."""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-3000:]


def run(cmd, cwd):
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, f"{cmd[0]}:\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}"
