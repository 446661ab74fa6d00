"""What ``evshield run --live`` serves to Foxglove, without rclpy: channels, decimation, JSON.

The live node (:mod:`evshield.live`) forwards the contract's topics to a
Foxglove WebSocket server as they arrive -- raw CDR bytes with their
``ros2msg`` schema, never deserialized -- and derives plot-ready JSON
channels from them.  This module is the pure part:

* :data:`RAW_TOPICS`: the contract topics forwarded raw;
* :data:`JSON_CHANNELS`: the plot-ready channels, each derived from one
  contract topic (:class:`JsonChannel`), and :func:`json_schema` for each;
* :class:`Decimator`: at most ``max_rate_hz`` messages per wall second per
  channel (state changes pass at once), so a run at 4x real time (400
  frames/s) costs the live process ~30 JSON messages/s per channel;
* ``*_json`` builders: one JSON object from one unpacked contract message
  (:mod:`evshield_base.contract` dataclasses), every one with ``t_s``, the
  sim time of its frame;
* :func:`cdr_stamp_ns` / :func:`frame_stamp_ns`: the sim-time stamp of a raw
  CDR message read from its first bytes (no deserialization);
* :class:`LiveRouter`: one raw message in -> its raw channel, and (when a
  client watches and the decimator allows) its JSON channels; the Foxglove
  channels and the CDR decoder are passed in, so it is tested without a
  server or rclpy;
* :class:`Watchers` and :func:`subscription_plan`: which channels clients
  subscribe to, hence which contract topics the node takes and how (every
  message of a topic whose raw channel is watched, else only the newest;
  nothing while nobody watches);
* :func:`check_port_free` / :func:`validate_port`: the loopback port checks
  ``evshield run --live`` makes before starting anything.

Times: sim time in integer nanoseconds (``*_ns``) or seconds (``t_s``); wall
time (for decimation only) in monotonic nanoseconds, always passed in.

Example
-------
>>> d = Decimator(30.0)
>>> d.allow("/evshield/live/attack_mw", 0), d.allow("/evshield/live/attack_mw", 10_000_000)
(True, False)
"""

from __future__ import annotations

import dataclasses
import errno
import json
import math
import socket
import struct
from typing import Any, Callable, Iterable, Mapping, Protocol, Sequence

import numpy as np

from evshield_base import contract as ct

from .live import DEFAULT_MAX_RATE_HZ, DEFAULT_PORT, HOST, NODE_NAME  # noqa: F401 - one definition

LIVE_PREFIX = "/evshield/live"
"""Topic prefix of the JSON channels."""


class LiveError(ValueError):
    """Bad live-server input (port, rate) or a message the live view cannot use."""


# --------------------------------------------------------------------------- channels

RAW_TOPICS: tuple[ct.Topic, ...] = (ct.PMU, ct.EV_COMMAND, ct.EV_APPLIED, ct.ATTACK,
                                    ct.RUN_STATUS)
"""Contract topics forwarded raw (CDR, ``ros2msg`` schema); ``/clock`` is not needed (the
server broadcasts the frames' sim time itself) and ``/evshield/state_estimate`` has no plot."""

PLANT_INPUT_TOPICS = frozenset({ct.EV_APPLIED.name, ct.ATTACK.name})
"""Topics whose ``frame_id`` is ``'seq:frame_stamp_ns'`` (stamp = effect time, not the frame's)."""


@dataclasses.dataclass(frozen=True)
class JsonChannel:
    """One plot-ready JSON channel.

    Attributes
    ----------
    name : str         Foxglove topic, under :data:`LIVE_PREFIX`
    source : str       the contract topic it is built from
    title : str        JSON schema title
    description : str  what the fields are, with units
    """

    name: str
    source: str
    title: str
    description: str


FREQUENCY = JsonChannel(
    f"{LIVE_PREFIX}/frequency_dev_hz", ct.PMU.name, "evshield.FrequencyDeviation",
    "generator frequency deviation f - 60 Hz, one field per generator (Hz); max_abs_dev_hz = "
    "largest |deviation| (Hz)")
