"""The real-robot path runs without the simulator: with `mujoco` and `gym_toolhit` unimportable, the policy
(`lerobot_forge`), the plugin's discovery module, the converter (`forge-convert-real`) and the per-frame
keypoint step a robot runs (`forge_datasets.tracking.online`) import, and a tiny recording converts.

The recording is synthetic (a textured tool sliding over a smooth table past a textured target, written
as an episode folder: PNG frames + data.npz), so this test itself needs no MuJoCo either. Everything runs
in a fresh interpreter, where `sys.modules[name] = None` makes any `import name` raise ImportError."""

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

SIZE, T, FPS = 64, 12, 20
BLOCKED = ("mujoco", "gym_toolhit")


def write_recording(root: Path) -> tuple[Path, Path]:
    """Two episodes in forge-convert-real's folder format and their first-frame annotations."""
    inp = root / "episodes"
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:SIZE, 0:SIZE]
    table = (110 + 50 * np.sin(xx / 11.0) * np.cos(yy / 13.0)).astype(np.uint8)
    table[44:52, 44:52] = cv2.resize(rng.integers(0, 256, (4, 4), dtype=np.uint8), (8, 8), interpolation=cv2.INTER_NEAREST)
    target = [48.0, 48.0]
    annotations = {}
    for i, name in enumerate(["ep0", "ep1"]):
        tool = cv2.resize(rng.integers(0, 256, (4, 8), dtype=np.uint8), (16, 8), interpolation=cv2.INTER_NEAREST)
        x0, y0 = 6 + 4 * i, 10
        cam = inp / name / "agentview"
        cam.mkdir(parents=True)
        for t in range(T):
            f = table.copy()
            x = x0 + 2 * t
            f[y0 : y0 + 8, x : x + 16] = tool
            cv2.imwrite(str(cam / f"{t:04d}.png"), np.repeat(f[..., None], 3, axis=2))
        q = np.tile([1.0, 0.0, 0.0, 0.0], (T, 1))
        np.savez(inp / name / "data.npz", joint_pos=rng.normal(size=(T, 7)), joint_vel=rng.normal(size=(T, 7)),
                 eef_pos=rng.normal(size=(T, 3)), eef_quat=q, gripper_qpos=np.full((T, 2), 0.02),
                 actions=np.clip(rng.normal(scale=0.3, size=(T, 7)), -1, 1), timestamp=np.arange(T) / FPS)
        annotations[name] = {"hit_point": [x0 + 0.5, y0 + 7.5], "target_point": target, "tool": "hammer", "pattern": 1}
    (inp / "info.json").write_text(json.dumps({"fps": FPS}))
    ann = root / "annotations.json"
    ann.write_text(json.dumps({"episodes": annotations}))
    return inp, ann


SCRIPT = """
import sys
for name in {blocked!r}:
    sys.modules[name] = None  # `import name` raises ImportError from here on
import json
from pathlib import Path

import numpy as np

import lerobot_forge
import lerobot_forge.modeling_forge
import lerobot_policy_forge
import forge_datasets.convert_real
import forge_datasets.tracking.online
from lerobot.processor.pipeline import ProcessorStepRegistry

assert lerobot_forge.ForgeConfig is lerobot_policy_forge.ForgeConfig
assert lerobot_policy_forge.ToolHitEnvConfig is None  # no simulator: no env, the policy still registers
step_cls = forge_datasets.tracking.online.ForgeOnlineKeypointsStep
assert ProcessorStepRegistry.get("forge_online_keypoints") is step_cls

inp, ann, root = (Path(p) for p in sys.argv[1:4])
forge_datasets.convert_real.main(["--input", str(inp), "--format", "folder", "--annotations", str(ann),
                                  "--root", str(root), "--repo-id", "local/no_sim"])

# the per-frame step a robot runs, on the first episode's frames
import cv2
frames = [cv2.imread(str(p))[..., ::-1] for p in sorted((inp / "ep0" / "agentview").glob("*.png"))]
a = json.loads(ann.read_text())["episodes"]["ep0"]
step = step_cls(camera="front", hit_px=a["hit_point"], target_px=a["target_point"])
for f in frames:
    obs = step.observation({{"front": f}})
assert obs["observation.keypoints"].shape == (14,) and np.all(np.isfinite(obs["observation.keypoints"]))
bad = sorted(m for m in sys.modules if m.split(".")[0] in {blocked!r} and sys.modules[m] is not None)
assert not bad, bad
print("no-sim ok")
"""


def test_the_real_robot_path_imports_and_converts_without_the_simulator(tmp_path):
    inp, ann = write_recording(tmp_path)
    root = tmp_path / "out"
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run([sys.executable, "-c", SCRIPT.format(blocked=BLOCKED), str(inp), str(ann), str(root)],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0 and "no-sim ok" in proc.stdout, proc.stderr[-4000:]
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["total_episodes"] == 2 and info["total_frames"] == 2 * T
    f = info["features"]
    assert f["observation.keypoints"]["shape"] == [14] and f["observation.keypoints_visible"]["shape"] == [7]
    assert f["observation.keypoints_future"]["shape"] == [8 * 14] and f["keypoints_future_is_pad"]["shape"] == [8]
    assert f["observation.environment_state"]["shape"] == [4] and f["observation.state"]["shape"] == [23]
    assert f["observation.images.agentview"]["shape"] == [SIZE, SIZE, 3]
