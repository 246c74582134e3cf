"""System 2's shift augmentation: the image and its keypoints move together, the motion targets do not."""

import pytest
import torch
from test_forge import make  # noqa: E402  (pytest puts this folder on sys.path)

from lerobot_forge.augment import shift_augment
from lerobot_forge.configuration_forge import ForgeConfigError


def test_a_marked_pixel_and_its_keypoint_move_by_the_same_offset():
    b, h, w, n = 32, 16, 20, 3
    image = torch.zeros(b, 3, h, w)
    image[:, :, 6, 9] = 1.0  # a bright pixel at x = 9, y = 6
    scale = torch.tensor([w / 2.0, h / 2.0])
    kp = (torch.tensor([9.0, 6.0]) / scale - 1.0).expand(b, 1, 2)
    shifted, (moved,) = shift_augment(image, [kp], n, scale, torch.Generator().manual_seed(0))
    px = (moved[:, 0] + 1.0) * scale  # (B, 2) x, y
    offsets = set()
    for i in range(b):
        y, x = (shifted[i, 0] == 1.0).nonzero()[0].tolist()
        assert (x, y) == tuple(round(v) for v in px[i].tolist())
        offsets.add((x - 9, y - 6))
    assert all(abs(dx) <= n and abs(dy) <= n for dx, dy in offsets) and len(offsets) > 5
    # the uncovered edge repeats the border, nothing is zero-filled
    ramp = torch.arange(w, dtype=torch.float32).expand(1, 3, h, w) + 1
    out, _ = shift_augment(ramp, [], n, scale, torch.Generator().manual_seed(1))
    assert out.min() >= 1 and out.max() <= w


def test_the_displacement_targets_are_unchanged_and_every_keypoint_tensor_moves_alike():
    policy = make("keypoints", keypoint_motion_scale=0.1)
    flow = policy.keypoint_flow
    hist, future = torch.rand(4, 3, 7, 2), torch.rand(4, 8, 7, 2)
    _, (h2, f2) = shift_augment(torch.rand(4, 3, 32, 32), [hist, future], 4, policy.px_scale,
                                torch.Generator().manual_seed(0))
    assert not torch.allclose(h2, hist)
    assert torch.allclose(flow.to_flow(f2, h2[:, -1]), flow.to_flow(future, hist[:, -1]), atol=1e-5)
    assert torch.allclose(h2 - hist, (f2 - future)[:, :1].expand_as(h2 - hist), atol=1e-6)


@pytest.mark.parametrize("n", [0, 3])
def test_stage1_training_feeds_the_flow_shifted_inputs_only_when_asked(n):
    policy = make("keypoints", keypoint_motion_scale=0.1, keypoint_shift_augment=n, n_obs_steps=1)
    seen = {}
    real = policy.keypoint_flow.loss

    def spy(image, kp_hist, future, mask, reduction="mean"):
        seen.update(image=image, kp=kp_hist)
        return real(image, kp_hist, future, mask, reduction)

    policy.keypoint_flow.loss = spy
    g = torch.Generator().manual_seed(0)
    image = torch.rand(8, 3, 32, 32, generator=g)
    kp = torch.rand(8, 7, 2, generator=g) * 20 + 6
    policy({"observation.images.agentview": image, "observation.keypoints": kp,
            "observation.keypoints_future": kp[:, None].repeat(1, 8, 1, 1),
            "keypoints_future_is_pad": torch.zeros(8, 8, dtype=torch.bool)})
    moved = not torch.allclose(seen["kp"][:, -1], policy._norm_kp(kp))
    assert moved == (n > 0) and (not torch.equal(seen["image"], image)) == (n > 0)


def test_a_negative_shift_is_refused():
    with pytest.raises(ForgeConfigError, match="keypoint_shift_augment must be >= 0"):
        make("keypoints", keypoint_shift_augment=-1)
