"""forge-build-sim: MPPI demonstrations of ToolHit-v0 -> LeRobotDatasets v3: all tools, and the
paper's split.

    forge-build-sim --tools all --settings 1,2,3 --episodes 30 --root DIR --repo-id USER/toolhit

The paper's simulation data (Appx. A.2, Tab. 5): for every tool and setting, `--episodes` successful
MPPI demonstrations, each with its own random target cube and hitting point on the tool's boundary
(from its seed). DIR holds every episode (stage 1, action-free: all tools); DIR_seen (repo
USER/toolhit_seen) the seen tools' episodes (stage 2 and the baselines) and DIR_unseen the held-out
tools', each written by LeRobot's own `split_dataset` with its own meta/stats.json, so no stage-2 or
baseline run normalises with unseen-tool data.

Two phases, both resumable:
1. plan: every MPPI attempt (seed, success, actions) is written atomically to `DIR.build/` as soon as
   it ends; a killed run loses at most the attempt in flight, and a rerun continues from the next
   seed. Only successful attempts are kept; each tool/setting gets at most
   `--max-attempts-factor x --episodes` attempts, then the build stops with a clear message.
2. assemble: the kept episodes are replayed from their seeds (the env is deterministic) with the
   camera on, and written by LeRobot's own writer into `DIR.tmp/`, split into `DIR_seen.tmp/` and
   `DIR_unseen.tmp/`, which are renamed to their names, `DIR` last, only once finalized: `DIR` is
   either absent or complete, with its splits beside it.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
import zlib
from dataclasses import asdict
from pathlib import Path

import numpy as np
from tqdm import tqdm

from gym_toolhit import ToolHitEnv
from lerobot_forge.spec import (
    AGENT_POS_DIM,
    KEYPOINTS_FUTURE_IS_PAD,
    OBS_ENV_STATE,
    OBS_IMAGE,
    OBS_KEYPOINTS,
    OBS_KEYPOINTS_FUTURE,
    OBS_KEYPOINTS_VISIBLE,
    OBS_STATE,
    SEEN_TOOLS,
    SIM_BUILD_FORMAT,
    STATE_NAMES,
    TOOLS,
    UNSEEN_TOOLS,
)

from .cli_args import check_sim_args, sim_parser
from .dataset_format import (
    ACTION_FEATURE,
    BUILD_META,
    ENV_STATE_FEATURE,
    SPLITS_FILE,
    BuildError,
    check_resumable,
    future_keypoints,
    keypoint_features,
    paper_card,
    replace_dir,
    split_record,
    split_root,
    write_json_atomic,
)
from .mppi import MPPIConfig, MPPIPlanner, plan_episode
from .quiet import progress_bars_off, quiet
from .sharded import build_sharded, shard_tools

SPLITS = {"seen": SEEN_TOOLS, "unseen": UNSEEN_TOOLS}  # written as DIR_seen, DIR_unseen


def features(image_size: int) -> dict:
    return {
        OBS_IMAGE: {"dtype": "video", "shape": (image_size, image_size, 3), "names": ["height", "width", "channels"]},
        OBS_STATE: {"dtype": "float32", "shape": (AGENT_POS_DIM,), "names": list(STATE_NAMES)},
        # the initial (first-frame) hitting and target points, pixels: what every method is told
        OBS_ENV_STATE: ENV_STATE_FEATURE,
        **keypoint_features(),
        "action": ACTION_FEATURE,
        "tool_index": {"dtype": "int64", "shape": (1,), "names": None},  # index into TOOLS
        "setting": {"dtype": "int64", "shape": (1,), "names": None},
        "hit_index": {"dtype": "int64", "shape": (1,), "names": None},  # row of hitpoints.boundary_table
        "hit_point": {"dtype": "float32", "shape": (3,), "names": ["x", "y", "z"]},  # tool frame, m
        "strike_pitch": {"dtype": "float32", "shape": (1,), "names": None},  # rad, about the finger axis
        "target_pos": {"dtype": "float32", "shape": (3,), "names": ["x", "y", "z"]},  # cube centre, m
    }


def group_seed(tool: str, setting: int, attempt: int) -> int:
    """Deterministic, distinct seeds per tool, setting and attempt (--seed-offset <= cli_args.MAX_SEED_OFFSET)."""
    return (zlib.crc32(f"{tool}/{setting}".encode()) % 10_000) * 100_000 + attempt


def _read_attempts(group_dir: Path) -> list[dict]:
    out = []
    for p in sorted(group_dir.glob("attempt_*.json")):
        try:
            out.append(json.loads(p.read_text()))
        except (OSError, json.JSONDecodeError) as e:
            raise BuildError(f"corrupted attempt file {p} ({e}); delete it and rerun to redo that attempt") from e
    return sorted(out, key=lambda a: a["attempt"])


def numpy_avx512() -> list[str]:
    """NumPy's dispatched AVX-512 kernels that are on in this process: [] on a CPU without AVX-512 or with
    them switched off (`forge-build-sim` switches them off: build_sim_cli.py says why)."""
    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    except ImportError:  # NumPy 1.x
        from numpy.core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    return [f for f in __cpu_dispatch__ if f.startswith("AVX512") and __cpu_features__.get(f)]


def openblas_core() -> str | None:
    """The kernels NumPy's OpenBLAS runs in this process (its core name: "Zen", "Haswell", "SkylakeX", ...),
    read from the library NumPy ships; None where NumPy links another BLAS or the name cannot be read.
    (threadpoolctl reports it too, but is not a dependency of ours.)"""
    import ctypes

    import numpy

    libs = Path(numpy.__file__).parent.with_name("numpy.libs")
    for so in sorted(libs.glob("lib*openblas*.so*")) if libs.is_dir() else []:
        try:
            lib = ctypes.CDLL(str(so))
        except OSError:
            continue
        for name in ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename", "openblas_get_corename64_",
                     "openblas_get_corename"):
            f = getattr(lib, name, None)
            if f is not None:
                f.restype = ctypes.c_char_p
                return f().decode()
    return None


def build_environment() -> dict:
    """What a build's bytes depend on besides its arguments, written to meta/forge_build.json as `built_with`:
    MPPI's rollouts pass through MuJoCo's contacts, where another MuJoCo release or another CPU's floating
    point gives other demonstrations from the same command (docs/dataset.md)."""
    import platform

    import mujoco

    cpu = {}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() in ("model name", "cpu family", "model", "stepping") and key.strip() not in cpu:
                cpu[key.strip()] = value.strip()
    except OSError:  # not Linux
        cpu["model name"] = platform.processor()
    return {"mujoco": mujoco.__version__, "numpy": np.__version__, "python": platform.python_version(),
            "machine": platform.machine(), "cpu": cpu, "numpy_avx512": numpy_avx512(),
            "openblas_core": openblas_core()}


class SimBuilder:
    def __init__(self, tools, settings, episodes, root, repo_id, image_size=128, max_attempts_factor=3,
                 mppi: MPPIConfig | None = None, splits: bool = True, seed_offset: int = 0):
        self.tools, self.settings, self.episodes = list(tools), list(settings), int(episodes)
        self.root = Path(root)
        self.work = self.root.with_name(self.root.name + ".build")
        self.tmp = self.root.with_name(self.root.name + ".tmp")
        self.repo_id, self.image_size = repo_id, int(image_size)
        self.max_attempts_factor = max_attempts_factor
        self.max_attempts = max(1, int(max_attempts_factor * self.episodes))
        self.splits = splits  # False: no DIR_seen / DIR_unseen (a shard of a sharded build; the combined build has them)
        self.mppi = mppi or MPPIConfig()
        # attempt n of a tool and setting runs seed group_seed(tool, setting, seed_offset + n): a build with
        # another offset (an evaluation set, e.g. 50000) draws episodes disjoint from the default build's
        self.seed_offset = int(seed_offset)
        # every field that changes what is built; the MPPI thread count only changes the speed
        # (mujoco.rollout is deterministic per sample), so it is recorded but not compared
        self.manifest = {
            "format": SIM_BUILD_FORMAT, "repo_id": repo_id, "tools": self.tools, "settings": self.settings,
            "episodes": self.episodes, "image_size": self.image_size,
            "mppi": {k: v for k, v in asdict(self.mppi).items() if k not in ("stages", "nthread")},
        }
        if self.seed_offset:  # recorded only when set, so builds made before the option stay resumable
            self.manifest["seed_offset"] = self.seed_offset

    def shard(self, tools, root) -> SimBuilder:
        """The builder of one shard of this build (sharded.py): `tools`, into `root`, no split datasets."""
        return SimBuilder(tools, self.settings, self.episodes, root, self.repo_id, self.image_size,
                          self.max_attempts_factor, self.mppi, splits=False, seed_offset=self.seed_offset)

    # ------------------------------------------------------------------ checks
    def split_roots(self) -> dict[str, Path]:
        if not self.splits:
            return {}
        return {name: split_root(self.root, name) for name, tools in SPLITS.items() if set(tools) & set(self.tools)}

    # what only changes the assembled dataset: the planned demos stay valid (each tool and setting's
    # seeds run in one fixed order, so a larger --episodes or another tool only adds attempts)
    REUSABLE = frozenset({"repo_id", "tools", "settings", "episodes", "image_size"})

    def kept_work(self) -> bool:
        return any(self.work.glob("*_s*/attempt_*.json"))

    def check_outputs(self) -> bool:
        """True if the dataset is already complete; raises BuildError on conflicting outputs."""
        done = check_resumable(self.work, self.root, self.manifest, "build", "forge-build-sim",
                               self.kept_work(), self.REUSABLE)
        for path in self.split_roots().values():
            if done and not (path / "meta" / "info.json").exists():
                raise BuildError(f"{self.root} is complete but its split {path} is missing; delete {self.root} and "
                                 f"rerun the same command to reassemble (the MPPI attempts in {self.work} are kept)")
            if not done and path.exists() and not self.root.exists():
                raise BuildError(f"{path} exists but {self.root} is not a finished build; choose a new --root or "
                                 f"delete {path}")
        return done

    # ------------------------------------------------------------------ phase 1: plan
    def plan(self) -> dict[tuple[str, int], dict]:
        self.work.mkdir(parents=True, exist_ok=True)
        mp = self.work / "manifest.json"
        try:
            old = json.loads(mp.read_text()) if mp.exists() else {}
        except json.JSONDecodeError:
            old = {}  # check_outputs let it pass: nothing was kept
        if not old or any(old.get(k) != v for k, v in self.manifest.items()):
            old = {**self.manifest, "complete": False, "mppi_threads_used": old.get("mppi_threads_used", [])}
            write_json_atomic(mp, old)
        threads = sorted(set(old.get("mppi_threads_used", [])) | {self.mppi.nthread})
        write_json_atomic(mp, {**old, "mppi_threads_used": threads})
        stats = {}
        for tool in self.tools:
            for setting in self.settings:
                stats[(tool, setting)] = self._plan_group(tool, setting)
        return stats

    def _plan_group(self, tool: str, setting: int) -> dict:
        gdir = self.work / f"{tool}_s{setting}"
        gdir.mkdir(exist_ok=True)
        for stale in gdir.glob("*.tmp*"):
            stale.unlink()  # an attempt killed while being written
        attempts = _read_attempts(gdir)
        kept = sum(a["success"] for a in attempts)
        bar = tqdm(total=self.episodes, initial=min(kept, self.episodes), desc=f"{tool} setting {setting}", unit="demo")
        env = planner = None
        try:
            while kept < self.episodes:
                n = len(attempts)
                if n >= self.max_attempts:
                    raise BuildError(
                        f"{tool} setting {setting}: only {kept}/{self.episodes} successful MPPI demos after {n} "
                        f"attempts ({kept / max(n, 1):.0%} success); raise --max-attempts-factor or tune the "
                        f"--mppi-* options"
                    )
                if env is None:
                    env = ToolHitEnv(tool=tool, setting=setting, obs_type="agent_pos")
                    planner = MPPIPlanner(env, self.mppi)
                t = time.perf_counter()
                rec = plan_episode(env, group_seed(tool, setting, self.seed_offset + n), planner=planner)
                rec.update(attempt=n, seconds=time.perf_counter() - t)
                write_json_atomic(gdir / f"attempt_{n:05d}.json", rec)
                attempts.append(rec)
                kept += rec["success"]
                bar.update(int(rec["success"]))
                bar.set_postfix(attempts=n + 1, success=f"{kept / (n + 1):.0%}")
        finally:
            bar.close()
            if planner is not None:
                planner.close()
            if env is not None:
                env.close()
        return {"attempts": len(attempts), "kept": kept, "success_rate": kept / max(len(attempts), 1),
                "seconds": sum(a.get("seconds", 0.0) for a in attempts)}

    def accepted(self, tool: str, setting: int) -> list[dict]:
        attempts = _read_attempts(self.work / f"{tool}_s{setting}")
        return [a for a in attempts if a["success"]][: self.episodes]

    # ------------------------------------------------------------------ phase 2: assemble
    def clear_stale(self) -> None:
        """Removes what a killed assembly left (DIR.tmp, the split scratch folders): redone from the kept attempts."""
        split_tmps = [p.with_name(p.name + ".tmp") for p in self.split_roots().values()]
        for stale in [self.tmp, self.tmp.with_name(self.tmp.name + "_splits"), *split_tmps]:
            if stale.exists():
                shutil.rmtree(stale)

    def assemble(self) -> None:
        """Replays the kept demos with the camera into DIR and splits it into DIR_seen / DIR_unseen."""
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        self.clear_stale()
        ds = LeRobotDataset.create(repo_id=self.repo_id, fps=ToolHitEnv.metadata["render_fps"],
                                   features=features(self.image_size),
                                   root=self.tmp, robot_type="panda", use_videos=True)
        episodes_meta, ranges = [], {}
        try:
            for tool in self.tools:
                start = len(episodes_meta)
                for setting in self.settings:
                    env = ToolHitEnv(tool=tool, setting=setting, observation_height=self.image_size,
                                     observation_width=self.image_size)
                    for rec in tqdm(self.accepted(tool, setting), desc=f"write {tool} s{setting}", unit="ep"):
                        self._write_episode(ds, env, rec)
                        episodes_meta.append({k: rec[k] for k in ("tool", "setting", "seed", "hit_index",
                                                                  "hit_point_local", "strike_pitch", "target_pos")}
                                             | {"episode_index": len(episodes_meta), "length": len(rec["actions"])})
                    env.close()
                ranges[tool] = [start, len(episodes_meta)]
        finally:
            ds.finalize()
        self.finish(episodes_meta, ranges)

    def finish(self, episodes_meta: list[dict], ranges: dict[str, list[int]]) -> None:
        """DIR.tmp holds the episodes: writes FORGE's meta files (the episode table, the split recipe), the split
        datasets by LeRobot's split_dataset, and renames everything into place, DIR last."""
        from lerobot.datasets.dataset_tools import split_dataset
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        split_tmps = {name: p.with_name(p.name + ".tmp") for name, p in self.split_roots().items()}
        meta = self.tmp / "meta"
        seen = [i for t in SEEN_TOOLS if t in ranges for i in range(*ranges[t])]
        (meta / "toolhit_episodes.jsonl").write_text("".join(json.dumps(e) + "\n" for e in episodes_meta))
        split_episodes = {name: [i for t in SPLITS[name] if t in ranges for i in range(*ranges[t])] for name in split_tmps}
        (meta / SPLITS_FILE).write_text(json.dumps({
            "episode_ranges_per_tool": ranges,
            "stage1_keypoints_all_tools": list(range(len(episodes_meta))),
            "stage2_actions_seen_tools": seen,
            "seen_tools": [t for t in SEEN_TOOLS if t in ranges],
            # each split's repo id and folder relative to DIR ("../DIR_seen"): no local absolute path
            "split_datasets": {name: split_record(self.root, name, f"{self.repo_id}_{name}",
                                                  [t for t in SPLITS[name] if t in ranges]) for name in split_tmps},
        }, indent=1))
        # the split datasets, by LeRobot's own tool: each gets its episodes' aggregated statistics
        if split_episodes:
            scratch = self.tmp.with_name(self.tmp.name + "_splits")
            full = LeRobotDataset(self.repo_id, root=self.tmp)
            with progress_bars_off():
                split_dataset(full, dict(split_episodes.items()), output_dir=scratch)
            for name, eps in split_episodes.items():
                own = [episodes_meta[i] | {"episode_index": j, "source_episode_index": i} for j, i in enumerate(eps)]
                (scratch / name / "meta" / "toolhit_episodes.jsonl").write_text("".join(json.dumps(e) + "\n"
                                                                                        for e in own))
                os.replace(scratch / name, split_tmps[name])
            shutil.rmtree(scratch)
        write_json_atomic(self.tmp / "meta" / BUILD_META, {**self.manifest, "command": "forge-build-sim",
                                                           "built_with": build_environment()})
        for name, path in split_tmps.items():
            replace_dir(path, self.split_roots()[name])
        replace_dir(self.tmp, self.root)  # last: DIR exists only with its splits beside it
        old = json.loads((self.work / "manifest.json").read_text())
        write_json_atomic(self.work / "manifest.json", {**old, **self.manifest, "complete": True})

    def _write_episode(self, ds, env: ToolHitEnv, rec: dict) -> None:
        obs, _ = env.reset(seed=rec["seed"])
        frames, info = [], {}
        for action in rec["actions"]:
            frames.append((obs, np.asarray(action, dtype=np.float32)))
            obs, _, terminated, _, info = env.step(np.asarray(action, dtype=np.float32))
            if terminated:
                break
        if not info.get("is_success") or len(frames) != len(rec["actions"]):
            raise BuildError(f"replaying {rec['tool']} setting {rec['setting']} seed {rec['seed']} did not reproduce "
                             f"the MPPI episode; delete {self.work} (MuJoCo version changed?) and rebuild")
        kps = np.stack([o["keypoints"] for o, _ in frames])
        future, pad = future_keypoints(kps)
        tool_index = TOOLS.index(rec["tool"])
        for t, (o, action) in enumerate(frames):
            ds.add_frame({
                OBS_IMAGE: o["pixels"]["agentview"],
                OBS_STATE: o["agent_pos"],
                OBS_ENV_STATE: o["environment_state"],
                OBS_KEYPOINTS: o["keypoints"].reshape(-1),
                OBS_KEYPOINTS_VISIBLE: o["keypoints_visible"],
                OBS_KEYPOINTS_FUTURE: future[t].reshape(-1),
                KEYPOINTS_FUTURE_IS_PAD: pad[t],
                "action": action,
                "tool_index": np.array([tool_index]),
                "setting": np.array([rec["setting"]]),
                "hit_index": np.array([rec["hit_index"]]),
                "hit_point": np.asarray(rec["hit_point_local"], dtype=np.float32),
                "strike_pitch": np.array([rec["strike_pitch"]], dtype=np.float32),
                "target_pos": np.asarray(rec["target_pos"], dtype=np.float32),
                "task": env.task_description,
            })
        with progress_bars_off():  # LeRobot's own switch for the datasets "Map:" bar of every episode
            ds.save_episode()

    # ------------------------------------------------------------------ hub
    def push_to_hub(self, private: bool = False) -> None:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        tags = ["forge", "toolhit", "tool-use", "keypoints", "mujoco", "mppi"]
        ds = LeRobotDataset(self.repo_id, root=self.root)
        ds.push_to_hub(tags=tags, license="apache-2.0", private=private, **dataset_card_kwargs(self))
        for name, path in self.split_roots().items():
            split = LeRobotDataset(f"{self.repo_id}_{name}", root=path)
            card = dataset_card_kwargs(self)
            card["dataset_description"] = (f"The {name}-tool split ({', '.join(SPLITS[name])}) of {self.repo_id}, with "
                                           f"its own statistics.\n\n" + card["dataset_description"])
            split.push_to_hub(tags=tags, license="apache-2.0", private=private, **card)


