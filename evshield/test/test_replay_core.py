"""Replay timeline and controller re-evaluation on a synthetic bag (no ROS)."""

import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from evshield_base import contract
from evshield.recorder_core import BagWriter
from evshield.replay import ReplayError, build_cores, evaluate, schedule, timeline

pytest.importorskip("observer_node.core")
pytest.importorskip("defender_node.core")

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
JS = "sensor_msgs/msg/JointState"
N_GEN, N_X = 10, 4
N_U = 2 * len(contract.EV_BUSES)


@pytest.fixture
def gain_files(tmp_path):
    """Two full-order gain files (K and 2 K) for a synthetic plant."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "grid_sim_node" / "test"))
    import synthetic

    rng = np.random.default_rng(3)
    A = -np.eye(N_X) + 0.1 * rng.standard_normal((N_X, N_X))
    B = 1e-4 * rng.standard_normal((N_X, N_U))
    C = 0.05 * rng.standard_normal((N_GEN, N_X))
    L = 0.5 * rng.standard_normal((N_X, N_GEN))
    K = 50.0 * rng.standard_normal((N_U, N_X))
    a = synthetic.save_gains(tmp_path / "a", K, L, A, B, C, 0.01, controller="a")
    b = synthetic.save_gains(tmp_path / "b", 2 * K, L, A, B, C, 0.01, controller="b")
    return a, b


def stamp(ns):
    return T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)


def js(seq, ns, values, names, effort):
    return TS.serialize_cdr(T[JS](header=T["std_msgs/msg/Header"](stamp=stamp(ns), frame_id=str(seq)),
                                  name=list(names), position=np.asarray(values, float),
                                  velocity=np.zeros(0), effort=np.asarray(effort, float)), JS)


def make_bag(path, gain, n=300, case_hash=None, commands=True):
    """Frames with a disturbance at frame 100, and the commands gain ``gain`` gives for them
    (``case_hash``: the grid case in the bag's metadata, as the recorder keeps it; without
    ``commands``, the frames only, as an open-loop run records them)."""
    obs, dfd, _ = build_cores(gain, 0.01, {})
    gens = [f"G{i}" for i in range(30, 30 + N_GEN)]
    t = np.arange(n)
    dev = np.where(t >= 100, 0.08 * np.exp(-(t - 100) / 80.0), 0.0)[:, None] * np.linspace(0.8, 1.2, N_GEN)
    w = BagWriter(path, custom={"case_hash": case_hash} if case_hash else None)
    w.add_topic("/clock", "rosgraph_msgs/msg/Clock")
    w.add_topic(contract.PMU.name, JS)
    w.add_topic(contract.EV_COMMAND.name, JS)
    prev = None
    for seq in range(n):
        ns = seq * 10_000_000
        f = 60.0 + dev[seq]
        stat = np.zeros(N_GEN)
        if prev is not None:
            obs.on_command(seq - 1, prev)
        x = obs.on_frame(seq, f, stat)
        cmd = dfd.on_pmu(seq, ns, f, stat, N_GEN) or dfd.on_estimate(seq, ns, x)
        prev = cmd.u
        log = 10**12 + seq * 3_000_000   # recorded 3.33x faster than real time
        w.write("/clock", TS.serialize_cdr(T["rosgraph_msgs/msg/Clock"](clock=stamp(ns)),
                                           "rosgraph_msgs/msg/Clock"), log)
        w.write(contract.PMU.name, js(seq, ns, f, gens, stat), log + 1)
        if commands:
            w.write(contract.EV_COMMAND.name, js(seq, ns, cmd.u, contract.ev_channel_names(),
                                                 cmd.flags), log + 2)
    w.close()
    return dfd.counters.engagements


def test_same_controller_gives_no_difference(tmp_path, gain_files):
    a, b = gain_files
    assert make_bag(tmp_path / "bag", a) >= 1
    ev = evaluate(tmp_path / "bag", a, defender_params={})
    assert ev.frames == 300 and ev.missing == 0
    assert ev.max_abs.max() < 1e-12 and ev.engagement_mismatch == 0
    assert ev.first_engaged_recorded_s == ev.first_engaged_new_s == pytest.approx(1.0)
    assert "P rms MW" in ev.format() and len(ev.per_bus()) == len(contract.EV_BUSES)


def test_other_controller_differs(tmp_path, gain_files):
    a, b = gain_files
    make_bag(tmp_path / "bag", a)
    ev = evaluate(tmp_path / "bag", b, defender_params={})
    assert ev.max_abs.max() > 0 and ev.controller == "b"
    d = ev.to_dict()
    assert d["frames"] == 300 and len(d["per_bus"]) == 19
    with pytest.raises(ReplayError, match="observer_input"):
        evaluate(tmp_path / "bag", b, observer_input="maybe")


def test_timeline_follows_the_recorded_clock(tmp_path, gain_files):
    make_bag(tmp_path / "bag", gain_files[0], n=50)
    entries = timeline(tmp_path / "bag")
    assert {e.topic for e in entries} == {"/clock", contract.PMU.name, contract.EV_COMMAND.name}
    pmu = [e for e in entries if e.topic == contract.PMU.name]
    assert [e.sim_ns for e in pmu] == [k * 10_000_000 for k in range(50)]
    offsets = [o for o, e in schedule(entries, rate=2.0) if e.topic == contract.PMU.name]
    assert offsets[-1] == pytest.approx(49 * 0.01 / 2)
    only = timeline(tmp_path / "bag", include=[contract.PMU.name])
    assert {e.topic for e in only} == {contract.PMU.name}
    with pytest.raises(ReplayError, match="rate"):
        list(schedule(entries, 0.0))


def test_timeline_needs_a_clock(tmp_path):
    w = BagWriter(tmp_path / "bag")
    w.add_topic(contract.PMU.name, JS)
    w.write(contract.PMU.name, js(0, 0, [60.0], ["G1"], [0.0]), 1)
    w.close()
    with pytest.raises(ReplayError, match="no /clock"):
        timeline(tmp_path / "bag")


def test_a_bag_takes_gain_files_of_its_own_case_only(tmp_path, gain_files):
    """The recorder keeps the run's case hash; --evaluate refuses a gain file for another case
    with the gain file loader's one line, and takes one for the same case."""
    from offline_synthesis.errors import GainFileError

    a, _ = gain_files                       # made for case "synthetic"
    make_bag(tmp_path / "other", a, n=50, case_hash="cfabe97bb195")
    with pytest.raises(GainFileError, match=r"gain file a: made for case 'synthetic', not the "
                                            r"case in use 'cfabe97bb195'"):
        evaluate(tmp_path / "other", a, defender_params={})
    make_bag(tmp_path / "own", a, n=50, case_hash="synthetic")
    assert evaluate(tmp_path / "own", a, defender_params={}).frames == 50


def test_a_bag_without_commands_is_refused_in_one_line(tmp_path, gain_files):
    a, _ = gain_files
    make_bag(tmp_path / "bag", a, n=50, commands=False)
    with pytest.raises(ReplayError, match=r"no EV command recorded \(an open-loop run"):
        evaluate(tmp_path / "bag", a)
