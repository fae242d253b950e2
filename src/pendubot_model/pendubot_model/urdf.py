"""The robot description (URDF) of a plant: ``base_link``, ``link1``, ``link2`` and ``tip``.

Frames follow REP 103 (z up, against gravity). ``base_link``'s origin is on the shoulder axis;
the arm moves in its y-z plane and both joint axes are +x, pointing at a viewer in front of
the arm, so a positive angle is counter-clockwise to that viewer (docs/conventions.md). At
zero both links hang straight down (-z); q1 = pi/2 points link 1 along +y, the viewer's
right. The plane of kinematics.link_ends (x right, y up) is base_link's (y, z). Joints are
named as in joint_states: ``shoulder`` (q1) and ``elbow`` (q2, relative to link 1), both of
URDF type ``continuous`` (revolute without stops: the rig's joints turn freely).
"""
from __future__ import annotations

import math
import textwrap
import xml.etree.ElementTree as ET
from typing import List, Tuple

from .kinematics import JOINT_NAMES
from .params import Physical, Plant

BAR = (0.01, 0.03)       # m, a link bar's thickness (along the axis) and width
LINK2_OFFSET = 0.015     # m, link 2's bar sits this far in front of link 1's (+x)
MOTOR = (0.035, 0.1)     # m, radius and length of the shoulder motor drawn behind the arm


def assumed_physical(p: Plant) -> Physical:
    """Link parameters for a lumped-only plant: the link lengths are p.link_lengths, each
    centre of mass is assumed at mid-length (lc_i = l_i / 2), and Block eq. (3.5) gives the
    rest: m2 = th5 / lc2, I2 = th2 - m2 lc2^2, m1 = (th4 - m2 l1) / lc1,
    I1 = th1 - m1 lc1^2 - m2 l1^2, with th = theta * input_gain (N*m units). These reproduce
    theta1, theta2, theta4 and theta5; theta3 = m2 l1 lc2 becomes th5 l1. A mass or inertia
    may come out non-positive when the assumption does not fit the plant."""
    th1, th2, _, th4, th5 = (t * p.input_gain for t in p.theta)
    l1, l2 = p.link_lengths
    lc1, lc2 = l1 / 2.0, l2 / 2.0
    m2 = th5 / lc2
    m1 = (th4 - m2 * l1) / lc1
    return Physical(m1, l1, lc1, th1 - m1 * lc1 ** 2 - m2 * l1 ** 2,
                    m2, l2, lc2, th2 - m2 * lc2 ** 2)


def _num(*values: float) -> str:
    return " ".join(f"{v:.9g}" for v in values)


def _sub(parent: ET.Element, tag: str, **attrs) -> ET.Element:
    return ET.SubElement(parent, tag, {k: str(v) for k, v in attrs.items()})


def _geometry(parent: ET.Element, material: str, xyz, rpy, shape: str, **size) -> None:
    for tag in ("visual", "collision"):
        el = _sub(parent, tag)
        _sub(el, "origin", xyz=_num(*xyz), rpy=_num(*rpy))
        _sub(_sub(el, "geometry"), shape, **{k: _num(*v) for k, v in size.items()})
        if tag == "visual":
            _sub(el, "material", name=material)


def _comment(parent: ET.Element, text: str) -> None:
    parent.append(ET.Comment(" " + "\n     ".join(textwrap.wrap(text, 92, break_on_hyphens=False)) + " "))


def _inertial(link: ET.Element, m: float, lc: float, inertia: float) -> None:
    """ixx is the inertia about the joint axis through the centre of mass (the model's I_i);
    iyy = ixx (a slender bar), izz that of the bar's section about its length, capped at ixx
    so the triangle inequality holds. Only ixx enters the planar dynamics."""
    izz = min(m * (BAR[0] ** 2 + BAR[1] ** 2) / 12.0, inertia)
    el = _sub(link, "inertial")
    _sub(el, "origin", xyz=_num(0.0, 0.0, -lc), rpy=_num(0.0, 0.0, 0.0))
    _sub(el, "mass", value=_num(m))
    _sub(el, "inertia", ixx=_num(inertia), ixy=0, ixz=0, iyy=_num(inertia), iyz=0,
         izz=_num(izz))


