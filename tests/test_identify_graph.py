"""A run recorded from the real node graph identifies the plant it came from:
`pendubot up` in the excitation mode with a bag, then `pendubot identify`."""
import json
import subprocess
import sys

import numpy as np

from pendubot_model import load_plant

PENDUBOT = [sys.executable, '-m', 'pendubot_tools.cli']


def test_identify_from_a_recorded_graph_run(ros_env, tmp_path):
    run = subprocess.run(PENDUBOT + [
        'up', '--headless', '--plant', 'block1996_energy', '--duration', '10',
        '-p', 'controller.start_mode=excitation', '-p', 'controller.excitation_type=sine',
        # the fit takes the sampled effort as held until the next sample. With the sim's
        # step at the sample rate a command acts from the sample after its arrival, so that
        # holds at any transport latency (with 1 kHz steps a command lands between two
        # samples, later the busier the machine); a command timeout between two samples (a
        # scheduling hiccup) would break it too, so the run allows the longest the sim takes
        '-p', 'sim.step_rate=200.0', '-p', 'sim.command_timeout=0.05',
        '--record', str(tmp_path / 'run')], env=ros_env, capture_output=True, text=True, timeout=180)
    assert run.returncode == 0, run.stderr[-3000:]
    summary = json.loads(run.stdout.strip().splitlines()[-1])
    # a staleness cut-off would have zeroed the excitation
    assert not [f for f in summary['faults'] if f.startswith('stale_')], json.dumps(summary)
    fitted = tmp_path / 'fitted.yaml'
    fit = subprocess.run(PENDUBOT + [
        'identify', str(tmp_path / 'run' / 'bag'), '--mode', 'excitation',
        '--unit-of', 'block1996_energy', '--method', 'simulation-error', '-o', str(fitted)],
        env=ros_env, capture_output=True, text=True, timeout=300)
    assert fit.returncode == 0, fit.stdout[-2000:] + fit.stderr[-2000:]
    true, got = load_plant('block1996_energy'), load_plant(str(fitted))
    err = np.abs(np.array(got.theta) / np.array(true.theta) - 1.0)
    print('relative errors theta1..5:', np.round(err * 100, 3), '%')
    # 2 % is the bound for pure-sim runs (tests/test_identification.py); a graph run adds the
    # transport latency between a command and its application, which the fit does not model
    assert np.all(err < 0.05), err


def test_identify_refuses_a_record_without_excitation(ros_env, tmp_path):
    run = subprocess.run(PENDUBOT + [
        'up', '--headless', '--plant', 'block1996_energy', '--duration', '2',
        '-p', 'controller.start_mode=idle', '--record', str(tmp_path / 'run')],
        env=ros_env, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-3000:]
    fit = subprocess.run(PENDUBOT + ['identify', str(tmp_path / 'run' / 'bag'), '--unit-of',
                                     'block1996_energy'], env=ros_env, capture_output=True, text=True,
                         timeout=120)
    assert fit.returncode == 2 and 'no excitation' in fit.stderr
