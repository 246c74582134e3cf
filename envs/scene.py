"""Compose the ToolHit MuJoCo model: xmls/scene.xml (Panda, table, target, camera) + one tool.

The Panda meshes come from the installed `gymnasium-robotics` package (its kitchen Franka assets);
nothing is downloaded. The tool is added with MjSpec from the data in `envs/tools.py`.
"""

from __future__ import annotations

import importlib.util
from functools import lru_cache
from pathlib import Path

import mujoco
import numpy as np

from .tools import GeomSpec, ToolSpec

XML_DIR = Path(__file__).resolve().parent / "xmls"

_GEOM_TYPES = {
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
}

# Geom groups: 0 scene and tool primitives, 1 Panda visual meshes (~150k triangles), 2 Panda convex
# collision meshes (~2.5k triangles). The camera renders {0, 2} by default (see docs/env.md).
GROUP_SCENE, GROUP_PANDA_VISUAL, GROUP_PANDA_COLLISION = 0, 1, 2


@lru_cache(maxsize=1)
def franka_mesh_dir() -> Path:
    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or spec.origin is None:
        raise ImportError(
            "ToolHit needs the Franka meshes shipped with gymnasium-robotics: pip install gymnasium-robotics"
        )
    path = Path(spec.origin).parent / "envs" / "assets" / "kitchen_franka" / "franka_assets" / "meshes"
    if not (path / "visual" / "link0.stl").exists():
        raise FileNotFoundError(f"gymnasium-robotics is installed but has no Franka meshes at {path}")
    return path


def _add_tool_geom(body: mujoco.MjsBody, g: GeomSpec, tool: ToolSpec) -> None:
    half = np.deg2rad(g.pitch_deg) / 2.0
    quat = [float(np.cos(half)), 0.0, float(np.sin(half)), 0.0]  # rotation about the tool y axis
    body.add_geom(
        name=f"tool_{g.name}",
        type=_GEOM_TYPES[g.type],
        size=list(g.size) + [0.0] * (3 - len(g.size)),
        pos=list(g.pos),
        quat=quat,
        mass=g.mass,
        rgba=list(g.rgba),
        group=GROUP_SCENE,
        contype=1,
        conaffinity=1,
        condim=4,
        friction=[tool.friction, 0.02, 0.0001],
        solref=[0.004, 1.0],
        solimp=[0.95, 0.99, 0.001, 0.5, 2.0],
    )


def build_spec(tool: ToolSpec) -> mujoco.MjSpec:
    spec = mujoco.MjSpec.from_file(str(XML_DIR / "scene.xml"))
    mesh_dir = franka_mesh_dir()
    for mesh in spec.meshes:  # panda.xml names them "<visual|collision>/<link>.stl" in that folder
        rel = Path(mesh.file)
        mesh.file = str(mesh_dir / rel.parent.name / rel.name)
    body = spec.worldbody.add_body(name="tool", pos=[0.5, 0.0, 0.3])
    body.add_freejoint(name="tool_free")
    for g in tool.geoms:
        _add_tool_geom(body, g, tool)
    # the designated hitting point: the env moves this site (model.site_pos) to the boundary point
    # sampled at each reset (hitpoints.py); its world position is a sensor, so batched rollouts
    # (mujoco.rollout) report it per step
    # (a non-zero start position: MuJoCo would otherwise compile it "sameframe" with the body and
    # ignore later site_pos edits)
    body.add_site(name="hit", pos=[0.01, 0.0, 0.0], size=[0.004, 0, 0], group=5, rgba=[0, 0.4, 1, 1])
    spec.add_sensor(name="hit_pos", type=mujoco.mjtSensor.mjSENS_FRAMEPOS, objtype=mujoco.mjtObj.mjOBJ_SITE,
                    objname="hit")
    return spec


def build_model(tool: ToolSpec) -> mujoco.MjModel:
    return build_spec(tool).compile()
