"""EV-Shield topic contract: names, types, QoS, units, channel order, pack/unpack.

Every node, the recorder, replay and the tests import this one module, so the
wire format is defined once.  It imports neither rclpy nor any message package
at import time: message classes and ``rclpy.qos.QoSProfile`` objects are built
lazily by :func:`msg_class` and :func:`qos_profile`.

Only standard ``common_interfaces`` types are used (nothing compiled here).
Most streams are ``sensor_msgs/msg/JointState`` used as a *stamped, named
float64 vector*: ``name`` holds channel ids, ``position`` the values and
``velocity`` / ``effort`` one extra per-channel vector each (documented per
topic below).  All times on the wire are simulation time (the grid's /clock).

The ``pack_*`` functions of the ``JointState`` topics build a :class:`evshield_base.cdr.JointStateMsg`
(the same fields, without rclpy's per-element checks) unless given a message to fill; the
node helpers (:mod:`evshield_base.rosnode`) publish it as CDR bytes and hand subscribers
decoded ones, and every ``unpack_*`` reads either kind.

Frame identity
--------------
The grid publishes PMU frame ``seq`` (0, 1, 2, ...) at sim time
``t = seq * frame_period`` (integer nanoseconds).  Every message derived from a
frame carries that frame's stamp and its ``seq``:

* PMU, state estimate, defender command: ``header.stamp`` is the frame
  stamp, ``header.frame_id`` is ``"<seq>"`` (decimal).
* applied EV set-points and attack load are *plant inputs*: ``header.stamp``
  is the (earliest) time the values take effect, ``header.frame_id`` is
  ``"<seq>:<frame stamp in ns>"`` and ``velocity[i]`` is channel ``i``'s effect
  time offset after ``header.stamp`` in seconds (>= 0; all zero when every
  channel has the same delay).  Channel ``i`` takes effect at
  ``header.stamp + velocity[i]`` and holds until a later value for it does.
  Applied EV set-points also carry a validity: ``effort[i]`` is how long
  (s) after its effect time channel ``i`` stays valid; an EV whose set-point
  is not refreshed in time ramps it to zero (:func:`evshield_base.faults.expiry_factor`).
  A validity <= 0 re-sends a set-point without refreshing it.
* control messages (EV command, applied set-points, attack load) end their
  ``frame_id`` with ``#<tag>``, an HMAC made with the run's key
  (:mod:`evshield_base.auth`); receivers refuse a message with a wrong tag.

Channel order
-------------
* generators: the order of ``GridCase.gen_names`` (or the linear model's
  ``output_names``) as sent in every PMU frame's ``name``; consumers check it
  against their gain file once, then rely on the order.
* EV channels: ``P<bus>, Q<bus>`` interleaved over :data:`EV_BUSES` (the
  controller's ``u`` order: P1, Q1, ..., P19, Q19), MW and Mvar, deviation
  from the operating point, positive = more load (charging), negative = less
  load / V2G discharge.
* attack channels: ``bus<bus>`` over :data:`ATTACK_BUSES`, MW, positive = more
  load.

PMU data-quality word (STAT)
----------------------------
Modelled on IEEE C37.118.2-2011 Table 7 (one STAT word per PMU, here one per
generator, carried in ``effort[i]`` as an exact small float):

==========  =====================================================================
bits 15-14  data error: 00 good; 01 PMU error, no information about data;
            10 PMU in test mode / absent data (do not use); 11 PMU error (do not use)
bit 13      PMU sync error (time not locked to the reference)
bit 12      data sorting: 0 by time stamp, 1 by arrival
bit 11      PMU trigger detected
bit 10      configuration change within 1 min
bit 9       data modified by post-processing
bits 8-6    PMU time quality (0 = not used)
bits 5-4    unlocked time (00 = sync locked or unlocked < 10 s)
bits 3-0    trigger reason
==========  =====================================================================

A frame is *usable* (:func:`check_pmu`) when every generator's data-error
bits are 00, at most half of the generators have the sync-error bit set,
and every value is finite and inside [:data:`F_MIN_HZ`, :data:`F_MAX_HZ`].
The values of unsynced generators (:func:`synced_mask`) are left out: the
observer corrects its estimate with the synced ones only and the defender's
threshold looks at the synced ones only.

Lock-step protocol (grid_sim parameter ``lockstep: true``, the default)
------------------------------------------------------------------------
Per frame ``k`` (sim time ``t_k = k * frame_period``):

1. grid_sim publishes ``/clock`` = t_k, then PMU frame k.
2. observer: on PMU k, corrects x_hat with y_k (if the frame is usable) and
   publishes state estimate k; for a rejected frame it publishes nothing.
3. defender: joins PMU k and state estimate k by ``seq`` and publishes EV
   command k.  For a rejected PMU k it answers at once (hold); when state
   estimates have been missing for ``stale_frames`` frames it answers every
   PMU frame at once (hold, then ramp to zero).  Exactly one command per frame.
4. cms_ocpp_bridge: on EV command k builds the OCPP requests and publishes
   applied set-points k (``frame_id`` seq k, effect times = t_k + delays).
5. attacker: on PMU k publishes attack load k (in parallel with 2-4).
6. grid_sim holds at t_k until it has applied set-points k AND attack k
   (matched by the ``seq`` in ``frame_id``).  After ``deadline_s`` of wall
   time without them it publishes frame k again (``resend_limit`` times; a
   node that already answered frame k repeats its answer), then counts a
   missed deadline and goes on with the inputs it has.  It then integrates
   [t_k, t_k+1], splitting at every effect time, and publishes frame k+1.

Run start / end
---------------
grid_sim starts in state ``waiting`` (published on ``/evshield/run_status``)
and does not advance until ``/evshield/run_control`` carries ``start`` (or,
with ``wait_for_start: false``, until its PMU publisher has
``min_subscribers`` subscribers and its input subscriptions have publishers).
At ``end_time_s`` (or on ``stop``) it publishes state ``finished`` with its
final counters and, with ``exit_on_finish: true``, exits 0 after
``finish_linger_s`` once every recorder reporting ``pmu_recorded`` holds all its
PMU messages (at most ``finish_drain_s``).  The other nodes run until SIGINT/SIGTERM.
"""

