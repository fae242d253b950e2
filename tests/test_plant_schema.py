"""The plant-file schema (docs/library.md, "Plant files"): what it refuses, what it leaves
optional, the physical inputs (centre-of-mass or joint-axis inertias, motor and gear)."""
import math
import re
from pathlib import Path

import pytest

from pendubot_model import Plant, plant_from_dict
from pendubot_model.params import (DEFAULT_COUNTS_PER_REV, DEFAULT_SAMPLE_PERIOD,
                                   FRICTION_KEYS, LUMPED_KEYS, PHYSICAL_KEYS, PLANT_KEYS)

LIBRARY_MD = Path(__file__).resolve().parents[1] / "docs" / "library.md"

# a uniform-bar arm (kg, m, kg*m^2; I about the centre of mass)
ARM = {"m1": 0.3, "l1": 0.2, "lc1": 0.1, "I1": 0.001, "m2": 0.15, "l2": 0.25, "lc2": 0.125,
       "I2": 0.00078}


def _physical(**ph):
    return {"name": "arm", "u_max": 2.0, "physical": {**ARM, **ph}}


def _lumped(**lp):
    base = {"gravity": 9.81, "theta1": 0.005, "theta2": 0.002, "theta3": 0.002,
            "theta4": 0.03, "theta5": 0.01}
    return {"name": "arm", "u_max": 1.0, "link_lengths": [0.2, 0.3], "lumped": {**base, **lp}}


def _drop(d, *path):
    for k in path[:-1]:
        d = d[k]
    del d[path[-1]]


@pytest.mark.parametrize("data, match", [
    # unknown keys, at every level
    ({**_lumped(), "countsperrev": [1, 2]}, r"countsperrev: unknown key \(allowed: name,"),
    (_lumped(theta6=0.1), r"lumped\.theta6: unknown key"),
    (_physical(I3=0.1), r"physical\.I3: unknown key"),
    ({**_lumped(), "friction": {"fv": [0.1, 0.0], "fv2": 1.0}}, r"friction\.fv2: unknown key"),
    # missing keys
    ({k: v for k, v in _lumped().items() if k != "u_max"}, r"u_max: missing"),
    ({k: v for k, v in _lumped().items() if k != "link_lengths"}, r"link_lengths: missing"),
    ({k: v for k, v in _physical().items() if k != "physical"}, r"lumped/physical"),
    (_physical(m2=None), r"m2: expected a number"),
    # lumped values no arm has
    (_lumped(theta3=0.004), r"theta1\*theta2 = .*theta3\^2 = .*not above .*not positive"),
    # a determinant of exactly zero, which rounding can leave at +1e-19
    (_lumped(theta3=(0.005 * 0.002) ** 0.5), r"theta1\*theta2 = .*singular"),
    (_lumped(theta4=-0.03), r"theta4 and theta5 .* must be >= 0"),
    (_lumped(theta5=-0.01), r"theta4 and theta5 .* must be >= 0"),
    ({**_lumped(), "input_gain": math.inf, "input_unit": "V"}, r"input_gain: must be finite"),
    ({**_lumped(), "sample_period": math.inf}, r"sample_period: must be finite"),
    ({**_lumped(), "friction": {"eps": math.inf}}, r"eps: must be finite"),
    ({**_lumped(), "link_lengths": [math.nan, 0.3]}, r"link_lengths: must be finite"),
    ({**_lumped(), "counts_per_rev": [math.inf, 4096]}, r"counts_per_rev: must be finite"),
    ({**_lumped(), "counts_per_rev": [4096.5, 4096]}, r"counts_per_rev: must be positive integers"),
    ({**_lumped(), "u_max": 1e300}, r"u_max: .* at most 1000 N\*m"),
    ({**_lumped(), "u_max": True}, r"u_max: expected a number"),
    (_lumped(theta1=-0.005), r"theta1 and theta2 must be positive"),
    (_lumped(theta4=math.inf), r"theta4: must be finite"),
    (_lumped(gravity=-9.81), r"gravity: must be positive"),
    # physical values no arm has
    (_physical(m1=-0.3), r"physical\.m1: must be >= 0"),
    (_physical(m2=0.0), r"physical\.m2: must be > 0"),
    (_physical(l1=0.0), r"physical\.l1: must be > 0"),
    (_physical(l2=-0.25), r"physical\.l2: must be > 0"),
    (_physical(I1=-1e-4), r"physical\.I1: must be >= 0"),
    (_physical(I2=-1e-4), r"physical\.I2: must be >= 0"),
    (_physical(lc1=math.inf), r"lc1: must be finite"),
    (_physical(I1_joint=0.004), r"physical\.I1/I1_joint: give exactly one"),
    (_physical(motor_inertia=-1e-6), r"physical\.motor_inertia: must be >= 0"),
    (_physical(motor_inertia=1e-6, gear_ratio=0.0), r"physical\.gear_ratio: must be > 0"),
    (_physical(gear_ratio=6.0), r"physical\.gear_ratio: given without motor_inertia"),
    (_physical(gravity=0.0), r"gravity: must be positive"),
    # encoder and sampling, when given
    ({**_lumped(), "counts_per_rev": [4096, 0]}, r"counts_per_rev: must be positive integers"),
    ({**_lumped(), "sample_period": -0.001}, r"sample_period: must be positive"),
])
def test_refused_with_the_key(data, match):
    with pytest.raises(ValueError, match=match):
        plant_from_dict(data)


