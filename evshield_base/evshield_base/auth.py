"""Message authenticity: an HMAC over each control message with a key made per run.

The launcher makes a random key for every run and gives it to the nodes it
starts in the environment variable :data:`KEY_ENV` (never in a parameter file,
so it is not recorded).  Publishers of the control topics append
``#<tag>`` to the message's ``header.frame_id``; subscribers refuse a message
whose tag is missing or wrong, and count the refusal.  Without a key (a node
started by hand, ``ros2 run``), nothing is signed or checked.

The tag is HMAC-SHA256 (truncated to 128 bits, 32 hex digits) over the topic
name, the frame_id before the tag, the stamp and the bytes of ``position``,
``velocity`` and ``effort``: a forger cannot make one, and a replayed tag does
not fit other values or another frame.
"""

from __future__ import annotations

import array
import hashlib
import hmac
import os
import secrets

from . import cdr

KEY_ENV = "EVSHIELD_RUN_KEY"
TAG_SEP = "#"
_TAG_HEX = 32


def new_key() -> str:
    """A fresh run key (hex)."""
    return secrets.token_hex(32)


def _digest(keyed, msg, frame_id: str) -> str:
    """The tag of ``msg`` with ``frame_id``; ``keyed`` is the HMAC with the key and the topic
    name already taken in (copied here, so the key is not prepared again per message)."""
    h = keyed.copy()
    stamp = msg.header.stamp
    h.update(b"\0" + frame_id.encode() + b"\0" + stamp.sec.to_bytes(8, "little", signed=True)
             + stamp.nanosec.to_bytes(4, "little"))
    for field in (msg.position, msg.velocity, msg.effort):
        b = field.tobytes() if hasattr(field, "tobytes") else array.array("d", field).tobytes()
        h.update(len(b).to_bytes(4, "little") + b)
    return h.hexdigest()[:_TAG_HEX]


class Authenticator:
    """Signs and checks the ``JointState`` messages of one topic.

    Parameters
    ----------
    topic : str
        Topic name (part of the signed data).
    key : str or None
        Hex key; None reads :data:`KEY_ENV` ('' or unset: off).
    """

    def __init__(self, topic: str, key: str | None = None):
        key = os.environ.get(KEY_ENV, "") if key is None else key
        self.topic = topic
        self._key = bytes.fromhex(key) if key else b""
        self._keyed = hmac.new(self._key, topic.encode(), hashlib.sha256) if key else None
        self.refused = 0

    @property
    def enabled(self) -> bool:
        return bool(self._key)

    def sign(self, msg) -> None:
        """Append the tag to ``msg.header.frame_id`` (in place; a no-op without a key)."""
        if self._key:
            fid = msg.header.frame_id.split(TAG_SEP, 1)[0]
            msg.header.frame_id = fid + TAG_SEP + _digest(self._keyed, msg, fid)

    def check(self, msg) -> bool:
        """True if ``msg`` carries a valid tag (always True without a key); counts refusals."""
        if not self._key:
            return True
        fid, sep, tag = msg.header.frame_id.partition(TAG_SEP)
        if sep and hmac.compare_digest(tag, _digest(self._keyed, msg, fid)):
            return True
        self.refused += 1
        return False

    def check_cdr(self, data: bytes) -> bool:
        """:meth:`check` of a ``JointState``'s CDR bytes (always True without a key, as
        :meth:`check`); bytes that do not decode carry no valid tag: False, and counted."""
        if not self._key:
            return True
        try:
            msg = cdr.decode(data)
        except cdr.CdrError:
            self.refused += 1
            return False
        return self.check(msg)


__all__ = ["Authenticator", "KEY_ENV", "TAG_SEP", "new_key"]