from __future__ import annotations

import array
import dataclasses
import enum
from typing import Any, Iterable, Sequence

import numpy as np
from offline_synthesis.case_spec import NEW_ENGLAND

from . import cdr

# --------------------------------------------------------------------------
# nodes

NODE_NAMES: dict[str, str] = {
    "grid_sim_node": "grid_sim",
    "observer_node": "observer",
    "defender_node": "defender",
    "cms_ocpp_bridge": "cms_ocpp_bridge",
    "attacker_node": "attacker",
}
"""ROS package (= console script, ``<pkg> = <pkg>.node:main``) -> node name (params.yaml key)."""

# --------------------------------------------------------------------------
# constants and channel order

NOMINAL_FREQ_HZ = 60.0
"""Nominal frequency; ``velocity`` of a PMU frame is ``f_hz - NOMINAL_FREQ_HZ``."""

F_MIN_HZ = 55.0
"""Lowest physically plausible generator frequency (Hz); below it a frame is rejected."""

F_MAX_HZ = 65.0
"""Highest physically plausible generator frequency (Hz)."""

TRIP_BAND_HZ = (57.5, 61.5)
"""The paper's trip band (Hz, 2.5 % of 60 Hz): a grid whose frequency leaves it is unstable
(its generators would trip); the plant ends a run there."""

FRAME_PERIOD_S = 0.01
"""Default PMU frame period (s): 100 frames/s."""

LOCKSTEP_DEADLINE_S = 0.5
"""Default lock-step deadline (s, wall): the plant sends a frame again when its answers have
not all come in this long (a dead or stalled node), then goes on without them."""

EV_BUSES: tuple[int, ...] = NEW_ENGLAND.ev_buses
"""The EV buses of the default case (``offline_synthesis/case/new_england.yaml``: its 19 load
buses), each with an aggregate EV load, in channel order."""

ATTACK_BUSES: tuple[int, ...] = NEW_ENGLAND.attack_buses
"""Buses of the paper's attacks 1-3 (section 4), from the case file."""

NE39_LOAD_MW: dict[int, float] = dict(NEW_ENGLAND.loads_mw)
"""Active load per bus (MW) of the project's case (the case file's ``loads_mw``)."""


def bus_loads_mw(buses: Sequence[int] = EV_BUSES) -> np.ndarray:
    """Active load (MW) of each of ``buses``, (len(buses),) ndarray."""
    try:
        return np.array([NE39_LOAD_MW[b] for b in buses], dtype=float)
    except KeyError as exc:
        raise ContractError(f"bus {exc.args[0]} is not a load bus of the 39-bus case") from None

EV_FLEET_MW = NEW_ENGLAND.fleet_mw
"""Average connected public EV load at 50 % penetration (paper section 4, 2,064 MW; the case file)."""

STAT_DATA_ERROR_MASK = 0xC000
STAT_PMU_ERROR_NO_INFO = 0x4000
STAT_TEST_MODE = 0x8000
STAT_PMU_ERROR = 0xC000
STAT_SYNC_ERROR = 0x2000
STAT_SORT_BY_ARRIVAL = 0x1000
STAT_TRIGGER = 0x0800
STAT_CONFIG_CHANGE = 0x0400
STAT_DATA_MODIFIED = 0x0200
STAT_REJECT_MASK = STAT_DATA_ERROR_MASK | STAT_SYNC_ERROR
"""A generator whose STAT has any of these bits set makes the frame unusable."""

# defender command flags, one word per EV channel in ``effort[i]``
CMD_ENGAGED = 0x1
"""The defender is engaged (same value on every channel)."""
CMD_SATURATED = 0x2
"""This channel was clipped to its EV capacity."""
CMD_HOLD = 0x4
"""Input was bad or missing: the last good command is held."""
CMD_RAMP = 0x8
"""Ramping to zero (after disengagement or after input went stale)."""


class ContractError(ValueError):
    """A message does not follow the contract (wrong size, bad frame_id, ...)."""


