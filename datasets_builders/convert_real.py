"""forge-convert-real: real robot recordings -> a LeRobotDataset with FORGE's keypoints.

    forge-convert-real --input demos.hdf5 --format hdf5 --first-frames frames/      # 1. PNGs to annotate
    forge-convert-real --input demos.hdf5 --format hdf5 --annotations ann.json \\
        --root data/franka_forge --repo-id USER/franka_forge                       # 2. convert

The paper's real-world data (Sec. 4.1, Appx. A.1): per episode, a person marks the hitting point and
the target point in the first frame; the tool is segmented there, 5 tool keypoints are chosen on its
mask by farthest point sampling seeded at the hitting point, and all 7 points are tracked through
the video. The output has the features forge-build-sim writes (observation.keypoints,
keypoints_visible, keypoints_future, keypoints_future_is_pad, action in ToolHit's convention), so
one `forge` policy trains on both.

Two phases, both resumable, as forge-build-sim:
1. track: each episode's keypoints are written atomically to `DIR.build/episodes/<episode>.npz` as
   soon as they are done; a rerun skips those (and redoes an episode whose annotation changed).
2. assemble: the episodes are written by LeRobot's own writer into `DIR.tmp/`, renamed to `DIR` once
   finalized: `DIR` is either absent or a complete dataset.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from .dataset_format import BuildError
from .quiet import quiet
from .real_annotations import annotation_for, load_annotations, write_first_frames
from .real_converter import DEFAULT_MASK, TRACKER_NAMES, RealConverter, dataset_card_kwargs
from .real_io import DEFAULT_STATE_KEYS, FLIPS, FORMATS, ConvertError, open_input, resolve_flip
from .tracking import DEFAULT_TRACKER, MASKS, MIN_MASK_PIXELS, TRACKERS

__all__ = ["DEFAULT_MASK", "MIN_MASK_PIXELS", "TRACKER_NAMES", "RealConverter", "annotation_for", "dataset_card_kwargs",
           "load_annotations", "main", "write_first_frames"]


def _image_size(text: str | None):
    if not text:
        return None
    try:
        parts = [int(x) for x in text.lower().replace("x", ",").split(",")]
    except ValueError:
        raise ConvertError(f"--image-size {text!r}: give N or H,W in pixels") from None
    hw = parts * 2 if len(parts) == 1 else parts
    if len(hw) != 2 or min(hw) < 16:
        raise ConvertError(f"--image-size {text!r}: give N or H,W, each >= 16 pixels")
    return tuple(hw)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="forge-convert-real", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--input", type=Path, required=True, help="HDF5 file, episode folder, or LeRobotDataset root")
    p.add_argument("--format", choices=FORMATS, required=True)
    p.add_argument("--annotations", type=Path, help="JSON or CSV of first-frame hitting / target points")
    p.add_argument("--root", type=Path, help="output dataset folder (must not exist, or be this conversion's)")
    p.add_argument("--repo-id", help="USER/NAME of the output dataset")
    p.add_argument("--camera", default="agentview", help="camera name: <camera>_image (HDF5), <camera>.mp4 (folder), "
                                                         "observation.images.<camera> (LeRobot)")
    p.add_argument("--fps", type=float, help="recording rate, Hz (else from the input's metadata or timestamps)")
    p.add_argument("--first-frames", type=Path, metavar="DIR",
                   help="only write a first-frame PNG per episode with a pixel grid, and an annotation template")
    p.add_argument("--state-keys", default=",".join(DEFAULT_STATE_KEYS),
                   help="fields concatenated into observation.state (HDF5 also finds robot0_<field>)")
    p.add_argument("--action-key", default="actions", help="the actions field")
    p.add_argument("--action-convention", choices=("delta", "absolute"), default="delta",
                   help="delta: already ToolHit's [dpos/0.05 m, drot/0.5 rad, gripper +-1]; absolute: rows "
                        "[x, y, z, quaternion (--quat-order), gripper 0..1] converted with the measured eef_pos / "
                        "eef_quat (docs/real_data.md)")
    p.add_argument("--quat-order", choices=("auto", "wxyz", "xyzw"), default="auto",
                   help="order of eef_quat and absolute targets; auto: xyzw for hdf5 (robosuite), else wxyz")
    p.add_argument("--pos-scale", type=float, default=0.05, help="absolute -> delta: metres per unit action")
    p.add_argument("--rot-scale", type=float, default=0.5, help="absolute -> delta: radians per unit action")
    p.add_argument("--image-size", help="resize the output video to N (square) or H,W pixels; keypoints follow")
    p.add_argument("--mask", choices=(*MASKS, "sam2"), default=DEFAULT_MASK,
                   help="tool mask of the first frame: grabcut from the clicks; motion: what moves rigidly with the "
                        "hitting point through the video, seeding GrabCut; auto: grabcut unless most of its mask never "
                        "moves, then motion; sam2 (optional model)")
    p.add_argument("--sam2-checkpoint", help="--mask sam2: local checkpoint file")
    p.add_argument("--sam2-config", help="--mask sam2: model config name, e.g. configs/sam2.1/sam2.1_hiera_s.yaml")
    p.add_argument("--tracker", choices=(*TRACKERS, "cotracker"), default=DEFAULT_TRACKER,
                   help="lk: OpenCV Lucas-Kanade with forward-backward and rigid-motion checks; local: every tool "
                        "keypoint carried by the grid points around it that moved (docs/real_data.md); cotracker: CoTracker3 (CC BY-NC 4.0, non-commercial)")
    p.add_argument("--cotracker-hub", help="--tracker cotracker: local clone of facebookresearch/co-tracker")
    p.add_argument("--robot-type", default="panda", help="the dataset's robot_type; 'panda' (the Franka Emika Panda) "
                                                        "as forge-build-sim, so the two merge")
    p.add_argument("--push-to-hub", action="store_true", help="upload the finished dataset with a dataset card")
    p.add_argument("--private", action="store_true", help="with --push-to-hub: a private repository")
    p.add_argument("--flip-vertical", default="auto", choices=list(FLIPS),
                   help="turn the frames upright: auto = yes for robosuite HDF5 (env_args type 1, images stored "
                        "bottom row first), no otherwise")
    p.add_argument("--verbose", action="store_true", help="the libraries' own logs too (SVT-AV1, torchcodec, datasets)")
    args = p.parse_args(argv)
    quiet(args.verbose)
    try:
        flip = resolve_flip(args.flip_vertical, args.format, args.input)
        if flip and args.flip_vertical == "auto":
            print("robosuite recording (env_args type 1, OpenGL image convention): frames turned upright "
                  "(--flip-vertical no keeps them as stored)")
        n, episodes = open_input(args.format, args.input, args.camera, args.fps, flip_vertical=flip)
        if args.first_frames:
            written, kept, added = write_first_frames(episodes, args.first_frames)
            note = f" (its {kept} existing entries kept as they were, {added} new added blank)" if kept else ""
            print(f"wrote {len(written)} first-frame PNGs and annotations_template.json{note} to {args.first_frames}")
            return
        for flag in ("annotations", "root", "repo_id"):
            if getattr(args, flag) is None:
                raise ConvertError(f"--{flag.replace('_', '-')} is required (or --first-frames DIR to make the PNGs)")
        if "/" not in args.repo_id:
            raise ConvertError(f"--repo-id {args.repo_id!r}: use the form USER/NAME")
        if args.mask == "sam2" and not (args.sam2_checkpoint and args.sam2_config):
            raise ConvertError("--mask sam2 needs --sam2-checkpoint FILE and --sam2-config NAME (no downloads)")
        if args.tracker == "cotracker" and not args.cotracker_hub:
            raise ConvertError("--tracker cotracker needs --cotracker-hub DIR (a local co-tracker clone)")
        conv = RealConverter(args.input, args.format, args.annotations, args.root, args.repo_id, args.camera, args.fps,
                             [k for k in args.state_keys.split(",") if k], args.action_key, args.action_convention,
                             args.pos_scale, args.rot_scale, _image_size(args.image_size), args.mask, args.tracker,
                             args.sam2_checkpoint, args.sam2_config, args.cotracker_hub, args.robot_type,
                             args.quat_order, flip_vertical=flip)
        start = time.perf_counter()
        if conv.check_outputs():
            print(f"{conv.root} is already complete")
        else:
            conv.track(episodes)
            conv.assemble(episodes)
            print(f"converted {n} episodes in {time.perf_counter() - start:.0f} s")
        if args.push_to_hub:
            conv.push_to_hub(private=args.private)
        print(f"dataset: {conv.root} (LeRobotDataset('{conv.repo_id}', root='{conv.root}'))")
    except BuildError as e:  # ConvertError, and the resume checks shared with forge-build-sim
        print(f"forge-convert-real: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
