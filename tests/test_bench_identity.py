"""The robustness sweep's runs are bit-identical whatever path computes them.

A fixed set of short runs (every rig of the sweep, both targets, swing-up and balance,
plant, input-path and measurement perturbations, a map's two axes, settle stop on and off)
is run two ways in this process: the sweep's path (``robustness.run_perturbed``, which
records only what its verdict reads, with the model's step compiled as the sweeps' workers
run it, ``executor._chunk``) and the reference path (``perturb.run`` recording every
control step, then the verdict from that record, the model in Python). Their final states,
verdicts and settle times must agree to the last bit. ``tests/data/bench_identity.json`` holds the
digests of the same runs as the code computed them on the machine it names
(``python tests/test_bench_identity.py --write`` rewrites it); on that machine the runs
must reproduce them too (another CPU or libm may round a last bit differently).
"""
import hashlib
import json
import math
import platform
import random
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

from pendubot_tools.bench import perturb
from pendubot_tools.bench import robustness as rb

DATA = Path(__file__).parent / "data" / "bench_identity.json"
T = 3.0
CFG = {"rate": 500.0}

# (rig, target, perturbations, run index, settle_stop)
RUNS = [
    ("block1996_energy", "top", (("nominal", 0.0),), 0, True),
    ("block1996_energy", "mid", (("nominal", 0.0),), 1, True),
    ("kourtikakis2014", "top", (("nominal", 0.0),), 0, False),
    ("kourtikakis2014", "mid", (("nominal", 0.0),), 2, True),
    ("quanser_mck", "top", (("nominal", 0.0),), 0, True),
    ("quanser_mck", "mid", (("nominal", 0.0),), 0, False),
    ("kourtikakis2014_physical", "top", (("m2", 0.125),), 0, True),
    ("kourtikakis2014_physical", "mid", (("nominal", 0.0),), 0, True),
    ("block1996_energy", "top", (("theta3", 0.25),), 0, True),
    ("kourtikakis2014", "top", (("theta3", 0.25),), 1, True),
    ("quanser_mck", "mid", (("theta1", -0.125),), 0, True),
    ("block1996_energy", "mid", (("delay", 0.02),), 0, True),
    ("quanser_mck", "top", (("vel_noise", 0.1),), 0, True),
    ("kourtikakis2014", "top", (("input_noise", 0.05),), 0, True),
    ("block1996_energy", "top", (("pulses", 2.0),), 0, True),
    ("quanser_mck", "top", (("input_lag", 0.02),), 0, True),
    ("kourtikakis2014", "mid", (("actuator", -0.25),), 0, True),
    ("quanser_mck", "top", (("friction", 2.0),), 0, True),
    ("block1996_energy", "top", (("actuator", -1.0),), 0, True),
    ("block1996_energy", "top", (("theta3", -0.3), ("delay", 0.04)), 0, True),
    ("kourtikakis2014", "top", (("torque_limit", -0.5),), 0, True),
]


def _hex(v):
    return None if v is None else float(v).hex()


def _key(run):
    rig, target, perts, idx, stop = run
    return f"{rig}|{target}|{perts}|{idx}|{stop}"


def _verdict(r):
    """What a sweep records of a run, to the last bit."""
    return {"success": r["success"], "error": r["error"], "settled_at": _hex(r["settled_at"]),
            "x_end": None if r["x_end"] is None else [_hex(v) for v in r["x_end"]]}


def reference(run):
    """The run on the reference path: every control step recorded, the verdict from the
    record (as ``run_perturbed`` makes it), and a digest of the record; the model in
    Python."""
    from pendubot_model.integrate import using_backend

    with using_backend("python"):
        return _reference(run)