EV_POWER = JsonChannel(
    f"{LIVE_PREFIX}/ev_power", ct.EV_APPLIED.name, "evshield.EvPower",
    "EV power the chargers apply: total_p_mw (MW), total_q_mvar (Mvar), p_mw / q_mvar per bus "
    "(bus3, ...); effect_t_s = earliest effect time (s)")
EV_COMMAND = JsonChannel(
    f"{LIVE_PREFIX}/ev_command", ct.EV_COMMAND.name, "evshield.EvCommand",
    "EV power the defender commands: total_p_mw (MW), total_q_mvar (Mvar), p_mw / q_mvar per bus")
ATTACK = JsonChannel(
    f"{LIVE_PREFIX}/attack_mw", ct.ATTACK.name, "evshield.AttackLoad",
    "attack load: total_mw (MW), p_mw per attacked bus (MW); effect_t_s = earliest effect time (s)")
ENGAGEMENT = JsonChannel(
    f"{LIVE_PREFIX}/engagement", ct.EV_COMMAND.name, "evshield.Engagement",
    "defender flags of each EV command (effort word): engaged, hold, ramp (0/1), "
    "saturated_channels (count), flags (OR of every channel's word: 1 engaged, 2 saturated, "
    "4 hold, 8 ramp)")
RUN_STATUS = JsonChannel(
    f"{LIVE_PREFIX}/run_status", ct.RUN_STATUS.name, "evshield.RunStatus",
    "plant state (waiting | running | finished | failed), level 0 OK / 1 WARN / 2 ERROR, "
    "counters (numbers where they parse)")

JSON_CHANNELS: tuple[JsonChannel, ...] = (FREQUENCY, EV_POWER, EV_COMMAND, ATTACK, ENGAGEMENT,
                                          RUN_STATUS)
"""Every JSON channel, in the layout's order."""


def json_channels_of(topic: str) -> tuple[JsonChannel, ...]:
    """The JSON channels built from contract topic ``topic``."""
    return tuple(c for c in JSON_CHANNELS if c.source == topic)


def _num() -> dict:
    return {"type": "number"}


def _buses_schema(names: Iterable[str]) -> dict:
    return {"type": "object", "properties": {n: _num() for n in names},
            "additionalProperties": _num()}


def json_schema(channel: JsonChannel, names: Sequence[str] = ()) -> dict:
    """JSON Schema (``type: object``, titled) of ``channel``'s messages.

    Parameters
    ----------
    names : sequence of str
        The source message's channel names (generators for :data:`FREQUENCY`,
        ``P3, Q3, ...`` for the EV channels, ``bus3, ...`` for :data:`ATTACK`),
        so Foxglove can offer each field; empty: generic.
    """
    props: dict[str, Any] = {"t_s": _num(), "seq": {"type": "integer"}}
    extra: Any = False
    if channel is FREQUENCY:
        props["max_abs_dev_hz"] = _num()
        props.update({n: _num() for n in names})
        extra = {"type": ["number", "null"]}        # generators other than the listed ones
    elif channel in (EV_POWER, EV_COMMAND):
        p_buses = [f"bus{n[1:]}" for n in names if n.startswith("P")]
        q_buses = [f"bus{n[1:]}" for n in names if n.startswith("Q")]
        props.update(total_p_mw=_num(), total_q_mvar=_num(), p_mw=_buses_schema(p_buses),
                     q_mvar=_buses_schema(q_buses))
        if channel is EV_POWER:
            props["effect_t_s"] = _num()
    elif channel is ATTACK:
        props.update(total_mw=_num(), effect_t_s=_num(), p_mw=_buses_schema(names))
    elif channel is ENGAGEMENT:
        props.update(engaged=_num(), hold=_num(), ramp=_num(), saturated_channels=_num(),
                     flags=_num())
    elif channel is RUN_STATUS:
        del props["seq"]
        props.update(state={"type": "string"}, level=_num(), counters={"type": "object"})
    else:
        raise LiveError(f"no schema for channel {channel.name!r}")
    schema = {"title": channel.title, "description": channel.description, "type": "object",
              "properties": props}
    if extra is not False:
        schema["additionalProperties"] = extra
    return schema


# --------------------------------------------------------------------------- decimation

