"""``pendubot plot`` / plot_run: a PNG of a run from a small synthetic bag."""
import os
import sys

if not os.environ.get("AMENT_PREFIX_PATH"):
    os.environ["AMENT_PREFIX_PATH"] = sys.prefix

import numpy as np
import pytest

from pendubot_tools import plot
from pendubot_tools.rundata import read_run, write_run_bag
from pendubot_control import excitation as ex
from pendubot_control import identification as idn
from pendubot_model import load_plant

PNG = b"\x89PNG\r\n\x1a\n"


def _synthetic(duration=4.0):
    p = load_plant("block1996_energy")

    def sig(t):
        return ex.chirp(t - 0.5, 1.0, 0.2, 3.0, 3.0) if 0.5 <= t < 3.5 else 0.0
    d = idn.simulate_excitation(p, sig, duration)
    t = d["t"]
    modes = np.where(t < 0.5, "idle", np.where(t < 3.5, "excitation", "balance")).astype(object)
    xs = np.zeros((len(t), 4))
    xs[t >= 3.5, 0] = 0.1
    state = dict(t=t, mode=modes, x_hat=d["x"], x_setpoint=xs, u=d["u"], effort=d["effort"],
                 saturated=np.abs(d["u"]) > 0.98)
    return d, state


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    d, state = _synthetic()
    path = tmp_path_factory.mktemp("plot") / "run_bag"
    write_run_bag(path, d["t"], d["q"], d["effort"], state=state)
    return path, d, state


def test_read_run_round_trip(bag):
    path, d, state = bag
    run = read_run(path)
    np.testing.assert_allclose(run["t"], d["t"] - d["t"][0], atol=1e-9)
    np.testing.assert_allclose(run["q"], d["q"])
    np.testing.assert_allclose(run["effort"], d["effort"])
    assert run["dq"] is None                     # like the rig: no velocities published
    assert list(run["mode"][:2]) == ["idle", "idle"] and run["mode"][-1] == "balance"
    np.testing.assert_allclose(run["x_hat"], d["x"])
    assert run["x_setpoint"][-1, 0] == pytest.approx(0.1)


def test_plot_cli_writes_png(bag, tmp_path):
    path, _, _ = bag
    out = tmp_path / "run.png"
    assert plot.main([str(path), "-o", str(out)]) == 0
    data = out.read_bytes()
    assert data[:8] == PNG
    assert 20_000 < len(data) < 3_000_000
    w, h = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    assert w >= 800 and h >= 600


def test_plot_run_panels(bag, tmp_path):
    path, _, _ = bag
    fig = plot.plot_run(read_run(path), tmp_path / "p.png")
    axes = {ax.get_label(): ax for ax in fig.axes}
    assert set(plot.PANELS) <= set(axes)
    assert "angle" in axes["angles"].get_ylabel()
    assert "velocity" in axes["velocities"].get_ylabel()
    assert "N·m" in axes["input"].get_ylabel()
    assert axes["mode"].get_xlabel() == "time (s)"
    labels = {ln.get_label() for ln in axes["angles"].get_lines()}
    assert {"q1", "q2", "q1 setpoint", "q2 setpoint"} <= labels
    vlabels = [ln.get_label() for ln in axes["velocities"].get_lines()]
    assert any("x_hat" in s for s in vlabels)
    ilabels = {ln.get_label() for ln in axes["input"].get_lines()}
    assert {"applied (joint_states)", "controller command"} <= ilabels
    mode_texts = {t.get_text() for t in axes["mode"].texts}
    assert {"idle", "excitation", "balance"} <= mode_texts
    # shaded mode bands on the data panels (one per mode run)
    assert len(axes["angles"].patches) == 3
    # all panels share the time axis
    assert axes["mode"].get_shared_x_axes().joined(axes["mode"], axes["angles"])