def _inertial_notes(p: Plant) -> Tuple[Physical, List[str]]:
    if p.physical is not None:
        marked = " (marked assumed in the plant file)" if "physical" in p.assumed else ""
        return p.physical, [f"Inertials: from the plant's physical parameters{marked}: "
                            "masses m1, m2, centres of mass lc1, lc2 from each joint, "
                            "inertias I1, I2 about them."]
    ph = assumed_physical(p)
    th3, th5 = p.theta[2] * p.input_gain, p.theta[4] * p.input_gain
    lengths = "assumed in the plant file" if "link_lengths" in p.assumed else "from the plant file"
    return ph, [
        f"Inertials: ASSUMED. Plant {p.name} is given by its lumped parameters theta1..theta5 "
        f"only. Link lengths l1 = {ph.l1:.4g} m, l2 = {ph.l2:.4g} m ({lengths}). Each "
        "centre of mass is assumed at mid-length (lc1 = l1/2, lc2 = l2/2); Block eq. (3.5) "
        "then gives m2 = th5/lc2, I2 = th2 - m2 lc2^2, m1 = (th4 - m2 l1)/lc1, "
        "I1 = th1 - m1 lc1^2 - m2 l1^2 (th = theta * input_gain, N*m units), which reproduce "
        f"theta1, theta2, theta4 and theta5; theta3 = m2 l1 lc2 = th5 l1 is then {th5 * ph.l1:.4g}"
        f" against the plant's {th3:.4g} (whose th3/th5 = {th3 / th5:.4g} m is the l1 its "
        "dynamics imply)."]


def urdf(p: Plant) -> str:
    """The URDF of plant p (see the module docstring for the frames)."""
    l1, l2 = p.link_lengths
    ph, notes = _inertial_notes(p)
    robot = ET.Element("robot", name="pendubot")
    _comment(robot, (
        f"Pendubot, plant {p.name}, written by pendubot_model.urdf (pendubot urdf). "
        "base_link: origin on the shoulder axis, z up; the arm moves in the y-z plane; "
        "joint axes +x point at a viewer in front, positive = counter-clockwise to that "
        "viewer. shoulder = q1 from the downward vertical (0 hanging down, pi/2 along +y), "
        "elbow = q2 relative to link 1 (docs/conventions.md)."))
    for note in notes:
        _comment(robot, note)
    fric = (f"damping = fv (N*m*s/rad), friction = fc (N*m) of the plant; the model smooths "
            f"the Coulomb term as fc tanh(dq / {p.friction_eps:g} rad/s)" if p.has_friction
            else "the plant has no joint friction")
    _comment(robot, f"Joint dynamics: {fric}.")
    for name, rgba in (("frame", (0.3, 0.3, 0.3, 1.0)), ("link1", (0.1, 0.35, 0.8, 1.0)),
                       ("link2", (0.9, 0.45, 0.1, 1.0))):
        _sub(_sub(robot, "material", name=name), "color", rgba=_num(*rgba))

    base = _sub(robot, "link", name="base_link")
    _geometry(base, "frame", (-BAR[0] - MOTOR[1] / 2.0, 0.0, 0.0), (0.0, math.pi / 2.0, 0.0),
              "cylinder", radius=(MOTOR[0],), length=(MOTOR[1],))
    links = {"link1": (l1, 0.0, (ph.m1, ph.lc1, ph.I1)),
             "link2": (l2, LINK2_OFFSET, (ph.m2, ph.lc2, ph.I2))}
    for name, (length, dx, (m, lc, inertia)) in links.items():
        link = _sub(robot, "link", name=name)
        _geometry(link, name, (dx, 0.0, -length / 2.0), (0.0, 0.0, 0.0), "box",
                  size=(BAR[0], BAR[1], length))
        if m > 0 and inertia > 0:
            _inertial(link, m, lc, inertia)
        else:
            _comment(link, f"no inertial: the assumption gives mass {m:.4g} kg, "
                     f"inertia {inertia:.4g} kg*m^2")
    _sub(robot, "link", name="tip")

    chain = ((JOINT_NAMES[0], "base_link", "link1", 0.0, 0),
             (JOINT_NAMES[1], "link1", "link2", -l1, 1),
             ("tip_joint", "link2", "tip", -l2, None))
    for name, parent, child, z, i in chain:
        joint = _sub(robot, "joint", name=name, type="fixed" if i is None else "continuous")
        _sub(joint, "parent", link=parent)
        _sub(joint, "child", link=child)
        _sub(joint, "origin", xyz=_num(0.0, 0.0, z), rpy=_num(0.0, 0.0, 0.0))
        if i is not None:
            _sub(joint, "axis", xyz=_num(1.0, 0.0, 0.0))
            _sub(joint, "dynamics", damping=_num(p.fv[i] * p.input_gain),
                 friction=_num(p.fc[i] * p.input_gain))
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"
