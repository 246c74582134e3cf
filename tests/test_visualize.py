"""forge-visualize: bad inputs are one-line errors before anything is loaded or written; a real run
draws a video from a stage-2 checkpoint alone."""

import json

import pytest

from lerobot_policy_forge.apps.visualize import main


def make(stage, **kw):
    from lerobot.configs.types import FeatureType, PolicyFeature

    from lerobot_forge.configuration_forge import ForgeConfig
    from lerobot_forge.modeling_forge import ForgePolicy

    inputs = {"observation.images.agentview": PolicyFeature(FeatureType.VISUAL, (3, 32, 32)),
              "observation.state": PolicyFeature(FeatureType.STATE, (23,)),
              "observation.keypoints": PolicyFeature(FeatureType.STATE, (14,)),
              "observation.keypoints_future": PolicyFeature(FeatureType.STATE, (112,)),
              "observation.environment_state": PolicyFeature(FeatureType.ENV, (4,))}
    cfg = ForgeConfig(stage=stage, input_features=inputs, output_features={"action": PolicyFeature(FeatureType.ACTION, (7,))},
                      image_feature_dim=32, keypoint_feature_dim=32, hidden_dim=64, num_blocks=1, time_embed_dim=16,
                      n_obs_steps=1, device="cpu", keypoint_motion_scale=0.1, **kw)
    return ForgePolicy(cfg)


@pytest.fixture(scope="module")
def stage2(tmp_path_factory):
    import shutil

    root = tmp_path_factory.mktemp("vis")
    make("keypoints").save_pretrained(root / "stage1")
    make("keypoints").save_pretrained(root / "s1_only")
    import torch
    from lerobot.policies.factory import make_pre_post_processors

    policy = make("actions", keypoint_model_path=str(root / "stage1"))
    policy.save_pretrained(root / "stage2")
    stats = {"observation.state": {"mean": torch.zeros(23), "std": torch.ones(23)},
             "action": {"mean": torch.zeros(7), "std": torch.ones(7)}}
    for proc in make_pre_post_processors(policy.config, dataset_stats=stats):
        proc.save_pretrained(root / "stage2")
    shutil.copytree(root / "stage2", root / "no_processors", ignore=shutil.ignore_patterns("policy_*"))
    shutil.rmtree(root / "stage1")  # the stage-2 folder must suffice
    return root


def error_of(args, capsys) -> str:
    with pytest.raises(SystemExit) as e:
        main(args)
    assert e.value.code != 0
    lines = capsys.readouterr().err.strip().splitlines()
    return lines[-1]


def test_bad_inputs(stage2, tmp_path, capsys):
    ok = ["--policy-path", str(stage2 / "stage2"), "--out", str(tmp_path / "v.mp4")]
    cases = [
        (["--tool", "spoon"], "--tool 'spoon': choose from"),
        (["--setting", "4"], "--setting 4: choose from 1, 2, 3"),
        (["--steps", "0"], "--steps must be >= 1"),
        (["--out", str(tmp_path / "v.gif")], "name it ....mp4"),
        (["--out", str(tmp_path / "adir.mp4")], "cannot write there"),
    ]
    (tmp_path / "adir.mp4").mkdir()
    for extra, message in cases:
        assert message in error_of(ok + extra, capsys)
    assert "stage-1 (keypoints) forge model" in error_of(["--policy-path", str(stage2 / "s1_only")], capsys)
    (tmp_path / "dp").mkdir()
    (tmp_path / "dp" / "config.json").write_text(json.dumps({"type": "diffusion"}))
    assert "is a 'diffusion' policy" in error_of(["--policy-path", str(tmp_path / "dp")], capsys)
    assert "has no config.json" in error_of(["--policy-path", str(tmp_path)], capsys)
    assert "has no policy_preprocessor.json" in error_of(["--policy-path", str(stage2 / "no_processors")], capsys)
    assert not (tmp_path / "v.mp4").exists()


def test_draws_a_video_from_the_stage2_folder_alone(stage2, tmp_path, capsys):
    main(["--policy-path", str(stage2 / "stage2"), "--tool", "book", "--steps", "3", "--out", str(tmp_path / "v.mp4")])
    assert (tmp_path / "v.mp4").stat().st_size > 1000 and "after 3 steps" in capsys.readouterr().out
