"""``sensor_msgs/msg/JointState`` in CDR, encoded and decoded here without rclpy's message objects.

Every frame, command, estimate and answer of the contract is a ``JointState``.  rclpy turns
a message object into CDR bytes (``publish``) and CDR bytes into a message object
(``deserialize_message``) through its generated Python classes, whose setters check every
element: 20-40 us per message each way, about as much as a node's own work on the frame.
:func:`encode` and :func:`decode` do the same in 3-6 us, with :class:`JointStateMsg`, a
plain object with the same fields (``header.stamp.sec``, ``header.stamp.nanosec``,
``header.frame_id``, ``name``, ``position``, ``velocity``, ``effort``), in place of the
generated class.  rclpy reads what :func:`encode` writes, and :func:`decode` reads what rclpy
writes, field for field (``evshield_base/test/test_cdr.py``); the padding here is zeros (Fast
CDR leaves whatever its buffer held) and nothing follows the last field (Fast CDR may add up
to 12 bytes).  :func:`decode` refuses a string without its NUL or not in UTF-8, which rclpy
passes on altered (the last byte kept, or U+FFFD).

The layout (XCDR1, the 4-byte encapsulation header first, alignment counted from the end of
that header): ``int32 sec``, ``uint32 nanosec``, ``frame_id`` (a string: ``uint32`` length
with its NUL, the UTF-8 bytes, the NUL), ``name`` (``uint32`` count, then each string,
4-aligned), then ``position``, ``velocity``, ``effort`` (each ``uint32`` count, 4-aligned,
then the float64 values, 8-aligned when there are any).

No ROS import: a plain-Python module of the base package.
"""

from __future__ import annotations

import struct
from typing import Sequence

import numpy as np

_LE = b"\x00\x01\x00\x00"       # encapsulation: CDR, little-endian; options 0
_BE = b"\x00\x00"               # CDR, big-endian (decoded, never written; options ignored)
_EMPTY = np.zeros(0)
_EMPTY.flags.writeable = False


class CdrError(ValueError):
    """Bytes that are not a CDR ``JointState``."""


class Time:
    """``builtin_interfaces/Time``: ``sec`` (int32), ``nanosec`` (uint32)."""

    __slots__ = ("sec", "nanosec")

    def __init__(self, sec: int = 0, nanosec: int = 0):
        self.sec, self.nanosec = sec, nanosec


class Header:
    """``std_msgs/Header``: ``stamp`` (:class:`Time`), ``frame_id`` (str)."""

    __slots__ = ("stamp", "frame_id")

    def __init__(self, stamp: Time | None = None, frame_id: str = ""):
        self.stamp = Time() if stamp is None else stamp
        self.frame_id = frame_id


class JointStateMsg:
    """A ``sensor_msgs/msg/JointState`` as plain fields.

    Attributes
    ----------
    header : Header
    name : list of str
    position, velocity, effort : float64 sequences (``array.array('d')`` or ndarray; a
        decoded message holds read-only ndarrays over the received bytes)
    """

    __slots__ = ("header", "name", "position", "velocity", "effort")

    def __init__(self):
        self.header = Header()
        self.name: Sequence[str] = []
        self.position = self.velocity = self.effort = _EMPTY


# -------------------------------------------------------------------------- encoding

_u32 = struct.Struct("<I").pack
_stamp_len = struct.Struct("<iII").pack
_KEEP = 8                       # name sequences kept per process, each way (a node has 1-3)
_name_blocks: dict[tuple[str, ...], bytes] = {}


def _name_block(names: Sequence[str]) -> bytes:
    """The ``name`` sequence's bytes, from a 4-aligned offset (every alignment inside is 4,
    so the bytes do not depend on where it starts); the newest few are kept."""
    key = tuple(names)
    block = _name_blocks.get(key)
    if block is None:
        parts, pos = [_u32(len(key))], 4
        for s in key:
            b = s.encode() + b"\0"
            pad = -pos % 4
            parts += [b"\0" * pad, _u32(len(b)), b]
            pos += pad + 4 + len(b)
        block = b"".join(parts)         # no padding after the last string: the next field pads
        if len(_name_blocks) >= _KEEP:
            _name_blocks.pop(next(iter(_name_blocks)))
        _name_blocks[key] = block
    return block


def _doubles(values) -> bytes:
    if isinstance(values, np.ndarray):
        return np.ascontiguousarray(values, dtype="<f8").tobytes()
    if hasattr(values, "typecode") and values.typecode == "d":
        return values.tobytes()
    return np.asarray(values, dtype="<f8").tobytes()


