"""Run metrics on hand-checkable arrays; reading a run's arrays from its bag."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from evshield import metrics as mt
from evshield.metrics import (TRIP_BAND_HZ, MetricsError, RunMetrics, RunSeries, band_exit_s,
                              ev_usage, format_table, frequency_metrics, reduction, run_metrics)
from evshield.recorder_core import BagWriter, iter_raw
from evshield_base import contract


def test_frequency_metrics_by_hand():
    t = np.arange(5.0)
    d = np.array([[0, 0], [0.1, -0.4], [-0.2, 0.2], [0.1, 0.0], [0.0, 0.0]])
    m = frequency_metrics(t, d, ["G1", "G2"], window_s=(1.0, 3.0))
    assert m.max_abs_hz == pytest.approx([0.2, 0.4])
    assert m.mean_abs_hz == pytest.approx([(0.1 + 0.2 + 0.1) / 3, (0.4 + 0.2 + 0.0) / 3])
    assert m.overall_max_hz == pytest.approx(0.4)
    assert m.overall_mean_hz == pytest.approx(np.mean(m.mean_abs_hz))


@pytest.mark.parametrize("args,msg", [
    (([0, 1], [[0.0]], ["G1"]), "expected shape"),
    (([], np.zeros((0, 1)), ["G1"]), "no PMU frames"),
    (([0, 1], [[np.nan], [np.inf]], ["G1"]), "every PMU frame holds NaN"),
], ids=["shape", "empty", "nan"])
def test_frequency_metrics_bad_input(args, msg):
    with pytest.raises(MetricsError, match=msg):
        frequency_metrics(*args)


def test_nan_frames_are_left_out_and_counted():
    m = frequency_metrics([0, 1, 2], [[0.1], [np.nan], [0.2]], ["G1"])
    assert m.invalid_frames == 1 and m.frames == 2 and m.overall_max_hz == pytest.approx(0.2)


def test_ev_usage_piecewise_constant():
    # 100 MW on one bus for 36 s, then -50 MW on two buses for 36 s, until t_end = 72
    t = np.array([0.0, 36.0])
    p = np.array([[100.0, 0.0], [-50.0, -50.0]])
    u = ev_usage(t, p, 72.0)
    assert u.energy_mwh == pytest.approx(100 * 36 / 3600 + 100 * 36 / 3600)
    assert u.net_energy_mwh == pytest.approx(0.0)
    assert u.peak_mw == 100.0 and u.peak_bus_mw == 100.0
    assert ev_usage([], np.zeros((0, 2))).energy_mwh == 0.0


def test_reduction_like_the_paper():
    # paper 4.4: 1.08 Hz -> 0.065 Hz is a 93.98 % reduction
    base = frequency_metrics([0, 1], [[0, 0], [1.08, 0.5]], ["G1", "G2"])
    mit = frequency_metrics([0, 1], [[0, 0], [0.065, 0.01]], ["G1", "G2"])
    r = reduction(mit, base)
    assert r.max_pct == pytest.approx(100 * (1 - 0.065 / 1.08))
    assert r.per_gen_max_pct == pytest.approx([100 * (1 - 0.065 / 1.08), 98.0])
    with pytest.raises(MetricsError, match="names differ"):
        reduction(mit, frequency_metrics([0], [[0.1]], ["X"]))


def series(dev, ev=None):
    t = np.arange(len(dev)) * 0.01
    f = 60.0 + np.asarray(dev, float)
    evp = np.zeros((len(dev), 4)) if ev is None else ev
    return RunSeries(t, f, ("G1", "G2"), t, evp, ("P3", "Q3", "P4", "Q4"),
                     {"missed_deadlines": "3", "state": "finished"})


def test_run_metrics_table_and_json(tmp_path):
    dev = np.zeros((100, 2))
    dev[50:, 0] = -0.02
    ev = np.zeros((100, 4))
    ev[50:, 0] = 10.0   # P3
    ev[50:, 1] = 99.0   # Q3: not active power
    base = series(dev * 10)
    m = run_metrics(series(dev, ev), window_start_s=0.5, baseline=base)
    assert isinstance(m, RunMetrics) and m.missed_deadlines == 3
    assert m.ev.peak_mw == 10.0
    assert m.reduction.max_pct == pytest.approx(90.0)
    text = format_table(m)
    assert "G1" in text and "overall" in text and "90.0%" in text and "missed deadlines: 3" in text
    m.write_json(tmp_path / "m.json", {"scenario": "x"})
    import json
    d = json.loads((tmp_path / "m.json").read_text())
    assert d["reduction_pct"]["max"] == pytest.approx(90.0) and d["scenario"] == "x"
    assert d["overall"]["max_abs_dev_hz"] == pytest.approx(0.02)
    assert d["trip_band"] == {"band_hz": list(TRIP_BAND_HZ), "left_s": None}


def test_band_exit_is_the_first_frame_outside_the_paper_band():
    t = np.arange(6) * 0.1
    f = np.full((6, 2), 60.0)
    assert band_exit_s(t, f) is None
    f[3, 1] = 61.51                       # over 61.5 Hz at 0.3 s
    f[4, 0] = 57.0
    assert band_exit_s(t, f) == pytest.approx(0.3)
    f[3, 0] = np.nan                      # a frame with NaN is left out (an invalid frame)
    assert band_exit_s(t, f) == pytest.approx(0.4)
    assert band_exit_s(t[:0], f[:0]) is None


def test_ev_impact_per_ev_energy_range_and_cost():
    from evshield.metrics import ev_impact
    # two buses of 2.4 MW (100 EVs of 24 kW each); bus 1 unused
    t = np.array([0.0, 10.0, 20.0])
    p = np.array([[-1.2, 0.0], [1.2, 0.0], [0.0, 0.0]])      # -12 kW per EV for 10 s, then +12 kW
    imp = ev_impact(t, p, [2.4, 2.4], 24.0, t_end_s=30.0)
    assert imp.evs == 100 and imp.engaged_s == 20.0
    assert imp.discharged_kwh == pytest.approx(12 * 10 / 3600)
    assert imp.charged_kwh == pytest.approx(12 * 10 / 3600) and imp.energy_lost_kwh == 0.0
    assert imp.charging_missed_kwh == pytest.approx(24 * 20 / 3600)
    assert imp.range_lost_miles == pytest.approx(imp.charging_missed_kwh / 0.2)
    # recharging 0.1333 kWh: 20 s at 24 kW (7.53 CAD/h), 9.6 -> 10 billed s at 50 kW (12.77 CAD/h)
    assert imp.cost_per_ev_cad[24.0] == pytest.approx(20 * 7.53 / 3600)
    assert imp.cost_per_ev_cad[50.0] == pytest.approx(10 * 12.77 / 3600)
    assert imp.utility_cost_cad[24.0] == pytest.approx(100 * imp.cost_per_ev_cad[24.0])
    # the paper's example (section 4.8): 0.2 kWh missed costs 6.28 cents at 24 kW
    paper = ev_impact(np.array([0.0]), np.array([[2.4]]), [2.4], 24.0, t_end_s=30.0)
    assert round(paper.cost_per_ev_cad[24.0] * 100, 2) == 6.28
    with pytest.raises(MetricsError, match="rate_kw"):
        ev_impact(t, p, [2.4, 2.4], 0.0, t_end_s=30.0)



# --------------------------------------------------------------------------
# load_series: decoding a topic's messages at once gives what decoding each one gives

REFERENCE_BAG = Path(__file__).resolve().parents[2] / "bags" / "default" / "bag"
needs_reference_bag = pytest.mark.skipif(not REFERENCE_BAG.is_dir(),
                                         reason="no bags/default (source tree only)")
TOPICS = [(contract.PMU, contract.unpack_pmu, contract.unpack_pmu_batch, ("position", "effort")),
          (contract.EV_APPLIED, contract.unpack_plant_input, contract.unpack_plant_input_batch,
           ("position", "velocity", "effort"))]


def assert_same(a, b):
    """Two dataclasses (RunSeries, batched PmuFrame / PlantInput) hold exactly the same."""
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y), f.name
        else:
            assert x == y and type(x) is type(y), f.name


def load_both(bag, monkeypatch) -> tuple[RunSeries, RunSeries, list[str]]:
    """``load_series(bag)``, the same with every message decoded on its own, and the
    unpack functions the first call fell back to one by one."""
    each, joint_states, fallbacks = mt._unpack_each, mt._joint_states, []

    def spy(msgs, unpack):
        fallbacks.append(unpack.__name__)
        return each(msgs, unpack)

    def one_by_one(msgs):
        if msgs:
            raise mt._Irregular("test: decode each message")
        return joint_states(msgs)

    monkeypatch.setattr(mt, "_unpack_each", spy)
    fast = mt.load_series(bag)
    used = list(fallbacks)
    monkeypatch.setattr(mt, "_joint_states", one_by_one)
    return fast, mt.load_series(bag), used


@needs_reference_bag
@pytest.mark.parametrize("topic,unpack,batch,fields", TOPICS, ids=lambda t: getattr(t, "name", ""))
def test_batch_unpack_of_a_reference_bag_equals_unpack_of_each(topic, unpack, batch, fields):
    msgs = [(t, d) for _, t, _, d in iter_raw(REFERENCE_BAG, {topic.name})]
    stamp_ns, frame_ids, names, arrays = mt._joint_states(msgs)
    each, each_names = mt._unpack_each(msgs, unpack)
    assert len(msgs) >= 3001 and names == each_names and len(names) > 0
    assert_same(batch(stamp_ns, frame_ids, *(arrays[f] for f in fields)), each)


@needs_reference_bag
def test_load_series_of_a_reference_bag_is_exact_also_when_killed(tmp_path, monkeypatch):
    fast, slow, fallbacks = load_both(REFERENCE_BAG, monkeypatch)
    assert fallbacks == [] and fast.t_s.size == 3001 and fast.status["state"] == "finished"
    assert_same(fast, slow)
    # a killed recorder leaves a torn file, read up to the damage
    torn = tmp_path / "torn"
    torn.mkdir()
    data = (REFERENCE_BAG / "bag_0.mcap").read_bytes()
    (torn / "bag_0.mcap").write_bytes(data[:len(data) * 3 // 5])
    monkeypatch.undo()
    tfast, tslow, fallbacks = load_both(torn, monkeypatch)
    assert fallbacks == []
    assert_same(tfast, tslow)
    n = tfast.t_s.size
    assert 0 < n < fast.t_s.size and 0 < tfast.ev_t_s.size < fast.ev_t_s.size
    assert np.array_equal(tfast.t_s, fast.t_s[:n]) and np.array_equal(tfast.f_hz, fast.f_hz[:n])


def write_run(bag_dir: Path, variant: str) -> None:
    """A small bag: 20 PMU frames (frame 12 logged before 11, frame 5 re-sent with other
    values), their applied set-points and 2 run statuses.  ``variant`` "irregular": one
    PMU frame names other generators and one set-point has no validities (the topics are
    decoded one by one); "short_stat": one PMU frame has a STAT word too few;
    "negative_delay": one set-point takes effect before its stamp."""
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    T, js, diag = ts.types, "sensor_msgs/msg/JointState", "diagnostic_msgs/msg/DiagnosticStatus"

    def joint_state(t_ns, frame_id, names, position, velocity=(), effort=()):
        stamp = T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)
        return bytes(ts.serialize_cdr(T[js](
            header=T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id), name=list(names),
            position=np.array(position, float), velocity=np.array(velocity, float),
            effort=np.array(effort, float)), js))

    gens, evs = ("G1", "G2"), contract.ev_channel_names((3, 4))
    with BagWriter(bag_dir, clock=lambda: 0) as w:
        for topic in (contract.PMU, contract.EV_APPLIED, contract.RUN_STATUS):
            w.add_topic(topic.name, topic.msg_type)
        log = 1
        for seq in [*range(11), 12, 11, *range(13, 20), 5]:
            t_ns, f = seq * 10_000_000, [60.0 + seq * 1e-3, 60.0 - seq * 1e-3 + (log > 20)]
            stat = [0.0] if variant == "short_stat" and seq == 7 else [0.0, 8192.0]
            names = ("G1", "G9") if variant == "irregular" and seq == 9 else gens
            w.write(contract.PMU.name, joint_state(t_ns, str(seq), names, f, effort=stat), log)
            delay = [0.002 * (i % 3) - (variant == "negative_delay" and seq == 7)
                     for i in range(len(evs))]
            valid = [] if variant == "irregular" and seq == 3 else [0.5] * len(evs)
            w.write(contract.EV_APPLIED.name, joint_state(
                t_ns + 1_000_000, f"{seq}:{t_ns}#00ff", evs, np.arange(len(evs)) * seq, delay,
                valid), log + 1)
            log += 2
        for i, state in enumerate(("running", "finished")):
            kv = [T["diagnostic_msgs/msg/KeyValue"](key="frames", value=str(20 * i))]
            w.write(contract.RUN_STATUS.name, bytes(ts.serialize_cdr(T[diag](
                level=i, name="grid_sim", message=state, hardware_id="evshield", values=kv),
                diag)), log + i)


@pytest.mark.parametrize("variant", ["regular", "irregular"])
def test_load_series_dedups_sorts_and_decodes_irregular_topics_one_by_one(
        tmp_path, monkeypatch, variant):
    write_run(tmp_path / "bag", variant)
    fast, slow, fallbacks = load_both(tmp_path / "bag", monkeypatch)
    assert fallbacks == ([] if variant == "regular" else ["unpack_pmu", "unpack_plant_input"])
    assert_same(fast, slow)
    assert np.array_equal(fast.t_s, np.arange(20) * 10_000_000 / 1e9)
    assert fast.gen_names == ("G1", "G2")
    assert fast.f_hz[5, 1] == 60.0 - 5e-3 + 1                 # the re-sent frame 5 wins
    ev_ns = np.sort(np.r_[np.arange(20), 5]) * 10_000_000 + 1_000_000    # earliest channel
    assert np.array_equal(fast.ev_t_s, ev_ns / 1e9)
    assert fast.ev_names == ("P3", "Q3", "P4", "Q4") and fast.ev_mw.shape == (21, 4)
    assert fast.status == {"frames": "20", "state": "finished", "level": 1}


@pytest.mark.parametrize("variant,error", [("short_stat", "1 STAT words for 2 frequencies"),
                                           ("negative_delay", "effect offsets must be finite")])
def test_load_series_reports_a_malformed_message_as_decoding_each_does(tmp_path, variant, error):
    write_run(tmp_path / "bag", variant)
    with pytest.raises(contract.ContractError, match=error):
        mt.load_series(tmp_path / "bag")
