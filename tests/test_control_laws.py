"""The controller's law contract and registry (pure): a live change rebuilds exactly the
parts whose parameter groups changed; a law added as docs/architecture.md shows runs
through the controller; the mode ids agree with the message constants."""
import math
import re
import subprocess
import sys
import types
from pathlib import Path

import pytest

from pendubot_control import ControllerConfig, PendubotController, laws, parameters
from pendubot_control.modes import MODE_IDS, MODES

ROOT = Path(__file__).resolve().parents[1]
PLANT = "block1996_energy"


def _ctl(**cfg):
    return PendubotController(PLANT, ControllerConfig.for_plant(PLANT, cfg))


@pytest.mark.parametrize("name, value, rebuilt", [
    ("energy_kp", 61.0, {"energy", "trajectory"}),      # trajectory falls back on energy
    ("pfl_top_kp", 140.0, {"pfl", "energy", "trajectory"}),  # energy's mid variant is PFL
    ("suboptimal_R", 3.0, {"suboptimal"}),
    ("dither_amplitude", 0.1, {"balance"}),
    ("excitation_frequency", 5.0, {"excitation"}),
    ("balance_R", 2.0, {"design", "catch", "observers", "suboptimal"}),  # the catch region
    # is the gain's; the nearest sub-optimal law reads balance_sampling_ratio
    ("catch_level", 5.0, {"catch"}),
    ("setpoint_q1", math.pi + 0.1, {"setpoint", "design", "catch", "observers", "suboptimal",
                                    "pfl", "energy", "lyapunov", "trajectory",
                                    "noncollocated"}),
    ("trajectory_rho", 5.0, {"trajectory"}),
    ("noncollocated_kp", 90.0, {"noncollocated"}),
    ("state_rate", 50.0, set()),
    ("observer_pole_factor", 2.0, {"design", "catch", "observers"}),
    ("estimator", "fd3", {"observers"}),                # (none: fd3 is not an observer)
])
def test_live_change_rebuilds_only_its_group(name, value, rebuilt):
    ctl = _ctl()
    for k in range(20):  # some state in the laws first
        ctl.step(0.002 * k, (0.01 * k, 0.0))
    before = ctl.parts
    est = ctl.observer.est
    ctl.update({name: value})
    after = ctl.parts
    assert {n for n in after if after[n] is not before[n]} == rebuilt
    assert (ctl.observer.est is not est) == (name == "estimator")
    assert ctl.config[name] == value


def test_a_group_change_is_seen_by_its_law():
    ctl = _ctl()
    ctl.update({"energy_kp": 61.0})
    assert ctl.parts["energy"].sw.kp == 61.0
    ctl.update({"dither_amplitude": 0.2})
    assert ctl.parts["balance"].amplitude == 0.2


def test_builder_reads_only_its_groups():
    from pendubot_control.laws.base import Params
    p = Params(ControllerConfig(), parameters.PARAMETERS.groups()["energy"], "energy")
    assert p.energy_kp == 60.0
    with pytest.raises(KeyError, match="not in its parameter groups"):
        _ = p.pfl_top_kp


def test_every_parameter_has_a_group_and_every_part_group_exists():
    groups = parameters.PARAMETERS.groups()
    assert "" not in groups
    for spec in laws.specs():
        for g in spec.groups:
            assert g in groups, (spec.name, g)
    assert set(parameters.SPECS["swingup_method"].choices) == set(laws.SWINGUP)


