"""The tests that compare two policies' outputs (save/load, flat vs reshaped keypoints, a stage-2
folder on its own) pass only because the two are the same: here each comparison is run against the
broken variant it must catch (a loader that skips a tensor, a reshape that swaps x and y), which
must make it fail. VelocityMLP starts with a zero output layer, so without `randomise` an untrained
policy returns its starting noise whatever its weights and inputs, and these would all pass."""

import pytest
import torch
from test_forge import batch, make, randomise  # noqa: E402  (pytest puts this folder on sys.path)

from lerobot_forge.modeling_forge import ForgePolicy


def actions(policy, obs, seed=7):
    policy.reset()
    torch.manual_seed(seed)
    return policy.predict_action_chunk(obs)


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    root = tmp_path_factory.mktemp("policies")
    randomise(make("keypoints")).save_pretrained(root / "s2")
    policy = randomise(make("actions", keypoint_model_path=str(root / "s2")), seed=1)
    policy.save_pretrained(root / "s1")
    obs = {k: v[:, -1] for k, v in batch(seed=3).items() if k.startswith("observation") and "future" not in k}
    return policy, root / "s1", obs


@pytest.mark.parametrize("skipped", ["action_flow.velocity.out.1.weight", "action_flow.image.proj.0.weight",
                                     "action_flow.plan.0.bias", "keypoint_flow.velocity.out.1.weight",
                                     "keypoint_flow.image.body.0.weight"])
def test_a_loader_that_skips_a_tensor_changes_the_actions(saved, skipped):
    """What test_save_load_gives_identical_actions catches: one tensor left at its initial value."""
    policy, folder, obs = saved
    loaded = ForgePolicy.from_pretrained(folder)
    assert torch.equal(actions(policy, obs), actions(loaded, obs))  # the real loader
    torch.manual_seed(123)  # what skipping leaves behind: the tensor as from_pretrained's constructor made it
    fresh = ForgePolicy(loaded.config, weights_follow=True)
    broken = {k: (fresh.state_dict()[k] if k == skipped else v) for k, v in loaded.state_dict().items()}
    assert not torch.equal(broken[skipped], loaded.state_dict()[skipped])
    loaded.load_state_dict(broken)
    assert not torch.equal(actions(policy, obs), actions(loaded, obs)), f"skipping {skipped} went unnoticed"


def test_a_reshape_that_swaps_x_and_y_changes_loss_and_actions(saved, monkeypatch):
    """What test_flat_keypoints_as_stored_equal_the_reshaped_ones catches: (2K,) read as (2, K).T."""
    policy, _, obs = saved
    data = batch(seed=2)
    flat = dict(data, **{"observation.keypoints": data["observation.keypoints"].flatten(2)})
    flat_obs = dict(obs, **{"observation.keypoints": obs["observation.keypoints"].flatten(1)})
    torch.manual_seed(1)
    good_loss, _ = policy(flat)
    good = actions(policy, flat_obs)
    real = ForgePolicy._unflatten

    def swapped(self, batch):
        out = dict(batch)
        kp = out["observation.keypoints"]
        if kp.shape[-1] == 2 * self.config.num_keypoints:
            out["observation.keypoints"] = kp.reshape(*kp.shape[:-1], 2, self.config.num_keypoints).transpose(-1, -2)
        return real(self, out)
    monkeypatch.setattr(ForgePolicy, "_unflatten", swapped)
    torch.manual_seed(1)
    bad_loss, _ = policy(flat)
    assert not torch.allclose(good_loss, bad_loss)
    assert not torch.equal(good, actions(policy, flat_obs))
