"""Property-based tests (hypothesis) of evshield_base: SeqGate, FrameFaults, expiry_factor,
Authenticator, and the contract's unpack_* / check_pmu on arbitrary message contents.

No ROS graph: messages are plain ``sensor_msgs/JointState`` objects (``contract.msg_class``).
"""

import array
import copy

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from evshield_base import contract as ct
from evshield_base.auth import TAG_SEP, Authenticator
from evshield_base.faults import FrameFaults, SeqGate, expiry_factor, parse_faults

PROPS = settings(max_examples=200, deadline=None, database=None, derandomize=True,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

I64 = np.iinfo(np.int64)
any_float = st.floats(allow_nan=True, allow_infinity=True)
float_lists = st.lists(any_float, max_size=12)
stat_words = st.one_of(st.integers(0, 0xFFFF), st.integers(-(2**31), 2**31 - 1),
                       st.sampled_from([0, ct.STAT_SYNC_ERROR, ct.STAT_PMU_ERROR, ct.STAT_TEST_MODE,
                                        ct.STAT_PMU_ERROR_NO_INFO, ct.STAT_TRIGGER]))
frame_ids = st.one_of(
    st.text(max_size=30),
    st.integers(-10**6, 10**25).map(str),
    st.builds(lambda s, t, tag: f"{s}:{t}{tag}", st.integers(-5, 10**20), st.integers(-5, 10**20),
              st.sampled_from(["", "#", "#00ff", "#x#y"])),
    st.sampled_from(["", ":", "#", "1:", ":1", "1:2:3", " 7 ", "1_0", "\u0661\u0662", "0x10", "1e3"]))


def joint_state(frame_id="0", sec=0, nanosec=0, name=(), position=(), velocity=(), effort=()):
    msg = ct.msg_class(ct.PMU)()
    msg.header.frame_id = frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    msg.name = list(name)
    msg.position, msg.velocity, msg.effort = (array.array("d", v) for v in (position, velocity, effort))
    return msg


joint_states = st.builds(
    joint_state, frame_ids, st.integers(-(2**31), 2**31 - 1), st.integers(0, 2**32 - 1),
    st.lists(st.text(max_size=8), max_size=6), float_lists, float_lists, float_lists)


# --------------------------------------------------------------------------- SeqGate

@PROPS
@given(st.lists(st.integers(-3, 60), max_size=80))
def test_seq_gate_takes_each_seq_at_most_once_and_never_an_older_one(seqs):
    gate = SeqGate()
    taken = [s for s in seqs if gate.take(s)]
    assert taken == sorted(set(taken))                     # strictly increasing: once, in order
    newest, expected_gaps = -1, 0
    for s in seqs:                                         # model: a seq is taken iff newer
        if s > newest:
            expected_gaps += s - newest - 1 if newest >= 0 else 0
            newest = s
    assert gate.newest == newest
    assert gate.gaps == expected_gaps
    assert len(taken) + gate.duplicates + gate.late == len(seqs)


# --------------------------------------------------------------------------- FrameFaults

frame_fault = st.one_of(
    st.fixed_dictionaries({"kind": st.sampled_from(["loss", "duplicate", "reorder"]),
                           "percent": st.floats(0, 100)},
                          optional={"from_s": st.floats(0, 0.5)}),
    st.fixed_dictionaries({"kind": st.just("burst"), "frames": st.integers(1, 20),
                           "at_s": st.floats(0, 0.5)}),
    st.fixed_dictionaries({"kind": st.just("late"), "mean_ms": st.floats(0, 60),
                           "std_ms": st.floats(0, 30), "percent": st.floats(0, 100)}))


class Token:
    """A message stand-in: deep copies keep the frame number and the send it came from."""

    def __init__(self, seq, send):
        self.seq, self.send = seq, send


@PROPS
@given(st.lists(frame_fault, max_size=4), st.integers(0, 2**31),
       st.lists(st.integers(0, 80), max_size=120))
def test_frame_faults_publish_each_message_at_most_1_plus_duplicates_times(entries, seed, seqs):
    faults = parse_faults(entries)
    ff = FrameFaults(faults, "pmu", 0.01, seed)
    twin = FrameFaults(faults, "pmu", 0.01, seed)
    max_copies = 1 + sum(f.kind == "duplicate" for f in faults)
    out_count: dict[int, int] = {}
    for send, seq in enumerate(seqs):
        before = ff.delays(seq)
        out, on_time = ff.send(seq, Token(seq, send))
        assert on_time == (0 in before)
        assert len(before) <= max_copies and all(d >= 0 for d in before)
        for m in out:
            out_count[m.send] = out_count.get(m.send, 0) + 1
            assert m.seq == seq or m.seq + 1 <= seq          # a held copy comes out later, never early
    assert all(n <= max_copies for n in out_count.values())
    for seq in set(seqs):                                  # delays depend on seq (and seed) only
        assert ff.delays(seq) == twin.delays(seq)


# --------------------------------------------------------------------------- expiry_factor

ns = st.integers(I64.min // 4, I64.max // 4)


@PROPS
@given(st.lists(ns, min_size=2, max_size=6), st.lists(ns, min_size=1, max_size=4),
       st.integers(-10**9, 10**12))
def test_expiry_factor_is_in_0_1_and_non_increasing_in_time(times, until, ramp_ns):
    until = np.array(until, dtype=np.int64)
    values = np.array([expiry_factor(t, until, ramp_ns) for t in sorted(times)])
    assert np.all((values >= 0) & (values <= 1))
    assert np.all(np.diff(values, axis=0) <= 0)


@PROPS
@given(st.integers(-2**52, 2**52), st.integers(-2**52, 2**52), st.integers(0, 2**40))
def test_expiry_factor_is_one_before_the_validity_and_zero_after_the_ramp(t, until, ramp_ns):
    f = float(expiry_factor(t, np.array([until]), ramp_ns)[0])
    if t <= until:
        assert f == 1.0
    if t >= until + ramp_ns and (ramp_ns > 0 or t > until):
        assert f == 0.0


# --------------------------------------------------------------------------- Authenticator

hex_keys = st.binary(min_size=1, max_size=48).map(bytes.hex)
topics = st.sampled_from([t.name for t in ct.TOPICS])
finite_lists = st.lists(st.floats(allow_nan=False), max_size=6)


def _bits(values):
    return array.array("d", values).tobytes()


def _mutate(msg, what, data):
    """Change one signed part of ``msg`` (in place); return False if the draw made no change."""
    if what in ("position", "velocity", "effort"):
        old = getattr(msg, what)
        new = data.draw(st.lists(any_float, max_size=6), label=what)
        setattr(msg, what, array.array("d", new))
        return _bits(new) != old.tobytes()
    if what == "sec":
        new = data.draw(st.integers(-(2**31), 2**31 - 1), label="sec")
        changed, msg.header.stamp.sec = new != msg.header.stamp.sec, new
        return changed
    if what == "nanosec":
        new = data.draw(st.integers(0, 2**32 - 1), label="nanosec")
        changed, msg.header.stamp.nanosec = new != msg.header.stamp.nanosec, new
        return changed
    fid, _, tag = msg.header.frame_id.partition(TAG_SEP)
    new = data.draw(st.text(max_size=12).filter(lambda s: TAG_SEP not in s and "\0" not in s),
                    label="frame_id")
    msg.header.frame_id = new + TAG_SEP + tag
    return new != fid


@PROPS
@given(hex_keys, hex_keys, topics, st.text(max_size=12).filter(lambda s: "\0" not in s),
       st.integers(-(2**31), 2**31 - 1), st.integers(0, 2**32 - 1), finite_lists, finite_lists,
       finite_lists)
def test_a_tag_verifies_only_with_its_own_key(key, other, topic, fid, sec, nanosec, p, v, e):
    msg = joint_state(fid, sec, nanosec, (), p, v, e)
    Authenticator(topic, key).sign(msg)
    assert Authenticator(topic, key).check(copy.deepcopy(msg))
    if bytes.fromhex(other) != bytes.fromhex(key):
        checker = Authenticator(topic, other)
        assert not checker.check(msg) and checker.refused == 1


@PROPS
@given(hex_keys, topics, st.text(max_size=12).filter(lambda s: TAG_SEP not in s and "\0" not in s),
       st.integers(-(2**31), 2**31 - 1), st.integers(0, 2**32 - 1), finite_lists, finite_lists,
       finite_lists, st.sampled_from(["position", "velocity", "effort", "sec", "nanosec", "frame_id"]),
       st.data())
def test_any_change_of_values_stamp_or_frame_id_fails_the_check(key, topic, fid, sec, nanosec, p, v,
                                                                 e, what, data):
    msg = joint_state(fid, sec, nanosec, (), p, v, e)
    auth = Authenticator(topic, key)
    auth.sign(msg)
    if _mutate(msg, what, data):
        assert not auth.check(msg)
    else:
        assert auth.check(msg)


# --------------------------------------------------------------------------- contract

UNPACKERS = {"pmu": ct.unpack_pmu, "state_estimate": ct.unpack_state_estimate,
             "ev_command": ct.unpack_ev_command, "plant_input": ct.unpack_plant_input}


@pytest.mark.parametrize("kind", sorted(UNPACKERS))
def test_unpack_of_any_joint_state_returns_or_raises_contract_error(kind):
    unpack = UNPACKERS[kind]

    @PROPS
    @given(joint_states)
    def check(msg):
        try:
            out = unpack(msg)
        except ct.ContractError:
            return
        assert isinstance(out.seq, int)
        if kind == "pmu":
            assert out.f_hz.shape == out.stat.shape
        if kind == "plant_input":
            assert out.values.shape == out.effect_ns.shape == out.until_ns.shape

    with np.errstate(all="ignore"):
        check()


def _check_pmu_model(f, stat, n_gen, lo, hi):
    """The rule of the contract's docstring, written out."""
    if n_gen is not None and f.shape != (n_gen,):
        return ct.FrameReject.WRONG_SIZE
    if np.any(stat & ct.STAT_DATA_ERROR_MASK):
        return ct.FrameReject.STAT_INVALID
    if 2 * np.count_nonzero(stat & ct.STAT_SYNC_ERROR) > stat.size:
        return ct.FrameReject.SYNC_ERROR
    if not np.all(np.isfinite(f)):
        return ct.FrameReject.NOT_FINITE
    if f.size and (f.min() < lo or f.max() > hi):
        return ct.FrameReject.OUT_OF_RANGE
    return None


pmu_values = st.one_of(st.floats(50, 70), st.floats(59.9, 60.1), any_float)


@PROPS
@given(st.integers(1, 12).flatmap(lambda n: st.tuples(st.lists(pmu_values, min_size=n, max_size=n),
                                                       st.lists(stat_words, min_size=n, max_size=n))),
       st.one_of(st.none(), st.integers(0, 12)))
def test_check_pmu_for_any_stat_word_follows_the_rule(frame, n_gen):
    f = np.array(frame[0], dtype=float)
    stat = np.array(frame[1], dtype=np.int64)
    got = ct.check_pmu(f, stat, n_gen)
    assert got == _check_pmu_model(f, stat, n_gen, ct.F_MIN_HZ, ct.F_MAX_HZ)
    if got is None:                                        # usable: nothing the consumers refuse
        assert np.all(np.isfinite(f)) and not np.any(stat & ct.STAT_DATA_ERROR_MASK)


@pytest.mark.parametrize("n_gen", [None, 0])
def test_check_pmu_of_an_empty_frame_answers(n_gen):
    assert ct.check_pmu(np.empty(0), np.empty(0, dtype=np.int64), n_gen) in (None, *ct.FrameReject)
