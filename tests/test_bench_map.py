"""Robustness maps (bench/robustmap.py) and where sweeps run (bench/executor.py): the axes,
two perturbations in one run, the cells, the files, and the Dask executor giving the local
pool's results."""
import csv
import json
import os
import random

import pytest

from pendubot_model import load_plant
from pendubot_tools.bench import executor, robustmap
from pendubot_tools.bench import robustness as rb


def test_axes_parse_with_units_and_refuse_what_they_cannot_mean():
    a = robustmap.parse_axis("theta3=-30%:30%:13")
    assert a.name == "theta3" and len(a.values) == 13
    assert a.values[0] == -0.3 and a.values[6] == 0.0 and a.values[-1] == 0.3
    d = robustmap.parse_axis("delay=0:40ms:9")
    assert d.values == (0.0, 0.005, 0.01, 0.015, 0.02, 0.025, 0.03, 0.035, 0.04)
    assert robustmap.parse_axis("friction=0:10:3").values == (0.0, 5.0, 10.0)
    assert robustmap.parse_axis("torque_limit=-0.5:0:2").unit.startswith("u_max")
    for bad, why in (("theta9=-1:1:3", "unknown perturbation"), ("delay", "NAME=LO:HI:N"),
                     ("delay=0:40ms", "LO:HI:N"), ("delay=0:4x:3", "not a number"),
                     ("delay=1:0:3", "HI >= LO"), ("delay=0:1:1", "N >= 2"),
                     ("delay=0:1:two", "integer")):
        with pytest.raises(ValueError, match=why):
            robustmap.parse_axis(bad)


def test_two_perturbations_compose_in_one_run():
    """The x axis's then the y axis's: a plant perturbation on top of another, a plant
    perturbation with a path one, each as bench robustness makes it alone."""
    p = load_plant("block1996_energy")
    rng = random.Random(1)
    pert, extra = rb.make_perturbation(p, "theta3", 0.2, rng, 5.0)
    pert, extra = rb.make_perturbation(p, "friction", 2.0, rng, 5.0, None, pert, extra)
    pert, extra = rb.make_perturbation(p, "delay", 0.02, rng, 5.0, None, pert, extra)
    assert abs(pert.plant_true.theta[2] / p.theta[2] - 1.2) < 1e-12
    alone = rb.make_perturbation(p, "friction", 2.0, rng, 5.0)[0].plant_true
    assert pert.plant_true.fv == alone.fv and pert.plant_true.fc == alone.fc
    assert pert.delay == 0.02 and extra["measurement_delay"] == 0.02
    lim = rb.make_perturbation(p, "torque_limit", -0.5, rng, 5.0)[0].plant_true
    assert lim.u_max == 0.5 * p.u_max and lim.theta == p.theta
    # two physical parameters: the rig's theta rebuilt from both
    ph = rb.perturb.physical_params("kourtikakis2014_physical")
    kp = load_plant("kourtikakis2014_physical")
    phys = dict(ph)
    both, _ = rb.make_perturbation(kp, "m2", 0.1, rng, 5.0, phys)
    both, _ = rb.make_perturbation(kp, "l1", -0.1, rng, 5.0, phys, both, {})
    v = dict(ph, m2=ph["m2"] * 1.1, l1=ph["l1"] * 0.9)
    assert abs(both.plant_true.theta[2] * kp.input_gain - v["m2"] * v["l1"] * v["lc2"]) < 1e-12


def test_a_robustness_point_is_the_same_run_as_before():
    """run_point is run_perturbed with its one perturbation: same seed, same outcome (the
    bench robustness figures do not move)."""
    job = ("quanser_mck", "top", "theta2", 0.25, 1, 3.0, {"rate": 500.0})
    a = rb.run_point(job)
    b = rb.run_perturbed("quanser_mck", "top", (("theta2", 0.25),), 1, 3.0, {"rate": 500.0})
    for k in ("success", "x_end", "settled_at", "error"):
        assert a[k] == b[k]
    assert a["criterion"] == "theta2" and a["level"] == 0.25


def test_a_map_writes_its_cells_as_png_json_and_csv(tmp_path):
    x = robustmap.parse_axis("theta3=-25%:25%:2")
    y = robustmap.parse_axis("delay=0:20ms:2")
    res = robustmap.run(["quanser_mck"], ["top"], x, y, runs=1, T=3.0, workers=1)
    assert len(res["results"]) == 4
    files = robustmap.write(res, str(tmp_path))
    assert sorted(p.rsplit(".", 1)[1] for p in files) == ["csv", "json", "png"]
    rows = list(csv.DictReader(open(tmp_path / "map_quanser_mck_top.csv")))
    assert {(float(r["x"]), float(r["y"])) for r in rows} == {
        (-0.25, 0.0), (-0.25, 0.02), (0.25, 0.0), (0.25, 0.02)}
    js = json.load(open(tmp_path / "map_quanser_mck_top.json"))
    assert js["x"] == "theta3" and js["y"] == "delay" and len(js["cells"]) == 4
    for r, c in zip(rows, js["cells"]):
        assert int(r["runs"]) == 1 and float(r["fraction"]) == c["fraction"]
    assert (tmp_path / "map_quanser_mck_top.png").stat().st_size > 5000
    lo, hi = robustmap.wilson(3, 4)
    assert 0.2 < lo < 0.75 < hi <= 1.0 and robustmap.wilson(0, 4)[0] == 0.0


def _outcomes(results):
    return [(r["rig"], r["target"], r["criterion"], r["level"], r["run"], r["success"],
             r["x_end"], r["settled_at"], r["error"]) for r in results]


def test_dask_gives_the_local_pools_results():
    """The same sweep on the local process pool and on a 2-worker Dask LocalCluster: the
    same runs, bit for bit, in the same order."""
    pytest.importorskip("dask.distributed")
    kw = dict(runs_per_point=1, workers=2, T=3.0, rigs=("block1996_energy",),
              targets=("top",), physical_rigs=(), criteria=("theta3", "delay"))
    local = rb.sweep(**kw)
    dask = rb.sweep(executor="dask", **kw)
    assert local["runs"] == dask["runs"] == 9 and dask["executor"] == "dask"
    assert _outcomes(local["results"]) == _outcomes(dask["results"])
    assert any(r["x_end"] for r in local["results"])


def test_the_executor_keeps_the_jobs_order_and_refuses_a_scheduler_without_dask():
    jobs = list(range(23))
    assert executor.run_jobs(abs, [-j for j in jobs], workers=2, chunksize=3) == jobs
    assert executor.run_jobs(abs, [-j for j in jobs], workers=1) == jobs
    with pytest.raises(ValueError, match="needs --executor dask"):
        executor.run_jobs(abs, jobs, scheduler="tcp://127.0.0.1:1")
    with pytest.raises(ValueError, match="one of local, dask"):
        executor.run_jobs(abs, jobs, executor="ray")


def _env(name):
    return os.environ.get(name)


def test_the_pools_workers_start_with_a_single_threaded_blas(monkeypatch):
    """The pool's workers get the BLAS thread variables at 1 where the caller left them
    unset; the caller's own value stays, and the caller's environment is as it was after."""
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    monkeypatch.delenv("MKL_NUM_THREADS", raising=False)
    got = executor.run_jobs(_env, list(executor.BLAS_THREADS), workers=2)
    assert got == ["1", "3", "1"]
    assert "OPENBLAS_NUM_THREADS" not in os.environ and os.environ["OMP_NUM_THREADS"] == "3"
