"""Does System 2 read its image? The planner metric's image ablations (blank, shuffled, another tool's)."""

import numpy as np
import torch
from test_forge import make, randomise  # noqa: E402  (pytest puts this folder on sys.path)

from lerobot_policy_forge.benchmark.planner_metric import ablated_images, evaluate_checkpoint, verdict


def frames(n=24, size=32, seed=0):
    g = torch.Generator().manual_seed(seed)
    hist = (torch.rand(n, 2, 7, 2, generator=g) * size).numpy()
    future = hist[:, -1:] + np.arange(1, 9, dtype=np.float32).reshape(1, 8, 1, 1)
    return {"images": torch.rand(n, 3, size, size, generator=g), "hist": hist, "future": future,
            "pad": np.zeros((n, 8), bool), "previous": hist[:, 0], "tool": ["scoop", "hammer", "book"] * (n // 3)}


def test_the_ablated_images_are_blank_another_frames_and_another_tools():
    f = frames()
    ab = ablated_images(f)
    assert torch.all(ab["blank"] == 0.5)
    flat = lambda x: {tuple(v.flatten()[:5].tolist()) for v in x}  # noqa: E731
    assert flat(ab["shuffled"]) == flat(f["images"]) and not torch.equal(ab["shuffled"], f["images"])
    src = {tuple(v.flatten()[:5].tolist()): f["tool"][i] for i, v in enumerate(f["images"])}
    assert all(src[tuple(v.flatten()[:5].tolist())] != f["tool"][i] for i, v in enumerate(ab["other_tool"]))


def test_a_system2_that_reads_its_image_plans_otherwise_with_another_and_the_verdict_says_so(tmp_path):
    s2 = randomise(make("keypoints"))
    s2.save_pretrained(tmp_path / "s2")
    out = evaluate_checkpoint(tmp_path / "s2", frames(), samples=2)
    for name in ("blank", "shuffled", "other_tool"):
        row = out[f"one_sample_image_{name}"]["unseen"]
        assert row["ade"] != out["one_sample"]["unseen"]["ade"]
    v = verdict(out)
    assert v["image_ratio"] == out["one_sample_image_shuffled"]["unseen"]["ade"] / out["one_sample"]["unseen"]["ade"]
    blind = {**out, "one_sample_image_shuffled": out["one_sample"]}
    assert verdict(blind)["reads_image"] is False
    keen = {**out, "one_sample_image_shuffled": {"unseen": {**out["one_sample"]["unseen"],
                                                            "ade": 1.5 * out["one_sample"]["unseen"]["ade"]}}}
    assert verdict(keen)["reads_image"] is True