def ev_channel_names(buses: Sequence[int] = EV_BUSES) -> tuple[str, ...]:
    """``("P3", "Q3", "P4", "Q4", ...)``: the EV channel names in ``u`` order."""
    return tuple(f"{pq}{b}" for b in buses for pq in ("P", "Q"))


def attack_channel_names(buses: Sequence[int] = ATTACK_BUSES) -> tuple[str, ...]:
    """``("bus3", "bus4", ...)``: the attack channel names."""
    return tuple(f"bus{b}" for b in buses)


def default_ev_capacity_mw(buses: Sequence[int] = EV_BUSES, fleet_mw: float = EV_FLEET_MW) -> np.ndarray:
    """EV capacity per bus (MW): ``fleet_mw`` spread over ``buses`` in proportion to load.

    Returns
    -------
    (len(buses),) ndarray, MW.
    """
    load = bus_loads_mw(buses)
    return fleet_mw * load / load.sum()


# --------------------------------------------------------------------------
# QoS and topics


class Reliability(enum.Enum):
    RELIABLE = "reliable"
    BEST_EFFORT = "best_effort"


class Durability(enum.Enum):
    VOLATILE = "volatile"
    TRANSIENT_LOCAL = "transient_local"


@dataclasses.dataclass(frozen=True)
class QosSpec:
    """A QoS choice with its reason; :func:`qos_profile` turns it into rclpy's."""

    reliability: Reliability
    durability: Durability
    depth: int
    reason: str

    def describe(self) -> str:
        return f"{self.reliability.value}, {self.durability.value}, keep_last {self.depth}"


QOS_FRAME = QosSpec(
    Reliability.RELIABLE, Durability.VOLATILE, 1000,
    "lock-step runs must be deterministic and the recorder must keep every frame: a lost "
    "frame would stall a frame until the deadline. In lock-step one frame is in flight, but a "
    "plant that does not wait (a dead node, a withheld frame, realtime mode) can run ahead of a "
    "slow reader on a loaded machine: a keep_last writer overwrites samples a reader has not "
    "acknowledged, so the history holds 10 s of frames (with 10 it lost 12-17 frames from the "
    "bag under a load of 7 on 2 cores). A BEST_EFFORT subscriber (e.g. a live plot) still matches.")
QOS_CLOCK = QosSpec(
    Reliability.RELIABLE, Durability.VOLATILE, 1000,
    "rclpy's TimeSource subscribes BEST_EFFORT depth 1, which matches a RELIABLE writer; "
    "RELIABLE lets the recorder keep every tick.")
QOS_LATCHED = QosSpec(
    Reliability.RELIABLE, Durability.TRANSIENT_LOCAL, 1,
    "published on state changes only; a late joiner (launcher, recorder) must see the last one.")
QOS_DIAGNOSTICS = QosSpec(
    Reliability.RELIABLE, Durability.VOLATILE, 10,
    "low-rate counters, like diagnostic_updater's /diagnostics: each one should arrive.")

# Fixed names the message type classes are imported from (lazily).
JOINT_STATE = "sensor_msgs/msg/JointState"
"""The type of every frame, estimate, command and plant input (:mod:`evshield_base.cdr`)."""

_MSG_TYPES = {
    JOINT_STATE: ("sensor_msgs.msg", "JointState"),
    "rosgraph_msgs/msg/Clock": ("rosgraph_msgs.msg", "Clock"),
    "std_msgs/msg/String": ("std_msgs.msg", "String"),
    "diagnostic_msgs/msg/DiagnosticStatus": ("diagnostic_msgs.msg", "DiagnosticStatus"),
    "diagnostic_msgs/msg/DiagnosticArray": ("diagnostic_msgs.msg", "DiagnosticArray"),
}


@dataclasses.dataclass(frozen=True)
class Topic:
    """One stream of the contract."""

    name: str
    msg_type: str
    qos: QosSpec
    publisher: str
    subscribers: str
    units: str
    layout: str


CLOCK = Topic(
    "/clock", "rosgraph_msgs/msg/Clock", QOS_CLOCK, "grid_sim", "any (use_sim_time), recorder",
    "s (sim time)", "clock = frame stamp; one tick per PMU frame, published just after the frame.")
PMU = Topic(
    "/evshield/pmu", "sensor_msgs/msg/JointState", QOS_FRAME, "grid_sim",
    "observer, defender, cms_ocpp_bridge (answers frames whose command is missing), attacker, recorder", "Hz",
    "stamp = frame time t_k; frame_id = seq; name = generator ids; position = f_hz (absolute); "
    "velocity = freq_dev_hz = f_hz - 60; effort = STAT word per generator (C37.118 bits).")
STATE_ESTIMATE = Topic(
    "/evshield/state_estimate", "sensor_msgs/msg/JointState", QOS_FRAME, "observer",
    "defender, recorder", "reduced-model state units; MW for d_hat",
    "stamp = source frame stamp; frame_id = seq; name = observer state ids (x0..: the reduced "
    "states, then the load-disturbance estimate d_hat if the gain file has one); "
    "position = x_hat[k|k] (filtered with frame k); velocity, effort empty. "
    "No message for a rejected frame.")
