"""Plant parameters and config/plants/*.yaml loading."""


import numpy as np
import pytest
import yaml

from pendubot_model import Plant, config_dir, f, list_plants, load_plant, plant_from_dict

EXPECTED = {"block1996_energy", "block1996_solid", "block1996_minimization", "block1996_friction",
            "kourtikakis2014", "kourtikakis2014_physical", "quanser_mck"}


def test_all_plants_listed_and_load():
    names = set(list_plants())
    assert EXPECTED <= names
    for name in names:
        p = load_plant(name)
        assert p.name == name
        assert p.source and p.convention
        assert p.input_unit in ("V", "N*m")
        assert p.u_max > 0 and p.sample_period > 0
        for field in p.assumed:
            assert field in Plant.__dataclass_fields__ or field in ("physical", "lumped", "gravity")
        with open(config_dir() / "plants" / f"{name}.yaml") as fh:
            raw = yaml.safe_load(fh)
        assert "source" in raw and "convention" in raw and "conversion" in raw


def test_thesis_units_and_rig_data():
    p = load_plant("block1996_energy")
    # per-inch values with g = 386 in/s^2 -> the thesis's own per-metre numbers (sec. 4.2)
    assert p.theta[3] == pytest.approx(0.42126, rel=1e-5)
    assert p.theta[4] == pytest.approx(0.10630, rel=1e-4)
    assert p.gravity == pytest.approx(9.8044, rel=1e-5)
    assert p.input_gain == pytest.approx(1.2 * 0.4006)
    assert p.counts_per_rev == (4096, 4096)
    assert p.link_lengths == pytest.approx((8 * 0.0254, 14 * 0.0254))
    assert p.u_max == 10.0 and p.u_max_nm == pytest.approx(4.8072)


def test_friction_plant_marks_assumptions():
    p = load_plant("block1996_friction")
    assert p.has_friction and {"fv", "fc"} <= set(p.assumed)
    assert p.theta == load_plant("block1996_energy").theta


def test_kourtikakis_rig():
    p = load_plant("kourtikakis2014")
    assert p.counts_per_rev == (2048 * 4, 1024 * 4)
    assert p.sample_period == pytest.approx(0.8e-3)
    # amplifier: 10 A max (not 10 V * 1.25 A/V = 12.5 A) -> 1.41 N*m
    assert p.u_max == pytest.approx(10 * 0.141)


def test_from_physical_hand_formulas():
    m1, l1, lc1, I1, m2, l2, lc2, I2 = 0.9, 0.2, 0.11, 0.004, 0.6, 0.35, 0.17, 0.006
    p = Plant.from_physical(m1, l1, lc1, I1, m2, l2, lc2, I2)
    assert p.theta == pytest.approx((m1 * lc1 ** 2 + m2 * l1 ** 2 + I1, m2 * lc2 ** 2 + I2,
                                     m2 * l1 * lc2, m1 * lc1 + m2 * l1, m2 * lc2))
    assert p.link_lengths == (l1, l2)
    pv = Plant.from_physical(m1, l1, lc1, I1, m2, l2, lc2, I2, input_gain=0.5, input_unit="V")
    assert pv.theta == pytest.approx(tuple(t / 0.5 for t in p.theta))


def test_physical_and_lumped_yaml_same_dynamics(tmp_path):
    phys = load_plant("kourtikakis2014_physical")
    with open(config_dir() / "plants" / "kourtikakis2014_physical.yaml") as fh:
        raw = yaml.safe_load(fh)
    ph = raw.pop("physical")
    # hand formulas, Block eq. (3.5)
    th = (ph["m1"] * ph["lc1"] ** 2 + ph["m2"] * ph["l1"] ** 2 + ph["I1"],
          ph["m2"] * ph["lc2"] ** 2 + ph["I2"], ph["m2"] * ph["l1"] * ph["lc2"],
          ph["m1"] * ph["lc1"] + ph["m2"] * ph["l1"], ph["m2"] * ph["lc2"])
    raw["lumped"] = {f"theta{i + 1}": t for i, t in enumerate(th)} | {"gravity": ph["gravity"]}
    raw["link_lengths"] = [ph["l1"], ph["l2"]]
    path = tmp_path / "lumped.yaml"
    path.write_text(yaml.safe_dump(raw))
    lump = load_plant(str(path))
    assert lump.theta == pytest.approx(phys.theta, rel=1e-12)
    rng = np.random.default_rng(1)
    for _ in range(20):
        x = rng.uniform(-4, 4, 4)
        u = rng.uniform(-1, 1)
        np.testing.assert_allclose(f(lump, x, u), f(phys, x, u), rtol=1e-12, atol=1e-12)


def test_replace():
    p = load_plant("block1996_energy")
    q = p.replace(fv=(0.1, 0.2))
    assert q.fv == (0.1, 0.2) and p.fv == (0.0, 0.0) and q.theta == p.theta


def _good():
    return {"name": "x", "source": "s", "convention": "horizontal", "input_unit": "N*m",
            "u_max": 1.0, "sample_period": 0.001, "counts_per_rev": [4096, 4096],
            "link_lengths": [0.2, 0.3],
            "lumped": {"gravity": 9.81, "theta1": 0.005, "theta2": 0.002, "theta3": 0.002,
                       "theta4": 0.03, "theta5": 0.01}}


@pytest.mark.parametrize("mutate, field", [
    (lambda d: d["lumped"].pop("theta3"), "theta3"),
    (lambda d: d["lumped"].update(theta2="abc"), "theta2"),
    (lambda d: d.update(input_unit="A"), "input_unit"),
    (lambda d: d.update(counts_per_rev=[4096]), "counts_per_rev"),
    (lambda d: d.update(counts_per_rev=[4096.5, 10]), "counts_per_rev"),
    (lambda d: d.update(physical={"m1": 1}), "lumped/physical"),
    (lambda d: d.update(frobnicate=1), "frobnicate"),
    (lambda d: d.update(convention="upside"), "convention"),
    (lambda d: d.update(u_max=-1), "u_max"),
    (lambda d: d.update(sample_period=0), "sample_period"),
    (lambda d: d.update(assumed=["nonsense"]), "assumed"),
    (lambda d: d["lumped"].update(theta3=0.01), "theta"),  # th1*th2 <= th3^2: D not pos. def.
    (lambda d: d.update(friction={"fv": [0.1, -1]}), "fv"),
    (lambda d: d.update(input_unit="V"), "input_gain"),  # V plant needs its gain
])
def test_bad_yaml_names_field(mutate, field):
    d = _good()
    assert plant_from_dict(d).name == "x"
    mutate(d)
    with pytest.raises(ValueError, match=field.replace("/", ".")):
        plant_from_dict(d)


def test_bad_yaml_file(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("lumped: [1, 2\n")
    with pytest.raises(ValueError, match="bad.yaml"):
        load_plant(str(path))
    path.write_text("- 1\n- 2\n")
    with pytest.raises(ValueError, match="top level"):
        load_plant(str(path))


def test_unknown_plant():
    with pytest.raises(FileNotFoundError, match="block1996_energy"):
        load_plant("no_such_plant")


def test_config_dir_env(tmp_path, monkeypatch):
    (tmp_path / "plants").mkdir()
    monkeypatch.setenv("PENDUBOT_CONFIG_DIR", str(tmp_path))
    assert config_dir() == tmp_path and list_plants() == []
