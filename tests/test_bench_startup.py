"""`pendubot bench startup`: the milestones of a real `pendubot up` run, in order, and its
table. No test asserts a time (docs/benchmarks.md has the figures)."""
import pytest

from pendubot_tools.bench import startup

pytestmark = pytest.mark.process  # starts the node graph


def test_a_run_reports_its_milestones_in_order():
    r = startup.run_once("block1996_energy", 1.0)
    assert "error" not in r, r
    assert 0.0 < r["spawned_s"] < r["trial_s"] < r["exit_s"], r
    # the trial lasts its duration: the exit comes at least that long after its start
    assert r["exit_s"] - r["trial_s"] >= 1.0 and r["teardown_s"] >= 0.0, r
    text = startup.table({"duration_s": 1.0, "repeat": 1, "runs": [r]})
    assert "block1996_energy" in text and text.rstrip().endswith("0"), text


def test_a_failed_run_is_an_error_row():
    r = startup.run_once("no_such_rig", 1.0)
    assert "error" in r and "trial_s" not in r, r
    text = startup.table({"duration_s": 1.0, "repeat": 1, "runs": [r]})
    assert "no_such_rig" in text and "exited with" in text, text