EV_COMMAND = Topic(
    "/evshield/ev_command", "sensor_msgs/msg/JointState", QOS_FRAME, "defender",
    "cms_ocpp_bridge, observer (its input u), recorder", "MW / Mvar",
    "stamp = source frame stamp; frame_id = seq; name = P3,Q3,...,P39,Q39; position = commanded "
    "delta_p_mw / delta_q_mvar; effort = flag word per channel (1 engaged, 2 saturated, 4 hold, 8 ramp). "
    "Exactly one per PMU frame, never NaN. frame_id ends with the HMAC tag '#<hex>'.")
EV_APPLIED = Topic(
    "/evshield/ev_applied", "sensor_msgs/msg/JointState", QOS_FRAME, "cms_ocpp_bridge",
    "grid_sim, recorder", "MW / Mvar, s",
    "stamp = effect time (earliest channel); frame_id = 'seq:frame_stamp_ns'; name = P3,Q3,...; "
    "position = what the EVs actually apply (p_mw / q_mvar); velocity = per-channel effect "
    "offset after stamp (s, >= 0); effort = per-channel validity after the effect time (s; "
    "then the set-point ramps to zero). One per EV command, or per PMU frame while commands are "
    "missing. frame_id ends with the HMAC tag '#<hex>'.")
ATTACK = Topic(
    "/evshield/attack", "sensor_msgs/msg/JointState", QOS_FRAME, "attacker",
    "grid_sim, recorder", "MW, s",
    "stamp = effect time (earliest channel); frame_id = 'seq:frame_stamp_ns'; name = bus3,bus4,...; "
    "position = attack load p_mw; velocity = per-channel effect offset after stamp (s, >= 0). "
    "One answer per PMU frame (also when unchanged). frame_id ends with the HMAC tag '#<hex>'.")
RUN_CONTROL = Topic(
    "/evshield/run_control", "std_msgs/msg/String", QOS_LATCHED, "launcher", "grid_sim",
    "-", "data = 'start' (begin advancing) or 'stop' (finish now, as if end_time_s was reached).")
RUN_STATUS = Topic(
    "/evshield/run_status", "diagnostic_msgs/msg/DiagnosticStatus", QOS_LATCHED, "grid_sim",
    "launcher, recorder", "-",
    "message = waiting | running | finished | failed; level 0 OK / 1 WARN (missed deadlines) / "
    "2 ERROR; values = key/value counters (seq, t_s, frames, missed_deadlines, ...). "
    "Published on state changes and every status_period_s of sim time.")
DIAGNOSTICS = Topic(
    "/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", QOS_DIAGNOSTICS, "every node",
    "launcher, recorder", "-",
    "one DiagnosticStatus per node, name = node name, values = counters "
    "(rejected frames, stale inputs, ...), every diag_period_s of wall time.")

TOPICS: tuple[Topic, ...] = (CLOCK, PMU, STATE_ESTIMATE, EV_COMMAND, EV_APPLIED, ATTACK,
                             RUN_CONTROL, RUN_STATUS, DIAGNOSTICS)
"""Every topic of the contract, in data-flow order."""

RUN_STATES = ("waiting", "running", "finished", "failed")


def msg_class(topic: Topic | str):
    """The message class of ``topic`` (a :class:`Topic` or a type string), imported now."""
    type_name = topic.msg_type if isinstance(topic, Topic) else topic
    module_name, cls_name = _MSG_TYPES[type_name]
    import importlib
    return getattr(importlib.import_module(module_name), cls_name)


def qos_profile(spec: QosSpec | Topic):
    """The ``rclpy.qos.QoSProfile`` of a :class:`QosSpec` or :class:`Topic` (imports rclpy)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    if isinstance(spec, Topic):
        spec = spec.qos
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=spec.depth,
        reliability=(ReliabilityPolicy.RELIABLE if spec.reliability is Reliability.RELIABLE
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if spec.durability is Durability.TRANSIENT_LOCAL
                    else DurabilityPolicy.VOLATILE))


def contract_markdown() -> str:
    """The contract as a Markdown table (for the README)."""
    rows = ["| topic | type | QoS | publisher | subscribers | units | layout |",
            "|---|---|---|---|---|---|---|"]
    for t in TOPICS:
        rows.append(f"| `{t.name}` | `{t.msg_type}` | {t.qos.describe()} | {t.publisher} | "
                    f"{t.subscribers} | {t.units} | {t.layout} |")
    rows.append("")
    rows.append("QoS reasons:")
    rows.append("")
    for label, spec in (("frames/commands", QOS_FRAME), ("/clock", QOS_CLOCK),
                        ("run control/status", QOS_LATCHED), ("/diagnostics", QOS_DIAGNOSTICS)):
        rows.append(f"- {label} ({spec.describe()}): {spec.reason}")
    rows.append("")
    rows.append(f"EV channel order: {', '.join(ev_channel_names())} (MW / Mvar, + = more load).")
    rows.append(f"Attack channel order: {', '.join(attack_channel_names())} (MW, + = more load).")
    rows.append("Generator order: as named in each PMU frame (GridCase.gen_names / LinearModel.output_names).")
    return "\n".join(rows)


# --------------------------------------------------------------------------
# time helpers

NS_PER_S = 1_000_000_000


def s_to_ns(t_s: float) -> int:
    """Seconds to integer nanoseconds (rounded)."""
    return int(round(t_s * NS_PER_S))


def stamp_to_ns(stamp) -> int:
    """``builtin_interfaces/Time`` to integer nanoseconds."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def _stamp_of(msg) -> int:
    """A received message's stamp, ns; sim time starts at 0, so a negative one is refused."""
    return _checked_ns(stamp_to_ns(msg.header.stamp))


