"""How ToolHit scores a strike (FORGE Sec. 4.1: "A rollout is considered successful only if the robot
strikes the target cube using the designated hitting point").

Every 5 physics steps (10 ms) the env hands the judge the contacts of that instant. Tool-cube
contacts within `success_radius` of the designated hitting point, measured in the tool's x-z plane
(the plane of the strike; the hitting point stands for the tool's profile point across its
thickness, so a flat face wider than the cube still strikes with its designated part), are the
designated part's; any other tool-cube contact is another part's.

rule "strict" (the default, the paper's scoring):
    success       a designated-part contact on the cube's top face while the hitting point is over that
                  face (within `over_cube_margin` of its edges), moves down at >= `strike_speed`, and
                  the tool is held (both finger pads touch it at that instant);
    wrong part    the tool touches the cube and no contact is the designated part's: the episode ends
                  as a failure (`info["wrong_part_contact"]`). A strike by the designated part that
                  also presses a neighbouring part of a flat face onto the cube is the designated strike.
    A tool that was dropped and falls onto the cube is not held: never a success.
rule "any_contact" (looser, not the paper's; for debugging planners): success as above without the
    hold condition; other-part contacts are reported but do not end the episode.
"""

from __future__ import annotations

import numpy as np

RULES = ("strict", "any_contact")


class StrikeJudge:
    def __init__(self, is_tool_geom: np.ndarray, pad_geoms: np.ndarray, target_geom: int, cfg: dict,
                 rule: str = "strict"):
        if rule not in RULES:
            raise ValueError(f"unknown success_rule {rule!r}: choose one of {', '.join(RULES)}")
        self.rule = rule
        self.is_tool = is_tool_geom
        self.pads = np.asarray(pad_geoms)
        self.target = int(target_geom)
        self.radius = cfg["success_radius"]
        self.top_z = 2 * cfg["target_half_size"] - cfg["top_face_tolerance"]
        self.over = cfg["target_half_size"] + cfg["over_cube_margin"]
        self.speed = cfg["strike_speed"]

    @property
    def wrong_part_ends_episode(self) -> bool:
        return self.rule == "strict"

    def pads_touching(self, data) -> int:
        """How many finger pads (0, 1, 2) touch the tool."""
        if data.ncon == 0:
            return 0
        g = data.contact.geom[: data.ncon]
        tool = self.is_tool[g]
        return sum(bool(((g[:, 0] == p) & tool[:, 1] | (g[:, 1] == p) & tool[:, 0]).any()) for p in self.pads)

    def held(self, data) -> bool:
        """Both finger pads touch the tool."""
        return self.pads_touching(data) == len(self.pads)

    def __call__(self, data, hit_pos: np.ndarray, down_speed: float, tool_rot: np.ndarray,
                 cube_xy: np.ndarray) -> tuple[bool, bool]:
        """(valid strike, contact by another part of the tool only) at this instant. `tool_rot` (3, 3):
        the tool body's world rotation; `cube_xy`: the cube's centre."""
        if data.ncon == 0:
            return False, False
        g = data.contact.geom[: data.ncon]
        tool = self.is_tool[g]
        idx = np.flatnonzero((tool[:, 0] & (g[:, 1] == self.target)) | (tool[:, 1] & (g[:, 0] == self.target)))
        if len(idx) == 0:
            return False, False
        pos = data.contact.pos[idx]
        rel = (pos - hit_pos) @ tool_rot  # tool frame
        near = np.hypot(rel[:, 0], rel[:, 2]) <= self.radius
        top = pos[:, 2] >= self.top_z  # a downward strike lands on the top face, not on a side
        over = bool(np.all(np.abs(hit_pos[:2] - cube_xy) <= self.over))
        strike = bool((near & top).any() and over and down_speed >= self.speed)
        if self.rule == "any_contact":
            return strike, bool((~near).any())
        if not near.any():
            return False, True
        return strike and self.held(data), False
