"""The robot description (URDF) of a plant: ``base_link``, ``link1``, ``link2`` and ``tip``.

Frames follow REP 103 (z up, against gravity). ``base_link``'s origin is on the shoulder axis;
the arm moves in its y-z plane and both joint axes are +x, pointing at a viewer in front of
the arm, so a positive angle is counter-clockwise to that viewer (docs/conventions.md). At
zero both links hang straight down (-z); q1 = pi/2 points link 1 along +y, the viewer's
right. The plane of kinematics.link_ends (x right, y up) is base_link's (y, z). Joints are
named as in joint_states: ``shoulder`` (q1) and ``elbow`` (q2, relative to link 1), both of
URDF type ``continuous`` (revolute without stops: the rig's joints turn freely).

``parse_joints`` and ``joint_transforms`` read a URDF back and give each joint's
parent -> child transform at given joint positions (what robot_state_publisher publishes on
/tf; the live view sends them to Foxglove).
"""
from __future__ import annotations

import math
import textwrap
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import List, Mapping, Optional, Sequence, Tuple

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


# -- the frames of a URDF at given joint positions (what robot_state_publisher puts on /tf) --
Vec3 = Tuple[float, float, float]
Quat = Tuple[float, float, float, float]  # x, y, z, w


@dataclass(frozen=True)
class Joint:
    """A URDF joint: its type, parent and child links, origin (xyz, rpy) and axis."""
    name: str
    type: str
    parent: str
    child: str
    xyz: Vec3 = (0.0, 0.0, 0.0)
    rpy: Vec3 = (0.0, 0.0, 0.0)
    axis: Vec3 = (1.0, 0.0, 0.0)


@dataclass(frozen=True)
class FrameTransform:
    """The pose of frame ``child`` in frame ``parent``: p_parent = rotation * p_child + translation."""
    parent: str
    child: str
    translation: Vec3
    rotation: Quat


def _triple(el: Optional[ET.Element], attr: str, default: Vec3) -> Vec3:
    if el is None or el.get(attr) is None:
        return default
    values = tuple(float(v) for v in el.get(attr).split())
    if len(values) != 3:
        raise ValueError(f'URDF: {attr}="{el.get(attr)}" is not three numbers')
    return values


def parse_joints(text: str) -> List[Joint]:
    """The joints of a URDF document, in document order (ValueError if it is not one)."""
    try:
        robot = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ValueError(f'URDF does not parse: {exc}') from None
    if robot.tag != 'robot':
        raise ValueError(f'URDF: root element <{robot.tag}>, not <robot>')
    out = []
    for j in robot.iter('joint'):
        parent, child = j.find('parent'), j.find('child')
        if parent is None or child is None:
            raise ValueError(f'URDF: joint {j.get("name")!r} without parent or child')
        origin = j.find('origin')
        out.append(Joint(j.get('name', ''), j.get('type', ''), parent.get('link', ''),
                         child.get('link', ''), _triple(origin, 'xyz', (0.0, 0.0, 0.0)),
                         _triple(origin, 'rpy', (0.0, 0.0, 0.0)),
                         _triple(j.find('axis'), 'xyz', (1.0, 0.0, 0.0))))
    return out


def _qmul(a: Quat, b: Quat) -> Quat:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def _axis_angle(axis: Vec3, angle: float) -> Quat:
    n = math.sqrt(sum(c * c for c in axis)) or 1.0
    s = math.sin(angle / 2.0) / n
    return (axis[0] * s, axis[1] * s, axis[2] * s, math.cos(angle / 2.0))


def _rotate(q: Quat, v: Vec3) -> Vec3:
    x, y, z, _ = _qmul(_qmul(q, (v[0], v[1], v[2], 0.0)), (-q[0], -q[1], -q[2], q[3]))
    return (x, y, z)


MOVING = ('revolute', 'continuous', 'prismatic')


def joint_transforms(joints: Sequence[Joint], positions: Mapping[str, float]) -> List[FrameTransform]:
    """parent -> child transform of each joint at ``positions`` (joint name -> rad or m), as
    robot_state_publisher computes them: the joint's origin (translation xyz, then the
    fixed-axis roll-pitch-yaw rotation Rz(yaw) Ry(pitch) Rx(roll)), followed by a rotation
    of q about the axis (revolute, continuous) or a translation of q along it (prismatic).
    Fixed joints are always included; a moving joint without a position is left out."""
    out = []
    for j in joints:
        if j.type in MOVING and j.name not in positions:
            continue
        roll, pitch, yaw = j.rpy
        rot = _qmul(_qmul(_axis_angle((0.0, 0.0, 1.0), yaw), _axis_angle((0.0, 1.0, 0.0), pitch)),
                    _axis_angle((1.0, 0.0, 0.0), roll))
        xyz = j.xyz
        q = float(positions.get(j.name, 0.0))
        if j.type in ('revolute', 'continuous'):
            rot = _qmul(rot, _axis_angle(j.axis, q))
        elif j.type == 'prismatic':
            n = math.sqrt(sum(c * c for c in j.axis)) or 1.0
            step = _rotate(rot, tuple(c * q / n for c in j.axis))
            xyz = tuple(a + b for a, b in zip(xyz, step))
        out.append(FrameTransform(j.parent, j.child, tuple(xyz), rot))
    return out
