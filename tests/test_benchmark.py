"""forge-benchmark: every method of the three tables through lerobot-train and lerobot-eval on tiny
data, resuming after a kill, the statistics, the oracle keypoints."""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from lerobot_policy_forge.benchmark.spec import TABLES
from lerobot_policy_forge.benchmark.stats import one_sided_p, wilson

BIN = Path(sys.executable).parent


def test_wilson_interval_matches_the_literature():
    # Newcombe (1998), Stat. Med. 17:857, Table I, method 3 (Wilson score, no continuity correction)
    for (k, n), (lo, hi) in {(81, 263): (0.2553, 0.3662), (15, 148): (0.0624, 0.1605), (0, 20): (0.0, 0.1611),
                             (1, 29): (0.0061, 0.1718)}.items():
        got = wilson(k, n)
        assert abs(got[0] - lo) < 1e-4 and abs(got[1] - hi) < 1e-4, (k, n, got)
    assert wilson(0, 0) == (0.0, 1.0)


def test_one_sided_test():
    assert one_sided_p(20, 30, 5, 30) < 0.001 and one_sided_p(5, 30, 20, 30) > 0.999
    assert abs(one_sided_p(12, 40, 9, 35) + one_sided_p(9, 35, 12, 40) - 1) < 1e-12
    assert one_sided_p(0, 30, 0, 30) == 1.0


@pytest.fixture(scope="module")
def two_tools(tmp_path_factory):
    """forge-build-sim of one hammer (seen) and one book (unseen) episode, 32 x 32."""
    root = tmp_path_factory.mktemp("bench") / "toolhit"
    subprocess.run([str(BIN / "forge-build-sim"), "--tools", "hammer,book", "--settings", "1", "--episodes", "1",
                    "--root", str(root), "--repo-id", "local/bench", "--image-size", "32"],
                   check=True, capture_output=True, timeout=600)
    return root


@pytest.fixture(scope="module")
def held_out(tmp_path_factory):
    """A held-out build for the planner metric: the same tools, seeds from --seed-offset 50000 on."""
    root = tmp_path_factory.mktemp("bench_eval") / "toolhit_eval"
    subprocess.run([str(BIN / "forge-build-sim"), "--tools", "hammer,book", "--settings", "1", "--episodes", "1",
                    "--root", str(root), "--repo-id", "local/bench_eval", "--image-size", "32", "--seed-offset", "50000"],
                   check=True, capture_output=True, timeout=600)
    return root


def bench(root, out, *extra, timeout=1800):
    cmd = [str(BIN / "forge-benchmark"), "--dataset", str(root), "--out", str(out / "work"), "--steps", "2",
           "--batch-size", "4", "--episodes-per-setting", "1", "--eval-settings", "1", "--save-freq", "1",
           "--num-workers", "0", "--results-dir", str(out / "results"), "--docs", str(out / "benchmark.md"),
           "--figure", str(out / "benchmark.png"), "--curve", "", *extra]
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)


@pytest.mark.slow
def test_every_method_trains_and_evaluates_then_a_rerun_only_prints(two_tools, held_out, tmp_path):
    proc = bench(two_tools, tmp_path, "--table", "all", "--planner-dataset", str(held_out))
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    for table, names in TABLES.items():
        t = json.loads((tmp_path / "results" / f"benchmark_{table}.json").read_text())
        assert set(t["methods"]) == set(names) and not t["missing"]
        assert t["budget"] == {**t["budget"], "steps": 2, "stage1_steps": 4, "batch_size": 4}
        for m in t["methods"].values():
            assert all(c["n"] == 1 and c["setting"] == 1 for c in m["results"])
            assert m["overall"]["n"] == len(m["results"]) and len(m["overall"]["ci95"]) == 2
    div = json.loads((tmp_path / "results" / "benchmark_diversity.json").read_text())["methods"]
    assert {c["tool"] for c in div["forge_1to6"]["results"]} == {"tobject", "pickaxe", "mustard", "scoop", "shoe", "book"}
    assert {c["tool"] for c in div["forge_6to1"]["results"]} == {"book"}
    assert div["forge_4to3"] == json.loads((tmp_path / "results" / "benchmark_main.json").read_text())["methods"]["forge"]
    # the oracle evaluation ran with its own env flag; DP is LeRobot's own diffusion
    work = tmp_path / "work"
    assert "--env.oracle_keypoints=true" in (work / "logs" / "eval_fm_keypoints_oracle_book.log").read_text()
    dp = json.loads((work / "runs" / "dp" / "checkpoints" / "last" / "pretrained_model" / "config.json").read_text())
    assert dp["type"] == "diffusion" and set(dp["input_features"]) >= {"observation.state", "observation.environment_state"}
    assert dp["normalization_mapping"]["ENV"] == "MIN_MAX"
    # System 2 trains twice the action policies' steps; the planner metric measured each of its checkpoints
    assert json.loads((work / "runs" / "stage1" / "checkpoints" / "last" / "training_state" / "training_step.json")
                      .read_text())["step"] == 4
    planner = json.loads((tmp_path / "results" / "benchmark_planner.json").read_text())
    assert [c["step"] for c in planner["curve"]] == [1, 2, 3, 4]
    last = planner["curve"][-1]
    assert set(last) >= {"one_sample", "mean_of_n", "copy", "constant_velocity", "linear_history"}
    assert set(last["copy"]) == {"hammer", "book", "seen", "unseen", "all"}
    assert planner["planner_dataset"]["seed_offset"] == 50000 and (tmp_path / "planner.png").stat().st_size > 1000
    # the last checkpoint also on the episodes it trained on (memorising or underfitting?)
    gap = planner["training_gap"]
    assert [r["step"] for r in gap["curve"]] == [1, 2, 3, 4] and gap["frames"] > 0 and gap["episodes"] == 2
    g = gap["curve"][-1]
    assert set(g["one_sample"]) == {"seen", "unseen"} and g["copy"]["unseen"]["held_out"] == last["copy"]["unseen"]["ade"]
    page = (tmp_path / "benchmark.md").read_text()
    assert "Table 1" in page and "human video prompts" in page and (tmp_path / "benchmark.png").stat().st_size > 1000
    assert "Does it plan?" in page and "training episodes, one in" in page
    before = {p: p.stat().st_mtime for p in work.rglob("model.safetensors")}
    again = bench(two_tools, tmp_path, "--table", "all", "--planner-dataset", str(held_out))
    assert again.returncode == 0, again.stderr[-3000:]
    assert not re.search(r": training \d+ steps", again.stdout) and "evaluated" not in again.stdout
    assert before == {p: p.stat().st_mtime for p in work.rglob("model.safetensors")}


@pytest.mark.slow
def test_a_killed_benchmark_resumes_from_its_checkpoint(two_tools, tmp_path):
    cmd_extra = ["--table", "main", "--methods", "fm", "--steps", "400", "--save-freq", "5"]
    args = [str(BIN / "forge-benchmark"), "--dataset", str(two_tools), "--out", str(tmp_path / "work"),
            "--batch-size", "4", "--episodes-per-setting", "1", "--eval-settings", "1", "--num-workers", "0",
            "--results-dir", str(tmp_path / "results"), "--docs", str(tmp_path / "b.md"),
            "--figure", str(tmp_path / "b.png"), *cmd_extra]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True,
                            env={**os.environ, "HF_HUB_OFFLINE": "1"})
    step_file = tmp_path / "work" / "runs" / "fm" / "checkpoints" / "last" / "training_state" / "training_step.json"
    deadline = time.time() + 600
    while not step_file.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.5)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    killed_at = json.loads(step_file.read_text())["step"]
    assert 0 < killed_at < 400
    rerun = subprocess.run(args, capture_output=True, text=True, timeout=1800, env={**os.environ, "HF_HUB_OFFLINE": "1"})
    assert rerun.returncode == 0, rerun.stdout[-2000:] + rerun.stderr[-2000:]
    assert f"fm: resuming at step {killed_at}/400" in rerun.stdout
    assert json.loads(step_file.read_text())["step"] == 400
    assert json.loads((tmp_path / "results" / "benchmark_main.json").read_text())["methods"]["fm"]["overall"]["n"] == 3


@pytest.mark.slow
def test_training_seeds_and_the_learning_curve(two_tools, tmp_path):
    proc = bench(two_tools, tmp_path, "--table", "main", "--methods", "fm", "--steps", "4", "--seeds", "7,8",
                 "--curve", "0.5", "--curve-episodes", "1", "--episodes-per-setting", "2", "--log-freq", "1")
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    work = tmp_path / "work"
    # one run per seed, each trained with its own seed; neither is --train-seed (1000), so neither is plain "fm"
    assert not (work / "runs" / "fm").exists()
    for run, seed in (("fm_seed7", 7), ("fm_seed8", 8)):
        cfg = json.loads((work / "runs" / run / "checkpoints" / "last" / "pretrained_model" / "train_config.json").read_text())
        assert cfg["seed"] == seed and cfg["num_workers"] == 0
        assert "forge-train" in (work / "logs" / f"{run}.log").read_text()
    # the curve's checkpoint was saved and evaluated with --curve-episodes, the last with --episodes-per-setting
    assert (work / "runs" / "fm_seed7" / "checkpoints" / "000002").is_dir()
    assert "--eval.n_episodes=1" in (work / "logs" / "eval_fm_seed7@2_book.log").read_text()
    fm = json.loads((tmp_path / "results" / "benchmark_main.json").read_text())["methods"]["fm"]
    # 3 unseen tools x 1 setting x 2 rollouts per seed; the curve's checkpoint 1 rollout each
    assert set(fm["seeds"]) == {"7", "8"} and all(v["n"] == 6 for v in fm["seeds"].values())
    assert fm["overall"]["n"] == 12 and fm["overall"]["successes"] == sum(v["successes"] for v in fm["seeds"].values())
    assert [(p["step"], p["n"]) for p in fm["curve"]["points"]] == [(2, 3), (4, 6)]
    assert fm["curve"]["verdict"] and (tmp_path / "curves_main.png").stat().st_size > 1000
    assert "Learning curves" in (tmp_path / "benchmark.md").read_text()


