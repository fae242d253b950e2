"""docs/library.md's worked example: its first python block drives the controller from a
plain simulation loop through a swing-up and prints whether the arm balances. Run in this
process (the test environment) and, as a ``process`` test, in a fresh venv with no ROS after
``pip install ./src/pendubot_model ./src/pendubot_control``."""
import os
import re
import shutil
import subprocess
import venv
from pathlib import Path

import pytest
import yaml

from pendubot_model.paramspec import node_section

ROOT = Path(__file__).resolve().parents[1]
BALANCED = "balanced: True"


def first_python_block() -> str:
    text = (ROOT / "docs" / "library.md").read_text()
    m = re.search(r"^```python\n(.*?)^```", text, re.S | re.M)
    assert m, "docs/library.md has no python block"
    return m.group(1)


def _clean_env() -> dict:
    """No ROS and no project paths: what a researcher's shell has."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "AMENT_PREFIX_PATH", "PENDUBOT_CONFIG_DIR",
                        "LD_LIBRARY_PATH", "CMAKE_PREFIX_PATH")}
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


def _run_example(python, cwd: Path) -> str:
    script = cwd / "example.py"
    script.write_text(first_python_block())
    out = subprocess.run([str(python), str(script)], cwd=cwd, env=_clean_env(),
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_example_balances(capsys):
    exec(compile(first_python_block(), "docs/library.md", "exec"), {"__name__": "__main__"})
    assert BALANCED in capsys.readouterr().out


@pytest.mark.process
def test_example_in_a_fresh_venv_without_ros(tmp_path):
    # copies with the symlinked plant data resolved, so that pip builds outside the tree
    src = tmp_path / "src"
    for pkg in ("pendubot_model", "pendubot_control"):
        shutil.copytree(ROOT / "src" / pkg, src / pkg,
                        ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=True).create(env_dir)
    py = env_dir / "bin" / "python"
    pip = subprocess.run(
        [str(py), "-m", "pip", "install", "--quiet", "--no-compile",
         "-c", str(ROOT / "constraints.txt"), "./pendubot_model", "./pendubot_control"],
        cwd=src, env=_clean_env(), capture_output=True, text=True, timeout=600)
    assert pip.returncode == 0, pip.stderr[-4000:]
    probe = subprocess.run(
        [str(py), "-c", "import importlib.util as u, pendubot_model as m;"
         "from pendubot_control.parameters import ControllerConfig as C;"
         "print(u.find_spec('rclpy') is None, m.config_dir(),"
         " C.for_plant('block1996_energy').energy_margin)"],
        cwd=tmp_path, env=_clean_env(), capture_output=True, text=True, timeout=60)
    assert probe.returncode == 0, probe.stderr
    no_ros, cfg, margin = probe.stdout.split()
    assert no_ros == "True"
    assert Path(cfg) == _shipped_data(env_dir), "plant files not found in the installed package"
    overlay = yaml.safe_load((ROOT / "config" / "controller" / "block1996_energy.yaml").read_text())
    assert float(margin) == node_section(overlay, "controller")["energy_margin"], \
        "the rig's controller overlay was not found"
    assert BALANCED in _run_example(py, tmp_path)


def _shipped_data(env_dir: Path) -> Path:
    (site,) = (env_dir / "lib").glob("python3*/site-packages")
    return site / "pendubot_model" / "data"