def _reference(run):
    rig, target, perts, idx, stop = run
    key = "|".join(f"{c}|{lv}" for c, lv in perts)
    seed = zlib.crc32(f"{rig}|{target}|{key}|{idx}".encode())
    rng = random.Random(seed)
    from pendubot_model import load_plant

    plant = load_plant(rig)
    phys = (perturb.physical_params(rig)
            if any(c in perturb.PHYSICAL_NAMES for c, _ in perts) else None)
    cfg = dict(CFG, target=target)
    pert = extra = None
    for c, lv in perts:
        pert, extra = rb.make_perturbation(plant, c, lv, rng, T, phys, pert, extra)
    cfg.update(extra)
    ctl = rb._controller(rig, cfg)
    x0 = (rng.gauss(0.0, 0.02), rng.gauss(0.0, 0.02), 0.0, 0.0)
    res = perturb.run(plant, ctl, pert, x0=x0, T=T, seed=seed, settle_stop=stop)
    ok = perturb.success(res, ctl.setpoint[0])
    h = hashlib.sha256()
    for name in ("t", "x", "x_hat", "u"):
        h.update(np.ascontiguousarray(res[name], dtype=np.float64).tobytes())
    h.update("|".join(res["mode"]).encode())
    verdict = _verdict({"success": bool(ok), "error": None, "settled_at": res["stopped"],
                        "x_end": list(res["x_end"])})
    return verdict, h.hexdigest()


def _swept(run):
    rig, target, perts, idx, stop = run
    return _verdict(rb.run_perturbed(rig, target, perts, idx, T, CFG, "graph", stop))


def swept(run):
    """The run as a sweep's worker runs it (its chunk, the model's step as ``auto``)."""
    from pendubot_model.integrate import using_backend
    from pendubot_tools.bench.executor import _chunk

    with using_backend("python"):  # _chunk sets the worker's backend; this one goes back
        return _chunk(_swept, [run], "auto")[0]


def machine():
    """What decides a run's last bits: the CPU, Python and numpy, and the SIMD extensions
    numpy dispatches to (a virtual machine may name its CPU only "AMD EPYC", whatever the
    generation under it)."""
    from numpy._core._multiarray_umath import __cpu_features__
    from pendubot_tools.bench.cli import machine as record

    return {"machine": platform.machine(), "cpu": record()["cpu"],
            "python": platform.python_version(), "numpy": np.__version__,
            "simd": sorted(k for k, on in __cpu_features__.items() if on)}


def test_sweep_path_is_the_reference_path():
    """Every run: the sweep's verdict and final state are the reference path's, bit for bit
    (and on the machine of the stored digests, the stored ones). Where numba is installed
    the sweep's path runs the model compiled."""
    stored = json.loads(DATA.read_text())
    same_machine = stored["machine"] == machine()
    for run in RUNS:
        ref, digest = reference(run)
        assert swept(run) == ref, _key(run)
        if same_machine:
            want = stored["runs"][_key(run)]
            assert ref == want["verdict"], _key(run)
            assert digest == want["record"], _key(run)


def _backend(_job):
    from pendubot_model.integrate import backend

    return backend()


def test_a_sweeps_worker_runs_the_compiled_model_where_numba_is():
    """The chunk a worker runs sets the model's backend (``auto``: numba where it imports);
    the sweep in this process leaves the backend as it found it."""
    from pendubot_model.integrate import backend
    from pendubot_tools.bench.executor import model_backend, run_jobs

    want = model_backend("auto")
    assert run_jobs(_backend, [0, 1], workers=1, progress=False) == [want, want]
    assert run_jobs(_backend, [0], workers=1, progress=False, model="python") == ["python"]
    assert backend() == "python"
    with pytest.raises(ValueError, match="model: one of auto, python, numba"):
        run_jobs(_backend, [0], workers=1, model="fast")


def test_runs_cover_the_sweep():
    """Every seed and physical rig at both targets, swing-up and balance, both stops."""
    stored = json.loads(DATA.read_text())
    rigs = {(r[0], r[1]) for r in RUNS}
    assert rigs >= {(g, t) for g in rb.SEED_RIGS + rb.PHYSICAL_RIGS for t in rb.TARGETS}
    assert {r[4] for r in RUNS} == {True, False}
    v = [stored["runs"][_key(r)]["verdict"] for r in RUNS]
    assert any(x["success"] for x in v) and not all(x["success"] for x in v)
    assert any(x["settled_at"] is not None for x in v)
    assert all(math.isfinite(float.fromhex(c)) for x in v if x["x_end"] for c in x["x_end"])


def write():
    runs = {}
    for run in RUNS:
        verdict, digest = reference(run)
        runs[_key(run)] = {"verdict": verdict, "record": digest}
    DATA.write_text(json.dumps({"machine": machine(), "T": T, "runs": runs}, indent=1) + "\n")


if __name__ == "__main__":
    if sys.argv[1:] == ["--write"]:
        write()
    else:
        pytest.main([__file__, "-q"])
