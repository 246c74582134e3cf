"""The strike judge on real MuJoCo contacts of hand-placed geoms: a strike counts only when the designated
part's contact is on the cube's top face, not when the designated part grazes a side while another part
lands on top (that one is the designated strike's neighbour only within `success_radius`)."""

import mujoco
import numpy as np
import pytest

from gym_toolhit.config import default_config
from gym_toolhit.scoring import StrikeJudge

CFG = default_config()
H = CFG["target_half_size"]  # the cube spans [-H, H] in x and y, [0, 2H] in z
EPS = 1e-4  # overlap that makes MuJoCo report a contact


def scene(parts: dict[str, tuple[float, float, float, float]], pads_over: str) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """A static cube, a free tool of box `parts` {name: (x, z, half_x, half_z)}, and two finger pads resting
    on part `pads_over`."""
    boxes = "".join(f'<geom name="{n}" type="box" pos="{x} 0 {z}" size="{hx} 0.01 {hz}"/>'
                    for n, (x, z, hx, hz) in parts.items())
    px, pz, phx, phz = parts[pads_over]
    top = pz + phz + 0.005 - EPS
    pads = "".join(f'<geom name="pad{i}" type="box" pos="{px + s * phx / 2} 0 {top}" size="0.003 0.005 0.005"/>'
                   for i, s in enumerate((-1, 1)))
    xml = f"""<mujoco><worldbody>
      <body name="cube"><geom name="cube" type="box" pos="0 0 {H}" size="{H} {H} {H}"/></body>
      <body name="tool"><freejoint/>{boxes}</body>
      <body name="hand"><freejoint/>{pads}</body>
    </worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    return m, d


def judge(m, d, parts, rule):
    gid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)  # noqa: E731
    is_tool = np.zeros(m.ngeom, bool)
    is_tool[[gid(n) for n in parts]] = True
    return StrikeJudge(is_tool, np.array([gid("pad0"), gid("pad1")]), gid("cube"), CFG, rule)


def strike(parts, pads_over, hit_xz, rule):
    m, d = scene(parts, pads_over)
    hit = np.array([hit_xz[0], 0.0, hit_xz[1]])
    return judge(m, d, parts, rule)(d, hit, down_speed=0.2, tool_rot=np.eye(3), cube_xy=np.zeros(2))


@pytest.mark.parametrize("rule", ["strict", "any_contact"])
def test_the_designated_part_on_the_top_face_strikes(rule):
    parts = {"head": (-0.01, 2 * H + 0.005 - EPS, 0.01, 0.005)}
    assert strike(parts, "head", (-0.01, 2 * H), rule) == (True, False)


@pytest.mark.parametrize("rule", ["strict", "any_contact"])
def test_the_designated_part_on_a_side_while_another_part_lands_on_top_is_no_strike(rule):
    # the designated part touches the cube's -x side half way up; the other part, > success_radius away
    # in the tool's x-z plane, rests on the top face
    parts = {"tip": (-H - 0.005 + EPS, H, 0.005, 0.005), "blade": (0.0175, 2 * H + 0.005 - EPS, 0.0075, 0.005)}
    m, d = scene(parts, "blade")
    assert d.ncon >= 4, "the tip-side, blade-top and both pad contacts"
    hit = (-H, H)
    assert np.hypot(0.01 - hit[0], 2 * H - hit[1]) > CFG["success_radius"], "the blade is another part"
    ok, wrong_only = strike(parts, "blade", hit, rule)
    assert not ok
    # a contact of the designated part: not "another part only", the episode goes on under the strict rule
    assert wrong_only is (rule == "any_contact")