class Decimator:
    """At most ``max_rate_hz`` messages per wall second for each key (a channel name).

    A token bucket per key: a token every ``1 / max_rate_hz`` s, at most
    ``burst`` kept, one spent per message, so a caller that polls at the
    same rate with a little jitter loses nothing while the long-run rate
    never exceeds ``max_rate_hz``.  ``force=True`` (a state change) always
    passes (spending a token if there is one).  ``max_rate_hz = 0`` lets
    everything through.

    Parameters
    ----------
    max_rate_hz : float
        Messages per wall second per key, >= 0.
    burst : int
        Most tokens a key keeps (>= 1).
    """

    EPS = 1e-6
    """A token this close to whole counts (a poll exactly one period later is not early)."""

    def __init__(self, max_rate_hz: float = DEFAULT_MAX_RATE_HZ, burst: int = 2):
        rate = float(max_rate_hz)
        if not (math.isfinite(rate) and rate >= 0):
            raise LiveError(f"max rate must be a number >= 0 Hz, got {max_rate_hz!r}")
        if int(burst) < 1:
            raise LiveError(f"burst must be >= 1, got {burst!r}")
        self.max_rate_hz = rate
        self.burst = float(int(burst))
        self._buckets: dict[str, list] = {}           # key -> [tokens, time of tokens (ns)]
        self.passed = 0          # messages allowed
        self.dropped = 0         # messages held back

    def _tokens(self, key: str, now_ns: int) -> list:
        b = self._buckets.get(key)
        if b is None:
            b = self._buckets[key] = [1.0, now_ns]     # the first message passes
        else:
            b[0] = min(self.burst, b[0] + (now_ns - b[1]) * 1e-9 * self.max_rate_hz)
            b[1] = now_ns
        return b

    def allow(self, key: str, now_ns: int, force: bool = False) -> bool:
        """True if a message of ``key`` may be sent at wall time ``now_ns`` (monotonic ns)."""
        if self.max_rate_hz == 0:
            self.passed += 1
            return True
        b = self._tokens(key, now_ns)
        if b[0] >= 1.0 - self.EPS or force:
            b[0] = max(0.0, b[0] - 1.0)
            self.passed += 1
            return True
        self.dropped += 1
        return False

    def due(self, key: str, now_ns: int) -> bool:
        """Whether :meth:`allow` would pass now (nothing is spent)."""
        if self.max_rate_hz == 0:
            return True
        b = self._buckets.get(key)
        return b is None or (min(self.burst, b[0] + (now_ns - b[1]) * 1e-9 * self.max_rate_hz)
                             >= 1.0 - self.EPS)


# --------------------------------------------------------------------------- raw CDR stamps

_TIME = struct.Struct("<iI")
_U32 = struct.Struct("<I")


def cdr_stamp_ns(data: bytes) -> int:
    """Sim time (ns) of a CDR message that starts with a ``builtin_interfaces/Time``.

    That is ``header.stamp`` of a ``JointState`` and ``clock`` of a ``Clock``:
    the 4-byte encapsulation header (little-endian CDR), then ``int32 sec``,
    ``uint32 nanosec``.

    Raises
    ------
    LiveError
        If the bytes are too short or not little-endian CDR.
    """
    if len(data) < 12:
        raise LiveError(f"CDR message of {len(data)} bytes has no stamp")
    if data[1] != 0x01:
        raise LiveError(f"not little-endian CDR (encapsulation {bytes(data[:2]).hex()})")
    sec, nanosec = _TIME.unpack_from(data, 4)
    return sec * ct.NS_PER_S + nanosec


def cdr_frame_id(data: bytes) -> str:
    """``header.frame_id`` of a CDR message with a ``std_msgs/Header`` first."""
    if len(data) < 16:
        raise LiveError(f"CDR message of {len(data)} bytes has no frame_id")
    (n,) = _U32.unpack_from(data, 12)          # string length including the NUL
    if n == 0 or 16 + n > len(data):
        raise LiveError(f"CDR frame_id of length {n} does not fit {len(data)} bytes")
    return bytes(data[16:16 + n - 1]).decode("utf-8", errors="replace")