def dataset_card_kwargs(builder: SimBuilder) -> dict:
    splits = json.loads((builder.root / "meta" / SPLITS_FILE).read_text())
    description = (
        "ToolHit: the simulated hitting benchmark of FORGE (Functional Reasoning and Grounded Execution). "
        f"A Franka Panda holds one of seven tools ({', '.join(TOOLS)}) and "
        "strikes a red target cube with a designated hitting point; every episode has its own random target "
        "position and hitting point. Demonstrations were generated by a four-stage MPPI planner in MuJoCo "
        "(ToolHit-v0, package lerobot_policy_forge) and only successful ones are kept.\n\n"
        f"Features: `{OBS_IMAGE}` (video), `{OBS_STATE}` (joint pos/vel, grip pose, "
        f"fingers), `{OBS_ENV_STATE}` (4): the first frame's hitting and target points in pixels "
        f"(what every method is told), `{OBS_KEYPOINTS}` (14) pixels, named: [hitting point, target point, "
        f"5 tool keypoints from mask + farthest point sampling] x (x, y), `{OBS_KEYPOINTS_VISIBLE}` (7), "
        f"`{OBS_KEYPOINTS_FUTURE}` (112): the next 8 keypoint frames, with `{KEYPOINTS_FUTURE_IS_PAD}`; "
        "`action` (7): end-effector delta position, delta rotation (axis-angle) and gripper in [-1, 1] at 20 Hz; "
        "per frame `tool_index`, `setting`, `hit_index`, `hit_point` (tool frame), `strike_pitch`, `target_pos`. "
        "The hitting point of every episode is sampled along the tool's boundary; a success is a downward strike "
        "with that point while the tool is held.\n\n"
        f"Split (meta/{SPLITS_FILE}): stage 1 (keypoints, action-free) uses all episodes; stage 2 "
        f"(actions) uses the seen tools {splits['seen_tools']}, episode ranges {splits['episode_ranges_per_tool']}."
    )
    return {"dataset_description": description, **paper_card()}


