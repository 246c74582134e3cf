"""Affordance images (FORGE Appx. A, "Affordance Images"): one picture per tool of the tool, its grasp
point and its hitting region, the time-invariant condition of the representation ablation (Tab. 2).

The paper annotates 7 photographs by hand. Here each is drawn from the tool's own geometry, the
side view the camera sees when the tool is held level: every geom's silhouette in the tool's x-z
plane (`hitpoints.geom_outline`) in the geom's colour on white, the strikable boundary (the rows of
`hitpoints.boundary_table`, where any episode's hitting point lies) in red and the grasp centre as
a green disc. x right, z up, scaled so the tool fills 90 % of the image.
"""

from __future__ import annotations

import cv2
import numpy as np

from .hitpoints import boundary_table, geom_outline
from .tools import TOOL_SPECS

HIT_RGB = (230, 20, 20)
GRASP_RGB = (20, 170, 40)


def affordance_image(tool: str, size: int = 128) -> np.ndarray:
    """(size, size, 3) uint8 RGB affordance image of `tool`."""
    if tool not in TOOL_SPECS:
        raise ValueError(f"unknown tool {tool!r}; choose from {list(TOOL_SPECS)}")
    spec = TOOL_SPECS[tool]
    outlines = [geom_outline(g) for g in spec.geoms]
    table = boundary_table(spec)
    pts = np.concatenate([*outlines, np.zeros((1, 2))])
    lo, hi = pts.min(0), pts.max(0)
    scale = 0.9 * size / float(max(hi - lo))
    centre = (lo + hi) / 2

    def px(xz: np.ndarray) -> np.ndarray:  # metres (x, z) -> pixels (col, row), z up
        rel = (np.asarray(xz) - centre) * scale
        return np.stack([size / 2 + rel[..., 0], size / 2 - rel[..., 1]], axis=-1)

    img = np.full((size, size, 3), 255, np.uint8)
    shift = 4  # sub-pixel drawing: coordinates in 1/16 px
    for g, poly in zip(spec.geoms, outlines, strict=True):
        colour = tuple(int(255 * c) for c in g.rgba[:3])
        cv2.fillPoly(img, [np.round(px(poly) * 2**shift).astype(np.int32)], colour, cv2.LINE_AA, shift)
    radius = max(1, size // 64)
    for p in px(table[:, :2]):
        cv2.circle(img, tuple(np.round(p * 2**shift).astype(int)), radius * 2**shift, HIT_RGB, -1, cv2.LINE_AA, shift)
    g = px(np.zeros(2))
    cv2.circle(img, tuple(np.round(g * 2**shift).astype(int)), 2 * radius * 2**shift, GRASP_RGB, -1, cv2.LINE_AA, shift)
    return img
