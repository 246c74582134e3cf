"""Hitting points along the tool boundary, each with its own strike pitch (FORGE Sec. 4.1: "we ...
sample the tool-specific hitting point along the tool boundary").

A rigid tool held between the fingers can be tilted about the finger axis (its pitch) but not rolled
in the grasp, so the strikes it can make live in its x-z plane: a point p can strike the cube downward
first exactly when some pitch makes p the lowest point of the tool. Those points are the boundary of
the convex hull of the tool's x-z profile, where that boundary lies on the tool's surface (a hull
edge bridging a concavity is air). For a point inside a hull edge the pitch puts that face flat
down; at a hull corner any pitch between its two faces' pitches does.

`boundary_table(spec)` discretises that set finely (1 mm along the faces, 3 degrees around the
corners) into rows of (x, z, pitch, weight) in the tool frame, keeping only strikes the robot can
make: |pitch| <= `MAX_PITCH_DEG` and the point at least `FINGER_CLEARANCE` below the grasp centre
(so the finger pads, 1.25 cm tall below it, stay above the cube). A reset samples one row from the
seed with probability proportional to its weight: arc length on the faces, and at a corner the
length of a 5 mm rounding arc, so corners and faces share the draw as on a rounded tool.
"""

from __future__ import annotations

import numpy as np

from .tools import ToolSpec

MAX_PITCH_DEG = 60.0  # steepest strike tilt about the finger axis (steeper strikes leave the wrist's reach in setting 3)
FINGER_CLEARANCE = 0.03  # m, hitting point below the grasp centre at the strike pitch
FACE_STEP = 0.001  # m between rows along a face
CORNER_STEP_DEG = 3.0  # degrees between rows around a corner
CORNER_RADIUS = 0.005  # m, the rounding radius that weights the corners in the draw
ON_SURFACE_TOL = 5e-4  # m


def geom_outline(g) -> np.ndarray:
    """The geom's silhouette in the tool's x-z plane, counter-clockwise (N, 2)."""
    if g.type == "box":
        hx, _, hz = g.size
        local = [(-hx, 0, -hz), (hx, 0, -hz), (hx, 0, hz), (-hx, 0, hz)]
    elif g.type == "cylinder":
        r, h = g.size[0], g.size[1]
        local = [(-r, 0, -h), (r, 0, -h), (r, 0, h), (-r, 0, h)]
    else:  # capsule: a rectangle closed by two half circles
        r, h = g.size[0], g.size[1]
        top = [(r * np.cos(a), 0, h + r * np.sin(a)) for a in np.linspace(0, np.pi, 25)]
        bottom = [(r * np.cos(a), 0, -h + r * np.sin(a)) for a in np.linspace(np.pi, 2 * np.pi, 25)]
        local = bottom + top
    return np.array([g.to_tool(p)[[0, 2]] for p in local])


def _convex_hull(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise hull vertices (monotone chain; numpy only, no scipy dependency)."""
    pts = sorted(set(map(tuple, np.round(points, 9))))

    def cross(o, a, b) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    def half(seq):
        out: list = []
        for p in seq:
            while len(out) >= 2 and cross(out[-2], out[-1], p) <= 1e-12:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def _dist_to_outlines(p: np.ndarray, outlines: list[np.ndarray]) -> float:
    best = np.inf
    for poly in outlines:
        a, b = poly, np.roll(poly, -1, axis=0)
        ab = b - a
        t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18), 0, 1)
        best = min(best, float(np.min(np.linalg.norm(a + t[:, None] * ab - p, axis=1))))
    return best


def _pitch_of_normal(n: np.ndarray) -> float:
    """The pitch at which outward normal n = (nx, nz) points straight down. A pitch a lowers the +x end:
    heights become -sin(a) x + cos(a) z, so the lowest point is the support point along (sin a, -cos a)."""
    return float(np.arctan2(n[0], -n[1]))


def _feasible(x: float, z: float, pitch: float) -> bool:
    height = -np.sin(pitch) * x + np.cos(pitch) * z  # of the point, the grasp centre at 0
    return abs(pitch) <= np.deg2rad(MAX_PITCH_DEG) + 1e-9 and height <= -FINGER_CLEARANCE


_TABLES: dict[str, np.ndarray] = {}


def boundary_table(spec: ToolSpec) -> np.ndarray:
    """(N, 4) rows [x, z, pitch, weight] (metres, radians, draw weight) of the tool's strikable boundary."""
    if spec.name not in _TABLES:
        _TABLES[spec.name] = _build_table(spec)
    return _TABLES[spec.name]


def _build_table(spec: ToolSpec) -> np.ndarray:
    outlines = [geom_outline(g) for g in spec.geoms]
    hull = _convex_hull(np.concatenate(outlines))
    rows = []
    n_v = len(hull)
    normals = []
    for i in range(n_v):
        a, b = hull[i], hull[(i + 1) % n_v]
        e = b - a
        normals.append(np.array([e[1], -e[0]]) / np.linalg.norm(e))  # outward for a ccw hull
    for i in range(n_v):
        a, b = hull[i], hull[(i + 1) % n_v]
        length = float(np.linalg.norm(b - a))
        pitch = _pitch_of_normal(normals[i])
        n_steps = max(1, int(np.ceil(length / FACE_STEP)))
        for s in (np.arange(n_steps) + 0.5) / n_steps:  # interior of the face
            p = a + s * (b - a)
            if _dist_to_outlines(p[None], outlines) <= ON_SURFACE_TOL and _feasible(p[0], p[1], pitch):
                rows.append((p[0], p[1], pitch, length / n_steps))
        # the corner at b, between this face's normal and the next one's
        p0, p1 = _pitch_of_normal(normals[i]), _pitch_of_normal(normals[(i + 1) % n_v])
        turn = (p1 - p0 + np.pi) % (2 * np.pi) - np.pi  # ccw turn of the normal, in (0, pi)
        n_c = max(1, int(np.ceil(np.rad2deg(abs(turn)) / CORNER_STEP_DEG)))
        for s in (np.arange(n_c) + 0.5) / n_c:
            pitch_c = (p0 + s * turn + np.pi) % (2 * np.pi) - np.pi
            if _feasible(b[0], b[1], pitch_c):
                rows.append((b[0], b[1], pitch_c, CORNER_RADIUS * abs(turn) / n_c))
    if not rows:
        raise ValueError(f"{spec.name}: no point of the tool's boundary can strike downward within "
                         f"{MAX_PITCH_DEG} degrees of pitch")
    return np.array(rows)


def sample_hit(spec: ToolSpec, rng: np.random.Generator) -> int:
    """Index of a row of `boundary_table(spec)`, drawn with the rows' weights."""
    w = boundary_table(spec)[:, 3]
    return int(rng.choice(len(w), p=w / w.sum()))


def hit_point_local(spec: ToolSpec, index: int) -> np.ndarray:
    """The row's point in the tool frame (3,), metres (on the tool's x-z mid-plane)."""
    x, z = boundary_table(spec)[index, :2]
    return np.array([x, 0.0, z])


def nearest_hit(spec: ToolSpec, x: float, z: float) -> int:
    """The row of `boundary_table(spec)` nearest to the tool-frame point (x, z), metres, with the
    gentlest strike pitch among a corner's rows (for scripted episodes that need a particular part,
    e.g. a hammer's butt)."""
    t = boundary_table(spec)
    dist = np.hypot(t[:, 0] - x, t[:, 1] - z)
    rows = np.flatnonzero(dist <= dist.min() + 1e-6)
    return int(rows[np.argmin(np.abs(t[rows, 2]))])
