"""LeRobot finds the plugin by itself and runs ToolHit through its own CLIs."""

import json
import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import draccus
import numpy as np
import pytest

BIN = Path(sys.executable).parent


def run(cmd, cwd, timeout=600):
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{cmd[0]} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-5000:]}"
    return proc


def test_discovered_by_register_third_party_plugins(tmp_path):
    # a fresh interpreter: nothing of ours is imported until LeRobot's own discovery runs
    code = (
        "import sys, gymnasium as gym\n"
        "from lerobot.envs.configs import EnvConfig\n"
        "assert 'toolhit' not in EnvConfig.get_known_choices()\n"
        "from lerobot.utils.import_utils import register_third_party_plugins\n"
        "register_third_party_plugins()\n"
        "assert 'lerobot_policy_forge' in sys.modules\n"
        "assert 'toolhit' in EnvConfig.get_known_choices()\n"
        "assert 'gym_toolhit/ToolHit-v0' in gym.registry\n"
        "print('ok')\n"
    )
    assert run([sys.executable, "-c", code], cwd=tmp_path).stdout.strip().endswith("ok")


def test_the_policy_imports_by_lerobots_three_names_without_the_simulator(tmp_path):
    code = (
        "import sys\n"
        "import lerobot_forge\n"
        "assert 'lerobot' not in sys.modules, 'the constants alone do not import LeRobot'\n"
        "from lerobot_forge import ForgeConfig, ForgePolicy, make_forge_pre_post_processors\n"
        "from lerobot.policies.pretrained import PreTrainedPolicy\n"
        "assert issubclass(ForgePolicy, PreTrainedPolicy) and ForgePolicy.config_class is ForgeConfig\n"
        "assert callable(make_forge_pre_post_processors)\n"
        "assert 'mujoco' not in sys.modules and 'gym_toolhit' not in sys.modules\n"
        "print('ok')\n"
    )
    assert run([sys.executable, "-c", code], cwd=tmp_path).stdout.strip().endswith("ok")
    with pytest.raises(AttributeError, match="no attribute 'ForgePolcy'"):
        import lerobot_forge

        lerobot_forge.ForgePolcy  # noqa: B018


