"""The `forge` policy through LeRobot's own CLIs: lerobot-train (both stages), lerobot-eval, torchrun."""

import json
import os
import subprocess

import pytest
import torch
from test_forge import BIN, REPO, python_ok, run  # noqa: E402,F401  (pytest puts this folder on sys.path)

from lerobot_forge.configuration_forge import ForgeConfig


@pytest.mark.slow
def test_two_stages_through_lerobot_train_then_lerobot_eval(tiny_toolhit, tmp_path):
    from safetensors.torch import load_file

    common = [f"--dataset.repo_id={REPO}", f"--dataset.root={tiny_toolhit}", "--policy.type=forge",
              "--policy.device=cpu", "--policy.push_to_hub=false", "--policy.hidden_dim=64",
              "--policy.image_feature_dim=32", "--policy.keypoint_feature_dim=32", "--policy.num_blocks=1",
              "--policy.n_obs_steps=2", "--batch_size=4", "--steps=3", "--save_freq=3", "--num_workers=0",
              "--wandb.enable=false"]
    run([str(BIN / "lerobot-train"), *common, "--policy.stage=keypoints", f"--output_dir={tmp_path / 's1'}"], tmp_path)
    stage1 = tmp_path / "s1" / "checkpoints" / "last" / "pretrained_model"
    run([str(BIN / "lerobot-train"), *common, "--policy.stage=actions", f"--policy.keypoint_model_path={stage1}",
         f"--output_dir={tmp_path / 's2'}"], tmp_path)
    stage2 = tmp_path / "s2" / "checkpoints" / "last" / "pretrained_model"
    w1, w2 = load_file(str(stage1 / "model.safetensors")), load_file(str(stage2 / "model.safetensors"))
    sys2 = [k for k in w1 if k.startswith("keypoint_flow.")]
    assert sys2 and all(torch.equal(w1[k], w2[k]) for k in sys2), "System 2 changed during stage 2"
    assert any(k.startswith("action_flow.") for k in w2)
    assert json.loads((stage2 / "config.json").read_text())["stage"] == "actions"
    # each checkpoint carries FORGE's model card: what it is, which stage, the dataset and split, how to run it
    card = (stage2 / "README.md").read_text()
    for want in ("stage 2: System 1, actions", f"`{REPO}`", "book (seen tools; evaluate on the unseen scoop, shoe)",
                 "pip install lerobot_policy_forge", f"lerobot-eval --policy.path={stage2.resolve()}", "library_name: lerobot",
                 "Towards Functional Tool-Use Generalization"):
        assert want in card, want
    assert "stage 1: System 2" in (stage1 / "README.md").read_text()

    run([str(BIN / "lerobot-eval"), f"--policy.path={stage2}", "--policy.device=cpu", "--env.type=toolhit",
         "--env.tools=[scoop]", "--env.settings=[2]", "--env.episode_length=12", "--env.observation_height=32",
         "--env.observation_width=32", "--eval.n_episodes=1", "--eval.batch_size=1",
         f"--output_dir={tmp_path / 'eval'}"], tmp_path)
    info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())
    assert info["per_task"][0]["task_group"] == "scoop" and info["overall"]["n_episodes"] == 1
    # the same checkpoint told keypoints from the online tracker a robot would run (docs/deploy.md)
    run([str(BIN / "lerobot-eval"), f"--policy.path={stage2}", "--policy.device=cpu", "--env.type=toolhit",
         "--env.tools=[scoop]", "--env.settings=[2]", "--env.episode_length=12", "--env.observation_height=32",
         "--env.observation_width=32", "--env.keypoint_source=tracked", "--eval.n_episodes=1", "--eval.batch_size=1",
         f"--output_dir={tmp_path / 'eval_tracked'}"], tmp_path)
    assert json.loads((tmp_path / "eval_tracked" / "eval_info.json").read_text())["overall"]["n_episodes"] == 1


def test_lerobot_train_commands_need_no_hub_repo(tiny_toolhit, tmp_path):
    """LeRobot pushes policies by default and then demands --policy.repo_id; forge opts out, so the
    documented commands run as printed (pushing stays one flag away)."""
    assert ForgeConfig().push_to_hub is False
    run([str(BIN / "lerobot-train"), f"--dataset.repo_id={REPO}", f"--dataset.root={tiny_toolhit}",
         "--policy.type=forge", "--policy.stage=keypoints", "--policy.device=cpu", "--policy.hidden_dim=64",
         "--policy.image_feature_dim=32", "--policy.keypoint_feature_dim=32", "--policy.num_blocks=1",
         "--batch_size=2", "--steps=1", "--num_workers=0", "--wandb.enable=false",
         f"--output_dir={tmp_path / 'run'}"], tmp_path)
    assert (tmp_path / "run" / "checkpoints" / "last" / "pretrained_model" / "model.safetensors").exists()


