"""Simulated EV charging stations: OCPP 2.1 clients over a real WebSocket.

No ROS import.  Powers in W / var (OCPP units), durations in seconds of wall
clock (measured with :func:`time.monotonic_ns`, nanoseconds inside), refusal
stamps in seconds since the epoch (:func:`time.time`).

One :class:`Station` per charging station (an EVCS cluster controller); many
run as asyncio tasks in one event loop (:class:`Simulator`).

Wire protocol (the CSMS side lives in ``cms_ocpp_bridge``)
----------------------------------------------------------
1. On every (re)connection to ``{url}/{station_id}`` (subprotocol ``ocpp2.1``):
   BootNotification (reason PowerUp), retried after the response's ``interval``
   until Accepted; StatusNotification (Available, EVSE 1, connector 1);
   Heartbeat; TransactionEvent Started (CablePluggedIn, seqNo 0, transaction
   ``{id}-tx``).  Then a Heartbeat every 60 s.
2. SetChargingProfile (``cms_ocpp_bridge.core.build_request`` payload plus a
   top-level ``customData`` ``{"vendorId", "frameSeq", "frameStampNs"}``) is
   answered Accepted, or Rejected with ``statusInfo.reasonCode`` InvalidValue
   (deviation from ``baseline_w`` beyond the station's limits, or an unreadable
   profile) or FaultInjection (every ``reject_every``-th request).
3. After the answer: TransactionEvent Updated (ChargingRateChanged, seqNo + 1)
   whose meter value is the total P (W) and Q (var) applied at the answer, with
   ``customData`` ``{"vendorId", "frameSeq", "accepted"}``, sent
   ``meter_report_delay_s`` after the answer (0: right after it); an answer
   before it went out replaces it (the newest set-point's values go out), so a
   station sends at most one report per delay.  The answer itself already
   carries what is applied, so the delay takes the reports off the set-point
   round trip of the stations that answer after this one.
4. A set-point is valid ``validity_s`` after it was applied; with none newer
   the applied deviation ramps to 0 over ``expiry_ramp_s``
   (:func:`evshield_base.faults.expiry_factor`) and a fallback is counted.
5. A lost connection is re-established with exponential backoff; nothing
   queued on the old connection is sent on the new one.

Applied deviation (Notes)
-------------------------
``d = clip(quantize(setpoint - baseline_w) * (1 + e), -limit, +limit)`` with
``quantize`` :class:`cms_ocpp_bridge.core.ClusterQuantizer` (whole clusters of
``cluster_evs`` EVs x ``ev_rate_kw``; identity when ``cluster_evs`` is 0) and
``e ~ U(-uncertainty, +uncertainty)``, one factor for P and one for Q, drawn
from ``numpy.random.default_rng([seed, index])`` per accepted set-point or
once.  The reported power is ``baseline_w + d * expiry_factor``.
"""

from __future__ import annotations

import asyncio
import base64
import dataclasses
import datetime as dt
import itertools
import json
import logging
import math
import os
import ssl
import time
import urllib.parse
from pathlib import Path
from typing import Any

import numpy as np

from cms_ocpp_bridge.core import ClusterQuantizer, IdentityQuantizer
from cms_ocpp_bridge.csms import write_text
from cms_ocpp_bridge.pki import PkiError, check_password, client_ssl_context
from evshield_base.faults import expiry_factor

from ocpp.exceptions import OCPPError
from ocpp.messages import Call, MessageType, validate_payload
from ocpp.routing import after, on
from ocpp.v21 import ChargePoint, call_result
from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import (ConnectionClosed, InvalidHandshake, InvalidMessage, InvalidStatus,
                                   WebSocketException)

NS_PER_S = 1_000_000_000
SUBPROTOCOL = "ocpp2.1"
VENDOR_ID = "org.evshield"
HEARTBEAT_S = 60.0          # Heartbeat period after the boot sequence, s
OPEN_TIMEOUT_S = 10.0       # TCP + TLS + HTTP upgrade, s
CLOSE_TIMEOUT_S = 1.0       # closing handshake, s
RESPONSE_TIMEOUT_S = 30     # an OCPP call's response, s
#: Default wall time from a set-point's answer to its meter-value report, s.  Sent at once, the
#: 19 reports of a round compete with the answers still to come (measured in a lock-step run
#: of attack 3: set-point round trip p50 6.1 -> 4.2 ms, p99 21.8 -> 13.9 ms with 5 ms).
METER_REPORT_DELAY_S = 0.005
LOOPBACK_HOSTS = ("127.0.0.1", "localhost")


class EvcsConfigError(ValueError):
    """Bad station-simulator configuration (a field, a file, a password, a URL)."""


# --------------------------------------------------------------------------
# configuration