def frame_stamp_ns(topic: str, data: bytes) -> int:
    """Sim time (ns) of the PMU frame a raw contract message belongs to.

    The header stamp, except for the plant inputs (:data:`PLANT_INPUT_TOPICS`),
    whose stamp is an effect time: their frame stamp is the second part of
    ``frame_id = 'seq:frame_stamp_ns'``.
    """
    if topic in PLANT_INPUT_TOPICS:
        fid = cdr_frame_id(data)
        try:
            return int(fid.split(":", 1)[1])
        except (IndexError, ValueError):
            raise LiveError(f"{topic}: frame_id {fid!r} is not 'seq:frame_stamp_ns'") from None
    return cdr_stamp_ns(data)


# --------------------------------------------------------------------------- JSON builders

def _t_s(t_ns: int) -> float:
    return t_ns / ct.NS_PER_S


def frequency_json(frame: ct.PmuFrame) -> dict:
    """``{t_s, seq, max_abs_dev_hz, <gen>: freq_dev_hz, ...}`` of one PMU frame (Hz, s).

    Generators are named as in the frame (``g0, g1, ...`` when unpacked
    without names).  A NaN value (a faulty frame) is sent as ``null``.
    """
    dev = frame.freq_dev_hz
    names = frame.names or tuple(f"g{i}" for i in range(dev.size))
    if len(names) != dev.size:
        raise LiveError(f"PMU frame {frame.seq}: {dev.size} values for {len(names)} generators")
    finite = dev[np.isfinite(dev)]
    out: dict[str, Any] = {"t_s": _t_s(frame.stamp_ns), "seq": frame.seq,
                           "max_abs_dev_hz": float(np.abs(finite).max()) if finite.size else None}
    for name, v in zip(names, dev.tolist()):
        out[name] = v if math.isfinite(v) else None
    return out


def _split_pq(names: Sequence[str], values: np.ndarray, what: str) -> tuple[dict, dict]:
    if len(names) != values.size:
        raise LiveError(f"{what}: {values.size} values for {len(names)} channels "
                        "(unpack with names=True)")
    p, q = {}, {}
    for name, v in zip(names, values.tolist()):
        if name[:1] == "P":
            p[f"bus{name[1:]}"] = v
        elif name[:1] == "Q":
            q[f"bus{name[1:]}"] = v
        else:
            raise LiveError(f"{what}: channel {name!r} is neither P<bus> nor Q<bus>")
    return p, q


def ev_power_json(applied: ct.PlantInput) -> dict:
    """``{t_s, seq, effect_t_s, total_p_mw, total_q_mvar, p_mw: {bus3: ...}, q_mvar: {...}}``
    of one ``/evshield/ev_applied`` message (MW, Mvar; ``t_s`` = its frame's sim time)."""
    p, q = _split_pq(applied.names, applied.values, "EV applied")
    return {"t_s": _t_s(applied.frame_stamp_ns), "seq": applied.seq,
            "effect_t_s": _t_s(int(applied.effect_ns.min())) if applied.effect_ns.size else None,
            "total_p_mw": float(sum(p.values())), "total_q_mvar": float(sum(q.values())),
            "p_mw": p, "q_mvar": q}


def ev_command_json(cmd: ct.StampedVector) -> dict:
    """``{t_s, seq, total_p_mw, total_q_mvar, p_mw: {bus3: ...}, q_mvar: {...}}`` of one
    defender command (MW, Mvar)."""
    p, q = _split_pq(cmd.names, cmd.values, "EV command")
    return {"t_s": _t_s(cmd.stamp_ns), "seq": cmd.seq, "total_p_mw": float(sum(p.values())),
            "total_q_mvar": float(sum(q.values())), "p_mw": p, "q_mvar": q}


def attack_json(attack: ct.PlantInput) -> dict:
    """``{t_s, seq, effect_t_s, total_mw, p_mw: {bus3: ...}}`` of one attack message (MW)."""
    names = attack.names or tuple(f"ch{i}" for i in range(attack.values.size))
    if len(names) != attack.values.size:
        raise LiveError(f"attack: {attack.values.size} values for {len(names)} channels")
    return {"t_s": _t_s(attack.frame_stamp_ns), "seq": attack.seq,
            "effect_t_s": _t_s(int(attack.effect_ns.min())) if attack.effect_ns.size else None,
            "total_mw": float(attack.values.sum()),
            "p_mw": dict(zip(names, attack.values.tolist()))}