@pytest.mark.slow
def test_outputs_go_under_out_never_beside_the_package(two_tools, tmp_path):
    """As after `pip install .` (not editable): the discovery package imported from a copy, the command run
    from another folder, no --results-dir / --docs / --figure: everything lands under --out."""
    import lerobot_policy_forge

    site = tmp_path / "site"
    shutil.copytree(Path(lerobot_policy_forge.__file__).parent, site / "lerobot_policy_forge",
                    ignore=shutil.ignore_patterns("__pycache__"))
    before = sorted(p.relative_to(site) for p in site.rglob("*"))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    cmd = [sys.executable, "-c", "import sys; from lerobot_policy_forge.benchmark.cli import main; main(sys.argv[1:])",
           "--dataset", str(two_tools), "--out", "out", "--table", "main", "--methods", "fm", "--steps", "1",
           "--batch-size", "2", "--episodes-per-setting", "1", "--eval-settings", "1", "--curve", ""]
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "PYTHONPATH": str(site), "PYTHONDONTWRITEBYTECODE": "1"}
    proc = subprocess.run(cmd, cwd=elsewhere, capture_output=True, text=True, timeout=1200, env=env)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    assert "site/lerobot_policy_forge" in subprocess.run(
        [sys.executable, "-c", "import lerobot_policy_forge; print(lerobot_policy_forge.__file__)"],
        cwd=elsewhere, env=env, capture_output=True, text=True).stdout  # the copy was the one imported
    assert sorted(p.relative_to(site) for p in site.rglob("*") if "__pycache__" not in p.parts) == before
    out = elsewhere / "out"
    assert (out / "results" / "benchmark_main.json").exists() and (out / "benchmark.md").exists()
    assert (out / "figures" / "benchmark.png").exists()
    assert sorted(p.name for p in elsewhere.iterdir()) == ["out"]  # nothing in the caller's folder either


def test_learning_curve_verdicts(tmp_path):
    from lerobot_policy_forge.benchmark.curves import learning_curve

    log = tmp_path / "train.log"
    flat = "\n".join(f"step:{s} smpl:0 loss:{0.5 + 0.001 * (s % 3):.3f} grdn:1" for s in range(0, 1000, 20))
    falling = "\n".join(f"step:{s} smpl:0 loss:{2.0 - 0.0015 * s:.3f} grdn:1" for s in range(0, 1000, 20))

    def cells(k, n):
        return [{"tool": "book", "setting": 1, "n": n, "successes": k}]
    log.write_text(flat)
    assert learning_curve({500: cells(10, 90), 1000: cells(30, 270)}, log)["verdict"] == "converged"
    assert learning_curve({500: cells(10, 90), 1000: cells(90, 270)}, log)["verdict"] == "still rising"
    log.write_text(falling)
    c = learning_curve({500: cells(10, 90), 1000: cells(30, 270)}, log)
    assert c["verdict"].startswith("not converged") and c["loss"]["relative_fall"] > 0.05


def test_dp_normalises_the_initial_points():
    """LeRobot's diffusion has no normalisation entry for observation.environment_state (FeatureType ENV): DP_FLAGS
    gives it MIN_MAX, so DP sees the initial hitting and target points in [-1, 1], not as 0..image-side pixels."""
    import draccus
    import torch
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
    from lerobot.policies.factory import make_pre_post_processors

    from lerobot_policy_forge.benchmark.spec import DP_FLAGS

    for preset, flags in DP_FLAGS.items():
        own = [f.replace("--policy.", "--", 1) for f in flags if not f.startswith("--policy.type")]
        cfg = draccus.parse(DiffusionConfig, args=[*own, "--device=cpu"])
        cfg.input_features = {"observation.images.agentview": PolicyFeature(FeatureType.VISUAL, (3, 32, 32)),
                              "observation.state": PolicyFeature(FeatureType.STATE, (23,)),
                              "observation.environment_state": PolicyFeature(FeatureType.ENV, (4,))}
        cfg.output_features = {"action": PolicyFeature(FeatureType.ACTION, (7,))}
        stats = {"observation.environment_state": {"min": torch.zeros(4), "max": torch.full((4,), 32.0),
                                                   "mean": torch.full((4,), 16.0), "std": torch.full((4,), 8.0)},
                 "observation.state": {"min": -torch.ones(23), "max": torch.ones(23), "mean": torch.zeros(23),
                                       "std": torch.ones(23)},
                 "action": {"min": -torch.ones(7), "max": torch.ones(7), "mean": torch.zeros(7), "std": torch.ones(7)},
                 "observation.images.agentview": {"mean": torch.zeros(3, 1, 1), "std": torch.ones(3, 1, 1),
                                                  "min": torch.zeros(3, 1, 1), "max": torch.ones(3, 1, 1)}}
        pre, _ = make_pre_post_processors(cfg, dataset_stats=stats)
        out = pre({"observation.images.agentview": torch.rand(3, 32, 32), "observation.state": torch.zeros(23),
                   "observation.environment_state": torch.tensor([0.0, 8.0, 16.0, 32.0]), "task": ""})
        assert torch.allclose(out["observation.environment_state"], torch.tensor([[-1.0, -0.5, 0.0, 1.0]])), preset


