"""Every shell command in README.md and docs/*.md runs as printed, on tiny data.

The commands are read from the ```bash blocks of each page and run in order in a fresh folder (a page
is a sequence: build, train, evaluate, ...). Only their sizes are shrunk, by appending or replacing
flags (`TINY`): one episode per tool, 32-pixel images, 2 training steps, one evaluation episode;
every other word is the page's. A few commands are not run, each for the reason in `NOT_RUN`.
"""

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
PAGES = ["README.md", "docs/dataset.md", "docs/env.md", "docs/policy.md", "docs/real_data.md", "docs/benchmark.md",
         "docs/deploy.md"]
NOT_RUN = {
    "bash scripts/test.sh": "this test suite itself",
    "bash scripts/demo.sh": "the whole demo (minutes); its steps are the commands run here",
    "pip install": "installs packages",
    "python benchmarks/": "a measurement that rewrites benchmarks/results (minutes to hours); run by hand",
    "apt-get": "system packages",
}
LEROBOT_TRAIN = ["--steps=2", "--batch_size=2", "--num_workers=0", "--save_freq=2", "--policy.device=cpu",
                 "--wandb.enable=false", "--log_freq=1"]
LEROBOT_EVAL = ["--eval.n_episodes=1", "--eval.batch_size=1", "--env.episode_length=5", "--env.tools=[scoop]",
                "--env.settings=[1]", "--env.observation_height=32", "--env.observation_width=32", "--policy.device=cpu"]


def commands(page: str) -> list[str]:
    """The page's shell commands, continuation lines joined, comments dropped."""
    out = []
    for block in re.findall(r"```(?:bash|sh|shell)\n(.*?)```", (REPO / page).read_text(), re.S):
        cmd = ""
        for line in block.splitlines():
            cmd = f"{cmd} {line.strip()}" if cmd else line.strip()
            if cmd.endswith("\\"):
                cmd = cmd[:-1].rstrip()
                continue
            cmd = re.sub(r"\s+#.*$", "", cmd) if not cmd.startswith("#") else ""
            if cmd:
                out.append(cmd)
            cmd = ""
    return out


def set_flag(args: list[str], flag: str, value: str) -> list[str]:
    """Replace `flag VALUE` / `flag=VALUE` in args, or append it."""
    out, i, found = [], 0, False
    while i < len(args):
        a = args[i]
        if a == flag:
            out += [flag, value]
            i, found = i + 2, True
            continue
        if a.startswith(flag + "="):
            out.append(f"{flag}={value}")
            found = True
        else:
            out.append(a)
        i += 1
    return out if found else out + [flag, value]


def tiny(cmd: str, sandbox: Path) -> list[str]:
    """The command as printed, sized for a test: flags replaced or appended, Hub ids made local."""
    args = [a.replace("USER/", "local/").replace("/tmp/", f"{sandbox}/tmp/") for a in shlex.split(cmd)]
    exe = args[0]
    if exe == "python":
        args[0] = sys.executable
    elif exe in ("lerobot-train", "forge-train", "lerobot-eval", "forge-build-sim", "forge-convert-real", "forge-merge",
                 "forge-visualize", "forge-benchmark", "forge-dataset-viz", "lerobot-dataset-viz", "torchrun"):
        args[0] = str(BIN / exe)
    if exe == "torchrun":  # torchrun [its flags] lerobot-train [flags]: the training command sized as below
        i = args.index("lerobot-train")
        args[i] = str(BIN / "lerobot-train")
        exe = "lerobot-train"
    if exe == "forge-build-sim":
        for flag, value in [("--tools", "hammer,book"), ("--settings", "1"), ("--episodes", "1"), ("--image-size", "32")]:
            args = set_flag(args, flag, value)
    elif exe in ("lerobot-train", "forge-train"):
        args += LEROBOT_TRAIN
        if "--policy.type=diffusion" in args:
            # 32-px images: a 28-px crop leaves ResNet's last map 1 x 1, which BatchNorm cannot train on
            args += ["--policy.crop_shape=[28,28]", "--policy.down_dims=[32,64,128]", "--policy.use_group_norm=true"]
        if "--policy.type=forge" in args:
            args += ["--policy.hidden_dim=64", "--policy.num_blocks=1", "--policy.image_feature_dim=32",
                     "--policy.keypoint_feature_dim=32"]
    elif exe == "lerobot-eval":
        args += LEROBOT_EVAL
    elif exe == "forge-visualize":
        args = set_flag(args, "--steps", "3")
    elif exe == "forge-convert-real" and "--image-size" in args:
        args = set_flag(args, "--image-size", "32")
    elif exe == "forge-benchmark":
        for flag, value in [("--table", "main"), ("--methods", "fm"), ("--steps", "2"), ("--batch-size", "2"),
                            ("--episodes-per-setting", "1"), ("--eval-settings", "1"), ("--num-workers", "0"),
                            ("--seeds", "1000"), ("--curve", ""),
                            ("--results-dir", "bench_results"), ("--docs", "bench.md"), ("--figure", "bench.png")]:
            args = set_flag(args, flag, value)
        if "--validate-episodes" in args:  # no curve checkpoints to choose among at this size (tests/test_benchmark.py
            args = set_flag(args, "--validate-episodes", "0")  # runs checkpoint choice on its own)
    elif args[:3] == [sys.executable, "-m", "forge_datasets.export_sim"]:
        args = set_flag(args, "--image-size", "32")
    return args