def test_toolhit_parses_through_lerobot_config_parser():
    from lerobot.envs.configs import EnvConfig

    import lerobot_policy_forge  # noqa: F401
    from lerobot_policy_forge.env_config import ToolHitEnvConfig

    @dataclass
    class Pipeline:  # the `env` field as lerobot-eval's EvalPipelineConfig nests it
        env: EnvConfig

    def parse(*args):
        return draccus.parse(Pipeline, args=["--env.type=toolhit", *args]).env

    cfg = parse("--env.tools=[scoop,book]", "--env.settings=[1,3]", "--env.observation_height=64",
                "--env.episode_length=50")
    assert cfg.type == "toolhit" and cfg.tools == ["scoop", "book"] and cfg.settings == [1, 3]
    assert cfg.features["pixels/agentview"].shape == (64, 128, 3)
    assert cfg.features_map["keypoints"] == "observation.keypoints"
    assert cfg.features_map["environment_state"] == "observation.environment_state"
    assert cfg.features["environment_state"].shape == (4,) and cfg.success_rule == "strict"
    for arg, message in [("--env.tools=[wrench]", "Cannot convert 'wrench' (<class 'str'>) into one of: hammer, "
                                                  "tobject, pickaxe, mustard, scoop, shoe, book"),
                         ("--env.settings=[0]", "Cannot convert '0' (<class 'int'>) into one of: 1, 2, 3")]:
        with pytest.raises(Exception, match=re.escape(message)):
            parse(arg)
    # in lerobot-eval itself the last line is LeRobot's one-line parse error naming the valid tools
    proc = subprocess.run([str(Path(sys.executable).parent / "lerobot-eval"), "--policy.path=/nonexistent",
                           "--env.type=toolhit", "--env.tools=[spoon]"], capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0
    assert proc.stderr.strip().splitlines()[-1] == ("error: `env.tools.0`: Cannot convert 'spoon' (<class 'str'>) into "
                                                   "one of: hammer, tobject, pickaxe, mustard, scoop, shoe, book")
    with pytest.raises(ValueError, match=r"env.tools: unknown tool\(s\) \['wrench'\]"):  # built in Python
        ToolHitEnvConfig(tools=["wrench"])


def test_create_envs_is_one_group_per_tool_one_task_per_setting():
    from lerobot_policy_forge import ToolHitEnvConfig

    envs = ToolHitEnvConfig(tools=["shoe", "book"], settings=[2, 3], obs_type="agent_pos").create_envs(n_envs=2)
    assert list(envs) == ["shoe", "book"] and all(list(v) == [2, 3] for v in envs.values())
    vec = envs["book"][3]
    obs, _ = vec.reset(seed=[0, 1])
    assert obs["keypoints"].shape == (2, 14) and obs["agent_pos"].shape == (2, 23)  # flat, as the datasets
    assert obs["environment_state"].shape == (2, 4)
    assert vec.call("task")[0] == "book_setting3" and vec.call("_max_episode_steps")[0] == 200
    assert not np.array_equal(obs["keypoints"][0], obs["keypoints"][1])
    for group in envs.values():
        for v in group.values():
            v.close()
    # lerobot-eval's default (async): workers start only when a task is evaluated
    lazy = ToolHitEnvConfig(tools=["scoop"], settings=[1, 3], obs_type="agent_pos").create_envs(2, use_async_envs=True)
    assert lazy["scoop"][3]._env is None
    obs, _ = lazy["scoop"][3].reset(seed=[0, 1])
    assert obs["keypoints"].shape == (2, 14) and lazy["scoop"][1]._env is None
    lazy["scoop"][3].close()


@pytest.mark.slow
def test_lerobot_train_then_lerobot_eval_end_to_end(tiny_toolhit, tmp_path):
    """A LeRobot baseline (ACT, offline backbone) trained 3 steps with lerobot-train on a real ToolHit
    dataset, then evaluated with lerobot-eval --env.type=toolhit: one task group per tool, one task per setting."""
    run([str(BIN / "lerobot-train"), "--dataset.repo_id=local/toolhit_tiny", f"--dataset.root={tiny_toolhit}",
         "--policy.type=act", "--policy.pretrained_backbone_weights=null", "--policy.chunk_size=8",
         "--policy.n_action_steps=8", "--policy.dim_model=64", "--policy.dim_feedforward=128",
         "--policy.n_encoder_layers=1", "--policy.n_decoder_layers=1", "--policy.device=cpu",
         "--policy.push_to_hub=false", "--batch_size=4", "--steps=3", "--save_freq=3", "--num_workers=0",
         f"--output_dir={tmp_path / 'train'}", "--wandb.enable=false"], cwd=tmp_path)
    model = tmp_path / "train" / "checkpoints" / "last" / "pretrained_model"
    run([str(BIN / "lerobot-eval"), f"--policy.path={model}", "--policy.device=cpu", "--env.type=toolhit",
         "--env.tools=[book,scoop]", "--env.settings=[1,3]", "--env.episode_length=6",
         "--env.observation_height=32", "--env.observation_width=32", "--eval.n_episodes=1",
         "--eval.batch_size=1", f"--output_dir={tmp_path / 'eval'}"], cwd=tmp_path)
    info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())
    assert [(t["task_group"], t["task_id"]) for t in info["per_task"]] == [("book", 1), ("book", 3), ("scoop", 1), ("scoop", 3)]
    assert set(info["per_group"]) == {"book", "scoop"}
    assert info["overall"]["n_episodes"] == 4 and 0.0 <= info["overall"]["pc_success"] <= 100.0
    assert all(len(t["metrics"]["successes"]) == 1 for t in info["per_task"])