def _example_module():
    """The law module of docs/architecture.md's worked example, loaded from that page."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    code = next(b for b in blocks if "class PDPump(Law)" in b)
    mod = types.ModuleType("pendubot_control.laws.pd_pump")
    mod.__package__ = "pendubot_control.laws"
    exec(compile(code, "docs/architecture.md", "exec"), mod.__dict__)
    return mod, blocks


@pytest.fixture
def pd_pump():
    mod, blocks = _example_module()
    assert any('"pd_pump": pd_pump.LAW,' in b for b in blocks)  # the registry line shown
    laws.register("pd_pump", mod.LAW)
    try:
        yield mod
    finally:
        laws.unregister("pd_pump")
    assert "pd_pump_kp" not in parameters.SPECS


def test_worked_example_runs_through_the_controller(pd_pump):
    from pendubot_control import closed_loop as sim
    from pendubot_model import load_plant

    assert parameters.SPECS["pd_pump_ke"].default == 20.0
    with pytest.raises(ValueError, match="pd_pump_ke"):
        ControllerConfig({"pd_pump_ke": -1.0})
    with pytest.raises(ValueError, match="swingup_method"):
        ControllerConfig({"swingup_method": "pd_pumpp"})
    plant = load_plant(PLANT)
    ctl = PendubotController(plant, ControllerConfig.for_plant(
        PLANT, {"swingup_method": "pd_pump", "pd_pump_ke": 30.0, "model_adapt": False}))
    assert isinstance(ctl.parts["pd_pump"], pd_pump.PDPump)
    assert ctl.parts["pd_pump"].ke == 30.0
    # the controller's input is the law's (saturated), and the law pumps energy in
    r = ctl.step(0.0, (0.3, 0.0))
    x, e = r.x_hat, [r.x_hat[0] - math.pi, r.x_hat[1]]
    assert r.mode == "swingup" and r.phase == "swing"
    assert r.u_unsat == pytest.approx(-5.0 * e[0] - 1.0 * x[2]
                                      + 30.0 * (r.energy_setpoint - r.energy)
                                      / ctl.E_top * x[2])
    res = sim.run(plant, ctl, x0=(0.3, 0.0, 0.0, 0.0), T=3.0)
    from pendubot_model import total_scalar
    E = [total_scalar(plant, x) for x in res["x"]]
    assert not res["diverged"] and max(E) > 0.3 * ctl.E_top, max(E) / ctl.E_top
    # a change of its group rebuilds it and nothing else
    before = ctl.parts
    ctl.update({"pd_pump_kp": 6.0})
    assert {n for n, p in ctl.parts.items() if p is not before[n]} == {"pd_pump"}


def test_mode_ids_agree_with_the_message():
    ControllerState = pytest.importorskip("pendubot_msgs.msg").ControllerState
    consts = {k[len("MODE_"):].lower(): getattr(ControllerState, k)
              for k in dir(ControllerState) if k.startswith("MODE_")}
    assert consts == MODE_IDS
    assert set(MODES) == set(MODE_IDS) - {"fault"}


def test_library_imports_without_ros():
    code = ("import sys; import pendubot_control; from pendubot_control import "
            "PendubotController, ControllerConfig; PendubotController('block1996_energy');"
            "bad = [m for m in sys.modules if m.split('.')[0] in ('rclpy', 'pendubot_common',"
            " 'pendubot_msgs')]; assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_measured_velocities_with_an_estimator_that_ignores_them_are_an_error():
    from pendubot_model import load_plant
    p = load_plant("block1996_energy")
    ctl = PendubotController(p, ControllerConfig.for_plant(p.name, {"estimator": "kalman"}))
    with pytest.raises(ValueError, match="dq: given, but estimator 'kalman'"):
        ctl.step(0.0, (0.0, 0.0), (0.1, 0.0))
    ctl.step(0.0, (0.0, 0.0))                       # without dq: fine
    m = PendubotController(p, ControllerConfig.for_plant(p.name, {"estimator": "measured"}))
    assert m.step(0.0, (0.0, 0.0), (0.0, 0.0)).mode is not None


@pytest.mark.parametrize("key, value, says", [
    ("balance_Q", "1234", "expected a list"),          # a string is not four weights
    ("balance_Q", [True, 1, 1, 1], "expected a list of numbers"),
    ("balance_Q", [1.0, 1.0, 1.0, float("nan")], "balance_Q"),
    ("rate", True, "expected a number"),               # booleans, bytes, dicts are not numbers
    ("rate", b"500", "expected a number"),
    ("rate", {"hz": 500}, "expected a number"),
    ("energy_kp", "60", "expected a number"),
    ("fill_in", 1, "expected true or false"),
])
def test_the_library_refuses_what_the_ros_types_would(key, value, says):
    # the node is guarded by ROS parameter types; the library used on its own is guarded here
    with pytest.raises(ValueError, match=says):
        ControllerConfig({key: value})