def _checked_ns(t_ns):
    """``t_ns`` (received stamps, ns: an int or an int64 ndarray) if none is negative."""
    low = t_ns if isinstance(t_ns, int) else t_ns.min(initial=0)
    if low < 0:
        raise ContractError(f"negative stamp {low} ns")
    return t_ns


def set_stamp(stamp, t_ns: int) -> None:
    """Write integer nanoseconds into a ``builtin_interfaces/Time`` in place."""
    if t_ns < 0:
        raise ContractError(f"negative stamp {t_ns} ns")
    stamp.sec, stamp.nanosec = divmod(int(t_ns), NS_PER_S)


def _dvec(values: np.ndarray, msg) -> np.ndarray | array.array:
    """float64 values for a field of ``msg``: a copy of them as an ndarray for a
    :class:`evshield_base.cdr.JointStateMsg`, an ``array.array('d')`` (made without a
    per-element Python loop) for rclpy's message."""
    if type(msg) is cdr.JointStateMsg:
        return np.array(values, dtype=np.float64)
    out = array.array("d")
    out.frombytes(np.ascontiguousarray(values, dtype=np.float64).tobytes())
    return out


def _view(field) -> np.ndarray:
    """A message's float64 sequence as a read-only ndarray (zero-copy for array.array)."""
    if isinstance(field, array.array):
        return np.frombuffer(field, dtype=np.float64) if len(field) else np.empty(0)
    return np.asarray(field, dtype=np.float64)


def _per_channel(x, shape: tuple[int]) -> np.ndarray:
    """``x`` (a number or an array) as a float64 array of ``shape``: ``np.broadcast_to``'s
    values, a number without its 5 us."""
    if isinstance(x, (int, float)):
        return np.full(shape, x, dtype=np.float64)
    if type(x) is np.ndarray and x.shape == shape and x.dtype == np.float64:
        return x
    return np.broadcast_to(np.asarray(x, dtype=np.float64), shape)


def _untagged(frame_id: str) -> str:
    """``frame_id`` without its authenticity tag (``#<hex>``, :mod:`evshield_base.auth`)."""
    return frame_id.split("#", 1)[0]


def _seq_of(frame_id: str) -> int:
    try:
        return int(_untagged(frame_id).split(":", 1)[0])
    except ValueError:
        raise ContractError(f"frame_id {frame_id!r} does not start with a sequence number") from None


# --------------------------------------------------------------------------
# PMU frames


@dataclasses.dataclass
class PmuFrame:
    """One PMU frame.

    Attributes
    ----------
    seq : int                frame sequence number (0 at t = 0)
    stamp_ns : int           frame time, sim ns
    f_hz : (g,) ndarray      generator frequencies, Hz (absolute)
    stat : (g,) ndarray      STAT word per generator (uint16 values, int64 dtype)
    names : tuple of str     generator ids (may be empty when unpacked with names=False)
    """

    seq: int
    stamp_ns: int
    f_hz: np.ndarray
    stat: np.ndarray
    names: tuple[str, ...] = ()

    @property
    def freq_dev_hz(self) -> np.ndarray:
        return self.f_hz - NOMINAL_FREQ_HZ


def pack_pmu(seq: int, stamp_ns: int, f_hz: np.ndarray, stat: np.ndarray | None,
             names: Sequence[str], msg=None):
    """Build (or fill ``msg``) a PMU ``JointState``. ``stat=None`` means all good (0)."""
    f_hz = np.asarray(f_hz, dtype=np.float64)
    if f_hz.shape != (len(names),):
        raise ContractError(f"PMU frame: {f_hz.shape[0] if f_hz.ndim else 0} values for {len(names)} generators")
    if msg is None:
        msg = cdr.JointStateMsg()
    set_stamp(msg.header.stamp, stamp_ns)
    msg.header.frame_id = str(int(seq))
    msg.name = list(names)
    msg.position = _dvec(f_hz, msg)
    msg.velocity = _dvec(f_hz - NOMINAL_FREQ_HZ, msg)
    msg.effort = _dvec(np.zeros(len(names)) if stat is None else np.asarray(stat, dtype=np.float64), msg)
    return msg


def unpack_pmu(msg, names: bool = True) -> PmuFrame:
    """Parse a PMU ``JointState`` into a :class:`PmuFrame` (arrays are copies)."""
    return _pmu_frame(msg.header.frame_id, stamp_to_ns(msg.header.stamp), _view(msg.position),
                      _view(msg.effort), tuple(msg.name) if names else ())


