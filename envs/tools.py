"""The seven FORGE tools as data: primitive geoms, masses and grasp region.

Tool frame (metres): origin at the grasp centre (the point midway between the finger pads), x along
the tool's long axis away from the hand, y across the grip (the finger closing axis), z "up" in the
held pose of setting 1. `envs/scene.py` turns these specs into MuJoCo bodies with MjSpec.

Shapes, sizes and masses follow the real objects of the paper's benchmark (Sec. 4.1, Fig. 3): a claw
hammer, a T-shaped object, a (hand) pickaxe, a YCB-style mustard bottle, a kitchen scoop, a shoe
and a hardback book. Masses are those of light real objects the Panda can swing (<= 0.5 kg).
Hitting points are not listed here: every reset samples one along the tool's boundary from the
geoms (`hitpoints.py`), so they follow any edit of a size.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# the tool names, their words in the task string and task_description are lerobot_forge.spec's (re-exported)
from lerobot_forge.spec import TOOL_DESCRIPTIONS, TOOLS, task_description  # noqa: F401


@dataclass(frozen=True)
class GeomSpec:
    name: str
    type: str  # "box" | "capsule" | "cylinder" (capsule/cylinder axis = the geom's local z)
    size: tuple[float, ...]  # MuJoCo half-sizes, metres
    pos: tuple[float, float, float]  # centre in the tool frame, metres
    pitch_deg: float = 0.0  # rotation about the tool y axis, degrees
    mass: float = 0.0  # kg
    rgba: tuple[float, float, float, float] = (0.6, 0.6, 0.6, 1.0)

    def rotation(self) -> np.ndarray:
        a = np.deg2rad(self.pitch_deg)
        c, s = np.cos(a), np.sin(a)
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])

    def to_tool(self, local: tuple[float, float, float]) -> np.ndarray:
        """A point given in this geom's local frame, expressed in the tool frame."""
        return np.asarray(self.pos) + self.rotation() @ np.asarray(local, dtype=float)

    def surface_samples(self, n: int = 6) -> np.ndarray:
        """Points on the geom's surface (corners/edges and a grid), in the tool frame: (N, 3)."""
        if self.type == "box":
            hx, hy, hz = self.size
            g = np.linspace(-1.0, 1.0, n)
            pts = [(x * hx, y * hy, z * hz) for x in g for y in (-1, 1) for z in g]
            pts += [(x * hx, y * hy, z * hz) for x in (-1, 1) for y in g for z in g]
        else:
            r, h = self.size[0], self.size[1]
            ang = np.linspace(0.0, 2 * np.pi, 4 * n, endpoint=False)
            zs = np.linspace(-h, h, n)
            pts = [(r * np.cos(a), r * np.sin(a), z) for a in ang for z in zs]
            if self.type == "capsule":
                pts += [(0.0, 0.0, h + r), (0.0, 0.0, -h - r)]
        return np.array([self.to_tool(p) for p in pts])


@dataclass(frozen=True)
class ToolSpec:
    name: str
    description: str  # the tool's words in the task string: lerobot_forge.spec.TOOL_DESCRIPTIONS[name]
    geoms: tuple[GeomSpec, ...]
    grasp_geom: str  # the geom squeezed by the fingers (its y half-size is the half grip width)
    friction: float = 1.2
    extra: dict = field(default_factory=dict)

    @property
    def mass(self) -> float:
        return float(sum(g.mass for g in self.geoms))

    def geom(self, name: str) -> GeomSpec:
        for g in self.geoms:
            if g.name == name:
                return g
        raise KeyError(f"tool {self.name!r} has no geom {name!r}")

    @property
    def grip_half_width(self) -> float:
        """Half the grasp region's width across the fingers, metres."""
        g = self.geom(self.grasp_geom)
        # a box's y half-size; a capsule's or cylinder's radius (their axis lies in the x-z plane)
        return float(g.size[1] if g.type == "box" else g.size[0])

    def surface_samples(self) -> np.ndarray:
        return np.concatenate([g.surface_samples() for g in self.geoms])


WOOD = (0.62, 0.45, 0.25, 1.0)
STEEL = (0.55, 0.57, 0.62, 1.0)
RUBBER = (0.12, 0.12, 0.14, 1.0)


def _spec(name, geoms, grasp, **kw) -> ToolSpec:
    return ToolSpec(name, TOOL_DESCRIPTIONS[name], tuple(geoms), grasp, **kw)