def engagement_state(cmd: ct.StampedVector) -> tuple[int, int, int]:
    """``(engaged, hold, ramp)`` (0/1 each) of a defender command: what a state change is."""
    word = int(np.bitwise_or.reduce(cmd.flags)) if cmd.flags.size else 0
    return (int(bool(word & ct.CMD_ENGAGED)), int(bool(word & ct.CMD_HOLD)),
            int(bool(word & ct.CMD_RAMP)))


def engagement_json(cmd: ct.StampedVector) -> dict:
    """``{t_s, seq, engaged, hold, ramp, saturated_channels, flags}`` of one defender command.

    ``engaged``, ``hold``, ``ramp`` are 0/1 (any channel), ``saturated_channels``
    counts the channels clipped to their EV capacity, ``flags`` is the OR of
    every channel's effort word.
    """
    flags = cmd.flags.astype(np.int64)
    engaged, hold, ramp = engagement_state(cmd)
    return {"t_s": _t_s(cmd.stamp_ns), "seq": cmd.seq, "engaged": engaged, "hold": hold,
            "ramp": ramp, "saturated_channels": int(np.count_nonzero(flags & ct.CMD_SATURATED)),
            "flags": int(np.bitwise_or.reduce(flags)) if flags.size else 0}


def _number_or_text(value: str) -> float | str:
    try:
        v = float(value)
    except ValueError:
        return value
    return v if math.isfinite(v) else value


def run_status_json(state: str, level: int, counters: Mapping[str, str], t_ns: int) -> dict:
    """``{t_s, state, level, counters}`` of one run status (``counters`` values as numbers where
    they parse); ``t_ns`` = its ``t_s`` counter, else the latest frame's sim time."""
    t = counters.get("t_s")
    t_s = _number_or_text(t) if t not in (None, "") else None
    return {"t_s": t_s if isinstance(t_s, float) else _t_s(t_ns), "state": state,
            "level": int(level),
            "counters": {str(k): _number_or_text(str(v)) for k, v in counters.items()}}


def status_sim_ns(counters: Mapping[str, str]) -> int | None:
    """Sim time (ns) of a run status's ``t_s`` counter, or None."""
    t = counters.get("t_s")
    try:
        return ct.s_to_ns(float(t)) if t not in (None, "") else None
    except ValueError:
        return None


# --------------------------------------------------------------------------- routing

@dataclasses.dataclass(frozen=True)
class ChannelSpec:
    """A channel to open on the Foxglove server.

    Attributes
    ----------
    topic : str
    message_encoding : str   ``"cdr"`` (raw ROS 2) or ``"json"``
    schema_name : str        ``pkg/msg/Type`` or the JSON schema's title
    schema_encoding : str    ``"ros2msg"`` or ``"jsonschema"``
    schema : bytes           the ``.msg`` text with its dependencies, or the JSON schema
    """

    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema: bytes


def raw_channel_spec(topic: ct.Topic, definition: str) -> ChannelSpec:
    """The CDR channel of contract topic ``topic``; ``definition`` = its ``ros2msg`` schema
    text (:func:`evshield.msgdefs.message_definition`)."""
    return ChannelSpec(topic.name, "cdr", topic.msg_type, "ros2msg", definition.encode("utf-8"))


def json_channel_spec(channel: JsonChannel, names: Sequence[str] = ()) -> ChannelSpec:
    """The JSON channel ``channel`` with its schema (:func:`json_schema`)."""
    schema = json_schema(channel, names)
    return ChannelSpec(channel.name, "json", channel.title, "jsonschema",
                       json.dumps(schema, separators=(",", ":")).encode("utf-8"))


class ChannelLike(Protocol):
    """What the router needs of a server channel (``foxglove.Channel`` has both)."""

    def has_sinks(self) -> bool: ...

    def log(self, msg: bytes, *, log_time: int | None = None) -> None: ...