def test_bad_flags_are_one_line_errors(tmp_path):
    for extra, message in [(["--methods", "spoon"], "not in --table main"),
                           (["--methods", "fm,fm"], "names a method twice"),
                           (["--steps", "0"], "--steps must be >= 1"),
                           (["--eval-settings", "4"], "--eval-settings: choose from"),
                           (["--table", "planner"], "--table planner needs --planner-dataset"),
                           (["--table", "planner", "--planner-dataset", str(tmp_path / "none")], "is not a LeRobotDataset"),
                           (["--stage1-steps", "0"], "--stage1-steps must be >= 1"),
                           (["--seeds", "1,1"], "give distinct integers"),
                           (["--seeds", ""], "--seeds '' is empty"),
                           (["--methods", " , "], "--methods ' , ' is empty"),
                           (["--seeds", "a"], "comma list of integers"),
                           (["--curve", "1.5"], "fractions of --steps in (0, 1)"),
                           (["--keypoint-steps", "0"], "--keypoint-steps 0: integration steps >= 1"),
                           (["--validate-episodes", "-1"], "--validate-episodes -1: rollouts per training tool"),
                           (["--validate-episodes", "5", "--curve", ""], "chooses among the --curve checkpoints")]:
        proc = subprocess.run([str(BIN / "forge-benchmark"), "--dataset", str(tmp_path), "--out", str(tmp_path / "o"),
                               *extra], capture_output=True, text=True, timeout=120)
        assert proc.returncode != 0 and message in proc.stderr.strip().splitlines()[-1], proc.stderr
    proc = subprocess.run([str(BIN / "forge-benchmark"), "--dataset", str(tmp_path / "nothing"), "--out",
                           str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0 and proc.stderr.strip().splitlines()[-1].startswith("error: ")
    assert "forge-build-sim" in proc.stderr and "Traceback" not in proc.stderr


def test_variants_refuse_missing_inputs_with_one_line_errors():
    from lerobot_forge.configuration_forge import ForgeConfig, ForgeConfigError

    with pytest.raises(ForgeConfigError, match="variant=atm needs the frozen System 2: set --policy.keypoint_model_path"):
        ForgeConfig(stage="actions", variant="atm")
    with pytest.raises(ForgeConfigError, match="needs the affordance images: set --policy.affordance_dir"):
        ForgeConfig(stage="actions", variant="fm_affordance")


def test_oracle_keypoints_are_the_same_seeds_mppi_demonstration():
    """--env.oracle_keypoints: each step is told the keypoints after its place along an MPPI demonstration planned
    from the episode's seed; replaying that demonstration's actions reaches exactly those keypoints, and a
    policy that holds still is told the future of where it is."""
    from forge_datasets.mppi import plan_episode
    from gym_toolhit import ToolHitEnv
    from lerobot_policy_forge.env_config import make_toolhit

    env = make_toolhit("book", 1, True, oracle_keypoints=True, obs_type="agent_pos", observation_height=32,
                       observation_width=32)
    obs, _ = env.reset(seed=1234)
    rec = plan_episode(ToolHitEnv(tool="book", setting=1, obs_type="agent_pos", observation_height=32,
                                  observation_width=32), 1234)
    futures, current = [obs["keypoints_future"].reshape(8, 14)], [obs["keypoints"]]
    for a in rec["actions"][:10]:
        obs, *_ = env.step(np.asarray(a, dtype=np.float32))
        futures.append(obs["keypoints_future"].reshape(8, 14))
        current.append(obs["keypoints"])
    for t in range(len(current) - 1):
        assert np.allclose(futures[t][0], current[t + 1], atol=1e-4)
    # a policy that lags (here: holds still) is told the future of the place it is at, not of elapsed time
    from lerobot_policy_forge.env_config import nearest_progress

    track = np.asarray(current + [obs["keypoints"]]).reshape(-1, 7, 2)  # the demonstration's first frames
    obs, _ = env.reset(seed=1234)
    hold = np.zeros(7, dtype=np.float32)
    hold[6] = rec["actions"][0][6]  # keep the grip
    for _ in range(10):
        obs, *_ = env.step(hold)
    j = nearest_progress(track, obs["keypoints"].reshape(7, 2))
    told = obs["keypoints_future"].reshape(8, 14)
    assert j <= 2, j
    assert np.allclose(told[0], track[j + 1].reshape(-1), atol=1e-4)
    assert np.abs(told[0] - track[11].reshape(-1)).max() > 1.0  # what indexing by time would have told it
    unseeded, _ = env.reset(options={"lerobot_new_rollout": True})  # LeRobot's own options pass
    assert np.allclose(unseeded["keypoints_future"].reshape(8, 14), unseeded["keypoints"][None])
    with pytest.raises(ValueError, match=r"from the seed alone; reset options \['hit_index'\]"):
        env.reset(seed=1234, options={"hit_index": 3})


def test_loss_curves_count_steps_past_lerobots_rounding_and_resumes(tmp_path):
    """LeRobot logs "step:2K" for every step from 1500 to 2499: the steps are counted from log_freq, and a
    resumed attempt restarts at its checkpoint, replacing what the killed attempt logged past it."""
    from lerobot_policy_forge.benchmark.plots import read_loss

    def line(step, loss):
        shown = f"{step}" if step < 1000 else f"{round(step / 1000)}K"
        return f"INFO 2026-12-16 10:00:00 ot_train.py:1 step:{shown} smpl:1K ep:1 epch:1.00 loss:{loss} grdn:1.0"
    first = ["$ forge-train --steps=3000 --log_freq=500", " 'log_freq': 500,"]
    first += [line(s, s / 1000) for s in (500, 1000)] + ["INFO Checkpoint policy after step 1000"]
    first += [line(s, 9.0) for s in (1500, 2000)]  # killed at 2000, after its checkpoint at 1000
    again = ["$ forge-train --resume=true --config_path=x", " 'log_freq': 500,"]
    again += [line(s, s / 1000) for s in (1500, 2000, 2500, 3000)]
    log = tmp_path / "run.log"
    log.write_text("\n".join(first + again))
    steps, loss = read_loss(log)
    assert steps.tolist() == [500, 1000, 1500, 2000, 2500, 3000]
    assert loss.tolist() == [0.5, 1.0, 1.5, 2.0, 2.5, 3.0]


def test_the_learning_curve_figure_draws_each_loss_in_its_methods_colour(tmp_path):
    """curves_TABLE.png: a method's loss line has the colour of its success line, also when a method before it
    has no log (DP's and ATM-style's runs whose logs stayed on another machine)."""
    import cv2

    from lerobot_policy_forge.benchmark.curves import curve_plot
    from lerobot_policy_forge.benchmark.plots import LINE_COLOURS

    point = lambda step, k: {"step": step, "successes": k, "n": 90, "rate": k / 90, "ci95": [k / 100, k / 80]}  # noqa: E731
    methods = {n: {"curve": {"points": [point(500, 20), point(1000, 30)], "verdict": "still rising"}}
               for n in ("dp", "fm")}
    log = tmp_path / "fm.log"
    log.write_text("\n".join(f"step:{s} smpl:0 loss:{2.0 - 0.0015 * s:.3f} grdn:1" for s in range(0, 1000, 20)))
    out = curve_plot(methods, {}, {"dp": tmp_path / "absent.log", "fm": log}, tmp_path / "curves.png")
    loss_panel = cv2.imread(str(out))[:, 1100 * 6 // 11:]
    count = lambda c: int(np.all(loss_panel == np.array(c, np.uint8), axis=-1).sum())  # noqa: E731
    assert count(LINE_COLOURS[1]) > 50 and count(LINE_COLOURS[0]) == 0


def test_the_page_pools_each_tool_and_setting_over_the_seeds():
    """Two seeds' cells of the same tool x setting (3/10 and 7/10) read 0.50 on the page, not the last seed's."""
    from lerobot_policy_forge.benchmark.report import table_markdown
    from lerobot_policy_forge.benchmark.results import summarise

    cells = [{"tool": "book", "setting": 1, "n": 10, "successes": 3}, {"tool": "book", "setting": 1, "n": 10, "successes": 7}]
    m = {**summarise(cells), "seeds": {"1": {"successes": 3, "n": 10}, "2": {"successes": 7, "n": 10}}}
    row = table_markdown({"table": "main", "methods": {"fm": m}, "paper": {}}).splitlines()[2].split(" | ")
    assert row[1] == "0.50" and "10/20" in row[-4], row


def test_the_page_sets_system_2_variants_side_by_side():
    from lerobot_policy_forge.benchmark.report import planner_variants

    def table(history, ade, **shift):
        return {"budget": {"keypoint_history": history, **shift},
                "verdict": {"ade_ratio": ade / 3.2, "hit_ratio": 0.9, "plans": False},
                "curve": [{"step": 8, "one_sample": {"unseen": {"ade": ade, "hit": 2.9}}}]}
    assert planner_variants([table("absolute", 2.5)]) == ""  # one System 2: nothing to compare
    rows = planner_variants([table("absolute", 2.5), table("relative", 2.6), table("absolute", 2.2, keypoint_shift=4)])
    rows = rows.splitlines()[-3:]
    assert rows[0].startswith("| not recorded | absolute | 0 | 8 | 10 | 2.50 | 0.78 |")
    assert rows[1].startswith("| not recorded | relative | 0 | 8 | 10 | 2.60 | 0.81 |")
    assert rows[2].startswith("| not recorded | absolute | 4 | 8 | 10 | 2.20 | 0.69 |")
    one_step = table("absolute", 2.3)
    one_step["curve"][-1]["system2_steps"] = 1  # how the planner table sampled it (--keypoint-steps 1)
    one_step["dataset"] = {"sha256": "4457caecf2c4"}  # the training build it was measured on
    assert "| `4457caec` | absolute | 0 | 8 | 1 | 2.30 |" in planner_variants([table("absolute", 2.5), one_step])
    assert rows[0].endswith("| no | -- |")  # measured before the image ablations
    blind = table("absolute", 2.3)
    blind["verdict"].update(image_ratio=1.01, reads_image=False)
    assert planner_variants([table("absolute", 2.5), blind]).splitlines()[-1].endswith("| no | 1.01x |")


def test_a_system_2_run_of_another_keypoint_history_is_refused(tmp_path):
    """OUT's stage1 is reused when finished; asking for the other --keypoint-history must not relabel it."""
    from types import SimpleNamespace

    from lerobot_policy_forge.benchmark.runner import check_keypoint_history
    from lerobot_policy_forge.benchmark.spec import BenchmarkError, Run

    model = tmp_path / "runs" / "stage1" / "checkpoints" / "last" / "pretrained_model"
    model.mkdir(parents=True)
    (model / "config.json").write_text(json.dumps({"type": "forge"}))  # saved before the field: absolute
    run, run_dir = Run("stage1", "full", []), tmp_path / "runs" / "stage1"
    asked = lambda history="absolute", shift=0: SimpleNamespace(keypoint_history=history, keypoint_shift=shift)  # noqa: E731
    check_keypoint_history(run, run_dir, asked())
    with pytest.raises(BenchmarkError, match="trained with --keypoint-history absolute.*use another --out"):
        check_keypoint_history(run, run_dir, asked("relative"))
    with pytest.raises(BenchmarkError, match="trained with --keypoint-shift 0, this benchmark asks for 4"):
        check_keypoint_history(run, run_dir, asked(shift=4))
    (model / "config.json").write_text(json.dumps({"type": "forge", "keypoint_shift_augment": 4}))
    check_keypoint_history(run, run_dir, asked(shift=4))
    check_keypoint_history(Run("fm", "seen", []), run_dir, asked("relative"))


def test_a_runs_name_means_one_seed_in_every_invocation_and_a_reused_run_of_another_seed_is_refused(tmp_path):
    """--seeds 1001,1002 in a later session trains fm_seed1001 and fm_seed1002 beside an earlier session's fm
    (seed 1000, --train-seed), never a second "fm"; a run in OUT trained with another seed than the one asked
    of its name is refused, not reported as that seed."""
    from lerobot_policy_forge.benchmark.cli import parse_args
    from lerobot_policy_forge.benchmark.runner import check_seed
    from lerobot_policy_forge.benchmark.spec import BenchmarkError, runs, seeded

    fm = runs(tmp_path, "cpu")["fm"]
    later = parse_args(["--dataset", str(tmp_path), "--out", str(tmp_path), "--seeds", "1001,1002"])
    first = parse_args(["--dataset", str(tmp_path), "--out", str(tmp_path), "--seeds", "1000,1001"])
    assert [(seeded(fm, s, later).name, seeded(fm, s, later).seed) for s in later.seeds] == \
        [("fm_seed1001", 1001), ("fm_seed1002", 1002)]
    assert [seeded(fm, s, first).name for s in first.seeds] == ["fm", "fm_seed1001"]
    saved = tmp_path / "runs" / "fm_seed1001" / "checkpoints" / "last" / "pretrained_model" / "train_config.json"
    saved.parent.mkdir(parents=True)
    saved.write_text(json.dumps({"seed": 1001}))
    check_seed(seeded(fm, 1001, later), saved.parents[3], later)  # the same seed: reused
    saved.write_text(json.dumps({"seed": 1000}))
    with pytest.raises(BenchmarkError, match="trained with seed 1000, this benchmark asks for 1001.*use another --out"):
        check_seed(seeded(fm, 1001, later), saved.parents[3], later)


def test_every_system1_run_spells_out_its_keypoint_condition(tmp_path):
    """The rows that condition System 1 on keypoints name their condition in their flags, so that the policy's
    default (the fuller condition since 2026-12-24) never changes what a committed row was trained as: the
    plan alone for FORGE's rows and Table 3's, x_t and the initial points for forge_full and fm_keypoints."""
    from lerobot_policy_forge.benchmark.spec import FULL_CONDITION, PLAN_ONLY, runs

    all_runs = runs(tmp_path, "cpu")
    told = lambda cond: {n for n, r in all_runs.items() if all(f in r.flags for f in cond)}  # noqa: E731
    assert told(PLAN_ONLY) == {"forge", "forge_1to6", "forge_6to1"}
    assert told(FULL_CONDITION) == {"forge_full", "fm_keypoints"}


def test_keypoint_steps_reach_every_run_that_acts_on_system_2s_plans_and_a_reused_run_is_checked(tmp_path):
    """--keypoint-steps N samples the plans FORGE and ATM-style act on in N steps; a finished run in OUT
    sampled another way is refused, not relabelled; the rows record how their plans were sampled."""
    from types import SimpleNamespace

    from lerobot_policy_forge.benchmark.runner import check_keypoint_history, system2_steps
    from lerobot_policy_forge.benchmark.spec import BenchmarkError, runs

    flag = "--policy.keypoint_inference_steps=1"
    all_runs = runs(tmp_path, "cpu", keypoint_steps=1)
    acting = {n for n, r in all_runs.items() if flag in r.flags}
    assert acting == {"forge", "forge_full", "atm", "forge_1to6", "forge_6to1"}, acting
    assert not any("keypoint_inference_steps" in f for r in runs(tmp_path, "cpu").values() for f in r.flags)
    from lerobot_policy_forge.benchmark.cli import parse_args

    default = parse_args(["--dataset", str(tmp_path), "--out", str(tmp_path / "o")])
    assert (default.keypoint_steps, default.keypoint_shift) == (1, 8)  # spelled out: the policy's default, the shift

    run_dir = tmp_path / "runs" / "forge"
    model = run_dir / "checkpoints" / "last" / "pretrained_model"
    model.mkdir(parents=True)
    saved = model / "config.json"
    saved.write_text(json.dumps({"type": "forge", "variant": "forge", "num_inference_steps": 10}))  # before the field
    assert system2_steps(saved) == 10
    asked = SimpleNamespace(keypoint_history="absolute", keypoint_shift=0)
    with pytest.raises(BenchmarkError, match="samples System 2's plans in 10 steps.*--keypoint-steps 1: use another --out"):
        check_keypoint_history(all_runs["forge"], run_dir, asked)
    saved.write_text(json.dumps({"type": "forge", "variant": "forge", "num_inference_steps": 10,
                                 "keypoint_inference_steps": 1}))
    check_keypoint_history(all_runs["forge"], run_dir, asked)
    assert system2_steps(saved) == 1
    saved.write_text(json.dumps({"type": "forge", "variant": "fm", "num_inference_steps": 10}))
    assert system2_steps(saved) is None  # FM has no System 2


def test_rows_of_another_system_2_merge_with_their_own_label(tmp_path):
    """A FORGE row rerun with another System 2 (--keypoint-shift/--keypoint-steps) joins the table's other
    rows of the same action-policy budget, each row that acted on plans saying which System 2; another
    action-policy budget, or another build, replaces the table."""
    from lerobot_policy_forge.benchmark.report import table_markdown
    from lerobot_policy_forge.benchmark.runner import merge_rows

    def row(k):
        return {"results": [{"tool": "book", "setting": 1, "n": 10, "successes": k}], "per_tool": {"book": {"rate": k / 10}},
                "overall": {"successes": k, "n": 10, "rate": k / 10, "ci95": [0.0, 1.0]}}
    old = {"table": "main", "preset": "cpu", "config_version": 2, "paper": {},
           "budget": {"steps": 4000, "stage1_steps": 8000, "keypoint_shift": 0},
           "methods": {"forge": row(3), "fm": row(2), "atm": row(1)}, "training": {"fm": {}}}
    s2 = {"keypoint_history": "absolute", "keypoint_shift": 4, "stage1_steps": 8000, "steps": 1}
    new = {**old, "budget": {**old["budget"], "keypoint_shift": 4}, "methods": {"forge": {**row(5), "system2": s2}},
           "training": {"forge": {}}}
    t = merge_rows(old, new, tmp_path)
    assert list(t["methods"]) == ["fm", "atm", "forge"] and t["methods"]["forge"]["overall"]["successes"] == 5
    assert "system2" not in t["methods"]["fm"]  # FM acts on no plan
    assert t["methods"]["atm"]["system2"] == {"keypoint_history": "absolute", "keypoint_shift": 0, "stage1_steps": 8000,
                                              "steps": 10}
    assert set(t["training"]) == {"fm", "forge"}
    page = table_markdown(t)
    assert "System 2 it acted on" in page and "shift 4 px, 8000 steps; sampled in 1 step |" in page
    assert "shift 0 px, 8000 steps; sampled in 10 steps |" in page
    other = {**new, "budget": {**new["budget"], "steps": 2000}}
    assert list(merge_rows(old, other, tmp_path)["methods"]) == ["forge"]
    # rows trained on another build (another content hash) are not set beside the new one
    built = {**old, "dataset": {"sha256": "aaaa"}}
    assert list(merge_rows(built, {**new, "dataset": {"sha256": "aaaa"}}, tmp_path)["methods"]) == ["fm", "atm", "forge"]
    assert list(merge_rows(built, {**new, "dataset": {"sha256": "bbbb"}}, tmp_path)["methods"]) == ["forge"]


def test_a_later_session_adds_training_seeds_to_a_row(tmp_path, capsys):
    """A row run on seed 1000 in one session and on 1001, 1002 in another (same build, budget, rollouts) is
    pooled seed by seed: cut out of the committed three-seed table and merged back, it is that table's row
    again (rates, per-seed rates, chosen checkpoints and their validation curves), with the first seed's
    learning curve; a rerun of a seed, or other rollouts, replaces the row and says which seeds it drops."""
    from lerobot_policy_forge.benchmark.report import chosen_markdown
    from lerobot_policy_forge.benchmark.results import summarise
    from lerobot_policy_forge.benchmark.runner import merge_rows

    whole = json.loads((Path(__file__).parents[1] / "benchmarks/results/benchmark_main_one_session_build_8a27d4ff.json").read_text())
    cell_block = 9  # 3 tools x 3 settings per seed, seed after seed

    def part(seeds: list[str]) -> dict:
        idx = [list(whole["budget"]["seeds"]).index(int(s)) for s in seeds]
        rows = {}
        for name, row in whole["methods"].items():
            c = row["chosen"]
            pick = lambda cs: [x for i in idx for x in cs[i * cell_block:(i + 1) * cell_block]]  # noqa: E731
            rows[name] = {**row, **summarise(pick(row["results"])), "seeds": {s: row["seeds"][s] for s in seeds},
                          "curve": {**row["curve"], "first_seed": seeds[0]},
                          "chosen": {**c, **summarise(pick(c["results"])), "seeds": {s: c["seeds"][s] for s in seeds},
                                     "steps": {s: c["steps"][s] for s in seeds},
                                     "validation": {**c["validation"],
                                                    "points": {s: c["validation"]["points"][s] for s in seeds}}}}
        return {**whole, "budget": {**whole["budget"], "seeds": [int(s) for s in seeds]}, "methods": rows,
                "training": {f"fm_{s}": {} for s in seeds}, "evaluation": {}, "wall": {}}

    early, late = part(["1000"]), part(["1001", "1002"])
    assert early["methods"]["fm"]["overall"]["successes"] == 75  # one seed's rollouts, not the pool's
    merged = merge_rows(early, late, tmp_path)
    assert "seeds 1000, 1001, 1002 pooled" in capsys.readouterr().out
    assert merged["budget"]["seeds"] == [1000, 1001, 1002] and set(merged["training"]) == {"fm_1000", "fm_1001", "fm_1002"}
    for name, row in whole["methods"].items():
        got = merged["methods"][name]
        for key in ("overall", "per_tool", "seeds"):
            assert got[key] == row[key], (name, key)
            assert got["chosen"][key] == row["chosen"][key], (name, "chosen", key)
        assert list(got["seeds"]) == ["1000", "1001", "1002"]
        assert got["chosen"]["steps"] == row["chosen"]["steps"]
        assert got["chosen"]["validation"] == row["chosen"]["validation"]
        assert got["curve"]["first_seed"] == "1000"  # the curve is the first seed's, whichever came later
    assert merge_rows(late, early, tmp_path)["methods"]["forge"]["curve"]["first_seed"] == "1000"
    uncosted = {"training": {}, "evaluation": {}, "wall": {}}  # the parts' costs are made up above: the rows alone
    assert chosen_markdown({**merged, **uncosted}, "rows.json") == chosen_markdown({**whole, **uncosted}, "rows.json")
    assert "| fm_1001 | -- | -- | -- |" in chosen_markdown(merged, "rows.json")  # a run whose log said nothing
    # a rerun of seed 1001 with 1000: the row is the new run's alone, and the seed it drops is named
    rerun = part(["1000", "1001"])
    t = merge_rows(late, rerun, tmp_path)
    assert list(t["methods"]["fm"]["seeds"]) == ["1000", "1001"] and "seeds 1002 are replaced" in capsys.readouterr().out
    # other test rollouts: not pooled
    other = {**late, "episodes_per_setting": 10}
    assert list(merge_rows(early, other, tmp_path)["methods"]["fm"]["seeds"]) == ["1001", "1002"]
    assert "other rollouts" in capsys.readouterr().out
    # tested on other settings, or with no checkpoint choice: not pooled either
    one_setting = {**late, "methods": {"fm": {**late["methods"]["fm"],
                                              "results": [c for c in late["methods"]["fm"]["results"] if c["setting"] == 1]}}}
    assert list(merge_rows(early, one_setting, tmp_path)["methods"]["fm"]["seeds"]) == ["1001", "1002"]
    assert "other tools or settings" in capsys.readouterr().out
    unchosen = {**late, "methods": {"fm": {k: v for k, v in late["methods"]["fm"].items() if k != "chosen"}}}
    assert list(merge_rows(early, unchosen, tmp_path)["methods"]["fm"]["seeds"]) == ["1001", "1002"]
    assert "another checkpoint choice" in capsys.readouterr().out
    # another batch size is another budget: the earlier rows are not kept beside it
    assert merge_rows(early, {**late, "budget": {**late["budget"], "batch_size": 32}}, tmp_path)["budget"]["seeds"] == [1001, 1002]


def test_across_budgets_compares_each_method_budget_to_budget_on_common_seeds(tmp_path):
    """The page's "Across budgets" section: a build where a method was trained at two budgets gets a row per
    budget (its first file), and a verdict from the rates on the training seeds both budgets share: flat when
    each lies inside the other's 95 % interval; FORGE at its budget is tested against every other row."""
    from lerobot_policy_forge.benchmark.report import across_budgets_markdown
    from lerobot_policy_forge.benchmark.stats import fmt, one_sided_p, rate

    def row(per_seed: dict, step: int) -> dict:
        k, n = sum(x for x, _ in per_seed.values()), sum(y for _, y in per_seed.values())
        seeds = {s: rate(x, y) for s, (x, y) in per_seed.items()}
        return {"overall": rate(k, n), "seeds": seeds,
                "chosen": {"overall": rate(k, n), "seeds": seeds, "steps": dict.fromkeys(per_seed, step),
                           "validation": {"points": {s: [{"step": step, "successes": 5, "n": 12}] for s in per_seed}}}}

    def table(h: str, steps: int, **rows) -> dict:
        return {"table": "main", "dataset": {"sha256": h * 8}, "budget": {"steps": steps}, "methods": rows}

    def write(name: str, t: dict) -> None:
        (tmp_path / name).write_text(json.dumps(t))

    write("benchmark_main.json", table("a", 4000, forge=row({"1": (80, 270), "2": (70, 270)}, 2000),
                                       fm=row({"1": (60, 270), "2": (72, 270)}, 4000)))
    write("benchmark_main_fm8000.json", table("a", 8000, fm=row({"1": (120, 270), "3": (10, 270)}, 8000)))
    write("benchmark_main_later.json", table("a", 8000, fm=row({"1": (61, 270)}, 8000)))  # not the first file
    write("benchmark_main_build_bbbbbbbb.json", table("b", 4000, fm=row({"1": (60, 270)}, 4000)))  # one budget
    page = across_budgets_markdown(tmp_path)
    assert "build `aaaaaaaa`" in page and "bbbbbbbb" not in page
    assert "| FM | 8000 | benchmark_main_fm8000.json | 1, 3 | 130/540" in page
    assert "4000 -> 8000 steps (seed 1): 60/270 -> 120/270, higher beyond it: **still rising with the budget**" in page
    assert f"FM at 8000 steps 130/540 (p = {one_sided_p(150, 540, 130, 540):.3f})" in page
    assert "FORGE at 4000 steps, the checkpoints chosen on the training tools, 150/540" in page
    assert "FORGE at 4000 steps, the last checkpoints, 150/540" in page
    assert f"FM at 4000 steps 132/540 (p = {one_sided_p(150, 540, 132, 540):.3f})" in page
    assert f"| FORGE | 4000 | benchmark_main.json | 1, 2 | {fmt(150, 540)} | {fmt(150, 540)} (2000, 2000) |" in page
    assert "2000: 10/24" in page  # validation pooled over the seeds
    assert "FORGE at 8000" not in page
    # FORGE at a second budget: its budget-to-budget verdict, and each of its budgets tested against every row
    write("benchmark_main_fm8000.json", table("a", 8000, fm=row({"1": (120, 270), "3": (10, 270)}, 8000),
                                              forge=row({"1": (82, 270)}, 2000)))
    page = across_budgets_markdown(tmp_path)
    assert "**FORGE**, last checkpoints, budget to budget: 4000 -> 8000 steps (seed 1): 80/270 -> 82/270" in page
    assert "FORGE at 4000 steps, the last checkpoints, 150/540" in page
    assert (f"FORGE at 8000 steps, the last checkpoints, 82/270, against each other row at its last checkpoints and "
            f"at its chosen ones (one-sided two-proportion z-test that it is higher, all of each row's seeds): "
            f"FM at 4000 steps 132/540 (p = {one_sided_p(82, 270, 132, 540):.3f})") in page
    assert f"FM at 8000 steps 130/540 (p = {one_sided_p(82, 270, 130, 540):.3f})" in page
    # the default condition's row (forge_full) is tested against every other row too, the plan alone's included
    write("benchmark_main_fm8000.json", table("a", 8000, fm=row({"1": (120, 270), "3": (10, 270)}, 8000),
                                              forge=row({"1": (82, 270)}, 2000),
                                              forge_full=row({"1": (100, 270)}, 2000)))
    page = across_budgets_markdown(tmp_path)
    assert ("FORGE, System 1 also told x_t and the initial points at 8000 steps, the last checkpoints, 100/270, "
            "against each other row") in page
    assert f"FORGE at 8000 steps 82/270 (p = {one_sided_p(100, 270, 82, 270):.3f})" in page
    full = "FORGE, System 1 also told x_t and the initial points"
    assert f"{full} at 8000 steps 100/270 (p = {one_sided_p(82, 270, 100, 270):.3f})" in page
    write("benchmark_main_fm8000.json", table("a", 8000, fm=row({"1": (66, 270), "3": (10, 270)}, 8000)))
    assert "60/270 -> 66/270, inside each other's 95 % interval: **flat across budgets**" in across_budgets_markdown(tmp_path)
    write("benchmark_main_fm16000.json", table("a", 16000, fm=row({"1": (70, 270)}, 16000)))
    assert ("66/270 -> 70/270, inside each other's 95 % interval: **flat across budgets**"
            in across_budgets_markdown(tmp_path))
    write("benchmark_main_fm8000.json", table("a", 8000, fm=row({"1": (120, 270)}, 8000)))
    assert ("60/270 -> 120/270, higher beyond it; 8000 -> 16000 steps (seed 1): 120/270 -> 70/270, lower beyond it: "
            "**fell with the budget**") in across_budgets_markdown(tmp_path)
    write("benchmark_main_fm16000.json", table("a", 16000, fm=row({"1": (125, 270)}, 16000)))
    assert ("**flat between its last two budgets (8000 and 16000 steps), not before them**"
            in across_budgets_markdown(tmp_path))
    (tmp_path / "benchmark_main_fm16000.json").unlink()
    write("benchmark_main_fm8000.json", table("a", 8000, fm=row({"3": (10, 270)}, 8000)))
    assert "no training seed in common: **not judged" in across_budgets_markdown(tmp_path)
    (tmp_path / "benchmark_main_fm8000.json").unlink()
    (tmp_path / "benchmark_main_later.json").unlink()
    assert across_budgets_markdown(tmp_path) == ""  # every method at one budget: no section


def test_a_table_of_another_build_is_kept_beside_the_new_one(tmp_path):
    """Rows of a new build replace Table 1, and the old build's table moves to benchmark_main_build_HASH.json;
    the page shows it as its own table, and a FORGE row retrained on that build is set beside that table,
    never beside the new build's rows."""
    from lerobot_policy_forge.benchmark.report import other_builds_markdown
    from lerobot_policy_forge.benchmark.runner import archive_of

    def row(k, seed="1000"):
        overall = {"successes": k, "n": 270, "rate": k / 270, "ci95": [0.0, 1.0]}
        return {"results": [{"tool": "book", "setting": 1, "n": 270, "successes": k}],
                "per_tool": {"book": {"rate": k / 270}}, "overall": overall, "seeds": {seed: overall}}
    base = {"table": "main", "preset": "cpu", "config_version": 2, "paper": {}, "hypotheses": {},
            "episodes_per_setting": 30, "eval_seed": 1000,
            "budget": {"steps": 4000, "stage1_steps": 8000, "batch_size": 64, "seeds": [1000], "keypoint_shift": 0}}
    old = {**base, "dataset": {"sha256": "a" * 64, "repo_id": "local/toolhit64", "episodes": 210, "frames": 11371},
           "methods": {"forge": row(87), "fm": row(86)}}
    new = {**base, "dataset": {"sha256": "b" * 64}, "methods": {"forge": row(120), "fm": row(90)}}
    assert archive_of(old, {**new, "dataset": old["dataset"]}, tmp_path, "main") is None  # one build: merged, not kept
    assert archive_of({**old, "dataset": {}}, new, tmp_path, "main") is None  # written before the hash: nothing to name
    kept = archive_of(old, new, tmp_path, "main")
    assert kept == tmp_path / "benchmark_main_build_aaaaaaaa.json"
    kept.write_text(json.dumps(old))
    variant = {**base, "dataset": old["dataset"], "budget": {**base["budget"], "keypoint_shift": 4, "keypoint_steps": 1},
               "methods": {"forge": row(97)}}
    (tmp_path / "benchmark_main_forge_shift4_steps1.json").write_text(json.dumps(variant))
    page = other_builds_markdown(new, tmp_path)
    assert "### Table 1 on build `aaaaaaaa`" in page and "11371 frames" in page
    table, beside = page.split("### FORGE on another System 2")
    assert "| 1000 | 97/270" in beside and "86/270" in beside and "90/270" not in beside  # FM of its own build
    assert "FORGE, build aaaaaaaa" in beside
    # a row whose build has no table here is named, not set beside another build's
    (tmp_path / "benchmark_main_build_aaaaaaaa.json").unlink()
    page = other_builds_markdown(new, tmp_path)
    assert "97/270" not in page and "Not shown (no Table 1 of their build here): benchmark_main_forge_shift4_steps1.json" in page


def test_tables_2_and_3_of_another_build_read_under_their_own_heading(tmp_path):
    """A Table 2 moved aside as benchmark_representation_build_HASH.json (a table of a new build replaced it)
    reads in Table 2's section, under a heading naming its build, with its own rows and verdicts."""
    from lerobot_policy_forge.benchmark.report import write_report

    committed = json.loads((Path(__file__).parents[1] / "benchmarks/results/benchmark_representation.json").read_text())
    old = {**committed, "dataset": {**committed["dataset"], "sha256": "a" * 64}}
    (tmp_path / "benchmark_representation_build_aaaaaaaa.json").write_text(json.dumps(old))
    new = {**committed, "dataset": {**committed["dataset"], "sha256": "b" * 64}}
    (tmp_path / "benchmark_representation.json").write_text(json.dumps(new))
    write_report(tmp_path, tmp_path / "benchmark.md", tmp_path / "figures" / "benchmark.png")
    page = (tmp_path / "benchmark.md").read_text()
    table2 = page.split("\n## Table 2")[1].split("\n## Table 3")[0]
    assert "### Table 2 on build `aaaaaaaa` (benchmarks/results/benchmark_representation_build_aaaaaaaa.json)" in table2
    kept = table2.split("### Table 2 on build")[1]
    assert "not comparable with the table above" in kept and "**H2**" in kept
    assert f"{old['methods']['fm_keypoints']['overall']['successes']}/270" in kept
    assert "on build" not in page.split("\n## Table 3")[1].split("\n## Deployment")[0]  # none kept of Table 3

def test_h1_across_builds_pools_every_build_and_counts_the_training_runs(tmp_path):
    """One row per build with FORGE and FM on two or more common seeds at the main table's budget (a second
    file of one build, a row of another budget or of one seed left out), the rollouts pooled over the builds,
    and a sign test over the build x seed differences."""
    from lerobot_policy_forge.benchmark.report import across_builds_markdown
    from lerobot_policy_forge.benchmark.stats import sign_test_p

    assert sign_test_p(8, 1) == 10 / 512 and sign_test_p(0, 0) == 1.0 and sign_test_p(0, 3) == 1.0

    def row(*ks, chosen=None):
        seeds = {str(1000 + i): {"successes": k, "n": 270} for i, k in enumerate(ks)}
        r = {"overall": {"successes": sum(ks), "n": 270 * len(ks)}, "seeds": seeds}
        return {**r, "chosen": {"overall": {"successes": chosen, "n": 270 * len(ks)}}} if chosen else r

    def table(h, steps=4000, **methods):
        return {"dataset": {"sha256": h * 64}, "budget": {"steps": steps, "stage1_steps": 8000}, "methods": methods}
    main = table("a", forge=row(71, 82, 93), fm=row(85, 77, 86))
    for name, t in {"benchmark_main.json": main,
                    "benchmark_main_build_bbbbbbbb.json": table("b", forge=row(104, 79, 96, chosen=304),
                                                                fm=row(77, 69, 91, chosen=237)),
                    "benchmark_main_again_build_bbbbbbbb.json": table("b", forge=row(0, 0), fm=row(270, 270)),
                    "benchmark_main_fm_steps8000_build_cccccccc.json": table("c", 8000, forge=row(9, 9), fm=row(1, 1)),
                    "benchmark_main_one_seed.json": table("d", forge=row(200), fm=row(1))}.items():
        (tmp_path / name).write_text(json.dumps(t))
    page = across_builds_markdown(tmp_path, main)
    rows = [line for line in page.splitlines() if line.startswith("| `")]
    assert [r.split(" | ")[0] for r in rows] == ["| `aaaaaaaa`", "| `bbbbbbbb`"], rows
    assert "| -14, +5, +7 |" in rows[0] and "| -- | -- |" in rows[0]
    assert "| +27, +10, +5 | 304/810 = 0.38" in rows[1]
    assert "FORGE 525/1620" in page and "FM 485/1620" in page
    assert "ahead in 5 of the 6 training runs (build x seed), behind in 1 (sign test p = 0.109)" in page
    assert "### H1 across builds: FORGE against FM, 4000 steps\n" in page and "FM, 8000 steps" not in page
    # a main table at another budget, of one build there: the budget two builds reached still reads across them
    eight = table("c", 8000, forge=row(9, 9), fm=row(1, 1))
    later = across_builds_markdown(tmp_path, eight)
    assert later.startswith("### H1 across builds: FORGE against FM, 4000 steps (not this table's budget, 8000)")
    assert "ahead in 5 of the 6 training runs" in later
    (tmp_path / "benchmark_main_build_bbbbbbbb.json").unlink()
    (tmp_path / "benchmark_main_again_build_bbbbbbbb.json").unlink()
    assert across_builds_markdown(tmp_path, main) == ""  # one build: nothing across builds to say


def test_a_variant_of_several_seeds_is_pooled_against_the_same_seeds():
    """FORGE retrained on another System 2 with 3 seeds: a pooled row sums its seeds and sets them against the
    sum of the same seeds of the table's FORGE and FM (a seed the table lacks: no pooled comparison)."""
    from lerobot_policy_forge.benchmark.report import variant_markdown

    def row(per_seed):
        seeds = {s: {"successes": k, "n": 270, "rate": k / 270, "ci95": [0.0, 1.0]} for s, k in per_seed.items()}
        return {"seeds": seeds}
    budget = {"steps": 4000, "stage1_steps": 8000, "batch_size": 64, "seeds": [1000, 1001, 1002]}
    main = {"budget": {**budget, "keypoint_shift": 8, "keypoint_steps": 1},
            "methods": {"forge": row({"1000": 71, "1001": 82, "1002": 93}), "fm": row({"1000": 85, "1001": 77})}}
    variant = {"budget": {**budget, "keypoint_shift": 0, "keypoint_steps": 10},
               "methods": {"forge": row({"1000": 78, "1001": 89, "1002": 86})}}
    pooled = next(line for line in variant_markdown(main, variant, "x.json").splitlines() if line.startswith("| all"))
    assert "253/810" in pooled and "246/810" in pooled and pooled.endswith("| -- | -- |")  # FM lacks seed 1002
    assert "0.353" in pooled  # one-sided p of 253/810 over 246/810


def test_the_tables_wall_clock_counts_the_time_spent_in_it(tmp_path):
    """A run reused from an earlier session and the hours between sessions are not time the table took:
    its wall clock is the union of its training and evaluation intervals, overlaps counted once; a run's
    evaluations are its own (any checkpoint, env tag or rollout set), not those of a run named after it."""
    import os
    from types import SimpleNamespace

    from lerobot_policy_forge.benchmark.runner import benchmark_wall

    def at(path, end, text):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        os.utime(path, (end, end))
    t0 = 1_000_000.0
    at(tmp_path / "runs" / "stage1" / "benchmark_wall_s.json", t0 + 100, json.dumps({"wall_s": 100}))  # a session before
    at(tmp_path / "runs" / "forge" / "benchmark_wall_s.json", t0 + 10_000 + 60, json.dumps({"wall_s": 60}))
    for tool, end in (("scoop", 30), ("shoe", 40)):  # two evaluations at once, 30 s each: 40 s of clock
        at(tmp_path / "eval" / "forge" / tool / "eval_info.json", t0 + 10_060 + end, json.dumps({"overall": {"eval_s": 30}}))
    at(tmp_path / "eval" / "forge@2000_val" / "hammer" / "eval_info.json", t0 + 10_200, json.dumps({"overall": {"eval_s": 20}}))
    for other in ("forge_full", "forge_seed1001@2000_val", "forge_1to6"):  # other runs, one hour later
        at(tmp_path / "eval" / other / "book" / "eval_info.json", t0 + 13_700, json.dumps({"overall": {"eval_s": 100}}))
    wall = benchmark_wall(SimpleNamespace(out=tmp_path), {"stage1", "forge"})
    assert wall["wall_s"] == pytest.approx(100 + 60 + 40 + 20) and wall["span_s"] == pytest.approx(10_200)
    assert benchmark_wall(SimpleNamespace(out=tmp_path / "none"), {"forge"}) == {}
    # rows added by a later invocation (--methods atm) into a table whose --out holds other tables' runs too:
    # the merged table counts the kept rows' time (the old table's intervals) and this invocation's runs', no other
    from lerobot_policy_forge.benchmark.runner import merge_rows

    at(tmp_path / "runs" / "atm" / "benchmark_wall_s.json", t0 + 20_000 + 50, json.dumps({"wall_s": 50}))
    table = {"table": "main", "preset": "cpu", "config_version": 2, "budget": {"steps": 4000, "stage1_steps": 8000}}
    old = {**table, "methods": {"fm": {}}, "training": {"fm": {}}, "evaluation": {},
           "wall": {"wall_s": 30, "intervals": [[t0 - 5_000, t0 - 4_970]]}}  # fm, trained in another --out
    new = {**table, "methods": {"atm": {}}, "training": {"atm": {}}, "evaluation": {},
           "wall": benchmark_wall(SimpleNamespace(out=tmp_path), {"atm"}, eval_files=[])}
    assert new["wall"]["wall_s"] == pytest.approx(50)
    merged = merge_rows(old, new, tmp_path)["wall"]
    assert merged["wall_s"] == pytest.approx(30 + 50) and merged["span_s"] == pytest.approx(25_050)
    # a table written before the intervals were kept: its runs' files in this --out are read instead
    legacy = {**old, "training": {"forge": {}}, "evaluation": {"forge": {}}, "wall": {"wall_s": 200}}
    assert merge_rows(legacy, new, tmp_path)["wall"]["wall_s"] == pytest.approx(60 + 40 + 20 + 50)


def test_merged_rows_bring_the_training_records_of_their_own_runs_alone(tmp_path, capsys):
    """A row merged into a table (--methods dp) records its own runs' timings, not every System 2 of the
    --out; a row acting on another System 2 than the table recorded (retrained for Table 3 in a shared
    --out) keeps the table's record and adds its own under a name that says which rows it serves, once."""
    from types import SimpleNamespace

    from lerobot_policy_forge.benchmark.runner import merge_rows, table_runs

    args = SimpleNamespace(out=tmp_path, preset="cpu", keypoint_history="absolute", keypoint_shift=0,
                           keypoint_steps=None, seeds=[1000, 1001], train_seed=1000)
    assert table_runs(["dp"], args) == {"dp", "dp_seed1001"}
    assert table_runs(["forge_full"], args) == {"forge_full", "forge_full_seed1001", "stage1"}
    assert table_runs(["atm", "fm"], args) == {"atm", "atm_seed1001", "stage1_atm", "fm", "fm_seed1001"}
    table = {"table": "main", "preset": "cpu", "config_version": 2, "budget": {"steps": 8000, "stage1_steps": 16000}}
    old = {**table, "methods": {"forge": {}, "fm": {}},
           "training": {"stage1": {"wall_s": 1500.0}, "forge": {"wall_s": 1200.0}, "fm": {"wall_s": 1100.0}}}
    dp = {**table, "budget": {**table["budget"], "seeds": [1000]}, "methods": {"dp": {}},
          "training": {"dp": {"wall_s": 3800.0}}}
    t = merge_rows(old, dp, tmp_path)
    assert t["training"] == {**old["training"], "dp": {"wall_s": 3800.0}}
    full = {**dp, "methods": {"forge_full": {}}, "training": {"forge_full": {"wall_s": 500.0}, "stage1": {"wall_s": 700.0}}}
    t = merge_rows(old, full, tmp_path)
    assert t["training"]["stage1"] == {"wall_s": 1500.0}
    assert t["training"]["stage1 (for forge_full, seeds 1000)"] == {"wall_s": 700.0}
    assert "is not the run the table recorded" in capsys.readouterr().out
    same = {**full, "training": {"forge_full": {"wall_s": 500.0}, "stage1": {"wall_s": 1500.0}}}
    assert set(merge_rows(old, same, tmp_path)["training"]) == {"stage1", "forge", "fm", "forge_full"}
    # a later session adds seeds on that same retrained System 2: recorded once, under the first label
    later = {**full, "budget": {**full["budget"], "seeds": [1001]}, "methods": {"forge_full": {}},
             "training": {"forge_full_seed1001": {"wall_s": 520.0}, "stage1": {"wall_s": 700.0}}}
    again = merge_rows(t, later, tmp_path)["training"]
    assert [k for k in again if k.startswith("stage1")] == ["stage1", "stage1 (for forge_full, seeds 1000)"]
    assert again["forge_full_seed1001"] == {"wall_s": 520.0}


def test_a_p_value_too_small_for_three_decimals_reads_below_a_thousandth():
    from lerobot_policy_forge.benchmark.report import p_text, tests_text

    h = {"tests": {"forge>fm": {"a": "304/810", "b": "237/810", "p_a_gt_b": 0.00004},
                   "forge>dp": {"a": "304/810", "b": "49/270", "p_a_gt_b": 0.0134}}}
    assert tests_text(h) == "forge>fm: 304/810 vs 237/810 (p < 0.001); forge>dp: 304/810 vs 49/270 (p = 0.013)"
    assert p_text(0.0004) == "< 0.001" and p_text(0.0006) == "0.001" and p_text(0.5) == "0.500"


def test_evaluations_run_at_once_share_the_cores_between_their_threads(monkeypatch):
    """--eval-jobs lerobot-eval processes get a share of the cores each for torch's threads (OMP_NUM_THREADS), and a
    user's own OMP_NUM_THREADS is kept."""
    from lerobot_policy_forge.benchmark.runner import eval_environment

    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    assert eval_environment(2)["OMP_NUM_THREADS"] == "1" and eval_environment(1)["OMP_NUM_THREADS"] == "2"
    monkeypatch.setattr(os, "cpu_count", lambda: 16)
    assert eval_environment(2)["OMP_NUM_THREADS"] == "8" and eval_environment(32)["OMP_NUM_THREADS"] == "1"
    assert eval_environment(2)["PATH"] == os.environ["PATH"]  # the rest of the environment as it is
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    assert eval_environment(2)["OMP_NUM_THREADS"] == "3"


def test_a_checkpoint_is_chosen_on_validation_rollouts_later_on_ties(tmp_path):
    """--validate-episodes: the checkpoint with the most validation successes, the later on a tie, and the row's
    chosen rates are the test cells at it, seed by seed and pooled; H1 is judged again on them."""
    from types import SimpleNamespace

    from lerobot_policy_forge.benchmark.report import chosen_markdown
    from lerobot_policy_forge.benchmark.results import hypotheses
    from lerobot_policy_forge.benchmark.runner import choose_checkpoint, chosen_row

    def c(k, n=12, tool="hammer"):
        return [{"tool": tool, "setting": 1, "n": n, "successes": k}]
    assert choose_checkpoint({1000: c(7), 2000: c(5), 4000: c(6)}) == 1000
    assert choose_checkpoint({1000: c(6), 2000: c(5), 4000: c(6)}) == 4000  # a tie: the later
    assert choose_checkpoint({1000: c(2), 2000: c(9), 4000: c(3)}) == 2000
    args = SimpleNamespace(seeds=[7, 8], validate_episodes=4, validate_seed=2000, eval_settings=[1])
    val = {7: {1000: c(7), 4000: c(6)}, 8: {1000: c(1), 4000: c(6)}}
    chosen = {7: (1000, c(20, 30, "book")), 8: (4000, c(10, 30, "book"))}
    row = chosen_row(val, chosen, ["hammer"], args)
    assert row["steps"] == {"7": 1000, "8": 4000} and row["overall"]["successes"] == 30 and row["overall"]["n"] == 60
    assert row["seeds"]["7"]["successes"] == 20 and row["validation"]["points"]["8"][0]["successes"] == 1
    last = {"overall": {"successes": 15, "n": 60}, "per_tool": {"book": {"successes": 15, "n": 60}},
            "seeds": {"7": {"successes": 5, "n": 30}, "8": {"successes": 10, "n": 30}}}
    fm = {**last, "chosen": {**row, "overall": {"successes": 12, "n": 60}, "per_tool": {"book": {"successes": 12, "n": 60}},
                             "seeds": {"7": {"successes": 6, "n": 30}, "8": {"successes": 6, "n": 30}},
                             "results": c(6, 30, "book") + c(6, 30, "book")}}
    forge = {**last, "chosen": row}
    h = hypotheses("main", {"forge": forge, "fm": fm})
    assert h["H1_chosen"]["tests"]["forge>fm"]["a"].startswith("30/60") and h["H1_chosen"]["verdict"] == "held against FM"
    assert h["H1"]["verdict"] == "not held against FM"  # the last checkpoints: level
    t = {"table": "main", "budget": {"seeds": [7, 8], "steps": 4000, "curve_steps": [1000, 4000]},
         "episodes_per_setting": 30, "eval_seed": 1000, "methods": {"forge": forge, "fm": fm}, "hypotheses": h}
    table1 = {"methods": {"forge": {"seeds": {"7": {"successes": 5, "n": 30}, "8": {"successes": 11, "n": 30}}}}}
    page = chosen_markdown(t, "x.json", table1)
    assert "| FORGE | 7 | 1000: 7/12, 4000: 6/12 | 1000 | 20/30" in page and "(= Table 1's)" in page
    assert "(Table 1's: 11/30)" in page and "**H1 at the chosen checkpoints**: **held against FM**" in page
    assert "`forge-benchmark --table main --methods forge,fm --seeds 7,8 --steps 4000 --validate-episodes 4`:" in page
    # a row with seeds of its own (pooled over sessions) gets a command of its own
    only7 = chosen_row({7: val[7]}, {7: chosen[7]}, ["hammer"], SimpleNamespace(**{**vars(args), "seeds": [7]}))
    one_seed = {**fm, "seeds": {"7": fm["seeds"]["7"]}, "chosen": only7}
    assert ("--methods forge --seeds 7,8 --steps 4000 --validate-episodes 4` and `forge-benchmark --table main "
            "--methods fm --seeds 7 --steps 4000 --validate-episodes 4`:") in chosen_markdown(
                {**t, "methods": {"forge": forge, "fm": one_seed}}, "x.json")
    # a run with checkpoint choice on a build without a Table 1 here reads on its own, its build named
    from lerobot_policy_forge.benchmark.report import other_builds_markdown

    t["dataset"] = {"sha256": "b" * 64, "repo_id": "local/toolhit64", "episodes": 210, "frames": 11520,
                    "built_with": {"mujoco": "4.2.0", "machine": "x86_64", "cpu": {"model name": "AMD EPYC"}}}
    (tmp_path / "benchmark_main_chosen.json").write_text(json.dumps(t))
    alone = other_builds_markdown({"dataset": {"sha256": "a" * 64}, "methods": {}}, tmp_path)
    assert "Checkpoints chosen on the training tools (benchmarks/results/benchmark_main_chosen.json, build `bbbbbbbb`" in alone
    assert "built with MuJoCo 4.2.0 on AMD EPYC" in alone and "Not shown" not in alone and "Table 1's" not in alone
    # H3 (FORGE against the ATM-style tracks, at the last checkpoints) reads beside H1 in a file of its own
    atm = {"overall": {"successes": 2, "n": 60}, "per_tool": {"book": {"successes": 2, "n": 60}},
           "seeds": {"7": {"successes": 2, "n": 60}}}
    with_atm = {**t, "hypotheses": hypotheses("main", {"forge": forge, "fm": fm, "atm": atm})}
    assert "**H3 at the last checkpoints**: **held**. forge>atm: 15/60" in chosen_markdown(with_atm, "x.json")
    assert "H3" not in chosen_markdown(with_atm, "x.json", own_file=False)
    # a file of its own says what its runs cost (a budget is sized to a session from it); the table above does already
    costed = {**t, "training": {"forge": {"updt_s": 0.13, "data_s": 0.01, "wall_s": 1152.0}},
              "evaluation": {"forge": {"eval_s": 540.0, "rollouts": 1080, "lerobot_eval_calls": 24}},
              "wall": {"wall_s": 11400.0, "note": "the union of its intervals"}}
    assert "| forge | 0.130 | 0.010 | 19.2 min |" in chosen_markdown(costed, "x.json")
    assert "1080 rollouts in 24 lerobot-eval calls, 9 min" in chosen_markdown(costed, "x.json")
    assert "The whole table took 190 min" in chosen_markdown(costed, "x.json")
    assert "The whole table took" not in chosen_markdown(costed, "x.json", own_file=False)



def test_tables_2_and_3_judge_their_hypotheses_again_at_the_chosen_checkpoints():
    """With --validate-episodes, H2 and H4 are judged on each row's chosen checkpoint as well as its last (as H1
    is), with H4's pairs still compared on the tools both rows are tested on; the table's chosen section says so."""
    from lerobot_policy_forge.benchmark.report import chosen_markdown
    from lerobot_policy_forge.benchmark.results import hypotheses

    def row(k, tools=("scoop", "shoe", "book"), n=90, chosen=None):
        per = {t: {"successes": k, "n": n} for t in tools}
        out = {"per_tool": per, "overall": {"successes": k * len(tools), "n": n * len(tools)}}
        return {**out, "seeds": {"1000": out["overall"]}, **({"chosen": chosen} if chosen else {})}

    def chosen(k, tools=("scoop", "shoe", "book"), step=2000):
        r = row(k, tools)
        return {**r, "steps": {"1000": step}, "validation": {"tools": ["hammer"], "episodes_per_setting": 10,
                                                                "seed": 2000, "points": {"1000": [
                                                                    {"step": step, "successes": 5, "n": 30}]}}}
    # last checkpoints level, chosen ones apart: H2 not held at the last, held at the chosen
    rep = {"fm": row(30, chosen=chosen(20)), "fm_affordance": row(30, chosen=chosen(20)),
           "fm_keypoints": row(31, chosen=chosen(45))}
    h = hypotheses("representation", rep)
    assert h["H2"]["verdict"] == "not held" and h["H2_chosen"]["verdict"] == "held"
    assert h["H2_chosen"]["tests"]["fm_keypoints>fm"]["a"].startswith("135/270")
    t = {"table": "representation", "budget": {"seeds": [1000], "steps": 8000, "curve_steps": [2000, 4000, 8000]},
         "episodes_per_setting": 30, "eval_seed": 1000, "methods": rep, "hypotheses": h}
    page = chosen_markdown(t, "this table", own_file=False)
    assert "**H2 at the chosen checkpoints**: **held**. fm_keypoints>fm_affordance: 135/270" in page
    assert "H2 at the last" not in page  # the table above judges the last checkpoints
    # H4: 6-to-1 against 4-to-3 on the book alone, at the chosen checkpoints too
    div = {"forge_1to6": row(10, ("tobject", "pickaxe", "mustard", "scoop", "shoe", "book"), chosen=chosen(
               10, ("tobject", "pickaxe", "mustard", "scoop", "shoe", "book"))),
           "forge_4to3": row(30, chosen=chosen(30)), "forge_6to1": row(20, ("book",), chosen=chosen(60, ("book",)))}
    h4 = hypotheses("diversity", div)
    assert h4["H4"]["verdict"] == "contradicted" and h4["H4_chosen"]["verdict"] == "held"
    assert h4["H4_chosen"]["tests"]["6to1>4to3"]["a"].startswith("60/90") and h4["H4_chosen"]["tests"]["6to1>4to3"]["b"].startswith("30/90")
    assert h4["H4_chosen"]["tests"]["4to3>1to6"]["b"].startswith("30/270")
    # each row was validated on its own training tools, and the section names them row by row
    div["forge_4to3"]["chosen"]["validation"]["tools"] = ["hammer", "tobject", "pickaxe", "mustard"]
    t4 = {**t, "table": "diversity", "methods": div, "hypotheses": h4}
    page4 = chosen_markdown(t4, "this table", own_file=False)
    assert "(per row: FORGE (1-to-6) hammer; FORGE (4-to-3) hammer, tobject, pickaxe, mustard; FORGE (6-to-1) hammer;" in page4
    assert "(hammer; 10 rollouts" in page  # one list where every row shares it
    # a row without a chosen checkpoint: no judgement at the chosen checkpoints
    assert "H2_chosen" not in hypotheses("representation", {**rep, "fm": row(30)})

@pytest.mark.slow
def test_validation_rollouts_choose_the_checkpoint_that_is_tested(two_tools, tmp_path):
    proc = bench(two_tools, tmp_path, "--table", "main", "--methods", "fm", "--steps", "4", "--curve", "0.5",
                 "--curve-episodes", "1", "--validate-episodes", "1", "--validate-seed", "3000")
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    work = tmp_path / "work"
    from lerobot_forge.spec import SEEN_TOOLS, UNSEEN_TOOLS

    for step in ("@2", ""):  # the training tools at every curve checkpoint, from --validate-seed
        for tool in SEEN_TOOLS:
            log = (work / "logs" / f"eval_fm{step}_val_{tool}.log").read_text()
            assert "--seed=3000" in log and f"--env.tools=[{tool}]" in log and "--eval.n_episodes=1" in log
    assert not list((work / "eval").glob("*_val/scoop"))  # the test tools never validate
    t = json.loads((tmp_path / "results" / "benchmark_main.json").read_text())
    fm = t["methods"]["fm"]
    ch = fm["chosen"]
    points = {p["step"]: p["successes"] for p in ch["validation"]["points"]["1000"]}
    assert set(points) == {2, 4} and ch["validation"]["tools"] == list(SEEN_TOOLS)
    best = max(points, key=lambda s: (points[s], s))
    assert ch["steps"] == {"1000": best}
    if best == 4:  # the last checkpoint: its test rollouts are the row's
        assert ch["overall"] == fm["overall"]
    else:
        for tool in UNSEEN_TOOLS:
            assert "--seed=1000" in (work / "logs" / f"eval_fm@2_chosen_{tool}.log").read_text()
    assert ch["overall"]["n"] == 3 and t["budget"]["validate_episodes"] == 1
    assert "Checkpoints chosen on the training tools" in (tmp_path / "benchmark.md").read_text()


def test_the_one_session_paragraph_says_whether_the_timed_run_chose_checkpoints():
    from lerobot_policy_forge.benchmark.report import one_session_markdown

    timed = json.loads((Path(__file__).parents[1] / "benchmarks/results/one_session.json").read_text())
    without = one_session_markdown({**timed, "budget": {**timed["budget"], "validate_episodes": None}})
    assert "without checkpoint choice" in without and "4000 steps, seeds 1000, 1001, 1002" in without
    plain = {k: {kk: vv for kk, vv in v.items() if kk != "chosen"} for k, v in timed["rates"].items()}
    chosen = one_session_markdown({**timed, "rates": plain, "budget": {**timed["budget"], "validate_episodes": 10}})
    assert "with checkpoint choice (`--validate-episodes 10`)" in chosen
    assert "validation chose" not in chosen  # a run without chosen rates names none
    picked = {"forge": {**plain["forge"], "chosen": {"overall": "304/810", "steps": {"1000": 2000, "1001": 4000},
                                                      "seeds": {}}}}
    with_rates = one_session_markdown({**timed, "rates": {**plain, **picked}, "reference_file": "x.json"})
    assert "at the checkpoints validation chose: forge 304/810 (steps 2000, 4000)" in with_rates
    assert "(`x.json`)" in with_rates
    by_seed = {"forge": {"1000": False, "1001": True, "1002": True}, "fm": {"1000": True, "1001": True, "1002": True}}
    differed = one_session_markdown({**timed, "rates_same_as_reference": {"forge": False, "fm": True},
                                     "seeds_same_as_reference": by_seed})
    assert "the rates differed on seed 1000, the same on 1001, 1002 (" in differed
    assert "the rates were the same (" in one_session_markdown({**timed, "seeds_same_as_reference": by_seed,
                                                                 "rates_same_as_reference": {"forge": True, "fm": True}})
    # the page's commands run at another budget (options one_session.sh passed on) say so, and which file they wrote
    opts = "--steps 8000 --save-freq 2000 --results-dir outputs/s8"
    other = one_session_markdown({**timed, "budget": {**timed["budget"], "steps": 8000}, "options": opts,
                                  "command": f"bash benchmarks/one_session.sh LOG {opts} && python benchmarks/one_session.py "
                                             "--log LOG --json benchmarks/results/one_session_steps8000.json",
                                  "json": "benchmarks/results/one_session_steps8000.json"})
    assert other.startswith("**One session at 8000 steps.**") and f"with `{opts}` after them" in other
    assert f"`bash benchmarks/one_session.sh LOG {opts}`" in other
    assert other.rstrip().endswith("writes `benchmarks/results/one_session_steps8000.json`.")
    assert one_session_markdown(timed).startswith("**One session.** The two commands at the top of this page, run")
    assert one_session_markdown(timed, timed["budget"]["steps"]).startswith("**One session.** The two commands at")
    # a run of the page's commands as they read before the page's budget moved says which budget it ran
    moved = one_session_markdown(timed, timed["budget"]["steps"] * 2)
    steps = timed["budget"]["steps"]
    assert moved.startswith(f"**One session at {steps} steps.** The two commands at the top of this page as they "
                            f"read when it ran (`--steps {steps}`), run from a fresh checkout")


def test_the_one_session_script_runs_the_pages_two_commands_verbatim():
    """benchmarks/one_session.sh times the commands at the top of docs/benchmark.md: the same two commands, with
    only the options given after LOG appended."""
    import re

    from lerobot_policy_forge.benchmark.report import INTRO

    def joined(text: str) -> list[str]:
        return [" ".join(c.split()) for c in text.replace("\\\n", " ").splitlines() if c.strip()]

    page = joined(re.search(r"```bash\n(.*?)```", INTRO, re.S).group(1))
    script = (Path(__file__).parents[1] / "benchmarks/one_session.sh").read_text()
    timed = [c.replace(' "$@"', "") for c in joined(script) if c.startswith(("forge-build-sim", "forge-benchmark"))]
    assert len(page) == 2 and timed == page
    assert '--figure docs/figures/benchmark.png "$@"' in " ".join(script.replace("\\\n", " ").split())


def test_the_one_session_log_gives_each_part_its_wall_clock_and_the_options_passed_on(tmp_path):
    """benchmarks/one_session.sh's log: the build's and the benchmark's wall clock from the stamps, the
    options after LOG (the table at another budget), none in a log written before they were passed on; a log
    of a run that has not finished is refused, naming what is missing."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("one_session", Path(__file__).parents[1] / "benchmarks/one_session.py")
    one_session = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(one_session)
    body = ("START build 2026-12-24T05:39:39Z 1000\nEND build rc=0 2026-12-24T05:49:39Z 1600\n"
            "END benchmark rc=0 2026-12-24T07:19:39Z 7000\n")
    log = tmp_path / "log"
    log.write_text("machine 2 cores, AMD EPYC\noptions --steps 8000 --save-freq 2000\n" + body)
    w = one_session.stamps(log)
    assert (w["build_s"], w["benchmark_s"], w["total_s"]) == (600, 5400, 6000)
    assert w["options"] == "--steps 8000 --save-freq 2000" and w["machine"] == "2 cores, AMD EPYC"
    log.write_text("machine 2 cores, AMD EPYC\n" + body)
    assert one_session.stamps(log)["options"] == ""
    log.write_text("machine 2 cores, AMD EPYC\n" + body.splitlines()[0] + "\n")
    with pytest.raises(SystemExit, match="no END build, END benchmark stamp"):
        one_session.stamps(log)
