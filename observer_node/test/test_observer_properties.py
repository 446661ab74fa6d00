"""Property-based tests (hypothesis) of observer_node.core on its whole input path.

Any sequence of PMU frames (any seq order, NaN / inf / huge / out-of-range values, any STAT
word, wrong sizes, any stamps) and commands (any values, any size): on_frame never returns a
non-finite estimate, returns one only for a usable frame newer (seq and stamp) than the last
one, and never raises.  The observer is the committed ``mixed_robust`` one (30 states).
"""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings, strategies as st

from evshield_base import contract as ct
from observer_node.core import ObserverMatrices, StateObserver
from offline_synthesis.gainfile import load_gain_file

PROPS = settings(max_examples=200, deadline=None, database=None, derandomize=True,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

GAINS = (Path(__file__).resolve().parents[2] / "offline_synthesis" / "offline_synthesis" / "gains"
         / "mixed_robust")
_g = load_gain_file(GAINS)
MATS = ObserverMatrices.from_discrete(_g.Ad_obs, _g.Bd_obs, _g.Ld_obs, _g.C_obs)   # as the node
N_GEN, N_U = MATS.n_outputs, MATS.n_inputs
PERIOD_NS = 10_000_000

bad_values = st.sampled_from([np.nan, np.inf, -np.inf, 1e308, -1e308, 0.0, 54.9, 65.1])


@st.composite
def frames(draw, seq):
    size = draw(st.sampled_from([N_GEN] * 8 + [0, 1, N_GEN - 1, N_GEN + 1]))
    f = np.full(size, 60.0 + draw(st.floats(-0.5, 0.5)))
    stat = np.zeros(size, dtype=np.int64)
    if size and draw(st.booleans()):
        i = draw(st.integers(0, size - 1))
        if draw(st.booleans()):
            f[i] = draw(bad_values)
        else:
            stat[i:] = draw(st.one_of(st.integers(0, 0xFFFF), st.sampled_from(
                [ct.STAT_SYNC_ERROR, ct.STAT_PMU_ERROR, ct.STAT_TEST_MODE, ct.STAT_TRIGGER])))
    stamp = draw(st.one_of(st.just(seq * PERIOD_NS), st.just(seq * PERIOD_NS), st.none(),
                           st.integers(-10**9, 10**12)))
    return ("frame", seq, f, stat, stamp)


commands = st.builds(
    lambda seq, size, scale, bad: ("cmd", seq, np.resize(np.r_[scale, -scale, bad], size)),
    st.integers(-2, 60), st.sampled_from([N_U] * 6 + [0, N_U - 1, N_U + 1]),
    st.one_of(st.floats(-1e3, 1e3), st.floats(allow_nan=False, allow_infinity=False)),
    st.one_of(st.floats(-1e3, 1e3), st.floats()))

events = st.lists(st.one_of(st.integers(-2, 60).flatmap(frames), commands), max_size=40)


@PROPS
@given(events)
def test_on_frame_returns_only_finite_estimates_of_usable_newer_frames(evs):
    obs = StateObserver(MATS)
    last_seq, last_stamp = None, -1
    with np.errstate(all="ignore"):
        for ev in evs:
            if ev[0] == "cmd":
                obs.on_command(ev[1], ev[2])
                continue
            _, seq, f, stat, stamp = ev
            x = obs.on_frame(seq, f, stat, stamp)
            newer = last_seq is None or seq > last_seq
            reason = ct.check_pmu(f, stat, N_GEN) if newer else "old"
            if reason is None and stamp is not None and stamp <= last_stamp:
                reason = ct.FrameReject.STALE
            if x is not None:
                assert x.shape == (MATS.n_states,) and np.all(np.isfinite(x))
                assert reason is None, f"estimate published for a rejected frame ({reason})"
            elif reason is not None and newer:
                assert obs.last_reject == reason
            if newer:
                last_seq = seq
                if reason is None and stamp is not None:
                    last_stamp = stamp
    c = obs.counters
    assert c.frames == sum(e[0] == "frame" for e in evs)
    assert c.updates == c.frames - c.rejected - c.stale_frames - c.resets


class _TooMuchWork(Exception):
    pass


class CountingMatrix(np.ndarray):
    """``Ad`` that counts its products and stops a time update that would not end."""

    limit = 10_000
    calls = 0

    def __matmul__(self, other):
        CountingMatrix.calls += 1
        if CountingMatrix.calls > CountingMatrix.limit:
            raise _TooMuchWork(f"more than {CountingMatrix.limit} time-update steps for one frame")
        return np.asarray(self) @ other


@PROPS
@given(st.integers(1, 10**15))
@example(gap=10**12)
def test_one_frame_costs_bounded_work_whatever_its_seq(gap):
    obs = StateObserver(dataclasses.replace(MATS, Ad=MATS.Ad.view(CountingMatrix)))
    f, stat = np.full(N_GEN, 60.0), np.zeros(N_GEN, np.int64)
    obs.on_frame(0, f, stat, 0)
    CountingMatrix.calls = 0
    obs.on_frame(gap, f, stat, gap * PERIOD_NS)
