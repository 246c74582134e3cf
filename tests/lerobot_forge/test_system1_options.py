"""System 1's training options against memorisation (image shift, plan noise laid as a planner's error,
no image) and FM told x_t (the control that separates FORGE's plan from its current keypoints)."""

import pytest
import torch
from test_forge import TINY, batch, features, make, randomise  # noqa: E402  (pytest puts this folder on sys.path)

from lerobot_forge.augment import shift_image
from lerobot_forge.configuration_forge import ForgeConfig, ForgeConfigError


def chunk(policy, obs, seed=5):
    policy.reset()
    torch.manual_seed(seed)
    return policy.predict_action_chunk(obs)


def current_obs(data):
    return {k: v[:, -1] for k, v in data.items() if k.startswith("observation")}


def test_fm_told_x_t_reads_the_current_keypoints_and_plain_fm_does_not():
    data = batch()
    obs = current_obs(data)
    moved = dict(obs, **{"observation.keypoints": obs["observation.keypoints"] + 6.0})
    told = randomise(make("actions", variant="fm", fm_current_keypoints=True))
    assert not torch.equal(chunk(told, obs), chunk(told, moved))
    plain = randomise(make("actions", variant="fm"))
    assert torch.equal(chunk(plain, obs), chunk(plain, moved))
    told(data)  # trains on it
    with pytest.raises(ForgeConfigError, match="fm_current_keypoints is FM's x_t input"):
        make("actions", variant="gt_keypoints", fm_current_keypoints=True)


def test_system1_without_its_image_ignores_the_image_and_still_reads_the_keypoints():
    data = batch()
    obs = current_obs(data)
    blind = randomise(make("actions", variant="gt_keypoints", action_use_image=False))
    assert blind.action_flow.image is None
    other = dict(obs, **{"observation.images.agentview": torch.rand_like(obs["observation.images.agentview"])})
    assert torch.equal(chunk(blind, obs), chunk(blind, other))
    moved = dict(obs, **{"observation.keypoints": obs["observation.keypoints"] + 6.0})
    assert not torch.equal(chunk(blind, obs), chunk(blind, moved))
    seeing = randomise(make("actions", variant="gt_keypoints"))
    assert not torch.equal(chunk(seeing, obs), chunk(seeing, other))
    loss, _ = blind(data)
    assert torch.isfinite(loss)
    with pytest.raises(ForgeConfigError, match="action_use_image=false leaves --policy.variant=fm no view"):
        make("actions", variant="fm", action_use_image=False)


@pytest.mark.parametrize("mode", ["independent", "drift"])
def test_plan_noise_is_per_point_and_step_or_a_drift_that_grows_over_the_horizon(mode):
    policy = make("actions", variant="gt_keypoints", perturb_prob=1.0, perturb_mode=mode)
    plan = torch.zeros(64, 8, 7, 2)
    torch.manual_seed(0)
    offset = policy._perturb(plan)
    size = offset.norm(dim=-1)  # (B, H, K)
    if mode == "independent":
        assert size.min() >= 1.0 - 1e-5 and size.max() <= 5.0 + 1e-5
        assert not torch.allclose(offset[:, 0], offset[:, -1])
    else:  # step h is h / H of the last step's offset, which is 1-5 px
        last = offset[:, -1]
        assert size[:, -1].min() >= 1.0 - 1e-5 and size[:, -1].max() <= 5.0 + 1e-5
        for h in range(8):
            assert torch.allclose(offset[:, h], last * (h + 1) / 8, atol=1e-5)
        assert not torch.allclose(last[:, 0], last[:, 1])  # each point its own direction
    with pytest.raises(ForgeConfigError, match="perturb_mode='gaussian'"):
        make("actions", variant="gt_keypoints", perturb_mode="gaussian")


def test_system1_shift_moves_the_image_and_every_point_it_is_told_by_one_offset_and_leaves_the_motion():
    """With perturbation off the oracle's plan is the batch's own: System 1's condition with the shift equals
    the unshifted one with x_t and the initial points moved by one whole-pixel offset per sample, the plan's
    motion from x_t unchanged, and the image moved by that offset."""
    seen = []

    def spy(policy):
        inner = policy.action_flow.condition

        def condition(image, state, plan, aff=None):
            seen.append((image.clone(), plan.clone()))
            return inner(image, state, plan, aff)
        policy.action_flow.condition = condition
        return policy

    data = batch(size=32)
    plain = spy(make("actions", variant="gt_keypoints", perturb_prob=0.0))
    shifted = spy(make("actions", variant="gt_keypoints", perturb_prob=0.0, action_shift_augment=3))
    plain(data)
    torch.manual_seed(1)
    shifted(data)
    (img0, cond0), (img1, cond1) = seen
    k, h = 7, 8
    cur0, cur1 = cond0[:, : 2 * k].view(-1, k, 2), cond1[:, : 2 * k].view(-1, k, 2)
    motion = slice(2 * k, 2 * k + 2 * k * h)
    d_norm = (cur1 - cur0)[:, 0]  # (B, 2) normalised units: 16 px per unit at 32 px
    assert torch.allclose(cur1 - cur0, d_norm[:, None].expand_as(cur0), atol=1e-5)
    d_px = d_norm * 16.0
    assert torch.allclose(d_px, d_px.round(), atol=1e-4) and d_px.abs().max() <= 3 and d_px.abs().sum() > 0
    assert torch.allclose(cond1[:, motion], cond0[:, motion], atol=1e-5)
    env0, env1 = cond0[:, -4:].view(-1, 2, 2), cond1[:, -4:].view(-1, 2, 2)
    assert torch.allclose(env1 - env0, d_norm[:, None].expand_as(env0), atol=1e-5)
    assert torch.equal(img1, shift_image(img0, d_px.round().long(), 3))
    with pytest.raises(ForgeConfigError, match="action_shift_augment must be >= 0"):
        inputs, outputs = features()
        ForgeConfig(stage="actions", variant="fm", action_shift_augment=-1, input_features=inputs,
                    output_features=outputs, **TINY)