def prepare(sandbox: Path, page: str) -> None:
    """What a page assumes a user has: a robomimic-style recording with its annotation (README, real
    data), a built dataset (policy, real data), trained checkpoints (env)."""
    (sandbox / "tmp").mkdir(parents=True, exist_ok=True)
    if page in ("README.md", "docs/real_data.md"):
        subprocess.run([sys.executable, "-m", "forge_datasets.export_sim", "--format", "hdf5", "--out", "demos.hdf5",
                        "--tools", "hammer", "--tool-clicks", "1", "--image-size", "32"],
                       cwd=sandbox, check=True, capture_output=True, timeout=600)
        shutil.copy(sandbox / "demos.hdf5.annotations.json", sandbox / "ann.json")


def after(cmd: str, sandbox: Path) -> None:
    """What the page asks the user to do by hand between two commands."""
    if "--first-frames frames/" in cmd and (sandbox / "demos.hdf5.annotations.json").exists():
        # "fill frames/annotations_template.json": the recording's true annotation
        shutil.copy(sandbox / "demos.hdf5.annotations.json", sandbox / "frames" / "annotations_template.json")


@pytest.fixture(scope="module")
def readme_sandbox(tmp_path_factory):
    return tmp_path_factory.mktemp("readme")


def run_page(page: str, sandbox: Path, base: Path | None = None) -> list[str]:
    if base is not None:  # the ToolHit build and the checkpoints the README's commands made
        for d in (base / "data").glob("toolhit*"):
            shutil.copytree(d, sandbox / "data" / d.name)
        if (base / "runs").exists():
            shutil.copytree(base / "runs", sandbox / "runs")
        for f in base.glob("demos.hdf5*"):
            shutil.copy(f, sandbox / f.name)
    prepare(sandbox, page)
    ran = []
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    for cmd in commands(page):
        reason = next((why for prefix, why in NOT_RUN.items() if cmd.startswith(prefix)), None)
        if reason:
            continue
        out_dir = re.search(r"--output_dir=(\S+)", cmd)
        if base is not None and cmd.startswith("lerobot-train") and out_dir:
            shutil.rmtree(sandbox / out_dir.group(1), ignore_errors=True)  # the page trains its own
        proc = subprocess.run(tiny(cmd, sandbox), cwd=sandbox, env=env, capture_output=True, text=True, timeout=900)
        assert proc.returncode == 0, f"{page}: `{cmd}` failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
        after(cmd, sandbox)
        ran.append(cmd)
    return ran


def test_every_documented_command_is_run_or_has_a_reason():
    for page in PAGES:
        for cmd in commands(page):
            assert "..." not in cmd and "<" not in cmd and "[--" not in cmd, f"{page}: `{cmd}` is not a command"
            known = ("lerobot-", "forge-", "python", "bash scripts/", "pip ", "apt-get", "torchrun ")
            assert cmd.startswith(known), f"{page}: `{cmd}`: add a TINY rule or a NOT_RUN reason"


@pytest.mark.slow
def test_readme_commands(readme_sandbox):
    ran = run_page("README.md", readme_sandbox)
    assert any(c.startswith("forge-benchmark") for c in ran) and any(c.startswith("forge-merge") for c in ran)


@pytest.mark.slow
@pytest.mark.parametrize("page", ["docs/dataset.md", "docs/env.md", "docs/policy.md", "docs/real_data.md",
                                  "docs/deploy.md"])
def test_docs_commands(page, readme_sandbox, tmp_path):
    if not (readme_sandbox / "runs").exists():
        run_page("README.md", readme_sandbox)
    run_page(page, tmp_path, base=readme_sandbox)
