"""forge-dataset-viz: one episode of a FORGE dataset in rerun, keypoints drawn over the camera image.

    forge-dataset-viz --repo-id USER/toolhit --root data/toolhit --episode-index 0            # opens the viewer
    forge-dataset-viz --repo-id USER/toolhit --root data/toolhit --episode-index 0 --save --output-dir viz/
    rerun viz/USER_toolhit_episode_0.rrd

LeRobot's `lerobot-dataset-viz` (installed by the `viz` extra: `pip install lerobot_policy_forge[viz]`)
shows the camera, the state and the action of our datasets, with their names; it has no hook for
other features, so this command logs the same entities with LeRobot's own blueprint and helpers and
adds FORGE's:
  <camera>/keypoints        the current keypoints (hit, target, tool0..tool4; the visible ones), labelled
  <camera>/future           the future window: each point's track from t to t+8 (padded steps left out)
  <camera>/initial          observation.environment_state: the first frame's hitting and target points
  keypoints/<name>/x|y      the keypoints as time series
`--save` writes the recording to `--output-dir` (LeRobot's file name), with no viewer: what the tests read back.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from gym_toolhit.overlay import COLOURS  # (hit, target, tool points: as env.render and forge-visualize)
from lerobot_forge.spec import (
    KEYPOINTS_FUTURE_IS_PAD,
    OBS_ENV_STATE,
    OBS_KEYPOINTS,
    OBS_KEYPOINTS_FUTURE,
    OBS_KEYPOINTS_VISIBLE,
)


class VizError(RuntimeError):
    """A bad input; the message says what to do."""


def _names(features: dict, key: str, n: int) -> list[str]:
    names = features.get(key, {}).get("names")
    return [str(x) for x in names] if isinstance(names, list) and len(names) == n else [f"{key}_{i}" for i in range(n)]


def log_episode(dataset, episode_index: int, batch_size: int = 32) -> int:
    """Logs the episode's frames into the current rerun recording; returns the number of frames."""
    import rerun as rr
    import torch
    from lerobot.scripts.lerobot_dataset_viz import to_hwc_uint8_numpy
    from lerobot.utils.constants import ACTION, OBS_STATE

    feats = dataset.features
    if OBS_KEYPOINTS not in feats:
        raise VizError(f"{dataset.root} has no observation.keypoints: not a FORGE dataset (forge-build-sim, "
                       "forge-convert-real); for any other dataset use lerobot-dataset-viz")
    cam = dataset.meta.camera_keys[0]
    k = feats[OBS_KEYPOINTS]["shape"][0] // 2
    point_names = [n.removesuffix("_x") for n in _names(feats, OBS_KEYPOINTS, 2 * k)[::2]]
    colours = (COLOURS + [(200, 200, 200)] * k)[:k]
    frames = 0
    loader = torch.utils.data.DataLoader(dataset, batch_size=batch_size, num_workers=0)
    for batch in loader:
        for i in range(len(batch["index"])):
            rr.set_time("frame_index", sequence=int(batch["frame_index"][i]))
            rr.set_time("timestamp", timestamp=float(batch["timestamp"][i]))
            for key in dataset.meta.camera_keys:
                rr.log(key, rr.Image(to_hwc_uint8_numpy(batch[key][i])))
            if ACTION in batch:
                rr.log(ACTION, rr.Scalars(batch[ACTION][i].numpy()))
            if OBS_STATE in batch:
                rr.log("state", rr.Scalars(batch[OBS_STATE][i].numpy()))
            kp = batch[OBS_KEYPOINTS][i].numpy().reshape(k, 2)
            vis = (batch[OBS_KEYPOINTS_VISIBLE][i].numpy() > 0.5 if OBS_KEYPOINTS_VISIBLE in batch
                   else np.ones(k, bool))
            rr.log(f"{cam}/keypoints", rr.Points2D(kp[vis], labels=[n for n, v in zip(point_names, vis, strict=False) if v],
                                                   colors=[c for c, v in zip(colours, vis, strict=False) if v], radii=1.5))
            for j, name in enumerate(point_names):
                rr.log(f"keypoints/{name}/x", rr.Scalars(float(kp[j, 0])))
                rr.log(f"keypoints/{name}/y", rr.Scalars(float(kp[j, 1])))
            if OBS_KEYPOINTS_FUTURE in batch:
                fut = batch[OBS_KEYPOINTS_FUTURE][i].numpy().reshape(-1, k, 2)
                pad = (batch[KEYPOINTS_FUTURE_IS_PAD][i].numpy().astype(bool) if KEYPOINTS_FUTURE_IS_PAD in batch
                       else np.zeros(len(fut), bool))
                tracks = [np.concatenate([kp[j : j + 1], fut[~pad, j]]) for j in range(k)]
                rr.log(f"{cam}/future", rr.LineStrips2D(tracks, colors=colours, radii=0.5,
                                                        labels=[f"{n} t..t+{len(fut)}" for n in point_names]))
            if OBS_ENV_STATE in batch:
                env_state = batch[OBS_ENV_STATE][i].numpy().reshape(-1, 2)[:2]
                rr.log(f"{cam}/initial", rr.Points2D(env_state, labels=["hit (t=0)", "target (t=0)"],
                                                     colors=colours[:2], radii=3.0))
            frames += 1
    return frames


