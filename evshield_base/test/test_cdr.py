"""evshield_base.cdr against rclpy's own CDR: what one writes the other reads, field for field.

rclpy (Fast CDR) leaves its padding bytes as they were in its buffer and may end a message
with a few more bytes, so the bytes themselves are compared only through a decode.
"""

import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, strategies as st

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ros_fuzz import FUZZ, cdr_bytes, joint_state, joint_states  # noqa: E402

from evshield_base import cdr  # noqa: E402
from evshield_base import contract as ct  # noqa: E402

FIELDS = ("position", "velocity", "effort")


def fields(msg):
    """Everything a JointState carries, arrays as bytes (so NaN compares equal to itself)."""
    st_ = msg.header.stamp
    return ((st_.sec, st_.nanosec, msg.header.frame_id, list(msg.name))
            + tuple(np.asarray(getattr(msg, f), dtype=np.float64).tobytes() for f in FIELDS))


def rclpy_cdr():
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState

    return serialize_message, (lambda data: deserialize_message(data, JointState))


@FUZZ
@given(joint_states(sizes=(2, 10, 38)))
def test_rclpy_reads_what_encode_writes_and_decode_reads_what_rclpy_writes(msg):
    serialize, deserialize = rclpy_cdr()
    assert fields(deserialize(cdr.encode(msg))) == fields(msg)
    assert fields(cdr.decode(serialize(msg))) == fields(msg)


@FUZZ
@given(cdr_bytes(joint_states(sizes=(2, 10))))
def test_damaged_bytes_decode_as_rclpy_decodes_them_or_not_at_all(data):
    """What decode accepts, rclpy reads the same; what rclpy refuses, decode refuses.  (decode
    refuses more: a string without its NUL or not UTF-8, which rclpy passes on altered.)"""
    _, deserialize = rclpy_cdr()
    try:
        expected = fields(deserialize(data))
    except Exception:
        expected = None
    try:
        got = fields(cdr.decode(data))
    except cdr.CdrError:
        return
    assert got == expected


@pytest.mark.parametrize("damage, why", [
    (lambda d: d[:-1], "values"),                               # the last value cut
    (lambda d: d.replace(b"G1\0", b"G1x", 1), "NUL"),           # a name without its NUL
    (lambda d: d.replace(b"G1\0", b"\xff1\0", 1), "UTF-8"),     # a name not in UTF-8
    (lambda d: b"\x00\x02" + d[2:], "encapsulation"),           # a parameter-list header
    (lambda d: d[:10], "short"),
])
def test_what_is_not_a_joint_state_is_refused_with_the_reason(damage, why):
    good = cdr.encode(ct.pack_pmu(7, 70_000_000, [60.0, 60.01], [0, 0], ["G1", "G2"]))
    cdr.decode(good)
    with pytest.raises(cdr.CdrError, match=why):
        cdr.decode(damage(good))


def test_packed_messages_are_what_rclpy_messages_packed_the_same_way_are():
    """The contract's pack_* fill a JointStateMsg (the default) or an rclpy message alike."""
    _, deserialize = rclpy_cdr()
    names = ct.ev_channel_names()
    u = np.linspace(-50.0, 50.0, len(names))
    for pack in (lambda m: ct.pack_ev_command(12, 120_000_000, u, 1, names, msg=m),
                 lambda m: ct.pack_plant_input(12, 120_000_000, u, 0.004, names, msg=m,
                                               validity_s=0.5),
                 lambda m: ct.pack_state_estimate(12, 120_000_000, u, names, msg=m),
                 lambda m: ct.pack_pmu(12, 120_000_000, 60.0 + u[:10] * 1e-4, None, names[:10],
                                       msg=m)):
        light = pack(None)
        assert isinstance(light, cdr.JointStateMsg)
        assert fields(deserialize(cdr.encode(light))) == fields(pack(ct.msg_class(ct.PMU)()))


def test_name_lists_kept_per_process_never_mix():
    """Encoding and decoding keep the newest name sequences; more lists than are kept, in
    turn, still come back each as itself."""
    lists = [[f"G{i}_{j}" for j in range(i % 4 + 1)] for i in range(3 * cdr._KEEP)]
    for _ in range(2):
        for names in lists:
            msg = joint_state("1", 0, 0, names, [1.0] * len(names))
            assert cdr.decode(cdr.encode(msg)).name == names
    empty = cdr.decode(cdr.encode(joint_state("1")))
    assert empty.name == [] and all(len(getattr(empty, f)) == 0 for f in FIELDS)


def test_a_decoded_message_is_read_only():
    msg = cdr.decode(cdr.encode(ct.pack_pmu(7, 70_000_000, [60.0, 60.01], [0, 0], ["G1", "G2"])))
    with pytest.raises(ValueError):
        msg.position[0] = 0.0
