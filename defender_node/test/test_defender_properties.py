"""Property-based tests (hypothesis) of defender_node.core on its whole input path.

Any sequence of PMU frames (any seq order, NaN / inf / huge / out-of-range values, any STAT
word, wrong sizes, frozen stamps) and state estimates (any values, any size): every command
is finite, within each channel's capacity, at most one per PMU seq (in increasing seq order);
once the input stays unusable the command never grows and reaches zero within
stale_frames + hold_frames + ramp frames.

The gain is the committed ``mixed_robust`` K (38 x r), the capacities the node's defaults.
"""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings, strategies as st
from hypothesis.extra.numpy import arrays

from defender_node.core import Defender, DefenderConfig
from evshield_base import contract as ct
from offline_synthesis.gainfile import load_gain_file

PROPS = settings(max_examples=200, deadline=None, database=None, derandomize=True,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

GAINS = (Path(__file__).resolve().parents[2] / "offline_synthesis" / "offline_synthesis" / "gains"
         / "mixed_robust")
K = load_gain_file(GAINS).K
N_CH, N_STATES = K.shape
N_GEN = 10
CAP_P = ct.default_ev_capacity_mw()
PERIOD_NS = 10_000_000
_rng = np.random.default_rng(7)
DIRECTIONS = _rng.standard_normal((6, N_STATES))      # estimate directions (K x differs per channel)
DIRECTIONS[0] = np.sign(DIRECTIONS[0])                # +-1 entries: large mixed-sign sums

configs = st.builds(
    lambda hold, stale, age, ramp, hold_t, always, rel_cmd: DefenderConfig(
        capacity_p_mw=CAP_P, capacity_q_mvar=CAP_P / 2, hold_frames=hold, stale_frames=stale,
        max_age_frames=age, ramp_time_s=ramp * 0.01, hold_time_s=hold_t, always_engaged=always,
        release_command_mw=rel_cmd),
    st.integers(0, 6), st.integers(0, 4), st.integers(0, 4), st.integers(1, 8),
    st.sampled_from([0.0, 0.02, 0.05]), st.booleans(), st.sampled_from([5.0, 1e9]))

bad_values = st.sampled_from([np.nan, np.inf, -np.inf, 1e308, -1e308, 0.0, 54.9, 65.1, 70.0])


@st.composite
def pmu_frames(draw, seq):
    """(seq, stamp_ns, f_hz, stat): mostly plausible, often broken in one way."""
    size = draw(st.sampled_from([N_GEN] * 8 + [0, 1, N_GEN - 1, N_GEN + 1]))
    dev = draw(st.one_of(st.floats(-0.2, 0.2), st.floats(-0.01, 0.01), st.just(0.0)))
    f = np.full(size, ct.NOMINAL_FREQ_HZ + dev)
    stat = np.zeros(size, dtype=np.int64)
    if size and draw(st.booleans()):
        i = draw(st.integers(0, size - 1))
        if draw(st.booleans()):
            f[i] = draw(bad_values)
        else:
            stat[i] = draw(st.one_of(st.integers(0, 0xFFFF), st.sampled_from(
                [ct.STAT_SYNC_ERROR, ct.STAT_PMU_ERROR, ct.STAT_TEST_MODE, ct.STAT_TRIGGER])))
    stamp = draw(st.one_of(st.just(seq * PERIOD_NS), st.just(seq * PERIOD_NS),
                           st.integers(-10**9, 10**12)))
    return seq, stamp, f, stat


def estimates(max_abs):
    """State estimates: a scaled direction, sometimes with one bad entry or of the wrong size."""
    @st.composite
    def draw_estimate(draw):
        size = draw(st.sampled_from([N_STATES] * 8 + [0, 1, N_STATES - 1, N_STATES + 1]))
        x = np.resize(DIRECTIONS[draw(st.integers(0, len(DIRECTIONS) - 1))], size)
        x = x * draw(st.one_of(st.floats(-1.0, 1.0), st.floats(-max_abs, max_abs), st.just(0.0),
                               st.sampled_from([max_abs, -max_abs])))
        if size and draw(st.integers(0, 4)) == 0:
            x[draw(st.integers(0, size - 1))] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
        return x
    return draw_estimate()


def events(max_abs, max_seq=40):
    """Frames in any seq order, each with its PMU data and / or estimate in either order."""
    @st.composite
    def frame(draw):
        seq, order = draw(st.integers(0, max_seq)), draw(st.sampled_from(["pe", "ep", "p", "e"]))
        return [("pmu",) + draw(pmu_frames(seq)) if c == "p" else ("est", seq, draw(estimates(max_abs)))
                for c in order]
    return st.lists(frame(), max_size=25).map(lambda frames: [e for f in frames for e in f])


def run(defender, evs):
    """Feed ``evs``; return the commands and check the invariants of every one."""
    cap = defender.config.capacity
    cmds, pmu_seen = [], set()
    for ev in evs:
        if ev[0] == "pmu":
            _, seq, stamp, f, stat = ev
            pmu_seen.add(seq)
            cmd = defender.on_pmu(seq, stamp, f, stat, N_GEN)
        else:
            _, seq, x = ev
            cmd = defender.on_estimate(seq, seq * PERIOD_NS, x)
        if cmd is None:
            continue
        assert cmd.u.shape == (N_CH,) and cmd.flags.shape == (N_CH,)
        assert np.all(np.isfinite(cmd.u)), f"non-finite command for frame {cmd.seq}: {cmd.u}"
        assert np.all(np.abs(cmd.u) <= cap), f"command above capacity for frame {cmd.seq}"
        assert cmd.seq in pmu_seen                     # only frames that came are answered
        if defender.disarm_reason:
            assert not cmd.u.any()
        cmds.append(cmd)
    seqs = [c.seq for c in cmds]
    assert seqs == sorted(set(seqs)), f"frames answered twice or out of order: {seqs}"
    return cmds


@PROPS
@given(configs, st.booleans(), events(max_abs=1e100))
def test_every_command_is_finite_within_capacity_and_one_per_frame(config, disarmed, evs):
    with np.errstate(all="ignore"):
        run(Defender(K, config, "test: disarmed" if disarmed else ""), evs)


@PROPS
@given(arrays(np.float64, N_STATES, elements=st.floats(allow_nan=False, allow_infinity=False)),
       st.floats(-0.2, 0.2))
@example(x=np.full(N_STATES, 1e307), dev=0.0)   # hypothesis: np.full(r, 2.774e305)
def test_every_command_is_finite_for_any_finite_estimate(x, dev):
    d = Defender(K, DefenderConfig(capacity_p_mw=CAP_P, capacity_q_mvar=CAP_P / 2, always_engaged=True))
    assert d.on_pmu(0, 0, np.full(N_GEN, 60.0 + dev), np.zeros(N_GEN, np.int64), N_GEN) is None
    with np.errstate(all="ignore"):
        cmd = d.on_estimate(0, 0, x)
    assert np.all(np.isfinite(cmd.u)) and np.all(np.abs(cmd.u) <= d.config.capacity)


@st.composite
def unusable_frames(draw):
    """One frame of the unusable suffix: 'bad' PMU data, or good data whose estimate is
    missing ('quiet') or unusable ('bad_est', sent before or after the frame)."""
    kind = draw(st.sampled_from(["bad", "quiet", "bad_est_before", "bad_est_after"]))
    f = np.full(N_GEN, 60.0 + draw(st.floats(-0.2, 0.2)))
    stat = np.zeros(N_GEN, dtype=np.int64)
    if kind == "bad":
        how = draw(st.sampled_from(["value", "stat", "size"]))
        if how == "value":
            f[draw(st.integers(0, N_GEN - 1))] = draw(st.sampled_from([np.nan, np.inf, 70.0, 50.0]))
        elif how == "stat":
            stat[:] = draw(st.sampled_from([ct.STAT_PMU_ERROR, ct.STAT_TEST_MODE, ct.STAT_SYNC_ERROR]))
        else:
            f = f[:draw(st.integers(0, N_GEN - 1))]
            stat = stat[:f.size]
    bad_x = draw(st.sampled_from([np.full(N_STATES, np.nan), np.zeros(N_STATES - 1), np.zeros(0)]))
    return kind, f, stat, bad_x


@PROPS
@given(configs, events(max_abs=1e6, max_seq=25), st.floats(-1e3, 1e3),
       st.lists(unusable_frames(), max_size=20))
def test_unusable_input_holds_then_ramps_monotonically_to_zero(config, prefix, scale, suffix):
    d = Defender(K, config)
    good = np.full(N_GEN, 60.1), np.zeros(N_GEN, np.int64)     # engaged: 0.1 Hz off
    t0 = 2 * 10**12                                    # later than every stamp before
    engage = [("pmu", 9_000, t0) + good, ("est", 9_000, DIRECTIONS[1] * scale)]
    with np.errstate(all="ignore"):
        cmds = run(d, prefix + engage)                 # the input goes bad while commanding
    last = cmds[-1].u if cmds else np.zeros(N_CH)
    ramp_frames = max(1, int(round(config.ramp_time_s / config.frame_period_s)))
    zero_by = config.stale_frames + config.hold_frames + ramp_frames
    quiet = ("quiet",) + good + (np.zeros(0),)
    suffix = suffix + [quiet] * zero_by                # long enough to reach zero
    seq0 = 10_000                                      # above every seq before
    for i, (kind, f, stat, bad_x) in enumerate(suffix, start=1):
        seq, answers = seq0 + i, []
        if kind == "bad_est_before":
            answers.append(d.on_estimate(seq, seq * PERIOD_NS, bad_x))
        answers.append(d.on_pmu(seq, t0 + i * PERIOD_NS, f, stat, N_GEN))
        if kind == "bad_est_after":
            answers.append(d.on_estimate(seq, seq * PERIOD_NS, bad_x))
        answers = [a for a in answers if a is not None]
        assert len(answers) <= 1
        if i > config.stale_frames:
            assert len(answers) == 1, f"suffix frame {i} not answered (lock-step would stall)"
        for cmd in answers:
            assert cmd.seq == seq and np.all(np.isfinite(cmd.u))
            assert np.all(np.abs(cmd.u) <= np.abs(last)), f"command grew at suffix frame {i}"
            assert cmd.flags[0] & ct.CMD_HOLD
            if i >= zero_by:
                assert not cmd.u.any(), f"not zero {i} frames into unusable input"
            last = cmd.u