def unpack_pmu_batch(stamp_ns: np.ndarray, frame_ids: Sequence[str], position: np.ndarray,
                     effort: np.ndarray) -> PmuFrame:
    """:func:`unpack_pmu` of ``K`` messages at once, from their fields (same checks; no names).

    Parameters
    ----------
    stamp_ns : (K,) int64 ndarray         header stamps, ns
    frame_ids : K str                     header frame_ids
    position, effort : (K, g) ndarray     f_hz and STAT words

    Returns
    -------
    PmuFrame whose fields have a leading K axis: seq (K,) int64, stamp_ns (K,) int64,
    f_hz (K, g) float64 (a copy), stat (K, g) int64.
    """
    return _pmu_frame(frame_ids, np.asarray(stamp_ns), position, effort, ())


def _pmu_frame(frame_id, t_ns, f, st, names) -> PmuFrame:
    """:func:`unpack_pmu` of one message (a str ``frame_id``, int ``t_ns``, (g,) arrays)
    or of K (K frame_ids, (K,) stamps, (K, g) arrays)."""
    f = np.array(f, dtype=np.float64)
    st = np.asarray(st)
    if st.shape != f.shape:
        raise ContractError(f"PMU frame: {st.shape[-1]} STAT words for {f.shape[-1]} frequencies")
    seq = (_seq_of(frame_id) if isinstance(frame_id, str)
           else np.array([_seq_of(x) for x in frame_id], dtype=np.int64))
    return PmuFrame(seq=seq, stamp_ns=_checked_ns(t_ns), f_hz=f, stat=st.astype(np.int64),
                    names=names)


class FrameReject(enum.Enum):
    """Why a PMU frame is unusable (:func:`check_pmu`)."""

    STAT_INVALID = "STAT data-error bits set"
    SYNC_ERROR = "STAT sync-error bit set"
    NOT_FINITE = "NaN or inf value"
    OUT_OF_RANGE = "frequency outside the physical range"
    WRONG_SIZE = "wrong number of generators"
    STALE = "time stamp not newer than the previous frame's (frozen PMU)"


def check_pmu(f_hz: np.ndarray, stat: np.ndarray, n_gen: int | None = None,
              f_min_hz: float = F_MIN_HZ, f_max_hz: float = F_MAX_HZ) -> FrameReject | None:
    """``None`` if a frame is usable, else the first reason it is not.

    The same test is used by the observer and the defender, so they reject the
    same frames.
    """
    if (n_gen is not None and f_hz.shape != (n_gen,)) or f_hz.size == 0:
        return FrameReject.WRONG_SIZE
    st = np.asarray(stat)
    if st.any():                        # all-zero STAT words (the usual frame) pass both tests
        st = st.astype(np.int64)
        if np.any(st & STAT_DATA_ERROR_MASK):
            return FrameReject.STAT_INVALID
        if 2 * np.count_nonzero(st & STAT_SYNC_ERROR) > st.size:
            return FrameReject.SYNC_ERROR
    low, high = f_hz.min(), f_hz.max()
    if low >= f_min_hz and high <= f_max_hz:
        return None                     # in range, so finite (NaN compares false, inf is out)
    if not np.all(np.isfinite(f_hz)):
        return FrameReject.NOT_FINITE
    return FrameReject.OUT_OF_RANGE


def synced_mask(stat: np.ndarray) -> np.ndarray:
    """(g,) bool: the generators whose STAT has no sync-error bit (their values can be used)."""
    return (np.asarray(stat).astype(np.int64) & STAT_SYNC_ERROR) == 0


def without_unsynced(values: np.ndarray, stat: np.ndarray) -> tuple[np.ndarray, int]:
    """``values`` (g,) with the unsynced generators' entries (:func:`synced_mask`) set to 0, and
    how many they were; ``values`` itself when every STAT word is zero (the usual frame)."""
    if not np.asarray(stat).any():
        return values, 0
    synced = synced_mask(stat)
    if synced.all():
        return values, 0
    return np.where(synced, values, 0.0), int(np.count_nonzero(~synced))


# --------------------------------------------------------------------------
# frame-stamped vectors (state estimate, EV command)


@dataclasses.dataclass
class StampedVector:
    """A vector derived from frame ``seq``.

    Attributes
    ----------
    seq : int              source frame sequence number
    stamp_ns : int         source frame stamp, sim ns
    values : (n,) ndarray  the vector (x_hat, or EV command MW/Mvar)
    flags : (n,) ndarray   per-channel flag words (int64), or empty
    names : tuple of str   channel names (may be empty when unpacked with names=False)
    """

    seq: int
    stamp_ns: int
    values: np.ndarray
    flags: np.ndarray
    names: tuple[str, ...] = ()


def pack_state_estimate(seq: int, stamp_ns: int, x_hat: np.ndarray, names: Sequence[str], msg=None):
    """Build a state-estimate ``JointState``."""
    x_hat = np.asarray(x_hat, dtype=np.float64)
    if x_hat.shape != (len(names),):
        raise ContractError(f"state estimate: {x_hat.size} values for {len(names)} names")
    if msg is None:
        msg = cdr.JointStateMsg()
    set_stamp(msg.header.stamp, stamp_ns)
    msg.header.frame_id = str(int(seq))
    msg.name = list(names)
    msg.position = _dvec(x_hat, msg)
    return msg