@pytest.mark.slow
def test_two_process_training_with_torchrun(tiny_toolhit, tmp_path):
    """Both stages under `torchrun --nproc_per_node=2 lerobot-train` (CPU, gloo): LeRobot's accelerate path;
    the frozen System 2 leaves stage 2 bitwise unchanged."""
    from safetensors.torch import load_file

    common = [f"--dataset.repo_id={REPO}", f"--dataset.root={tiny_toolhit}", "--policy.type=forge",
              "--policy.device=cpu", "--policy.push_to_hub=false", "--policy.hidden_dim=64",
              "--policy.image_feature_dim=32", "--policy.keypoint_feature_dim=32", "--policy.num_blocks=1",
              "--policy.n_obs_steps=2", "--batch_size=4", "--steps=3", "--save_freq=3", "--num_workers=0",
              "--wandb.enable=false"]
    launch = [str(BIN / "torchrun"), "--standalone", "--nproc_per_node=2", str(BIN / "lerobot-train")]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    logs = []
    for stage, extra in (("keypoints", []), ("actions", [f"--policy.keypoint_model_path={tmp_path / 's1' / 'checkpoints' / 'last' / 'pretrained_model'}"])):
        out = tmp_path / ("s1" if stage == "keypoints" else "s2")
        r = subprocess.run([*launch, *common, f"--policy.stage={stage}", *extra, f"--output_dir={out}"],
                           capture_output=True, text=True, cwd=tmp_path, env=env)
        assert r.returncode == 0, r.stderr[-4000:]
        logs.append(r.stdout + r.stderr)
    assert all("Effective batch size: 4 x 2 = 8" in log for log in logs)
    w1 = load_file(str(tmp_path / "s1" / "checkpoints" / "last" / "pretrained_model" / "model.safetensors"))
    w2 = load_file(str(tmp_path / "s2" / "checkpoints" / "last" / "pretrained_model" / "model.safetensors"))
    sys2 = [k for k in w1 if k.startswith("keypoint_flow.")]
    assert sys2 and all(torch.equal(w1[k], w2[k]) for k in sys2), "System 2 changed during 2-process stage 2"
    assert any(k.startswith("action_flow.") for k in w2)


def test_a_killed_forge_train_resumes_with_the_same_command_and_resume_true(tiny_toolhit, tmp_path):
    import signal
    import time

    out = tmp_path / "run"
    cmd = [str(BIN / "forge-train"), f"--dataset.repo_id={REPO}", f"--dataset.root={tiny_toolhit}",
           "--policy.type=forge", "--policy.stage=keypoints", "--policy.device=cpu", "--policy.hidden_dim=64",
           "--policy.image_feature_dim=32", "--policy.keypoint_feature_dim=32", "--policy.num_blocks=1",
           "--batch_size=2", "--steps=60", "--save_freq=20", "--wandb.enable=false", f"--output_dir={out}"]
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    last = out / "checkpoints" / "last"
    deadline = time.time() + 600
    while not last.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert last.exists(), "killed after its first checkpoint"
    stopped = int(last.resolve().name)
    if stopped == 60:
        pytest.skip("the run finished before it could be killed")
    again = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert again.returncode != 0 and again.stderr.strip().splitlines()[-1] == (
        f"forge-train: --output_dir {out} holds a run stopped at step {stopped}: add --resume=true to continue it, "
        "or choose another --output_dir")
    done = subprocess.run([*cmd, "--resume=true"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert f"resuming {out} from step {stopped}" in done.stdout
    assert int(last.resolve().name) == 60


@pytest.mark.parametrize("steps", ["0", "-1", "ten"])
def test_forge_train_refuses_a_step_count_below_one_in_one_line(steps, tmp_path):
    proc = subprocess.run([str(BIN / "forge-train"), "--policy.type=forge", f"--steps={steps}",
                           f"--output_dir={tmp_path / 'run'}"], capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0 and proc.stderr.strip().splitlines()[-1] == (
        f"forge-train: --steps={steps}: the number of updates, a whole number >= 1")
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("trainer", ["lerobot-train", "forge-train"])
def test_a_bad_policy_value_reaches_the_user_with_the_field_and_the_fix(trainer, tiny_toolhit, tmp_path):
    proc = subprocess.run([str(BIN / trainer), f"--dataset.repo_id={REPO}", f"--dataset.root={tiny_toolhit}",
                           "--policy.type=forge", "--policy.stage=action", f"--output_dir={tmp_path / 'run'}"],
                          capture_output=True, text=True, timeout=300, env={**os.environ, "HF_HUB_OFFLINE": "1"})
    assert proc.returncode != 0
    assert proc.stderr.strip().splitlines()[-1].strip() == "PreTrainedConfig: policy.stage='action': choose one of ('keypoints', 'actions')"
    assert not (tmp_path / "run").exists()