def test_plot_without_controller_state(tmp_path):
    d, _ = _synthetic(2.0)
    fig = plot.plot_run({"t": d["t"], "q": d["q"], "effort": d["effort"]}, tmp_path / "q.png")
    axes = {ax.get_label(): ax for ax in fig.axes}
    vlabels = [ln.get_label() for ln in axes["velocities"].get_lines()]
    assert any("differentiated" in s for s in vlabels)
    # the differentiated velocity tracks the true one
    v = axes["velocities"].get_lines()[0].get_ydata()
    assert np.sqrt(np.mean((v - d["x"][:, 2]) ** 2)) < 0.05
    assert (tmp_path / "q.png").read_bytes()[:8] == PNG


def test_mode_intervals():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    assert plot.mode_intervals(t, ["idle", "idle", "swingup", "balance"], 4.0) == [
        ("idle", 0.0, 2.0), ("swingup", 2.0, 3.0), ("balance", 3.0, 4.0)]


@pytest.mark.parametrize("extra, says", [
    (["--t0", "1000"], "--t0/--t1: no joint sample in [1000.0, None]"),
    (["--dpi", "0"], "--dpi: must be a positive integer"),
    (["-o", "/nonexistent-folder/x.png"], "folder /nonexistent-folder does not exist"),
])
def test_plot_cli_bad_input_is_one_line_and_exit_2(bag, tmp_path, capsys, extra, says):
    path, _, _ = bag
    argv = [str(path), "-o", str(tmp_path / "x.png")] + extra
    assert plot.main(argv) == 2
    err = capsys.readouterr().err
    assert says in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def _bag_of(path, topics):
    """A bag with ``topics``: name -> (type, message) written three times."""
    from rclpy.serialization import serialize_message
    from pendubot_bag import BagWriter
    w = BagWriter(path)
    for name, (typ, _m) in topics.items():
        w.add_topic(name, typ)
    for k in range(3):
        for name, (_typ, m) in topics.items():
            w.write(name, serialize_message(m), 1_000_000 * (k + 1))
    w.close()
    return path


def test_plot_of_joint_states_recorded_as_another_type_names_both(tmp_path, capsys):
    from std_msgs.msg import String
    bag = _bag_of(tmp_path / "b", {"/joint_states": ("std_msgs/msg/String", String(data="x"))})
    with pytest.raises(ValueError, match="/joint_states is recorded as std_msgs/msg/String, "
                                         "not sensor_msgs/msg/JointState"):
        read_run(bag)
    assert plot.main([str(bag), "-o", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert "recorded as std_msgs/msg/String" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.png").exists()


def test_plot_with_controller_state_of_another_type_keeps_the_joint_panels(tmp_path):
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    js = JointState(name=["shoulder", "elbow"], position=[0.1, 0.2], velocity=[0.0, 0.0],
                    effort=[0.0, 0.0])
    bag = _bag_of(tmp_path / "b", {"/joint_states": ("sensor_msgs/msg/JointState", js),
                                   "/controller/state": ("std_msgs/msg/String", String(data="x"))})
    with pytest.warns(RuntimeWarning, match="/controller/state is recorded as std_msgs/msg/String"):
        run = read_run(bag)
    assert len(run["t"]) == 3 and run["state_t"] is None
    np.testing.assert_allclose(run["q"], [[0.1, 0.2]] * 3)


def test_a_run_opens_its_bag_once_so_a_bag_warning_comes_once(bag, tmp_path):
    """rig_topics and read_run on one open reader: a metadata.yaml of the wrong shape is
    warned about once, not once per pass over the bag."""
    import shutil
    import warnings
    import yaml
    from pendubot_tools.rundata import open_bag, rig_topics
    path, _, _ = bag
    copy = tmp_path / "run_bag"
    shutil.copytree(path, copy)
    meta = yaml.safe_load((copy / "metadata.yaml").read_text())
    meta["rosbag2_bagfile_information"]["relative_file_paths"] = 7
    (copy / "metadata.yaml").write_text(yaml.safe_dump(meta))
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        reader = open_bag(copy)
        run = read_run(reader, *rig_topics(reader))
    assert len(run["t"]) > 100
    assert sum("metadata.yaml ignored" in str(w.message) for w in seen) == 1, seen