def encode(msg) -> bytes:
    """CDR bytes of a ``JointState`` (a :class:`JointStateMsg` or rclpy's): the fields rclpy's
    ``serialize_message`` writes, where they write them, with zero padding."""
    stamp = msg.header.stamp
    fid = msg.header.frame_id.encode() + b"\0"
    parts = [_LE, _stamp_len(stamp.sec, stamp.nanosec, len(fid)), fid]
    pos = 12 + len(fid)                 # offset from the end of the encapsulation header
    pad = -pos % 4
    block = _name_block(msg.name)
    parts += [b"\0" * pad, block]
    pos += pad + len(block)
    for values in (msg.position, msg.velocity, msg.effort):
        data = _doubles(values)
        pad = -pos % 4
        parts += [b"\0" * pad, _u32(len(data) // 8)]
        pos += pad + 4
        if data:
            pad = -pos % 8
            parts += [b"\0" * pad, data]
            pos += pad + len(data)
    return b"".join(parts)


# -------------------------------------------------------------------------- decoding

_known_blocks: list[tuple[str, bytes, tuple[str, ...]]] = []
_READERS = {o: (struct.Struct(o + "I").unpack_from, struct.Struct(o + "iI").unpack_from)
            for o in "<>"}      # per byte order: a uint32, the stamp


def _string(data: bytes, pos: int, end: str, n_of) -> tuple[str, int]:
    """A CDR string at 4-aligned ``pos``: (text, position after its NUL)."""
    if pos + 4 > len(data):
        raise CdrError(f"message ends inside {end}")
    n = n_of(data, pos)[0]
    pos += 4
    if n < 1 or pos + n > len(data) or data[pos + n - 1] != 0:
        raise CdrError(f"{end}: a string of {n} bytes without its NUL")
    try:
        return data[pos:pos + n - 1].decode(), pos + n
    except UnicodeDecodeError as exc:
        raise CdrError(f"{end}: not UTF-8 ({exc.reason})") from None


def _names(data: bytes, pos: int, order: str, n_of) -> tuple[tuple[str, ...], int]:
    """The ``name`` sequence at 4-aligned ``pos``: (names, position after it).  Bytes equal
    to a sequence decoded before (in the same byte order) are that sequence."""
    for known in _known_blocks:
        if known[0] == order and data.startswith(known[1], pos):
            return known[2], pos + len(known[1])
    start = pos
    if pos + 4 > len(data):
        raise CdrError("message ends inside name")
    count = n_of(data, pos)[0]
    pos += 4
    if count > len(data) - pos:
        raise CdrError(f"name: {count} strings in {len(data) - pos} bytes")
    out = []
    for _ in range(count):
        pos += -(pos - 4) % 4
        s, pos = _string(data, pos, "name", n_of)
        out.append(s)
    names = tuple(out)
    _known_blocks.insert(0, (order, data[start:pos], names))
    del _known_blocks[_KEEP:]
    return names, pos


def decode(data: bytes) -> JointStateMsg:
    """A :class:`JointStateMsg` from CDR bytes; :class:`CdrError` for bytes that are not one
    (too short, a string without its NUL or not UTF-8, a count past the end)."""
    data = bytes(data)
    head = data[:2]
    if head == _LE[:2]:
        order = "<"
    elif head == _BE:
        order = ">"
    else:
        raise CdrError(f"not a CDR encapsulation header: {data[:4].hex() or 'empty'}")
    n_of, stamp_of = _READERS[order]
    if len(data) < 16:
        raise CdrError(f"{len(data)} bytes: too short for a JointState")
    sec, nanosec = stamp_of(data, 4)
    frame_id, pos = _string(data, 12, "frame_id", n_of)
    pos += -(pos - 4) % 4
    names, pos = _names(data, pos, order, n_of)
    arrays = []
    for field in ("position", "velocity", "effort"):
        pos += -(pos - 4) % 4
        if pos + 4 > len(data):
            raise CdrError(f"message ends before {field}")
        n = n_of(data, pos)[0]
        pos += 4
        if not n:
            arrays.append(_EMPTY)
            continue
        pos += -(pos - 4) % 8
        if pos + 8 * n > len(data):
            raise CdrError(f"{field}: {n} values in {max(0, len(data) - pos)} bytes")
        arrays.append(np.frombuffer(data, order + "f8", n, pos))
        pos += 8 * n
    msg = JointStateMsg()
    msg.header = Header(Time(sec, nanosec), frame_id)
    msg.name = list(names)
    msg.position, msg.velocity, msg.effort = arrays
    return msg


__all__ = ["CdrError", "Header", "JointStateMsg", "Time", "decode", "encode"]