def unpack_state_estimate(msg, names: bool = True) -> StampedVector:
    return StampedVector(seq=_seq_of(msg.header.frame_id), stamp_ns=_stamp_of(msg),
                         values=_view(msg.position).copy(), flags=np.empty(0, dtype=np.int64),
                         names=tuple(msg.name) if names else ())


def pack_ev_command(seq: int, stamp_ns: int, u: np.ndarray, flags: np.ndarray | int,
                    names: Sequence[str], msg=None):
    """Build a defender-command ``JointState``.

    Parameters
    ----------
    u : (2 n_ev,) array      delta_p_mw / delta_q_mvar in ``ev_channel_names`` order
    flags : (2 n_ev,) array or int   CMD_* flag word per channel (an int is broadcast)
    """
    u = np.asarray(u, dtype=np.float64)
    if u.shape != (len(names),):
        raise ContractError(f"EV command: {u.size} values for {len(names)} channels")
    if not np.isfinite(u).all():
        raise ContractError("EV command contains NaN or inf")
    if msg is None:
        msg = cdr.JointStateMsg()
    set_stamp(msg.header.stamp, stamp_ns)
    msg.header.frame_id = str(int(seq))
    msg.name = list(names)
    msg.position = _dvec(u, msg)
    msg.effort = _dvec(_per_channel(flags, u.shape), msg)
    return msg


def unpack_ev_command(msg, names: bool = True) -> StampedVector:
    u = _view(msg.position).copy()
    fl = _view(msg.effort)
    if fl.size and fl.shape != u.shape:
        raise ContractError(f"EV command: {fl.size} flags for {u.size} channels")
    return StampedVector(seq=_seq_of(msg.header.frame_id), stamp_ns=_stamp_of(msg),
                         values=u, flags=fl.astype(np.int64), names=tuple(msg.name) if names else ())


def command_engaged(cmd: StampedVector) -> bool:
    """The engaged flag of a command."""
    return bool(cmd.flags.size and int(cmd.flags[0]) & CMD_ENGAGED)


# --------------------------------------------------------------------------
# plant inputs (applied EV set-points, attack load)


@dataclasses.dataclass
class PlantInput:
    """Values for the plant with per-channel effect times.

    Attributes
    ----------
    seq : int                  the frame this answers
    frame_stamp_ns : int       that frame's stamp, sim ns
    effect_ns : (n,) int64     per-channel effect time, sim ns
    values : (n,) ndarray      MW / Mvar
    names : tuple of str
    until_ns : (n,) int64      per-channel end of validity, sim ns (:data:`NEVER_NS`: no validity)
    """

    seq: int
    frame_stamp_ns: int
    effect_ns: np.ndarray
    values: np.ndarray
    names: tuple[str, ...] = ()
    until_ns: np.ndarray | None = None


MAX_OFFSET_S = 1.0e6
"""Longest effect offset (and validity) a plant input may carry, s."""

NEVER_NS = np.iinfo(np.int64).max
"""``until_ns`` of an input without a validity."""


def pack_plant_input(seq: int, frame_stamp_ns: int, values: np.ndarray, delay_s: np.ndarray | float,
                     names: Sequence[str], msg=None, validity_s: np.ndarray | float | None = None):
    """Build an applied-set-point or attack ``JointState``.

    Parameters
    ----------
    values : (n,) array        MW / Mvar, finite
    delay_s : (n,) array or float   per-channel delay after the frame stamp, s (>= 0)
    validity_s : (n,) array, float or None
        per-channel validity after the effect time, s (None: no validity, ``effort`` empty)
    """
    values = np.asarray(values, dtype=np.float64)
    if values.shape != (len(names),):
        raise ContractError(f"plant input: {values.size} values for {len(names)} channels")
    if not np.isfinite(values).all():
        raise ContractError("plant input contains NaN or inf")
    delay_ns = np.rint(_per_channel(delay_s, values.shape) * NS_PER_S)
    first_ns = delay_ns.min() if delay_ns.size else 0
    if first_ns < 0:
        raise ContractError("negative delay")
    first_ns = int(first_ns)
    if msg is None:
        msg = cdr.JointStateMsg()
    set_stamp(msg.header.stamp, frame_stamp_ns + first_ns)
    msg.header.frame_id = f"{int(seq)}:{int(frame_stamp_ns)}"
    msg.name = list(names)
    msg.position = _dvec(values, msg)
    msg.velocity = _dvec((delay_ns - first_ns) / NS_PER_S, msg)
    if validity_s is None:
        msg.effort = array.array("d")
    else:
        valid = _per_channel(validity_s, values.shape)
        if not np.isfinite(valid).all():
            raise ContractError("plant input validity contains NaN or inf")
        msg.effort = _dvec(valid, msg)
    return msg


def unpack_plant_input(msg, names: bool = True) -> PlantInput:
    seq, frame_ns = _plant_frame_of(msg.header.frame_id)
    v = _view(msg.position).copy()
    eff, until = _plant_times(stamp_to_ns(msg.header.stamp), v, _view(msg.velocity),
                              _view(msg.effort))
    return PlantInput(seq=seq, frame_stamp_ns=frame_ns, effect_ns=eff, values=v,
                      names=tuple(msg.name) if names else (), until_ns=until)