def unpack(topic: str, msg) -> Any:
    """The contract dataclass of a deserialized contract message (``names=True``).

    Returns a :class:`~evshield_base.contract.PmuFrame` (PMU),
    :class:`~evshield_base.contract.StampedVector` (EV command),
    :class:`~evshield_base.contract.PlantInput` (EV applied, attack) or
    ``(name, message, level, counters)`` (run status).
    """
    if topic == ct.PMU.name:
        return ct.unpack_pmu(msg)
    if topic == ct.EV_COMMAND.name:
        return ct.unpack_ev_command(msg)
    if topic in PLANT_INPUT_TOPICS:
        return ct.unpack_plant_input(msg)
    if topic == ct.RUN_STATUS.name:
        return ct.unpack_status(msg)
    raise LiveError(f"{topic} is not served live")


class Watchers:
    """Which channels clients subscribe to, and so which contract topics the node must take.

    The server calls :meth:`subscribe` / :meth:`unsubscribe` from its own
    thread (a disconnect unsubscribes every channel of that client); the node
    reads :meth:`sources` from its executor thread.  A topic nobody watches,
    directly or through a JSON channel, is not subscribed to at all, so a live
    server without a client costs the run nothing per frame.
    """

    def __init__(self):
        import threading

        self._lock = threading.Lock()
        self._watched: set[tuple[int, str]] = set()      # (client id, channel topic)
        self.version = 0                                # bumped on every change

    def subscribe(self, client_id: int, channel: str) -> None:
        with self._lock:
            self._watched.add((int(client_id), channel))
            self.version += 1

    def unsubscribe(self, client_id: int, channel: str) -> None:
        with self._lock:
            self._watched.discard((int(client_id), channel))
            self.version += 1

    def channels(self) -> frozenset[str]:
        """Channel topics at least one client subscribes to."""
        with self._lock:
            return frozenset(c for _, c in self._watched)

    def sources(self) -> frozenset[str]:
        """Contract topics the watched channels need (:func:`source_of`)."""
        return frozenset(filter(None, (source_of(c) for c in self.channels())))


LATEST_DEPTH = 1
"""Reader history of a topic only its JSON channels need: each poll takes the newest message."""

DRAIN_DEPTH = 200
"""Reader history of a topic whose raw channel is watched: each poll takes every message
received since the last (200 per poll at 30 polls/s covers 6,000 messages/s)."""


def subscription_plan(channels: Iterable[str]) -> dict[str, int]:
    """``{contract topic: reader depth}`` for the watched ``channels``.

    A topic whose raw CDR channel is watched is drained (:data:`DRAIN_DEPTH`,
    every message forwarded); one needed only by JSON channels keeps its
    newest message (:data:`LATEST_DEPTH`), which is all a decimated channel
    sends.  Topics nobody needs are absent (not subscribed to).
    """
    channels = set(channels)
    raw = {t.name for t in RAW_TOPICS}
    plan: dict[str, int] = {}
    for c in channels:
        src = source_of(c)
        if src is not None:
            depth = DRAIN_DEPTH if c in raw else LATEST_DEPTH
            plan[src] = max(plan.get(src, 0), depth)
    return plan


def source_of(channel: str) -> str | None:
    """The contract topic a served channel comes from (itself for a raw one), or None."""
    if channel in {t.name for t in RAW_TOPICS}:
        return channel
    for jc in JSON_CHANNELS:
        if jc.name == channel:
            return jc.source
    return None


DEFAULT_NAMES: dict[str, tuple[str, ...]] = {
    ct.PMU.name: tuple(f"G{n}" for n in range(30, 40)),
    ct.EV_COMMAND.name: ct.ev_channel_names(),
    ct.EV_APPLIED.name: ct.ev_channel_names(),
    ct.ATTACK.name: ct.attack_channel_names(),
    ct.RUN_STATUS.name: (),
}
"""Channel names the JSON schemas list (the New England case's generators G30..G39, the
contract's EV and attack channels); messages with other names are sent all the same."""


@dataclasses.dataclass
class RouterStats:
    """Counters of a :class:`LiveRouter` (logged by the node at exit)."""

    received: int = 0       # raw messages in
    forwarded: int = 0      # raw messages sent to a subscribed CDR channel
    decoded: int = 0        # messages deserialized for JSON
    json_sent: int = 0      # JSON messages sent
    errors: int = 0         # messages that could not be used
    last_error: str = ""