TOOL_SPECS: dict[str, ToolSpec] = {
    # 33 cm claw hammer, 0.45 kg, steel head perpendicular to a wooden handle; striking face down.
    "hammer": _spec(
        "hammer",
        [
            GeomSpec("handle", "box", (0.145, 0.013, 0.016), (0.095, 0.0, 0.0), mass=0.14, rgba=WOOD),
            GeomSpec("head", "box", (0.016, 0.014, 0.045), (0.255, 0.0, -0.01), mass=0.22, rgba=STEEL),
            GeomSpec("face", "cylinder", (0.016, 0.012), (0.255, 0.0, -0.067), mass=0.06, rgba=STEEL),
            GeomSpec("claw", "box", (0.01, 0.011, 0.028), (0.242, 0.0, 0.06), pitch_deg=-25, mass=0.03, rgba=STEEL),
        ],
        "handle",
    ),
    # T-shaped object (the paper's "tobject"): a 20 cm stem ending in a 16 cm crossbar, 0.2 kg.
    "tobject": _spec(
        "tobject",
        [
            GeomSpec("stem", "box", (0.1, 0.012, 0.012), (0.06, 0.0, 0.0), mass=0.08, rgba=(0.2, 0.45, 0.8, 1)),
            GeomSpec("bar", "box", (0.012, 0.012, 0.08), (0.172, 0.0, 0.0), mass=0.12, rgba=(0.2, 0.45, 0.8, 1)),
        ],
        "stem",
    ),
    # Hand pickaxe, 0.5 kg: 32 cm handle, curved steel head with a pick (down) and an adze (up).
    "pickaxe": _spec(
        "pickaxe",
        [
            GeomSpec("handle", "box", (0.16, 0.013, 0.016), (0.11, 0.0, 0.0), mass=0.2, rgba=WOOD),
            GeomSpec("pick", "box", (0.011, 0.011, 0.075), (0.272, 0.0, -0.062), pitch_deg=20, mass=0.15, rgba=STEEL),
            GeomSpec("adze", "box", (0.011, 0.013, 0.06), (0.272, 0.0, 0.055), pitch_deg=-20, mass=0.15, rgba=STEEL),
        ],
        "handle",
    ),
    # Mustard bottle (YCB 006, 19 x 9.5 x 6 cm) held across its 6 cm depth near its base, 0.4 kg.
    "mustard": _spec(
        "mustard",
        [
            GeomSpec("body", "box", (0.075, 0.03, 0.045), (0.045, 0.0, 0.0), mass=0.36, rgba=(0.95, 0.8, 0.1, 1)),
            GeomSpec("shoulder", "box", (0.012, 0.022, 0.03), (0.132, 0.0, 0.008), mass=0.02, rgba=(0.95, 0.8, 0.1, 1)),
            GeomSpec("cap", "capsule", (0.011, 0.012), (0.16, 0.0, 0.02), pitch_deg=90, mass=0.02, rgba=(0.9, 0.1, 0.1, 1)),
        ],
        "body",
    ),
    # Kitchen scoop, 0.1 kg: 16 cm handle and a 10 x 6 cm bowl.
    "scoop": _spec(
        "scoop",
        [
            GeomSpec("handle", "capsule", (0.011, 0.075), (0.035, 0.0, 0.0), pitch_deg=90, mass=0.04, rgba=(0.2, 0.6, 0.3, 1)),
            GeomSpec("bowl", "box", (0.05, 0.03, 0.012), (0.16, 0.0, -0.018), mass=0.05, rgba=STEEL),
            GeomSpec("lip", "box", (0.004, 0.03, 0.02), (0.214, 0.0, -0.01), mass=0.01, rgba=STEEL),
        ],
        "handle",
    ),
    # Shoe (EU 42-ish, 27 cm sole), 0.35 kg, held by the heel counter.
    "shoe": _spec(
        "shoe",
        [
            GeomSpec("collar", "box", (0.018, 0.02, 0.03), (0.0, 0.0, -0.01), mass=0.04, rgba=(0.25, 0.2, 0.45, 1)),
            GeomSpec("upper", "box", (0.1, 0.042, 0.03), (0.125, 0.0, -0.035), mass=0.15, rgba=(0.25, 0.2, 0.45, 1)),
            GeomSpec("sole", "box", (0.135, 0.046, 0.012), (0.105, 0.0, -0.077), mass=0.16, rgba=RUBBER),
        ],
        "collar",
    ),
    # Hardback book, 23 x 16 x 3 cm, 0.4 kg, held by a corner of its top edge.
    "book": _spec(
        "book",
        [
            GeomSpec("block", "box", (0.08, 0.015, 0.115), (0.06, 0.0, -0.09), mass=0.4, rgba=(0.7, 0.15, 0.2, 1)),
        ],
        "block",
    ),
}

assert tuple(TOOL_SPECS) == TOOLS, "a tool of lerobot_forge.spec.TOOLS without a spec here, or the other way"