def main(argv: list[str] | None = None) -> None:
    args = sim_parser(__doc__, MPPIConfig()).parse_args(argv)
    quiet(args.verbose)
    try:
        check_sim_args(args)
        cfg = MPPIConfig(samples=args.mppi_samples, horizon=args.mppi_horizon, temperature=args.mppi_temperature,
                         noise=args.mppi_noise, nthread=args.mppi_threads)
        b = SimBuilder(args.tool_list, args.setting_list, args.episodes, args.root, args.repo_id, args.image_size,
                       args.max_attempts_factor, cfg, seed_offset=args.seed_offset)
        start = time.perf_counter()
        if b.check_outputs():
            print(f"{b.root} is already complete")
        elif args.shards > 1:  # sharded.py takes the builder; it never imports this module
            slurm = {"partition": args.slurm_partition, "time": args.slurm_time} if args.executor == "slurm" else None
            build_sharded(b, args.shards, args.executor, args.workers, slurm, verbose=args.verbose)
            blocks = shard_tools(b.tools, args.shards)
            print(f"\n{len(blocks)} shards ({'; '.join(','.join(x) for x in blocks)}) built and combined in "
                  f"{time.perf_counter() - start:.0f} s")
        else:
            stats = b.plan()
            b.assemble()
            print(f"\nMPPI success per tool and setting (kept / attempts), {time.perf_counter() - start:.0f} s:")
            for (tool, setting), s in stats.items():
                print(f"  {tool:8s} S{setting}: {s['kept']}/{s['attempts']} = {s['success_rate']:.0%}, "
                      f"{s['seconds'] / max(s['kept'], 1):.1f} s per kept demo")
        if args.push_to_hub:
            b.push_to_hub(private=args.private)
        print(f"dataset: {b.root} (LeRobotDataset('{b.repo_id}', root='{b.root}')), all tools: stage 1")
        for name, path in b.split_roots().items():
            print(f"  split {name}: {path} (repo_id {b.repo_id}_{name})" + (": stage 2 and baselines" if name == "seen" else ""))
    except BuildError as e:
        print(f"forge-build-sim: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