def test_neither_com_nor_joint_inertia_refused():
    d = _physical()
    _drop(d, "physical", "I2")
    with pytest.raises(ValueError, match=r"physical\.I2/I2_joint: give exactly one"):
        plant_from_dict(d)


def test_joint_inertia_below_parallel_axis_bound_refused():
    d = _physical()
    _drop(d, "physical", "I1")
    d["physical"]["I1_joint"] = 0.002  # < m1 lc1^2 = 0.003: it is about the centre of mass
    with pytest.raises(ValueError, match=r"physical\.I1_joint: 0\.002 < m1\*lc1\^2 = 0\.003.*I1"):
        plant_from_dict(d)


def test_joint_axis_inertia_is_the_parallel_axis_shift():
    com = plant_from_dict(_physical())
    d = _physical()
    for i in (1, 2):
        ph = d["physical"]
        J = ph.pop(f"I{i}") + ph[f"m{i}"] * ph[f"lc{i}"] ** 2
        ph[f"I{i}_joint"] = J
    assert plant_from_dict(d).theta == pytest.approx(com.theta, rel=1e-12)


def test_motor_inertia_reflected_through_the_gear_adds_to_theta1_only():
    bare = plant_from_dict(_physical())
    geared = plant_from_dict(_physical(motor_inertia=2e-6, gear_ratio=6.0))
    assert geared.theta[0] == pytest.approx(bare.theta[0] + 2e-6 * 36.0, rel=1e-12)
    assert geared.theta[1:] == bare.theta[1:]
    # no gear: the rotor on the shaft
    direct = plant_from_dict(_physical(motor_inertia=2e-6))
    assert direct.theta[0] == pytest.approx(bare.theta[0] + 2e-6, rel=1e-12)


def test_motor_inertia_scaled_like_the_thetas_for_a_volts_plant():
    d = _physical(motor_inertia=1e-5, gear_ratio=3.0)
    d.update(input_unit="V", input_gain=0.5)
    bare = _physical()
    bare.update(input_unit="V", input_gain=0.5)
    dth1 = plant_from_dict(d).theta[0] - plant_from_dict(bare).theta[0]
    assert dth1 == pytest.approx(1e-5 * 9.0 / 0.5, rel=1e-9)


def test_from_physical_refuses_the_same_values():
    args = dict(ARM)
    args["m2"] = -0.15
    with pytest.raises(ValueError, match=r"physical\.m2: must be > 0"):
        Plant.from_physical(**args)


def test_counts_and_sample_period_optional_and_marked_assumed():
    d = _lumped()
    p = plant_from_dict(d)
    assert p.counts_per_rev == DEFAULT_COUNTS_PER_REV
    assert p.sample_period == DEFAULT_SAMPLE_PERIOD
    assert p.assumed == ("counts_per_rev", "sample_period")
    d.update(counts_per_rev=[8192, 4096], sample_period=0.001, assumed=["u_max"])
    p = plant_from_dict(d)
    assert p.counts_per_rev == (8192, 4096) and p.sample_period == 0.001
    assert p.assumed == ("u_max",)


def test_every_schema_key_is_documented():
    text = LIBRARY_MD.read_text()
    section = text[text.index("## Plant files"):]
    names = set()
    for line in section.splitlines():  # the first column: "`theta1`, `theta2`, `theta3`"
        if line.startswith("| `"):
            names.update(re.findall(r"`([^`]+)`", line.split("|")[1]))
    for key in PLANT_KEYS + LUMPED_KEYS + PHYSICAL_KEYS + FRICTION_KEYS:
        assert key in names, f"{key} is not in docs/library.md's plant-file tables"


def test_library_example_plant_file_loads(tmp_path):
    from pendubot_control import PendubotController
    from pendubot_model import load_plant

    text = LIBRARY_MD.read_text()
    block = re.search(r"^```yaml\n(.*?)^```", text, re.S | re.M).group(1)
    path = tmp_path / "my_arm.yaml"
    path.write_text(block)
    plant = load_plant(str(path))
    assert plant.assumed == ("counts_per_rev", "sample_period")
    assert plant.theta[0] > 0.004 + 0.15 * 0.2 ** 2 + 2e-6 * 36 - 1e-9  # J1 + m2 l1^2 + J N^2
    ctl = PendubotController(plant, {"input_delay": 0.0})
    assert ctl.mode == "swingup"
