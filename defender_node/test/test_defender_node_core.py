"""Unit tests of defender_node.core (no ROS)."""

import numpy as np
import pytest

from evshield_base import contract as ct
from defender_node.core import Defender, DefenderConfig, DefenderError, Mode

N_EV, R = 3, 2
CAP = np.array([100.0, 50.0, 10.0])
OK = np.zeros(4, dtype=np.int64)


def make(K=None, **kw):
    K = np.ones((2 * N_EV, R)) * 1000.0 if K is None else K
    cfg = DefenderConfig(capacity_p_mw=CAP, capacity_q_mvar=CAP / 2, **kw)
    return Defender(K, cfg)


def f(dev):
    return 60.0 + np.full(4, dev)


def frame(d, seq, dev, x):
    """PMU then estimate for one frame; returns the command."""
    assert d.on_pmu(seq, seq * 10, f(dev), OK, 4) is None
    return d.on_estimate(seq, seq * 10, np.asarray(x, float))


def test_idle_below_threshold_then_engages_and_saturates():
    d = make()
    c = frame(d, 0, 0.02, [1e-3, 0.0])
    assert d.mode is Mode.IDLE and np.all(c.u == 0) and not c.flags[0] & ct.CMD_ENGAGED
    c = frame(d, 1, -0.031, [0.04, 0.0])        # K x = 40 on every channel
    assert d.mode is Mode.ENGAGED and c.flags[0] & ct.CMD_ENGAGED
    np.testing.assert_allclose(c.u, [40, 40, 40, 25, 10, 5])   # clipped to P 100/50/10, Q 50/25/5
    assert list(c.flags & ct.CMD_SATURATED) == [0, 0, 0, 2, 2, 2]
    assert c.stamp_ns == 10 and c.seq == 1


def test_estimate_before_pmu_is_joined_by_seq():
    d = make()
    assert d.on_estimate(0, 0, np.zeros(R)) is None
    c = d.on_pmu(0, 0, f(0.0), OK, 4)
    assert c is not None and c.seq == 0


def test_release_needs_calm_frequency_and_small_command_then_ramps():
    d = make(hold_time_s=0.05, ramp_time_s=0.04)     # 5 frames calm, 4-frame ramp
    frame(d, 0, 0.05, [0.005, 0.0])                  # engaged, u = 5 per channel
    seq = 1
    for _ in range(10):                              # calm frequency but a large command: stays
        frame(d, seq, 0.001, [0.02, 0.0])
        seq += 1
    assert d.mode is Mode.ENGAGED
    for _ in range(5):                               # calm and small command
        c = frame(d, seq, 0.001, [0.001, 0.0])
        seq += 1
    assert d.mode is Mode.RELEASING and c.flags[0] & ct.CMD_RAMP
    values = [frame(d, seq + i, 0.001, [0.001, 0.0]).u[0] for i in range(4)]
    assert values == sorted(values, reverse=True) and values[-1] == 0.0
    assert d.mode is Mode.IDLE and d.counters.releases == 1


@pytest.mark.parametrize("f_bad, stat", [
    (np.array([60.0, np.nan, 60.0, 60.0]), OK),
    (np.array([60.0, np.inf, 60.0, 60.0]), OK),
    (np.array([60.0, 70.0, 60.0, 60.0]), OK),
    (np.full(4, 60.0), OK | ct.STAT_PMU_ERROR),
], ids=["nan", "inf", "range", "stat"])
def test_bad_frame_holds_then_ramps_never_nan(f_bad, stat):
    d = make(hold_frames=2, ramp_time_s=0.03)
    good = frame(d, 0, 0.05, [0.01, 0.0])
    out = [d.on_pmu(k, k, f_bad, stat, 4) for k in range(1, 7)]
    assert all(c is not None and np.all(np.isfinite(c.u)) for c in out)
    np.testing.assert_array_equal(out[0].u, good.u)            # hold
    np.testing.assert_array_equal(out[1].u, good.u)
    assert out[0].flags[0] & ct.CMD_HOLD and not out[0].flags[0] & ct.CMD_RAMP
    assert out[2].flags[0] & ct.CMD_RAMP and abs(out[2].u[0]) < abs(good.u[0])
    assert np.all(out[-1].u == 0)                              # ramped to zero
    assert d.counters.bad_frames == 6


def test_bad_estimate_gives_fallback_for_its_frame():
    d = make()
    frame(d, 0, 0.05, [0.01, 0.0])
    assert d.on_estimate(1, 10, np.array([np.nan, 0.0])) is None
    c = d.on_pmu(1, 10, f(0.05), OK, 4)
    assert c is not None and c.flags[0] & ct.CMD_HOLD and d.counters.bad_estimates == 1
    assert d.on_estimate(2, 20, np.zeros(R + 1)) is None       # wrong size
    assert d.counters.bad_estimates == 2


