"""Run metrics on hand-checkable arrays."""

import numpy as np
import pytest

from evshield.metrics import (TRIP_BAND_HZ, MetricsError, RunMetrics, RunSeries, band_exit_s,
                              ev_usage, format_table, frequency_metrics, reduction, run_metrics)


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
