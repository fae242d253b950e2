"""The robot description (pendubot_model.urdf, `pendubot urdf`) read back with yourdfpy, a
URDF parser from PyPI: it parses and validates for every plant in config/plants, the joints
are joint_states' names, its forward kinematics (yourdfpy's, from the joint origins and axes)
is the model's (pendubot_model.kinematics) and the convention's (docs/conventions.md), and
its inertials and joint dynamics are the plant's."""
import io
import math

import numpy as np
import pytest
import yourdfpy

from pendubot_tools import urdf_cli
from pendubot_model import Plant, list_plants, load_plant
from pendubot_model.kinematics import link_ends
from pendubot_model.urdf import urdf

PLANTS = list_plants()


def parse(text):
    robot = yourdfpy.URDF.load(io.StringIO(text), build_scene_graph=True, load_meshes=False)
    assert robot.validate(), robot.errors
    return robot


def position(robot, frame, q):
    robot.update_cfg({'shoulder': q[0], 'elbow': q[1]})
    return robot.get_transform(frame, 'base_link')[:3, 3]


def test_plants_exist():
    assert {'block1996_energy', 'kourtikakis2014_physical', 'quanser_mck'} <= set(PLANTS)


@pytest.mark.parametrize('name', PLANTS)
def test_parses_with_joint_states_names(name):
    robot = parse(urdf(load_plant(name)))
    assert robot.base_link == 'base_link'
    assert robot.actuated_joint_names == ['shoulder', 'elbow']
    for joint, parent, child in (('shoulder', 'base_link', 'link1'), ('elbow', 'link1', 'link2')):
        j = robot.joint_map[joint]
        assert (j.type, j.parent, j.child) == ('continuous', parent, child)
        np.testing.assert_array_equal(j.axis, [1.0, 0.0, 0.0])
    assert set(robot.link_map) == {'base_link', 'link1', 'link2', 'tip'}
    for link in ('base_link', 'link1', 'link2'):
        assert robot.link_map[link].visuals and robot.link_map[link].collisions


@pytest.mark.parametrize('name', PLANTS)
def test_forward_kinematics_is_the_models(name):
    """The URDF's elbow and tip over random angles, in the model's plane (base_link's y, z)."""
    p = load_plant(name)
    robot = parse(urdf(p))
    rng = np.random.default_rng(7)
    for q in rng.uniform(-2 * math.pi, 2 * math.pi, (50, 2)):
        ends = link_ends(p, q)
        for frame, (x, y) in zip(('link2', 'tip'), ends):
            np.testing.assert_allclose(position(robot, frame, q), [0.0, x, y], atol=1e-12)


def test_angles_follow_the_convention():
    """docs/conventions.md: 0 hangs down; q1 = pi/2 points link 1 to the front viewer's right
    (+y for a viewer on +x, looking back along the +x axes, up z); mid = link 2 upright."""
    p = load_plant('block1996_energy')
    l1, l2 = p.link_lengths
    robot = parse(urdf(p))
    cases = {(0.0, 0.0): (0.0, 0.0, -l1 - l2),
             (math.pi / 2, 0.0): (0.0, l1 + l2, 0.0),
             (math.pi, 0.0): (0.0, 0.0, l1 + l2),          # top
             (0.0, math.pi): (0.0, 0.0, l2 - l1),          # mid
             (0.0, math.pi / 2): (0.0, l2, -l1)}
    for q, tip in cases.items():
        np.testing.assert_allclose(position(robot, 'tip', q), tip, atol=1e-12)
        np.testing.assert_allclose(link_ends(p, q)[1], tip[1:], atol=1e-12)


def _theta_nm(robot):
    """Block eq. (3.5) from the URDF's inertials: th1..th5 in N*m units."""
    l1 = -robot.joint_map['elbow'].origin[2, 3]
    links = []
    for name in ('link1', 'link2'):
        inertial = robot.link_map[name].inertial
        links.append((inertial.mass, -inertial.origin[2, 3], inertial.inertia[0, 0]))
    (m1, lc1, I1), (m2, lc2, I2) = links
    return np.array([m1 * lc1 ** 2 + m2 * l1 ** 2 + I1, m2 * lc2 ** 2 + I2, m2 * l1 * lc2,
                     m1 * lc1 + m2 * l1, m2 * lc2])