def test_silent_observer_answers_from_pmu_and_ramps_to_zero():
    d = make(stale_frames=3, hold_frames=2, ramp_time_s=0.02)
    frame(d, 0, 0.05, [0.01, 0.0])
    answers = [d.on_pmu(k, k, f(0.05), OK, 4) for k in range(1, 10)]
    assert answers[:3] == [None, None, None]                   # frames 1-3 still wait for x_hat
    rest = answers[3:]
    assert all(c is not None for c in rest) and d.counters.stale_answers == len(rest)
    assert np.all(rest[-1].u == 0) and rest[-1].flags[0] & ct.CMD_HOLD


def test_old_estimates_are_ignored():
    d = make(max_age_frames=2)
    for k in range(5):
        d.on_pmu(k, k, f(0.0), OK, 4)
    assert d.on_estimate(1, 1, np.zeros(R)) is None
    assert d.counters.old_estimates == 1


def test_mismatched_gain_disarms():
    d = make(K=np.ones((4, R)))                                # 4 rows for 6 channels
    assert "rows" in d.disarm_reason
    c = d.on_pmu(0, 0, f(0.1), OK, 4)
    assert np.all(c.u == 0) and c.flags[0] & ct.CMD_HOLD and d.counters.disarmed_commands == 1


@pytest.mark.parametrize("kw, match", [
    (dict(threshold_hz=0.0), "threshold_hz"),
    (dict(release_hz=0.05), "release_hz"),
    (dict(hold_frames=-1), "hold_frames"),
    (dict(f_min_hz=61.0), "contain"),
], ids=["threshold", "release", "hold", "range"])
def test_bad_config(kw, match):
    with pytest.raises(DefenderError, match=match):
        DefenderConfig(capacity_p_mw=CAP, capacity_q_mvar=CAP, **kw)


def test_bad_capacity():
    with pytest.raises(DefenderError, match="one value per EV bus"):
        DefenderConfig(capacity_p_mw=CAP, capacity_q_mvar=CAP[:2])


def test_always_engaged_commands_from_the_first_frame_and_never_releases():
    d = make(always_engaged=True, hold_time_s=0.05, ramp_time_s=0.04)
    c = frame(d, 0, 0.001, [1e-3, 0.0])             # far below the threshold: engaged anyway
    assert d.mode is Mode.ENGAGED and c.flags[0] & ct.CMD_ENGAGED
    np.testing.assert_allclose(c.u, 1.0)
    for seq in range(1, 20):                          # calm frequency and small command
        c = frame(d, seq, 0.0, [1e-4, 0.0])
    assert d.mode is Mode.ENGAGED and d.counters.releases == 0
    np.testing.assert_allclose(c.u, 0.1)


def test_repeated_late_and_stale_frames_are_never_used():
    d = make(always_engaged=True)
    frame(d, 0, 0.0, [0.01, 0.0])
    last = frame(d, 1, 0.0, [0.02, 0.0])
    assert d.on_pmu(1, 10, f(0.0), OK, 4) is None and d.on_pmu(0, 0, f(0.0), OK, 4) is None
    assert d.counters.old_frames == 2
    # a frozen PMU: a new seq with the previous frame's stamp is unusable -> hold
    c = d.on_pmu(2, 10, f(0.0), OK, 4)
    assert c is not None and c.flags[0] & ct.CMD_HOLD and d.counters.bad_frames == 1
    np.testing.assert_array_equal(c.u, last.u)                # the last command, held


def test_unsynced_generators_are_left_out_of_the_threshold():
    d = make(threshold_hz=0.03)
    stat = OK.copy()
    stat[0] = ct.STAT_SYNC_ERROR
    bad_gen = 60.0 + np.array([0.5, 0.0, 0.0, 0.0])         # only the unsynced one is off
    assert d.on_pmu(0, 0, bad_gen, stat, 4) is None
    c = d.on_estimate(0, 0, np.array([0.01, 0.0]))
    assert d.mode is Mode.IDLE and np.all(c.u == 0)
    stat[:3] = ct.STAT_SYNC_ERROR                             # 3 of 4 unsynced: the frame is unusable
    c = d.on_pmu(1, 10, f(0.0), stat, 4)
    assert c is not None and c.flags[0] & ct.CMD_HOLD


def test_defender_waits_for_estimates_again_once_a_late_one_shows_the_observer_is_back():
    d = make(always_engaged=True, stale_frames=3)
    frame(d, 0, 0.0, [0.01, 0.0])
    for s in range(1, 6):                                   # the observer falls silent
        c = d.on_pmu(s, s * 10, f(0.0), OK, 4)
    assert c is not None and c.flags[0] & ct.CMD_HOLD       # answering alone (stale)
    assert d.on_estimate(5, 50, np.array([0.01, 0.0])) is None   # late: frame 5 is answered
    assert d.on_pmu(6, 60, f(0.0), OK, 4) is None           # waits for estimate 6 again
    c = d.on_estimate(6, 60, np.array([0.03, 0.0]))
    assert c is not None and not c.flags[0] & ct.CMD_HOLD and np.allclose(c.u[:3], 30.0)
