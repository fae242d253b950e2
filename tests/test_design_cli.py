"""`pendubot design` CLI (pendubot_tools.design_cli)."""
import os
import sys

import json
import math
import subprocess

import numpy as np
import pytest

from pendubot_tools.design_cli import main
from pendubot_control.design import thesis_to_project

KEYS = {"plant", "state_order", "q_eq", "u_eq", "A", "B", "K", "input_unit"}


def _run(capsys, argv):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_thesis_top_json(capsys):
    code, out, err = _run(capsys, ["--plant", "block1996_energy", "--at", "top", "--method", "dlqr",
                                   "--Ts", "0.005", "--Q", "1,1,0,0", "--R", "1", "--json"])
    assert code == 0, err
    lines = out.strip().splitlines()
    assert len(lines) > 2  # human summary first
    data = json.loads(lines[-1])
    assert KEYS <= set(data)
    assert data["plant"] == "block1996_energy"
    assert data["state_order"] == ["q1", "q2", "dq1", "dq2"]
    assert data["q_eq"] == pytest.approx([math.pi, 0.0])
    assert data["u_eq"] == 0.0 and data["input_unit"] == "V"
    assert np.asarray(data["A"]).shape == (4, 4) and len(data["B"]) == 4
    assert data["B"] == pytest.approx([0, 0, 15.9549, -29.3596], rel=1e-3)
    np.testing.assert_allclose(data["K"], thesis_to_project([-32.68, -7.14, -32.76, -4.88]), rtol=1e-2)
    assert "K_discrete" not in data  # dlqr's K is already the discrete gain


def test_acker_gives_K_discrete(capsys):
    code, out, _ = _run(capsys, ["--plant", "kourtikakis2014", "--q1", repr(math.pi / 2 + math.pi / 3),
                                 "--method", "acker", "--Ts", "0.0008",
                                 "--poles=-7.5+2j,-7.5-2j,-8.5,-8", "--json"])
    assert code == 0
    data = json.loads(out.strip().splitlines()[-1])
    np.testing.assert_allclose(data["K_discrete"], [-1.2348, -1.3391, -0.2231, -0.1458], rtol=1e-2)
    assert data["u_eq"] == pytest.approx(0.151, abs=1e-3) and data["input_unit"] == "N*m"


@pytest.mark.parametrize("plant, at", [("block1996_energy", "top"), ("quanser_mck", "mid")])
def test_output_feedback(capsys, plant, at):
    """Seed 002 sec. 3.1.2: the observers' gains, the compensator's coefficients and
    closed-loop poles, P(s)'s poles and zeros (a right-half-plane zero at the up
    configurations), printed and in the JSON."""
    code, out, err = _run(capsys, ["--plant", plant, "--at", at, "--method", "compensator",
                                   "--Ts", "0.002", "--json"])
    assert code == 0, err
    for text in ("P(s) = q1/u", "right-half-plane zero", "observer luenberger", "observer reduced",
                 "G(s):", "sampled closed loop poles"):
        assert text in out
    of = json.loads(out.strip().splitlines()[-1])["output_feedback"]
    assert of["rhp_zero"] > 0 and len(of["P_poles"]) == 4 and len(of["P_zeros"]) == 2
    assert np.asarray(of["luenberger"]["L"]).shape == (4, 2)
    assert np.asarray(of["reduced"]["L"]).shape == (2, 2)
    c = of["compensator"]
    assert len(c["b_s"]) == 4 and len(c["a_s"]) == 4 and c["a_s"][0] == 1.0
    assert len(c["sampled_poles"]) == 7 and max(re for re, _ in c["sampled_poles"]) < 0
    assert of["observability_margin_q"] > 1e-3 and of["observability_margin_q1"] > 1e-3


def test_output_feedback_needs_Ts(capsys):
    code, _, err = _run(capsys, ["--plant", "block1996_energy", "--at", "top", "--method", "lqr",
                                 "--output-feedback"])
    assert code == 2 and "--Ts" in err


def test_no_json_flag(capsys):
    code, out, _ = _run(capsys, ["--plant", "block1996_energy", "--at", "mid", "--method", "lqr"])
    assert code == 0 and "K =" in out and not out.strip().splitlines()[-1].startswith("{")


@pytest.mark.parametrize("argv, reason", [
    (["--plant", "nope", "--at", "top", "--method", "lqr"], "unknown plant"),
    (["--plant", "block1996_energy", "--q1", "1.5707963267948966", "--method", "lqr"], "uncontrollable"),
    (["--plant", "block1996_energy", "--at", "top", "--method", "lqr", "--Q", "1,2,3"], "--Q"),
    (["--plant", "block1996_energy", "--at", "top", "--method", "lqr", "--Q", "1,a,3,4"], "--Q"),
    (["--plant", "block1996_energy", "--at", "top", "--method", "acker", "--poles=-1,-2"], "--poles"),
    (["--plant", "block1996_energy", "--at", "top", "--method", "acker", "--poles=-1,-2,x,-4"], "--poles"),
    (["--plant", "block1996_energy", "--at", "top", "--method", "dlqr"], "Ts"),
    (["--plant", "block1996_energy", "--method", "lqr"], "--q1"),
    (["--plant", "block1996_energy", "--at", "top", "--q1", "1", "--method", "lqr"], "not allowed"),
    (["--plant", "block1996_energy", "--at", "top", "--method", "nope"], "--method"),
    # what the controller node refuses, and non-finite values (no traceback)
    (["--plant", "block1996_energy", "--at", "top", "--method", "lqr", "--Q=-1,1,1,1"], "--Q: weights[0]"),
    (["--plant", "block1996_energy", "--at", "top", "--method", "lqr", "--R=0"], "--R: weights"),
    (["--plant", "block1996_energy", "--q1", "inf", "--method", "lqr"], "--q1: must be a finite"),
    (["--plant", "block1996_energy", "--q1", "nan", "--method", "lqr"], "--q1: must be a finite"),
    (["--plant", "block1996_energy", "--at", "top", "--method", "dlqr", "--Ts", "inf"], "--Ts: must be"),
    (["--plant", "block1996_energy", "--at", "top", "--method", "place", "--poles=nan,-1,-2,-3"],
     "--poles: must be finite"),
])
def test_errors_exit_2(capsys, argv, reason):
    code, out, err = _run(capsys, argv + ["--json"])
    assert code == 2
    assert reason in err and "error" in err
    assert "{" not in out


@pytest.mark.process
def test_python_dash_m(tmp_path):

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [os.path.join(root, "src", d)
         for d in ("pendubot_model", "pendubot_control", "pendubot_bringup", "pendubot_tools")]
        + [env.get("PYTHONPATH", "")])
    r = subprocess.run([sys.executable, "-m", "pendubot_tools.design_cli", "--plant", "quanser_mck",
                        "--at", "top", "--method", "lqr", "--json"], capture_output=True, text=True,
                       env=env, timeout=60)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout.strip().splitlines()[-1])["plant"] == "quanser_mck"
    r = subprocess.run([sys.executable, "-m", "pendubot_tools.design_cli", "--plant", "x"],
                       capture_output=True, text=True, env=env, timeout=60)
    assert r.returncode == 2 and "error" in r.stderr
