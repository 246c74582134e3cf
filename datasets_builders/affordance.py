"""ToolHit's 7 affordance images, as the folder `--policy.variant=fm_affordance` reads.

    python -m forge_datasets.affordance --out outputs/affordance [--size 128]

Writes one PNG per tool (gym_toolhit.affordance: the tool's side view, hitting region red, grasp
green) and `index.json`, {task string: file}: the policy finds each sample's image by the task
string the datasets and ToolHit's env carry ("Strike the red target cube with the marked hitting
point of the <tool>.").
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import imageio.v3 as iio

from gym_toolhit.affordance import affordance_image
from lerobot_forge.spec import TOOLS, task_description

task_string = task_description  # ToolHit's task string for a tool (the env's and the datasets')


def write_affordance_dir(out: Path, size: int = 128, tools=TOOLS) -> Path:
    """Render the images into `out` (atomically: `out` is absent or complete); returns `out`."""
    out = Path(out)
    tmp = out.with_name(out.name + ".tmp")
    tmp.mkdir(parents=True, exist_ok=True)
    index = {}
    for tool in tools:
        iio.imwrite(tmp / f"{tool}.png", affordance_image(tool, size))
        index[task_string(tool)] = f"{tool}.png"
    (tmp / "index.json").write_text(json.dumps(index, indent=1))
    if out.exists():
        import shutil

        shutil.rmtree(out)
    os.replace(tmp, out)
    return out


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--size", type=int, default=128, help="image side, pixels")
    args = p.parse_args(argv)
    if not 16 <= args.size <= 1024:
        raise SystemExit(f"error: --size {args.size}: choose 16..1024 pixels")
    print(f"wrote {write_affordance_dir(args.out, args.size)}")


if __name__ == "__main__":
    main()