def blueprint(dataset):
    """LeRobot's blueprint (cameras, state and action with their names) plus the keypoint series."""
    import rerun.blueprint as rrb
    from lerobot.scripts.lerobot_dataset_viz import build_blueprint_from_dataset

    base = build_blueprint_from_dataset(dataset)
    grid = base.root_container
    return rrb.Blueprint(rrb.Grid(*grid.contents, rrb.TimeSeriesView(origin="keypoints", name="keypoints")))


def visualize(repo_id: str, root: Path, episode_index: int, save: bool, output_dir: Path | None,
              spawn: bool = True) -> Path | None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
    from lerobot.utils.import_utils import require_package

    require_package("rerun-sdk", extra="viz", import_name="rerun")
    import rerun as rr

    if not (Path(root) / "meta" / "info.json").exists():
        raise VizError(f"--root {root} is not a LeRobotDataset (no meta/info.json); pass a forge-build-sim --root")
    meta = LeRobotDatasetMetadata(repo_id, root=root)
    if not 0 <= episode_index < meta.total_episodes:
        raise VizError(f"--episode-index {episode_index}: {root} has episodes 0..{meta.total_episodes - 1}")
    dataset = LeRobotDataset(repo_id, root=root, episodes=[episode_index])
    rec = f"{repo_id}/episode_{episode_index}"
    path = None
    if save:
        output_dir = Path(output_dir)
        output_dir.mkdir(parents=True, exist_ok=True)
        path = output_dir / f"{repo_id.replace('/', '_')}_episode_{episode_index}.rrd"  # LeRobot's name
        tmp = path.with_name(path.name + ".tmp")
        rr.init(rec, spawn=False, default_blueprint=blueprint(dataset))
        rr.save(tmp, default_blueprint=blueprint(dataset))
        log_episode(dataset, episode_index)
        rr.disconnect()
        tmp.replace(path)  # a killed run leaves no half-written .rrd under the final name
    else:
        rr.init(rec, spawn=spawn, default_blueprint=blueprint(dataset))
        log_episode(dataset, episode_index)
    return path


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="forge-dataset-viz", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--repo-id", required=True, help="the dataset's USER/NAME")
    p.add_argument("--root", type=Path, required=True, help="the dataset folder")
    p.add_argument("--episode-index", type=int, default=0)
    p.add_argument("--save", action="store_true", help="write an .rrd to --output-dir instead of opening the viewer")
    p.add_argument("--output-dir", type=Path, default=None)
    p.add_argument("--verbose", action="store_true", help="the libraries' own logs too")
    args = p.parse_args(argv)
    if args.save and args.output_dir is None:
        p.error("--save needs --output-dir (where the .rrd goes)")
    from forge_datasets.quiet import quiet

    quiet(args.verbose)
    try:
        path = visualize(args.repo_id, args.root, args.episode_index, args.save, args.output_dir)
    except VizError as e:
        sys.exit(f"forge-dataset-viz: error: {e}")
    if path is not None:
        print(f"wrote {path} (open it with: rerun {path})")


if __name__ == "__main__":
    main()
