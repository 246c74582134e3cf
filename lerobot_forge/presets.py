"""Named flag sets for `forge`, as lerobot-train flags (docs/policy.md shows them in commands).

paper: Appx. A.3 (history 8, chunk 8, batch 64; 240k steps stage 1, 120k stage 2) with a ResNet18
encoder; cpu: what trains in minutes on a 2-core machine (the small conv encoder, the paper's history 8:
read from the dataset's table by index, `history_from_index`, so it costs no extra video decoding).
Each stage's cosine schedule decays over that stage's own steps (`--policy.scheduler_decay_steps`).
"""

PRESETS: dict[str, dict[str, str]] = {
    "paper": {
        "policy.n_obs_steps": "8", "policy.vision_backbone": "resnet18", "policy.hidden_dim": "512",
        "policy.num_blocks": "4", "policy.image_feature_dim": "256", "policy.keypoint_feature_dim": "256",
        "batch_size": "64", "steps.keypoints": "240000", "steps.actions": "120000",
    },
    "cpu": {
        "policy.n_obs_steps": "8", "policy.vision_backbone": "cnn", "policy.hidden_dim": "256",
        "policy.num_blocks": "3", "policy.image_feature_dim": "128", "policy.keypoint_feature_dim": "128",
        "batch_size": "64", "steps.keypoints": "3000", "steps.actions": "3000",
    },
}


def train_flags(preset: str, stage: str) -> list[str]:
    """lerobot-train flags of a preset for one stage ("keypoints" or "actions")."""
    out = []
    for key, value in PRESETS[preset].items():
        if key.startswith("steps."):
            if key == f"steps.{stage}":
                out += [f"--steps={value}", f"--policy.scheduler_decay_steps={value}"]
        else:
            out.append(f"--{key}={value}")
    return out


def policy_kwargs(preset: str) -> dict:
    """The preset's policy fields as ForgeConfig keyword arguments."""
    return {k.removeprefix("policy."): (int(v) if v.isdigit() else v) for k, v in PRESETS[preset].items()
            if k.startswith("policy.")}
