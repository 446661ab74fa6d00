"""Fault injection specs, the frame-fault injector, the consumers' seq gate, set-point expiry, HMAC."""

from __future__ import annotations

import numpy as np
import pytest

from evshield_base import cdr
from evshield_base import contract as ct
from evshield_base.auth import Authenticator, new_key
from evshield_base.faults import (FaultSpecError, FrameFaults, SeqGate, expiry_factor, faults_from_param,
                                  faults_json, parse_faults)


def test_specs_round_trip_through_the_node_parameter():
    faults = parse_faults([{"kind": "loss", "percent": 5}, {"kind": "kill", "node": "defender", "at_s": 3}])
    again = faults_from_param(faults_json(faults))
    assert [(f.kind, f.keys) for f in again] == [(f.kind, f.keys) for f in faults]
    assert again[0]["topic"] == "pmu" and again[1]["restart_after_s"] is None


@pytest.mark.parametrize("entry,message", [
    ({"kind": "loss"}, r"\[0\]\.percent: required"),
    ({"kind": "loss", "percent": "x"}, r"expected a number"),
    ({"kind": "late", "mean_ms": 5, "topic": "clock"}, r"'clock' is not one of pmu, ev_command"),
    ({"kind": "signal", "node": "defender", "signal": "SIGINT", "at_s": 1}, r"is not one of recorder"),
    ({"kind": "sync_loss", "generators": [], "from_s": 1}, r"non-empty list"),
    ({"kind": "stale", "from_s": 2, "to_s": 1}, r"to_s: must be after from_s"),
])
def test_bad_specs_are_one_line(entry, message):
    with pytest.raises(FaultSpecError, match=message) as info:
        parse_faults([entry])
    assert "\n" not in str(info.value)


def _sent(ff, n):
    out = []
    for k in range(n):
        msgs, on_time = ff.send(k, k)          # the "message" is its seq
        out.extend(msgs)
    return out


def test_loss_burst_and_duplication_counts():
    loss = FrameFaults(parse_faults([{"kind": "loss", "percent": 20}]), "pmu", 0.01, seed=3)
    sent = _sent(loss, 5000)
    assert 0.17 < 1 - len(sent) / 5000 < 0.23 and sent == sorted(set(sent))
    burst = FrameFaults(parse_faults([{"kind": "burst", "frames": 10, "at_s": 1.0}]), "pmu", 0.01, 0)
    assert set(range(200)) - set(_sent(burst, 200)) == set(range(100, 110))
    dup = FrameFaults(parse_faults([{"kind": "duplicate", "percent": 50}]), "pmu", 0.01, 1)
    sent = _sent(dup, 1000)
    assert 400 < len(sent) - 1000 < 600 and sorted(set(sent)) == list(range(1000))
    # the other topic is untouched
    assert not FrameFaults(parse_faults([{"kind": "loss", "percent": 20}]), "ev_command", 0.01, 3)


def test_reordered_and_late_frames_come_after_later_ones_and_decisions_depend_on_seq_only():
    ff = FrameFaults(parse_faults([{"kind": "reorder", "percent": 30}]), "pmu", 0.01, 5)
    sent = _sent(ff, 300)
    assert sorted(sent) == list(range(300)) and sent != list(range(300))
    for i, k in enumerate(sent[1:], 1):
        if k < sent[i - 1]:
            assert sent[i - 1] == k + 1                 # one frame late, right after its successor
    late = FrameFaults(parse_faults([{"kind": "late", "mean_ms": 50, "std_ms": 20}]), "pmu", 0.01, 2)
    assert all(d >= 1 for k in range(100) for d in late.delays(k))
    mean_frames = np.mean([late.delays(k)[0] for k in range(2000)])
    assert 4.5 < mean_frames < 6.5                       # 50 ms at 10 ms frames, rounded up
    assert [late.delays(k) for k in range(50)] == [late.delays(k) for k in range(50)]


def test_seq_gate_takes_each_frame_once_in_order():
    g = SeqGate()
    taken = [s for s in (0, 1, 1, 3, 2, 4, 4, 9) if g.take(s)]
    assert taken == [0, 1, 3, 4, 9]
    assert (g.gaps, g.duplicates, g.late) == (1 + 4, 2, 1)


def test_expiry_factor_holds_then_ramps_to_zero():
    until = np.array([1000, 2000])
    f = [expiry_factor(t, until, 1000) for t in (0, 1000, 1500, 2000, 2500, 3000, 9000)]
    assert np.allclose(np.array(f)[:, 0], [1, 1, 0.5, 0, 0, 0, 0])
    assert np.allclose(np.array(f)[:, 1], [1, 1, 1, 1, 0.5, 0, 0])
    assert np.allclose(expiry_factor(1001, until, 0), [0, 1])


def _cmd(seq=7, u=1.0):
    return ct.pack_ev_command(seq, seq * 10_000_000, np.full(4, u), 1, ["P3", "Q3", "P4", "Q4"])


def test_hmac_tags_verify_only_with_the_run_key_and_the_same_content():
    key = new_key()
    signer, checker = Authenticator(ct.EV_COMMAND.name, key), Authenticator(ct.EV_COMMAND.name, key)
    msg = _cmd()
    signer.sign(msg)
    assert checker.check(msg) and ct.unpack_ev_command(msg).seq == 7
    other = Authenticator(ct.EV_COMMAND.name, new_key())
    assert not other.check(msg)
    assert not Authenticator(ct.ATTACK.name, key).check(msg)          # another topic
    tampered = _cmd(u=2.0)
    tampered.header.frame_id = msg.header.frame_id                      # the tag of other values
    assert not checker.check(tampered)
    assert not checker.check(_cmd())                                    # no tag at all
    assert checker.refused == 2
    off = Authenticator(ct.EV_COMMAND.name, "")
    assert not off.enabled and off.check(_cmd())                        # no key: nothing checked


def test_tags_are_checked_on_cdr_bytes_and_bytes_that_do_not_decode_are_refused():
    key = new_key()
    msg = _cmd()
    Authenticator(ct.EV_COMMAND.name, key).sign(msg)
    data = cdr.encode(msg)
    checker = Authenticator(ct.EV_COMMAND.name, key)
    assert checker.check_cdr(data) and checker.refused == 0
    wrong = cdr.decode(data)
    wrong.position = np.full(4, 2.0)                                    # other values, same tag
    for bad in (cdr.encode(wrong), data[:len(data) // 2], b"", b"\x00\x01\x00\x00" + b"\xff" * 40):
        assert not checker.check_cdr(bad)
    assert checker.refused == 4
    assert Authenticator(ct.EV_COMMAND.name, "").check_cdr(b"")         # no key: nothing checked