class LiveRouter:
    """Raw contract messages in; raw CDR and decimated JSON channels out.

    Parameters
    ----------
    open_channel : callable
        ``open_channel(ChannelSpec) -> ChannelLike``: creates a server channel.
        Every channel (raw and JSON) is opened at once, so a client sees them
        all in its first advertisement.
    decode : callable
        ``decode(topic, data) -> message`` deserializes CDR bytes of a contract
        topic into a message object :func:`unpack` accepts (rclpy's
        ``deserialize_message`` in the node).  Called only for a JSON channel
        someone watches, at most about ``max_rate_hz`` times per second
        (every message of a watched engagement or run-status channel, whose
        state changes pass at once).
    definitions : mapping
        ``{msg_type: ros2msg schema text}`` of the served topics' types.
    max_rate_hz : float
        JSON messages per wall second per channel (0 = every message).
    broadcast_time : callable, optional
        ``broadcast_time(sim_ns)``: the server's current time, the latest
        frame's sim time (decimated like a channel).
    topics : iterable of Topic
        Contract topics served (default :data:`RAW_TOPICS`).
    names : mapping, optional
        ``{topic: channel names}`` listed by the JSON schemas (default
        :data:`DEFAULT_NAMES`).

    Each message is logged with its frame's sim time in ns (:func:`frame_stamp_ns`;
    the run status with its ``t_s`` counter, else the latest frame's).
    """

    TIME_KEY = "<time>"

    def __init__(self, open_channel: Callable[[ChannelSpec], ChannelLike],
                 decode: Callable[[str, bytes], Any], definitions: Mapping[str, str],
                 max_rate_hz: float = DEFAULT_MAX_RATE_HZ,
                 broadcast_time: Callable[[int], None] | None = None,
                 topics: Iterable[ct.Topic] = RAW_TOPICS,
                 names: Mapping[str, Sequence[str]] | None = None):
        self.decode = decode
        self.decimator = Decimator(max_rate_hz)
        self.broadcast_time = broadcast_time
        self.stats = RouterStats()
        self.sim_ns = 0                                # latest frame stamp seen, sim ns
        self.topics = {t.name: t for t in topics}
        unknown = set(self.topics) - {t.name for t in RAW_TOPICS}
        if unknown:
            raise LiveError(f"not served live: {', '.join(sorted(unknown))}")
        names = {**DEFAULT_NAMES, **(names or {})}
        self.raw: dict[str, ChannelLike] = {}
        self.json: dict[str, ChannelLike] = {}
        for t in self.topics.values():
            if t.msg_type not in definitions:
                raise LiveError(f"no ros2msg schema for {t.msg_type}")
            self.raw[t.name] = open_channel(raw_channel_spec(t, definitions[t.msg_type]))
        for jc in JSON_CHANNELS:
            if jc.source in self.topics:
                self.json[jc.name] = open_channel(json_channel_spec(jc, names[jc.source]))
        self._routes = {t: tuple((jc, self.json[jc.name]) for jc in json_channels_of(t))
                        for t in self.topics}
        self._state: dict[str, tuple] = {}             # last engagement / run state per channel

    def handle(self, topic: str, data: bytes, now_ns: int) -> None:
        """Route one raw message of ``topic`` received at wall time ``now_ns`` (monotonic ns).

        A message the live view cannot use is counted (``stats.errors``), never raised:
        the live view must not stop for one bad message.
        """
        st = self.stats
        st.received += 1
        try:
            self._handle(topic, data, now_ns)
        except (LiveError, ct.ContractError, ValueError, TypeError, IndexError,
                struct.error) as exc:
            st.errors += 1
            st.last_error = f"{topic}: {exc}"

    def _set_time(self, t_ns: int, now_ns: int) -> None:
        if t_ns > self.sim_ns:
            self.sim_ns = t_ns
        if self.broadcast_time and self.decimator.allow(self.TIME_KEY, now_ns):
            self.broadcast_time(self.sim_ns)

    def _handle(self, topic: str, data: bytes, now_ns: int) -> None:
        raw = self.raw.get(topic)
        if raw is None:
            raise LiveError(f"{topic} is not served live")
        status = topic == ct.RUN_STATUS.name
        t_ns = self.sim_ns if status else frame_stamp_ns(topic, data)
        if topic == ct.PMU.name:
            self._set_time(t_ns, now_ns)
        value = None
        if status:                                  # its sim time is inside: decode first
            value = unpack(topic, self.decode(topic, data))
            self.stats.decoded += 1
            t_ns = status_sim_ns(value[3]) or t_ns
            self._set_time(t_ns, now_ns)
        if raw.has_sinks():
            raw.log(data, log_time=t_ns)
            self.stats.forwarded += 1
        for jc, ch in self._routes[topic]:
            if not ch.has_sinks():
                continue                            # nobody watches: no decoding at all
            stateful = jc is ENGAGEMENT or jc is RUN_STATUS
            if not stateful and not self.decimator.due(jc.name, now_ns):
                self.decimator.dropped += 1
                continue
            if value is None:
                value = unpack(topic, self.decode(topic, data))
                self.stats.decoded += 1
            force = False
            if stateful:
                state = engagement_state(value) if jc is ENGAGEMENT else value[1:3]
                force = state != self._state.get(jc.name)
                self._state[jc.name] = state
            if not self.decimator.allow(jc.name, now_ns, force=force):
                continue
            payload = build_json(jc, value, t_ns)
            ch.log(json.dumps(payload, allow_nan=False, separators=(",", ":")).encode("utf-8"),
                   log_time=t_ns)
            self.stats.json_sent += 1