def test_physical_plant_inertials_are_its_parameters():
    p = load_plant('kourtikakis2014_physical')
    text = urdf(p)
    robot = parse(text)
    ph = p.physical
    for name, (m, lc, inertia) in (('link1', (ph.m1, ph.lc1, ph.I1)), ('link2', (ph.m2, ph.lc2, ph.I2))):
        inertial = robot.link_map[name].inertial
        assert inertial.mass == pytest.approx(m, rel=1e-8)
        np.testing.assert_allclose(inertial.origin[:3, 3], [0.0, 0.0, -lc])
        assert inertial.inertia[0, 0] == pytest.approx(inertia, rel=1e-8)
        assert np.all(np.linalg.eigvalsh(inertial.inertia) > 0)
    np.testing.assert_allclose(_theta_nm(robot), p.theta, rtol=1e-7)
    assert "from the plant's physical parameters" in text and 'ASSUMED' not in text


@pytest.mark.parametrize('name', [n for n in PLANTS if load_plant(n).physical is None])
def test_lumped_plant_inertials_reproduce_its_thetas(name):
    """Assumed centres of mass at mid-length: theta1, 2, 4, 5 are the plant's; theta3 =
    th5 l1, which the comment states against the plant's."""
    p = load_plant(name)
    text = urdf(p)
    robot = parse(text)
    text = ' '.join(text.split())  # the comments are wrapped
    th = _theta_nm(robot)
    want = np.array(p.theta) * p.input_gain
    np.testing.assert_allclose(th[[0, 1, 3, 4]], want[[0, 1, 3, 4]], rtol=1e-7)
    assert th[2] == pytest.approx(want[4] * p.link_lengths[0], rel=1e-7)
    for link in ('link1', 'link2'):
        assert -robot.link_map[link].inertial.origin[2, 3] == pytest.approx(
            p.link_lengths[link == 'link2'] / 2)
    assert 'ASSUMED' in text and 'mid-length' in text
    assert f"against the plant's {want[2]:.4g}" in text


def test_lumped_plant_that_the_assumption_does_not_fit():
    """A negative inertia from the mid-length assumption: that link has no inertial, the
    URDF says why, and it still parses."""
    p = Plant(name='odd', theta=(0.01, 0.01, 0.001, 0.1, 0.01), link_lengths=(1.0, 1.0))
    text = urdf(p)
    robot = parse(text)
    text = ' '.join(text.split())
    assert robot.link_map['link1'].inertial is None
    assert robot.link_map['link2'].inertial.mass == pytest.approx(0.02)
    assert 'no inertial: the assumption gives mass 0.16 kg, inertia -0.05' in text


def test_joint_dynamics_are_the_plants_friction_in_nm():
    p = load_plant('block1996_friction')
    robot = parse(urdf(p))
    for i, joint in enumerate(('shoulder', 'elbow')):
        dyn = robot.joint_map[joint].dynamics
        # (yourdfpy keeps these two attributes as the text it read)
        assert float(dyn.damping) == pytest.approx(p.fv[i] * p.input_gain)
        assert float(dyn.friction) == pytest.approx(p.fc[i] * p.input_gain)
    assert float(robot.joint_map['shoulder'].dynamics.friction) > 0
    frictionless = parse(urdf(load_plant('block1996_energy')))
    assert float(frictionless.joint_map['elbow'].dynamics.damping) == 0.0


def test_physical_is_dropped_when_theta_changes():
    p = load_plant('kourtikakis2014_physical')
    assert p.physical is not None and p.replace(u_max=1.0).physical == p.physical
    q = p.replace(theta=tuple(t * 1.1 for t in p.theta))
    assert q.physical is None and 'ASSUMED' in urdf(q)
    with pytest.raises(ValueError, match='physical'):
        Plant(name='x', theta=q.theta, link_lengths=q.link_lengths, physical=p.physical)


def test_cli_prints_and_writes(tmp_path, capsys):
    assert urdf_cli.main(['--plant', 'quanser_mck']) == 0
    printed = capsys.readouterr().out
    assert printed == urdf(load_plant('quanser_mck'))
    out = tmp_path / 'pendubot.urdf'
    assert urdf_cli.main(['--plant', 'quanser_mck', '-o', str(out)]) == 0
    assert out.read_text() == printed
    assert urdf_cli.main(['--plant', 'no_such_plant']) == 2
    assert 'unknown plant' in capsys.readouterr().err