def unpack_plant_input_batch(stamp_ns: np.ndarray, frame_ids: Sequence[str], position: np.ndarray,
                             velocity: np.ndarray, effort: np.ndarray) -> PlantInput:
    """:func:`unpack_plant_input` of ``K`` messages at once, from their fields (same checks,
    no names).

    Parameters
    ----------
    stamp_ns : (K,) int64 ndarray     header stamps, ns
    frame_ids : K str                 header frame_ids
    position : (K, n) ndarray         values, MW / Mvar
    velocity, effort : (K, n) or (K, 0) ndarray   effect offsets and validities, s

    Returns
    -------
    PlantInput whose fields have a leading K axis: seq, frame_stamp_ns (K,) int64;
    effect_ns, until_ns (K, n) int64; values (K, n) float64 (a copy).
    """
    frames = np.array([_plant_frame_of(f) for f in frame_ids], dtype=np.int64).reshape(-1, 2)
    v = np.array(position, dtype=np.float64)
    eff, until = _plant_times(np.asarray(stamp_ns)[:, None], v, np.asarray(velocity),
                              np.asarray(effort))
    return PlantInput(seq=frames[:, 0], frame_stamp_ns=frames[:, 1], effect_ns=eff, values=v,
                      until_ns=until)


def _plant_frame_of(frame_id: str) -> tuple[int, int]:
    """``(seq, frame_stamp_ns)`` of a plant input's ``frame_id`` (``seq:frame_stamp_ns#tag``)."""
    fid = _untagged(frame_id)
    try:
        seq_s, frame_s = fid.split(":")
        return int(seq_s), int(frame_s)
    except ValueError:
        raise ContractError(f"plant input frame_id {fid!r} is not 'seq:frame_stamp_ns'") from None


def _plant_times(t_ns, v: np.ndarray, off: np.ndarray, valid: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Checked per-channel ``(effect_ns, until_ns)`` (int64, shape of ``v``) of plant inputs.

    One message: ``t_ns`` its stamp (int, ns), ``v`` (n,) values, ``off`` (n,) or empty effect
    offsets (s), ``valid`` (n,) or empty validities (s); K messages: (K, 1) stamps, (K, n) or
    (K, 0) arrays.
    """
    if off.size == 0:
        off = np.zeros_like(v)
    if off.shape != v.shape:
        raise ContractError(f"plant input: {off.size} offsets for {v.size} values")
    if off.size and not (off.min() >= 0 and off.max() <= MAX_OFFSET_S):   # false for NaN, inf
        raise ContractError(f"plant input: effect offsets must be finite, in [0, {MAX_OFFSET_S:g}] s")
    eff = _checked_ns(t_ns) + np.rint(off * NS_PER_S).astype(np.int64)
    if valid.size == 0:
        until = np.full(v.shape, NEVER_NS, dtype=np.int64)
    elif valid.shape != v.shape or not np.isfinite(valid).all():
        raise ContractError(f"plant input: {valid.size} validities for {v.size} values, or not finite")
    else:       # np.clip's values for finite ones, without its wrapper's 5 us
        until = eff + np.rint(np.minimum(np.maximum(valid, -MAX_OFFSET_S), MAX_OFFSET_S)
                              * NS_PER_S).astype(np.int64)
    return eff, until


pack_ev_applied = pack_plant_input
unpack_ev_applied = unpack_plant_input
pack_attack = pack_plant_input
unpack_attack = unpack_plant_input


# --------------------------------------------------------------------------
# clock, run control, status, diagnostics


def pack_clock(t_ns: int, msg=None):
    if msg is None:
        msg = msg_class(CLOCK)()
    set_stamp(msg.clock, t_ns)
    return msg


def unpack_clock(msg) -> int:
    return stamp_to_ns(msg.clock)


def pack_run_control(command: str, msg=None):
    if command not in ("start", "stop"):
        raise ContractError(f"run control must be 'start' or 'stop', not {command!r}")
    if msg is None:
        msg = msg_class(RUN_CONTROL)()
    msg.data = command
    return msg


def pack_status(name: str, message: str, counters: dict[str, Any], level: int = 0,
                hardware_id: str = "evshield"):
    """A ``DiagnosticStatus`` with ``counters`` as key/value strings."""
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
    st = DiagnosticStatus()
    st.level = bytes([int(level)])
    st.name = name
    st.message = message
    st.hardware_id = hardware_id
    st.values = [KeyValue(key=str(k), value=str(v)) for k, v in counters.items()]
    return st


def unpack_status(msg) -> tuple[str, str, int, dict[str, str]]:
    """``(name, message, level, counters)`` of a ``DiagnosticStatus``."""
    lvl = msg.level
    level = lvl[0] if isinstance(lvl, (bytes, bytearray)) else int(lvl)
    return msg.name, msg.message, int(level), {kv.key: kv.value for kv in msg.values}


def pack_diagnostics(stamp_ns: int, statuses: Iterable, msg=None):
    if msg is None:
        msg = msg_class(DIAGNOSTICS)()
    set_stamp(msg.header.stamp, stamp_ns)
    msg.status = list(statuses)
    return msg


__all__ = [n for n in dir() if not n.startswith("_")]