def build_json(channel: JsonChannel, value, t_ns: int) -> dict:
    """The JSON object of ``channel`` from the unpacked source message ``value``
    (:func:`unpack`); ``t_ns`` = its frame's sim time (used by the run status)."""
    if channel is FREQUENCY:
        return frequency_json(value)
    if channel is EV_POWER:
        return ev_power_json(value)
    if channel is EV_COMMAND:
        return ev_command_json(value)
    if channel is ATTACK:
        return attack_json(value)
    if channel is ENGAGEMENT:
        return engagement_json(value)
    if channel is RUN_STATUS:
        _, message, level, counters = value
        return run_status_json(message, level, counters, t_ns)
    raise LiveError(f"no JSON builder for {channel.name!r}")


# --------------------------------------------------------------------------- port

def validate_port(port: int, allow_ephemeral: bool = False) -> int:
    """``port`` as an int in 1..65535 (0 too with ``allow_ephemeral``: the OS picks one)."""
    if isinstance(port, bool) or not isinstance(port, (int, np.integer)):
        raise LiveError(f"--port must be an integer, got {port!r}")
    lo = 0 if allow_ephemeral else 1
    if not lo <= int(port) <= 65535:
        raise LiveError(f"--port must be in {lo}..65535, got {port}")
    return int(port)


def check_port_free(port: int, host: str = HOST) -> None:
    """Raise :class:`LiveError` (one line) if ``host:port`` cannot be bound now.

    Binds and closes a socket with ``SO_REUSEADDR``, as the server's own
    listener does, so a port in TIME_WAIT counts as free.  ``evshield run
    --live`` calls it before starting anything; the live process repeats the
    check implicitly when it binds.
    """
    port = validate_port(port)
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((host, port))
    except OSError as exc:
        if exc.errno in (errno.EADDRINUSE, errno.EACCES):
            why = "in use" if exc.errno == errno.EADDRINUSE else "not allowed"
            raise LiveError(f"port {port} on {host} is {why}; choose another --port") from None
        raise LiveError(f"cannot bind {host}:{port}: {exc.strerror}") from None
    finally:
        s.close()


def describe_bind_error(exc: BaseException, port: int, host: str = HOST) -> str:
    """One line for the server's bind failure (foxglove raises ``RuntimeError('FoxgloveError:
    Failed to bind port: Address already in use (os error 98)')``)."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    if "in use" in text or "os error 98" in text:
        return f"port {port} on {host} is in use; choose another --port"
    return f"cannot serve on {host}:{port}: {text.removeprefix('FoxgloveError: ')}"