@dataclasses.dataclass(frozen=True)
class StationSpec:
    """One charging station.

    Attributes
    ----------
    id : str                    charging-station identity (URL path, Basic-auth user, certificate CN)
    bus : int                   grid bus it is connected to (reported only)
    index : int                 station index, seeds its random streams
    limit_w, limit_var : float  largest |deviation| from the baseline it accepts, W / var (> 0)
    baseline_w : float          operating point (default profile), W
    password : str or None      HTTP Basic password (profile 2), 16-40 bytes
    cert_file, key_file : str or None   client certificate and key (profile 3)
    reject_every : int          answer Rejected (FaultInjection) to every n-th SetChargingProfile (0 = never)
    disconnect_after : int      close the connection after n accepted set-points on it (0 = never)
    offline_s : float           least time offline after such a close, s
    """

    id: str
    bus: int
    index: int
    limit_w: float
    limit_var: float
    baseline_w: float = 0.0
    password: str | None = None
    cert_file: str | None = None
    key_file: str | None = None
    reject_every: int = 0
    disconnect_after: int = 0
    offline_s: float = 0.0


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Validated simulator configuration (see the package README for the JSON form).

    Attributes
    ----------
    url : str                       CSMS base URL: ``ws://`` (profile 1) or ``wss://``,
                                    host 127.0.0.1 or localhost
    security_profile : int          1 plain, 2 TLS + HTTP Basic, 3 mutual TLS
    ca_file : str or None           the only CA trusted (profiles 2, 3)
    passwords_file : str or None    ``{station_id: password}`` (profile 2)
    cluster_evs : int               EVs per cluster (0 = no clustering)
    ev_rate_kw : float              rate per EV, kW
    uncertainty : float             half-width of the multiplicative uncertainty, in [0, 1)
    uncertainty_per_frame : bool    redraw per accepted set-point (else drawn once)
    seed : int
    validity_s, expiry_ramp_s : float           set-point validity and fallback ramp, s
    reconnect_initial_s, reconnect_max_s : float  reconnection backoff bounds, s
    max_refusals : int              consecutive refusals before a station gives up (>= 1)
    validate_every : int            schema-validate the first message of each kind, then every
                                    n-th (0 = the first only)
    meter_report_delay_s : float    a set-point's meter-value report goes out this long after
                                    its answer, wall s (0 = right after it)
    stations : tuple of StationSpec
    """

    url: str
    security_profile: int
    stations: tuple[StationSpec, ...]
    ca_file: str | None = None
    passwords_file: str | None = None
    cluster_evs: int = 0
    ev_rate_kw: float = 24.0
    uncertainty: float = 0.0
    uncertainty_per_frame: bool = True
    seed: int = 0
    validity_s: float = 0.5
    expiry_ramp_s: float = 0.5
    reconnect_initial_s: float = 0.05
    reconnect_max_s: float = 2.0
    max_refusals: int = 3
    validate_every: int = 0
    meter_report_delay_s: float = METER_REPORT_DELAY_S


_TOP_FIELDS = {f.name for f in dataclasses.fields(SimConfig)}
_STATION_FIELDS = {f.name for f in dataclasses.fields(StationSpec)}
_TOP_REQUIRED = ("url", "security_profile", "stations")
_STATION_REQUIRED = ("id", "bus", "limit_w", "limit_var")


def _int(obj: dict, key: str, where: str, lo: int | None = None, default: Any = None) -> int:
    v = obj.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int):
        raise EvcsConfigError(f"{where}{key} must be an integer, got {v!r}")
    if lo is not None and v < lo:
        raise EvcsConfigError(f"{where}{key} must be >= {lo}, got {v}")
    return v


def _float(obj: dict, key: str, where: str, lo: float | None = None, default: Any = None,
           strict: bool = False) -> float:
    v = obj.get(key, default)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise EvcsConfigError(f"{where}{key} must be a finite number, got {v!r}")
    if lo is not None and (v <= lo if strict else v < lo):
        raise EvcsConfigError(f"{where}{key} must be {'>' if strict else '>='} {lo}, got {v}")
    return float(v)


def _path(obj: dict, key: str, where: str, base: Path, required: bool) -> str | None:
    v = obj.get(key)
    if v is None:
        if required:
            raise EvcsConfigError(f"{where}{key} is required for this security profile")
        return None
    if not isinstance(v, str) or not v:
        raise EvcsConfigError(f"{where}{key} must be a file path, got {v!r}")
    p = Path(v) if Path(v).is_absolute() else base / v
    if not p.is_file():
        raise EvcsConfigError(f"{where}{key} not found: {p}")
    return str(p)


def check_url(url: Any, profile: int) -> str:
    """Raise :class:`EvcsConfigError` unless ``url`` is a loopback CSMS URL matching ``profile``.

    Profile 1 needs ``ws://``, profiles 2 and 3 ``wss://``; the host must be
    127.0.0.1 or localhost (the simulator only ever connects to 127.0.0.1).
    """
    if not isinstance(url, str):
        raise EvcsConfigError(f"url must be a string, got {url!r}")
    try:
        u = urllib.parse.urlsplit(url)
        port = u.port
    except ValueError as exc:
        raise EvcsConfigError(f"url {url!r} invalid: {exc}") from None
    scheme = "ws" if profile == 1 else "wss"
    if u.scheme != scheme:
        raise EvcsConfigError(f"url must start with {scheme}:// for security profile {profile}, "
                              f"got {url!r}")
    if u.hostname not in LOOPBACK_HOSTS:
        raise EvcsConfigError(f"url host must be 127.0.0.1 or localhost (loopback only), got {url!r}")
    if port is None or u.username or u.password or u.query or u.fragment:
        raise EvcsConfigError(f"url must be {scheme}://HOST:PORT[/path] without credentials, "
                              f"query or fragment, got {url!r}")
    return url.rstrip("/")


def _station(obj: Any, i: int, profile: int, base: Path, passwords: dict | None) -> StationSpec:
    if not isinstance(obj, dict):
        raise EvcsConfigError(f"stations[{i}] must be an object")
    where = f"stations[{i}]."
    unknown = sorted(set(obj) - _STATION_FIELDS)
    if unknown:
        raise EvcsConfigError(f"{where} unknown field(s) {unknown}")
    for key in _STATION_REQUIRED:
        if key not in obj:
            raise EvcsConfigError(f"{where}{key} missing")
    sid = obj["id"]
    if (not isinstance(sid, str) or not sid or len(sid) > 48 or not sid.isprintable()
            or any(c in sid for c in "/: ?#%")):
        raise EvcsConfigError(f"{where}id must be 1-48 printable characters without "
                              f"'/', ':', ' ', '?', '#', '%', got {sid!r}")
    password = obj.get("password")
    if profile == 2:
        if password is None and passwords is not None:
            password = passwords.get(sid)
        if not isinstance(password, str):
            raise EvcsConfigError(f"{where}password missing for station {sid} (profile 2)")
        try:
            check_password(password)
        except PkiError as exc:
            raise EvcsConfigError(f"station {sid}: {exc}") from None
    elif password is not None and not isinstance(password, str):
        raise EvcsConfigError(f"{where}password must be a string or null")
    return StationSpec(
        id=sid, bus=_int(obj, "bus", where), index=_int(obj, "index", where, 0, default=i),
        limit_w=_float(obj, "limit_w", where, 0.0, strict=True),
        limit_var=_float(obj, "limit_var", where, 0.0, strict=True),
        baseline_w=_float(obj, "baseline_w", where, default=0.0),
        password=password if profile == 2 else None,
        cert_file=_path(obj, "cert_file", where, base, profile == 3) if profile == 3 else None,
        key_file=_path(obj, "key_file", where, base, profile == 3) if profile == 3 else None,
        reject_every=_int(obj, "reject_every", where, 0, default=0),
        disconnect_after=_int(obj, "disconnect_after", where, 0, default=0),
        offline_s=_float(obj, "offline_s", where, 0.0, default=0.0))


def parse_config(obj: Any, base_dir: str | Path = ".") -> SimConfig:
    """Validate a configuration object (the parsed JSON).

    Parameters
    ----------
    obj : dict          the configuration (see :class:`SimConfig`)
    base_dir : path     relative file paths are taken from here

    Raises
    ------
    EvcsConfigError
        A missing or invalid field, a missing file, a password outside 16-40
        bytes, a non-loopback URL.
    """
    if not isinstance(obj, dict):
        raise EvcsConfigError("configuration must be a JSON object")
    base = Path(base_dir)
    unknown = sorted(set(obj) - _TOP_FIELDS)
    if unknown:
        raise EvcsConfigError(f"unknown field(s) {unknown}")
    for key in _TOP_REQUIRED:
        if key not in obj:
            raise EvcsConfigError(f"{key} missing")
    profile = obj["security_profile"]
    if profile not in (1, 2, 3) or isinstance(profile, bool):
        raise EvcsConfigError(f"security_profile must be 1, 2 or 3, got {profile!r}")
    url = check_url(obj["url"], profile)
    ca_file = _path(obj, "ca_file", "", base, profile in (2, 3)) if profile in (2, 3) else None
    passwords = None
    passwords_file = None
    if profile == 2 and obj.get("passwords_file") is not None:
        passwords_file = _path(obj, "passwords_file", "", base, True)
        try:
            passwords = json.loads(Path(passwords_file).read_text())
        except (OSError, ValueError) as exc:
            raise EvcsConfigError(f"passwords_file unreadable: {passwords_file}: {exc}") from None
        if not isinstance(passwords, dict):
            raise EvcsConfigError(f"passwords_file must hold a JSON object: {passwords_file}")
    stations = obj["stations"]
    if not isinstance(stations, list) or not stations:
        raise EvcsConfigError("stations must be a non-empty list")
    specs = tuple(_station(s, i, profile, base, passwords) for i, s in enumerate(stations))
    for what in ("id", "index"):
        seen = [getattr(s, what) for s in specs]
        dup = sorted({v for v in seen if seen.count(v) > 1}, key=str)
        if dup:
            raise EvcsConfigError(f"duplicate station {what}(s): {dup}")
    w = ""
    uncertainty = _float(obj, "uncertainty", w, 0.0, default=0.0)
    if uncertainty >= 1:
        raise EvcsConfigError(f"uncertainty must be in [0, 1), got {uncertainty}")
    per_frame = obj.get("uncertainty_per_frame", True)
    if not isinstance(per_frame, bool):
        raise EvcsConfigError(f"uncertainty_per_frame must be true or false, got {per_frame!r}")
    cfg = SimConfig(
        url=url, security_profile=profile, stations=specs, ca_file=ca_file,
        passwords_file=passwords_file,
        cluster_evs=_int(obj, "cluster_evs", w, 0, default=0),
        ev_rate_kw=_float(obj, "ev_rate_kw", w, 0.0, default=24.0, strict=True),
        uncertainty=uncertainty, uncertainty_per_frame=per_frame,
        seed=_int(obj, "seed", w, 0, default=0),
        validity_s=_float(obj, "validity_s", w, 0.0, default=0.5, strict=True),
        expiry_ramp_s=_float(obj, "expiry_ramp_s", w, 0.0, default=0.5),
        reconnect_initial_s=_float(obj, "reconnect_initial_s", w, 0.0, default=0.05, strict=True),
        reconnect_max_s=_float(obj, "reconnect_max_s", w, 0.0, default=2.0, strict=True),
        max_refusals=_int(obj, "max_refusals", w, 1, default=3),
        validate_every=_int(obj, "validate_every", w, 0, default=0),
        meter_report_delay_s=_float(obj, "meter_report_delay_s", w, 0.0,
                                    default=METER_REPORT_DELAY_S))
    if cfg.reconnect_max_s < cfg.reconnect_initial_s:
        raise EvcsConfigError("reconnect_max_s must be >= reconnect_initial_s")
    return cfg


def load_config(path: str | Path) -> SimConfig:
    """Read and validate a configuration file (relative paths inside are relative to it).

    Raises
    ------
    EvcsConfigError
        Unreadable file, bad JSON, or anything :func:`parse_config` refuses.
    """
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise EvcsConfigError(f"cannot read config {p}: {exc.strerror or exc}") from None
    try:
        obj = json.loads(text)
    except ValueError as exc:
        raise EvcsConfigError(f"config {p} is not valid JSON: {exc}") from None
    return parse_config(obj, p.parent)


def ssl_context(cfg: SimConfig, spec: StationSpec) -> ssl.SSLContext | None:
    """The station's TLS context (None for profile 1).

    Raises
    ------
    EvcsConfigError
        A missing or unusable CA, certificate or key file.
    """
    if cfg.security_profile == 1:
        return None
    try:
        return client_ssl_context(cfg.ca_file, spec.cert_file, spec.key_file)
    except PkiError as exc:
        raise EvcsConfigError(f"station {spec.id}: {exc}") from None


# --------------------------------------------------------------------------
# schema validation policy


class ValidationPolicy:
    """Which messages are JSON-schema validated: the first of each kind (action), then every n-th.

    Parameters
    ----------
    every : int     validate every n-th message of a kind after the first (0 = the first only)

    Attributes
    ----------
    validated_messages : int    messages validated so far (a request and its response count 2)
    """

    def __init__(self, every: int = 0):
        self.every = int(every)
        self.seen: dict[str, int] = {}
        self.validated_messages = 0

    def want(self, kind: str) -> bool:
        """Whether the next message of ``kind`` is to be validated (and count it)."""
        n = self.seen.get(kind, 0)
        self.seen[kind] = n + 1
        if n == 0 or (self.every and n % self.every == 0):
            self.validated_messages += 2
            return True
        return False


# --------------------------------------------------------------------------
# set-point logic (no network)


@dataclasses.dataclass
class StationCounters:
    """Per-station counters (the report's fields)."""

    boots: int = 0                  # BootNotifications Accepted
    boots_rejected: int = 0         # BootNotifications answered Pending / Rejected
    setpoints_accepted: int = 0
    setpoints_rejected: int = 0
    fallbacks: int = 0              # set-points that expired with none newer
    reconnects: int = 0             # WebSocket connections opened after the first
    gave_up: bool = False
    last_frame_seq: int | None = None
    refusals: list = dataclasses.field(default_factory=list)   # [{"reason", "t_wall"}]


class SetpointLogic:
    """What one station applies: quantization, uncertainty, limits, validity and fallback.

    Parameters
    ----------
    spec : StationSpec
    cfg : SimConfig

    All times are ``time.monotonic_ns()`` nanoseconds passed in explicitly.
    """

    def __init__(self, spec: StationSpec, cfg: SimConfig):
        self.spec = spec
        self.baseline_w = spec.baseline_w
        self.limit_w = spec.limit_w
        self.limit_var = spec.limit_var
        self.quantizer = (ClusterQuantizer(cfg.cluster_evs, cfg.ev_rate_kw) if cfg.cluster_evs
                          else IdentityQuantizer())
        self.unit_w = getattr(self.quantizer, "unit_w", 0.0)   # W per cluster, 0 = continuous
        self.uncertainty = cfg.uncertainty
        self.per_frame = cfg.uncertainty_per_frame
        self.rng = np.random.default_rng([cfg.seed, spec.index])
        self._fp, self._fq = 1.0, 1.0          # current uncertainty factors (1 + e)
        self._block: list = []                 # pre-drawn factor pairs, next one last
        if self.uncertainty > 0 and not self.per_frame:
            self._fp, self._fq = self._draw()
        self.validity_ns = int(round(cfg.validity_s * NS_PER_S))
        self.ramp_ns = int(round(cfg.expiry_ramp_s * NS_PER_S))
        self.dp = 0.0          # held applied deviation, W
        self.dq = 0.0          # held applied deviation, var
        self.until_ns = 0      # end of its validity (monotonic ns); 0 = nothing held
        self.requests = 0      # SetChargingProfile requests seen

    def _draw(self) -> tuple[float, float]:
        """Next (1 + e_P, 1 + e_Q); drawn 256 pairs at a time (the same stream, cheaper)."""
        if not self._block:
            u = self.uncertainty
            self._block = (1.0 + self.rng.uniform(-u, u, (256, 2)))[::-1].tolist()
        return tuple(self._block.pop())

    def offer(self, setpoint_w: float, setpoint_var: float, now_ns: int) -> str | None:
        """A SetChargingProfile set-point (total W, var); applied unless rejected.

        Returns
        -------
        None if accepted and applied, else the rejection's reason code
        (``"InvalidValue"`` or ``"FaultInjection"``); the previous set-point stays.
        """
        self.requests += 1
        dp = setpoint_w - self.baseline_w
        if not (abs(dp) <= self.limit_w and abs(setpoint_var) <= self.limit_var):
            return "InvalidValue"          # also NaN
        if self.spec.reject_every and self.requests % self.spec.reject_every == 0:
            return "FaultInjection"
        if self.unit_w:
            qp, qq = self.quantizer.quantize_one(dp, setpoint_var, self.limit_w, self.limit_var)
        else:
            qp, qq = dp, setpoint_var
        if self.uncertainty > 0 and self.per_frame:
            self._fp, self._fq = self._draw()
        lw, lq = self.limit_w, self.limit_var
        self.dp = min(max(float(qp) * self._fp, -lw), lw)
        self.dq = min(max(float(qq) * self._fq, -lq), lq)
        self.until_ns = now_ns + self.validity_ns
        return None

    def applied(self, now_ns: int) -> tuple[float, float]:
        """Total active (W) and reactive (var) power applied at ``now_ns``."""
        if now_ns <= self.until_ns:
            return self.baseline_w + self.dp, self.dq
        f = float(expiry_factor(now_ns, self.until_ns, self.ramp_ns))
        return self.baseline_w + self.dp * f, self.dq * f


# --------------------------------------------------------------------------
# OCPP


def _now_iso() -> str:
    return dt.datetime.now(dt.timezone.utc).isoformat(timespec="milliseconds").replace("+00:00", "Z")


class StationChargePoint(ChargePoint):
    """The OCPP side of one station on one connection (a new instance per connection).

    Calls are sent from plain camelCase dicts (:meth:`call_payload`), not
    dataclasses; incoming calls are validated as :class:`ValidationPolicy` says.
    """

    def __init__(self, station: "Station", connection, epoch: int):
        super().__init__(station.spec.id, connection, response_timeout=RESPONSE_TIMEOUT_S)
        self.station = station
        self.epoch = epoch
        self.ready = asyncio.Event()           # boot sequence done
        self.seq_no = 0                        # TransactionEvent seqNo on this connection
        self.accepted_here = 0                 # set-points accepted on this connection
        self._ids = itertools.count(1)
        self.pending: set[asyncio.Future] = set()   # TransactionEvent reports in flight
        self._last = (None, False)                  # (frameSeq, accepted) of the last answer
        self._report_due: dict | None = None        # the report waiting for its delay
        spec = station.spec
        self._tx = {"transactionId": f"{spec.id}-tx"}
        self._evse = {"id": 1}

    # -- sending

    async def call_payload(self, action: str, payload: dict) -> dict:
        """Send ``action`` with a camelCase dict payload; return the response payload (dict).

        Raises
        ------
        OCPPError
            The CSMS answered with a CallError.
        asyncio.TimeoutError, ConnectionClosed
        """
        msg = Call(str(next(self._ids)), action, payload)
        validate = self.station.policy.want(action)
        if validate:
            await validate_payload(msg, self._ocpp_version)
        async with self._call_lock:
            await self._connection.send(msg.to_json())
            response = await self._get_specific_response(msg.unique_id, self._response_timeout)
        if response.message_type_id == MessageType.CallError:
            raise response.to_exception()
        if validate:
            response.action = action
            await validate_payload(response, self._ocpp_version)
        return response.payload

    async def route_message(self, raw_msg):
        """Route an incoming message; a SetChargingProfile skips ocpp's generic path unless validated.

        ocpp's path converts every payload key camelCase -> snake_case with regular
        expressions, inspects the handler signatures and serializes a dataclass answer
        (about 3/4 of a station's CPU time per set-point); the fast path reads the
        camelCase payload and writes the answer on the socket at once.  Both paths share
        :meth:`_answer` and :meth:`_report`.
        """
        try:
            kind, uid, action, payload = json.loads(raw_msg)
        except (ValueError, TypeError):
            kind = None                             # not a call: ocpp's path
        if kind == 2 and isinstance(action, str):
            validate = self.station.policy.want(action)
            if action == "SetChargingProfile" and not validate and isinstance(payload, dict):
                self._setpoint_fast(uid, payload)
                return
            route = self.route_map.get(action)
            if route is not None:
                route["_skip_schema_validation"] = not validate
        await super().route_message(raw_msg)

    def _setpoint_fast(self, uid, payload: dict) -> None:
        frame_seq = p = q = None
        try:
            cd = payload.get("customData")
            frame_seq = cd.get("frameSeq") if cd is not None else None
            period = payload["chargingProfile"]["chargingSchedule"][0]["chargingSchedulePeriod"][0]
            p = float(period["setpoint"])
            q = float(period.get("setpointReactive", 0.0))
        except (KeyError, IndexError, TypeError, ValueError, AttributeError):
            p = None
        reason = self._answer(p, q, frame_seq)
        answer = {"status": "Accepted"} if reason is None else {
            "status": "Rejected", "statusInfo": {"reasonCode": reason}}
        answer["customData"] = self._applied_data(frame_seq, reason is None)
        if write_text(self._connection, json.dumps([3, uid, answer], separators=(",", ":"))):
            self._report(frame_seq, reason is None)

    # -- SetChargingProfile

    def _answer(self, p: float | None, q: float | None, frame_seq) -> str | None:
        """Offer set-point ``p`` W / ``q`` var (None = unreadable) and count; None or the reason code."""
        st = self.station
        if p is None:
            st.logic.requests += 1
            reason = "InvalidValue"
        else:
            reason = st.logic.offer(p, q, time.monotonic_ns())
        c = st.counters
        if reason is None:
            c.setpoints_accepted += 1
            self.accepted_here += 1
            st.arm_watchdog()
            if frame_seq is not None:
                c.last_frame_seq = frame_seq
        else:
            c.setpoints_rejected += 1
        self._last = (frame_seq, reason is None)
        return reason

    @on("SetChargingProfile")
    def on_set_charging_profile(self, charging_profile=None, evse_id=None, custom_data=None,
                                **kwargs):
        # ocpp's path (validated messages): keys arrive snake_case
        frame_seq = p = q = None
        try:
            if custom_data is not None:
                frame_seq = custom_data.get("frame_seq")
            period = charging_profile["charging_schedule"][0]["charging_schedule_period"][0]
            p = float(period["setpoint"])
            q = float(period.get("setpoint_reactive", 0.0))
        except (KeyError, IndexError, TypeError, ValueError, AttributeError):
            p = None
        reason = self._answer(p, q, frame_seq)
        data = self._applied_data(frame_seq, reason is None)
        custom = {"vendor_id": data["vendorId"], "frame_seq": data.get("frameSeq"),
                  "accepted": data["accepted"], "applied_w": data["appliedW"],
                  "applied_var": data["appliedVar"]}
        if frame_seq is None:
            del custom["frame_seq"]
        if reason is None:
            return call_result.SetChargingProfile(status="Accepted", custom_data=custom)
        return call_result.SetChargingProfile(status="Rejected", custom_data=custom,
                                              status_info={"reason_code": reason})

    def _applied_data(self, frame_seq, accepted: bool) -> dict:
        """The answer's ``customData``: what the station applies now (W / var, total), so the
        CSMS has the frame's report with the answer; the TransactionEvent meter values that
        follow say the same."""
        p, q = self.station.logic.applied(time.monotonic_ns())
        data = {"vendorId": VENDOR_ID, "frameSeq": frame_seq, "accepted": accepted,
                "appliedW": p, "appliedVar": q}
        if frame_seq is None:
            del data["frameSeq"]
        return data

    @after("SetChargingProfile")
    def after_set_charging_profile(self, **kwargs):
        self._report(*self._last)

    def _report(self, frame_seq, accepted: bool) -> None:
        """Right after an answer: snapshot what is applied now; send it after the report delay
        (as a task), unless a newer answer's snapshot replaces it first."""
        st = self.station
        if accepted and st.spec.disconnect_after and \
                self.accepted_here % st.spec.disconnect_after == 0:
            self.spawn(st.fault_disconnect(self))
            return
        p, q = st.logic.applied(time.monotonic_ns())
        stamp = _now_iso()
        custom = {"vendorId": VENDOR_ID, "frameSeq": frame_seq, "accepted": accepted}
        if frame_seq is None:
            del custom["frameSeq"]
        payload = {
            "eventType": "Updated", "timestamp": stamp, "triggerReason": "ChargingRateChanged",
            "transactionInfo": self._tx, "evse": self._evse,
            "meterValue": [{"timestamp": stamp, "sampledValue": [
                {"value": p, "measurand": "Power.Active.Import"},
                {"value": q, "measurand": "Power.Reactive.Import"}]}],
            "customData": custom}
        delay = st.cfg.meter_report_delay_s
        if delay <= 0:
            self.spawn(self._send_report(payload))
            return
        waiting = self._report_due is not None
        self._report_due = payload
        if not waiting:
            self.spawn(self._send_due(delay))

    async def _send_due(self, delay_s: float) -> None:
        """After ``delay_s``: the newest waiting report."""
        await asyncio.sleep(delay_s)
        payload, self._report_due = self._report_due, None
        await self._send_report(payload)

    def spawn(self, coro) -> None:
        """Run ``coro`` as a task of this connection (cancelled when the connection ends)."""
        task = asyncio.ensure_future(coro)
        self.pending.add(task)
        task.add_done_callback(self.pending.discard)

    async def _send_report(self, payload: dict) -> None:
        try:
            if not self.ready.is_set():
                await self.ready.wait()
            if self.epoch != self.station.epoch:
                return                          # from before a reconnect: never sent
            self.seq_no += 1                    # in the order the reports go out
            payload["seqNo"] = self.seq_no
            await self.call_payload("TransactionEvent", payload)
        except (ConnectionClosed, asyncio.TimeoutError, asyncio.CancelledError):
            pass
        except OCPPError:                       # a CallError: the CSMS refused the report
            self.station.report_errors += 1

    # -- boot sequence

    async def boot(self) -> None:
        """BootNotification until Accepted, StatusNotification, Heartbeat, TransactionEvent Started."""
        st = self.station
        sid = st.spec.id
        boot = {"reason": "PowerUp", "chargingStation": {
            "model": "EVShield-EVCS", "vendorName": "EV-Shield", "serialNumber": sid}}
        while True:
            resp = await self.call_payload("BootNotification", boot)
            if resp.get("status") == "Accepted":
                break
            st.counters.boots_rejected += 1
            interval = resp.get("interval") or 0
            await asyncio.sleep(interval if interval > 0 else st.backoff_delay(0))
        st.counters.boots += 1
        await self.call_payload("StatusNotification", {
            "timestamp": _now_iso(), "connectorStatus": "Available", "evseId": 1, "connectorId": 1})
        await self.call_payload("Heartbeat", {})
        await self.call_payload("TransactionEvent", {
            "eventType": "Started", "timestamp": _now_iso(), "triggerReason": "CablePluggedIn",
            "seqNo": 0, "transactionInfo": self._tx, "evse": self._evse})
        self.ready.set()

    async def heartbeats(self) -> None:
        """A Heartbeat every :data:`HEARTBEAT_S` (a CallError answer is ignored)."""
        while True:
            await asyncio.sleep(HEARTBEAT_S)
            try:
                await self.call_payload("Heartbeat", {})
            except OCPPError:
                pass

    def cancel_pending(self) -> None:
        for task in list(self.pending):
            task.cancel()


# --------------------------------------------------------------------------
# one station: connection loop


class _Refused(Exception):
    """The CSMS refused the station (HTTP 4xx or a failed TLS handshake)."""


def _tls_reason(exc: BaseException | None) -> str | None:
    """A refusal reason when ``exc`` (or what caused it) is a TLS failure."""
    while exc is not None:
        if isinstance(exc, ssl.SSLCertVerificationError):
            return f"tls: certificate verify failed (server certificate: {exc.verify_message})"
        if isinstance(exc, ssl.SSLError):
            text = (exc.reason or str(exc)).lower().replace("_", " ")
            return f"tls: certificate verify failed ({text})"
        exc = exc.__cause__ or exc.__context__
    return None


class Station:
    """One simulated charging station: connects, boots, answers set-points, reconnects.

    Parameters
    ----------
    spec : StationSpec
    cfg : SimConfig
    policy : ValidationPolicy   shared by all stations of a process
    ssl_ctx : ssl.SSLContext or None
    """

    def __init__(self, spec: StationSpec, cfg: SimConfig, policy: ValidationPolicy,
                 ssl_ctx: ssl.SSLContext | None = None):
        self.spec = spec
        self.cfg = cfg
        self.policy = policy
        self.ssl_ctx = ssl_ctx
        self.logic = SetpointLogic(spec, cfg)
        self.counters = StationCounters()
        self.connected = False
        self.epoch = 0                      # incremented per connection; stale work checks it
        self.report_errors = 0              # TransactionEvents answered with a CallError
        self._jitter = np.random.default_rng([cfg.seed, spec.index, 1])
        self._armed = asyncio.Event()
        self._fault_closed = False
        self.stopping = False               # set by Simulator.stop: no more reconnections
        self._conn: ClientConnection | None = None
        self._last_raw: ClientConnection | None = None
        self.uri = f"{cfg.url}/{urllib.parse.quote(spec.id, safe='')}"
        headers = {}
        if cfg.security_profile == 2:
            token = base64.b64encode(f"{spec.id}:{spec.password}".encode()).decode()
            headers["Authorization"] = f"Basic {token}"
        self._headers = headers

    # -- helpers

    def backoff_delay(self, failures: int) -> float:
        """Delay before reconnection attempt ``failures`` (0 = the first), s: x2 per failure up to
        ``reconnect_max_s``, +-20 % jitter."""
        c = self.cfg
        d = min(c.reconnect_initial_s * 2.0 ** min(failures, 60), c.reconnect_max_s)
        return d * float(self._jitter.uniform(0.8, 1.2))

    def arm_watchdog(self) -> None:
        if not self._armed.is_set():
            self._armed.set()

    async def watchdog(self) -> None:
        """Counts a fallback whenever the held set-point's validity ends with none newer."""
        logic = self.logic
        while True:
            await self._armed.wait()
            while True:
                left = logic.until_ns - time.monotonic_ns()
                if left <= 0:
                    break
                await asyncio.sleep(left / NS_PER_S)
            self._armed.clear()
            self.counters.fallbacks += 1

    def fault_disconnect(self, cp: StationChargePoint):
        """Close the connection (``disconnect_after`` fault); nothing pending is sent."""
        self._fault_closed = True
        self.epoch += 1                      # everything queued on this connection is stale now

        async def close():
            try:
                await cp._connection.close()
            except Exception:
                pass
        return close()

    def refuse(self, reason: str) -> None:
        self.counters.refusals.append({"reason": reason, "t_wall": time.time()})

    def _make_connection(self, *args, **kwargs) -> ClientConnection:
        conn = ClientConnection(*args, **kwargs)
        self._last_raw = conn
        return conn

    async def _open(self) -> ClientConnection:
        """Open the WebSocket; raises :class:`_Refused` for a refusal, OSError etc. otherwise."""
        self._last_raw = None
        try:
            return await connect(
                self.uri, subprotocols=[SUBPROTOCOL], ssl=self.ssl_ctx, host="127.0.0.1",
                additional_headers=self._headers or None, proxy=None, compression=None,
                open_timeout=OPEN_TIMEOUT_S, close_timeout=CLOSE_TIMEOUT_S,
                create_connection=self._make_connection)
        except InvalidStatus as exc:
            code = exc.response.status_code
            if 400 <= code < 500:
                what = {401: " (wrong password)", 403: " (forbidden)", 404: " (unknown station)"}
                raise _Refused(f"http {code}{what.get(code, '')}") from None
            raise
        except ssl.SSLError as exc:
            raise _Refused(_tls_reason(exc)) from None
        except InvalidHandshake as exc:
            lost = self._last_raw.connection_exc if self._last_raw is not None else None
            reason = _tls_reason(lost) or _tls_reason(exc)
            if reason is None and self.ssl_ctx is not None and isinstance(exc, InvalidMessage):
                # TLS 1.3: the CSMS checks the client certificate after the client's side of the
                # handshake and just closes; the alert does not reach the client
                reason = ("tls: certificate verify failed (the CSMS rejected the station "
                          "certificate and closed the connection)" if self.spec.cert_file else
                          "tls: handshake closed by the CSMS")
            if reason is not None:
                raise _Refused(reason) from None
            raise

    async def run(self) -> None:
        """Connect, boot and serve until cancelled or given up."""
        failures = 0                     # consecutive failed attempts (backoff exponent)
        refusals = 0                     # consecutive refusals
        opened = 0
        while not self.stopping:
            try:
                ws = await self._open()
            except _Refused as exc:
                self.refuse(str(exc))
                refusals += 1
                if refusals >= self.cfg.max_refusals:
                    self.counters.gave_up = True
                    return
                await asyncio.sleep(self.backoff_delay(failures))
                failures += 1
                continue
            except (OSError, asyncio.TimeoutError, WebSocketException):
                await asyncio.sleep(self.backoff_delay(failures))
                failures += 1
                continue
            refusals = 0
            opened += 1
            if opened > 1:
                self.counters.reconnects += 1
            booted = await self._session(ws)
            if self.stopping:
                return
            if booted:
                failures = 0
            delay = self.backoff_delay(failures)
            failures += 1
            if self._fault_closed:
                delay = max(delay, self.spec.offline_s)
                self._fault_closed = False
            await asyncio.sleep(delay)

    async def _session(self, ws: ClientConnection) -> bool:
        """Serve one connection until it closes; True if the boot sequence completed."""
        self.epoch += 1
        cp = StationChargePoint(self, ws, self.epoch)
        self._conn = ws
        self.connected = True
        serve = asyncio.ensure_future(cp.start())
        beats = None
        try:
            boot = asyncio.ensure_future(cp.boot())
            await asyncio.wait([serve, boot], return_when=asyncio.FIRST_COMPLETED)
            if not boot.done():
                boot.cancel()
                return False
            if boot.exception() is not None:
                return False
            beats = asyncio.ensure_future(cp.heartbeats())
            await asyncio.wait([serve, beats], return_when=asyncio.FIRST_COMPLETED)
            return True
        finally:
            self.connected = False
            self.epoch += 1
            self._conn = None
            cp.cancel_pending()
            tasks = [t for t in (serve, beats) if t is not None]
            for t in tasks:
                t.cancel()
            # gather: a cancellation of this task itself still propagates
            await asyncio.gather(*tasks, return_exceptions=True)
            try:
                await ws.close()
            except Exception:
                pass

    async def close(self) -> None:
        """Stop reconnecting and close the open connection, if any."""
        self.stopping = True
        ws = self._conn
        if ws is not None:
            try:
                await ws.close()
            except Exception:
                pass

    def report(self) -> dict:
        """This station's entry of the report."""
        c = self.counters
        p, q = self.logic.applied(time.monotonic_ns())
        return {"id": self.spec.id, "bus": self.spec.bus, "connected": self.connected,
                "boots": c.boots, "boots_rejected": c.boots_rejected,
                "setpoints_accepted": c.setpoints_accepted,
                "setpoints_rejected": c.setpoints_rejected, "fallbacks": c.fallbacks,
                "reconnects": c.reconnects, "refusals": list(c.refusals), "gave_up": c.gave_up,
                "last_frame_seq": c.last_frame_seq, "applied_w": p, "applied_var": q}


# --------------------------------------------------------------------------
# all stations of a process


def write_json_atomic(path: str | Path, obj: Any) -> None:
    """Write ``obj`` as JSON to ``path`` via a temporary file and :func:`os.replace`."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w") as f:
        json.dump(obj, f, indent=1)
        f.write("\n")
    os.replace(tmp, path)


class Simulator:
    """All stations of one configuration in one event loop.

    Parameters
    ----------
    cfg : SimConfig
    report_path : path or None      written every ``report_period_s`` and at the end
    report_period_s : float         s

    Raises
    ------
    EvcsConfigError
        A station's TLS context cannot be built (missing or unusable files).
    """

    def __init__(self, cfg: SimConfig, report_path: str | Path | None = None,
                 report_period_s: float = 1.0):
        for name in ("ocpp", "websockets"):
            logging.getLogger(name).setLevel(logging.WARNING)
        self.cfg = cfg
        self.report_path = report_path
        self.report_period_s = report_period_s
        self.policy = ValidationPolicy(cfg.validate_every)
        self.stations = [Station(s, cfg, self.policy, ssl_context(cfg, s)) for s in cfg.stations]
        self._tasks: list[asyncio.Task] = []

    def report(self) -> dict:
        """The report: per-station counters and the number of validated messages."""
        return {"stations": [s.report() for s in self.stations],
                "validated_messages": self.policy.validated_messages}

    def write_report(self) -> None:
        if self.report_path is not None:
            write_json_atomic(self.report_path, self.report())

    async def start(self) -> None:
        """Start every station's tasks (connection loop and watchdog)."""
        for s in self.stations:
            self._tasks.append(asyncio.ensure_future(s.run()))
            self._tasks.append(asyncio.ensure_future(s.watchdog()))
        if self.report_path is not None:
            self._tasks.append(asyncio.ensure_future(self._reporter()))

    async def _reporter(self) -> None:
        while True:
            await asyncio.sleep(self.report_period_s)
            self.write_report()

    async def stop(self) -> None:
        """Close all connections, stop all tasks, write the final report."""
        await asyncio.gather(*(s.close() for s in self.stations), return_exceptions=True)
        for t in self._tasks:
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks = []
        self.write_report()

    async def run(self, stop: asyncio.Event) -> None:
        """Run until ``stop`` is set."""
        await self.start()
        try:
            await stop.wait()
        finally:
            await self.stop()


__all__ = ["EvcsConfigError", "SetpointLogic", "SimConfig", "Simulator", "Station",
           "StationChargePoint", "StationCounters", "StationSpec", "ValidationPolicy",
           "check_url", "load_config", "parse_config", "ssl_context", "write_json_atomic"]
