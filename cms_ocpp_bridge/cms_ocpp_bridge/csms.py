"""The CMS bridge as an OCPP 2.1 CSMS on a real WebSocket (``transport: websocket``).

No ROS import.  :class:`Csms` runs an asyncio event loop in a thread of its own with a
``websockets`` server on 127.0.0.1 (subprotocol ``ocpp2.1``) and one ``ocpp.v21.ChargePoint``
per connected charging station (:mod:`evcs_sim`).  The ROS side calls :meth:`Csms.submit`
with one frame's ``SetChargingProfile`` payloads and their order (the bridge's: largest change
first); the set-points are written on the sockets back to back in that order, in one loop
callback (no task or await per station).  Each station has one call in flight at most (OCPP-J)
and gets the newest set-point only (a mailbox of depth one: a set-point superseded before it
went out is dropped, and nothing is queued across a disconnect).  A station answers with what it now applies in the answer's
``customData`` (``appliedW``, ``appliedVar``, ``frameSeq``), then reports the same power in a
``TransactionEvent`` (Updated, meter values), which the CSMS answers and cross-checks against
the answer (``meter_mismatches``).  The round ends on the answers: when every station that got
a set-point has answered, or ``answer_timeout_s`` has passed, its
:class:`~cms_ocpp_bridge.link.LinkRound` goes to the ``on_round`` callback (on the loop's thread).
Ending it on the answers rather than on the meter values halves the messages on the critical
path (measured on the loaded 2-core machine: round p50 of 19 stations 22 -> 18 ms).

Security profiles (OCPP 2.1 part 2, A00):

1. plain ``ws://`` with no authentication (allowed on loopback only, with a warning);
2. TLS (the run's CSMS certificate) + HTTP Basic auth, user = station id, password from the
   run's ``passwords.json`` (:mod:`cms_ocpp_bridge.pki`);
3. mutual TLS: a station certificate signed by the run's CA, common name = station id.

A refused station (wrong password, certificate of another CA or expired, unknown id, user or
certificate not matching the URL) is counted; where the CSMS can name it (profile 2, the id in
the URL), it is named in :meth:`Csms.stats`.  A TLS handshake that fails names nobody: it is
counted as ``tls_refused``.

Times: ``rtt_s`` is wall time (``time.perf_counter``) from the request leaving the CSMS to the
station's answer arriving.
"""

from __future__ import annotations

import asyncio
import dataclasses
import gc
import hmac
import itertools
import json
import logging
import threading
import time
import weakref
from datetime import datetime, timezone
from typing import Callable

import numpy as np

from .core import CmsError
from .link import MISSING, REJECTED, REPORTED, LinkRound
from .pki import Pki, check_password, server_ssl_context

SUBPROTOCOL = "ocpp2.1"
VENDOR_ID = "org.evshield"
#: The only address the CSMS listens on.
HOST = "127.0.0.1"

log = logging.getLogger("evshield.csms")


class LinkError(CmsError):
    """Bad link configuration, or the CSMS could not start."""


@dataclasses.dataclass(frozen=True)
class LinkConfig:
    """CSMS settings.

    Attributes
    ----------
    station_ids : tuple of str     stations in channel order (one per EVCS cluster)
    security_profile : {1, 2, 3}
    pki_dir : str or None          the run's PKI folder (profiles 2 and 3)
    port : int                     TCP port on 127.0.0.1 (0 = any free port)
    answer_timeout_s : float       wall time a round waits for its reports, s
    validate_every : int           schema-validate the first message of each kind and every n-th
                                   after it (0 = the first of each kind only)
    """

    station_ids: tuple
    security_profile: int = 2
    pki_dir: str | None = None
    port: int = 0
    answer_timeout_s: float = 0.25
    validate_every: int = 0

    def __post_init__(self):
        ids = tuple(self.station_ids)
        object.__setattr__(self, "station_ids", ids)
        if not ids:
            raise LinkError("the OCPP link needs at least one station")
        if len(set(ids)) != len(ids):
            raise LinkError("station ids must be unique")
        if self.security_profile not in (1, 2, 3):
            raise LinkError(f"security_profile must be 1, 2 or 3, got {self.security_profile}")
        if self.security_profile > 1 and not self.pki_dir:
            raise LinkError(f"security profile {self.security_profile} needs pki_dir")
        if not (0 <= int(self.port) <= 65535):
            raise LinkError(f"port must be in 0-65535, got {self.port}")
        if not (np.isfinite(self.answer_timeout_s) and self.answer_timeout_s > 0):
            raise LinkError(f"answer_timeout_s must be finite and > 0, got {self.answer_timeout_s}")
        if self.validate_every < 0:
            raise LinkError(f"validate_every must be >= 0, got {self.validate_every}")


def _validator(message_type: int, action: str):
    from ocpp.messages import get_validator

    return get_validator(message_type, action, "2.1")


class _Round:
    __slots__ = ("seq", "stamp_ns", "result", "waiting", "sent_at", "timer")

    def __init__(self, seq, stamp_ns, n):
        self.seq, self.stamp_ns = seq, stamp_ns
        self.result = LinkRound.empty(seq, stamp_ns, n)
        self.waiting: set[int] = set()
        self.sent_at = np.full(n, np.nan)
        self.timer = None


def _make_station_class():
    """The CSMS's view of one station (an ocpp ChargePoint), built on first use (ocpp import)."""
    from ocpp.messages import unpack
    from ocpp.routing import on
    from ocpp.v21 import ChargePoint, call_result
    from ocpp.v21.enums import Action, RegistrationStatusEnumType

    class Station(ChargePoint):
        def __init__(self, idx, sid, connection, csms):
            super().__init__(sid, connection, response_timeout=5)
            self.idx, self.csms = idx, csms
            self.booted = False
            self.mailbox = None                 # (seq, uid, json text) of the newest set-point
            self.inflight = None                # (seq, uid, timer) of the set-point out now
            self.reports = 0

        def offer(self, seq, uid, text):
            """Send this set-point now, or (one still awaiting its answer: OCPP allows one call
            in flight) keep it as the next, dropping an older one that never went out."""
            if self.inflight is None:
                self._send_setpoint(seq, uid, text)
                return
            if self.mailbox is not None:
                self.csms._drop(self.idx, self.mailbox[0])
                self.csms.counters["superseded"] += 1
            self.mailbox = (seq, uid, text)

        def _send_setpoint(self, seq, uid, text):
            """Write one set-point on the socket, here and now (no task, no await: a round's
            sends run back to back in one loop callback)."""
            conn = self._connection
            timer = asyncio.get_running_loop().call_later(self._response_timeout,
                                                          self._no_answer, uid)
            self.inflight = (seq, uid, timer)
            self.csms._sent(self.idx, seq)
            if not write_text(conn, text):
                self._no_answer(uid)

        def _no_answer(self, uid):
            """The set-point in flight got no answer in time (or could not be written)."""
            if self.inflight is None or self.inflight[1] != uid:
                return
            self.inflight[2].cancel()
            self.inflight = None
            self._send_next()

        def _send_next(self):
            item, self.mailbox = self.mailbox, None
            if item is not None:
                self._send_setpoint(*item)

        async def route_message(self, raw_msg):
            """The hot path (set-point answers and reports) without ocpp's generic (de)serialization,
            which costs about 1 ms per message; everything else goes through ocpp."""
            try:
                msg = json.loads(raw_msg)
                kind = msg[0]
            except (ValueError, TypeError, IndexError, KeyError):
                kind = None
            if kind in (3, 4) and len(msg) >= 3:               # CallResult / CallError
                if self.inflight is not None and msg[1] == self.inflight[1]:
                    seq, _, timer = self.inflight
                    timer.cancel()
                    self.inflight = None
                    self._on_result(seq, msg)
                    self._send_next()
                    return
            elif kind == 2 and len(msg) == 4 and msg[2] == "TransactionEvent" \
                    and isinstance(msg[3], dict) and isinstance(msg[3].get("customData"), dict):
                if self.csms._maybe_validate(2, "TransactionEvent", msg[3], strict=False):
                    self._on_meter_values(msg[3])
                    write_text(self._connection, f'[3,{json.dumps(msg[1])},{{}}]')
                    return
            self.csms._maybe_validate_incoming(raw_msg, unpack)
            await super().route_message(raw_msg)

        def _on_result(self, seq, resp):
            if resp[0] == 4:
                self.csms._call_error(self.idx, seq, resp)
            elif self.csms._maybe_validate(3, "SetChargingProfile", resp[2], strict=False):
                self._on_answer(seq, resp[2])

        def _on_meter_values(self, payload):
            """A TransactionEvent's meter values: what the station applies, as its answer said."""
            cd = payload["customData"]
            self.csms.counters["meter_reports"] += 1
            self.csms._meter(self.idx, cd.get("frameSeq"), payload)

        @on(Action.boot_notification, skip_schema_validation=True)
        def on_boot(self, **kw):
            self.booted = True
            self.csms._booted(self)
            return call_result.BootNotification(
                current_time=datetime.now(timezone.utc).isoformat(), interval=60,
                status=RegistrationStatusEnumType.accepted)

        @on(Action.status_notification, skip_schema_validation=True)
        def on_status(self, **kw):
            return call_result.StatusNotification()

        @on(Action.heartbeat, skip_schema_validation=True)
        def on_heartbeat(self, **kw):
            return call_result.Heartbeat(current_time=datetime.now(timezone.utc).isoformat())

        @on(Action.transaction_event, skip_schema_validation=True)
        def on_transaction_event(self, **kw):
            return call_result.TransactionEvent()        # Started / Ended (reports take the hot path)

        def _on_answer(self, seq, payload):
            """A set-point's answer: its ``customData`` says what the station applies now."""
            try:
                cd = payload["customData"]
                p, q = float(cd["appliedW"]), float(cd["appliedVar"])
                accepted = payload["status"] == "Accepted"
            except (KeyError, TypeError, ValueError):
                self.csms.counters["bad_reports"] += 1
                self.csms._drop(self.idx, seq)
                return
            self.reports += 1
            self.csms._report(self.idx, seq, p, q, accepted)

    return Station


class Csms:
    """OCPP 2.1 CSMS on 127.0.0.1 for the stations of :class:`LinkConfig` (see the module doc).

    Parameters
    ----------
    config : LinkConfig
    on_round : callable(LinkRound)   called on the CSMS thread when a round completes
    """

    def __init__(self, config: LinkConfig, on_round: Callable[[LinkRound], None]):
        self.config = config
        self.on_round = on_round
        self.n = len(config.station_ids)
        self.index = {sid: i for i, sid in enumerate(config.station_ids)}
        self.stations: list = [None] * self.n
        self.port = None
        self.loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._server = None
        self._rounds: dict[int, _Round] = {}
        self._seq_of_station = np.full(self.n, -1, dtype=np.int64)   # frame of the set-point in flight
        self._uids = itertools.count()
        self._validated: dict[tuple, int] = {}
        self._last_answer: dict[int, tuple] = {}   # station -> (seq, W, var) of its last answer
        self._booted_event = threading.Event()
        self.rtt_s: list[list[float]] = [[] for _ in range(self.n)]
        self.refusals: list[dict] = []
        self.counters = dict(connections=0, disconnects=0, boots=0, tls_refused=0,
                             auth_refused=0, superseded=0, timeouts=0, call_errors=0,
                             late_reports=0, validated=0, rounds=0,
                             invalid_messages=0, bad_reports=0, meter_reports=0,
                             meter_mismatches=0)
        self._passwords: dict[str, str] = {}
        self._ssl = None
        if config.security_profile > 1:
            pki = Pki(config.pki_dir)
            self._ssl = server_ssl_context(pki, mutual=config.security_profile == 3)
            if config.security_profile == 2:
                self._passwords = pki.passwords()
                missing = [s for s in config.station_ids if s not in self._passwords]
                if missing:
                    raise LinkError(f"no password for station(s) {missing[:3]} in {pki.passwords_file}")
                for s in config.station_ids:
                    check_password(self._passwords[s])
        logging.getLogger("ocpp").setLevel(logging.WARNING)
        logging.getLogger("websockets").setLevel(logging.CRITICAL)

    # ------------------------------------------------------------------ lifecycle

    def start(self, timeout_s: float = 10.0) -> int:
        """Start the loop thread and the server; return the port it listens on.

        Raises
        ------
        LinkError
            The server could not listen (port in use, ...).
        """
        ready = threading.Event()
        error: list[BaseException] = []

        def run():
            self.loop = new_event_loop()
            asyncio.set_event_loop(self.loop)
            try:
                self.loop.run_until_complete(self._listen())
            except BaseException as exc:      # reported to start()'s caller
                error.append(exc)
                ready.set()
                return
            ready.set()
            self.loop.run_forever()
            self.loop.run_until_complete(self._shutdown())
            self.loop.close()

        self._thread = threading.Thread(target=run, name="csms", daemon=True)
        self._thread.start()
        if not ready.wait(timeout_s):
            raise LinkError("the CSMS did not start in time")
        if error:
            raise LinkError(f"the CSMS could not listen on {HOST}:{self.config.port}: {error[0]}")
        return self.port

    def stop(self) -> None:
        if self.loop is not None and self._thread is not None and self._thread.is_alive():
            self.loop.call_soon_threadsafe(self.loop.stop)
            self._thread.join(5.0)

    def wait_booted(self, timeout_s: float, refusals_to_give_up: int = 3) -> list[str]:
        """Wait until every station has booted, or the missing ones have each been refused
        ``refusals_to_give_up`` times (the stations stop trying then), or ``timeout_s`` passed;
        return the missing ids."""
        deadline = time.monotonic() + timeout_s
        while True:
            missing = [sid for sid, st in zip(self.config.station_ids, self.stations)
                       if st is None or not st.booted]
            if not missing or time.monotonic() >= deadline:
                return missing
            self.stats_refusals_gc()
            named = [r["station"] for r in self.refusals if r["station"] is not None]
            unnamed = sum(1 for r in self.refusals if r["station"] is None)
            left = [sid for sid in missing if named.count(sid) < refusals_to_give_up]
            if len(left) * refusals_to_give_up <= unnamed:
                return missing
            self._booted_event.wait(min(0.05, max(0.0, deadline - time.monotonic())))
            self._booted_event.clear()

    def stats_refusals_gc(self) -> None:
        """Count refused TLS handshakes now (their connection objects are collected)."""
        gc.collect()

    def booted_count(self) -> int:
        return sum(1 for st in self.stations if st is not None and st.booted)

    async def _listen(self):
        from websockets.asyncio.server import ServerConnection, basic_auth, serve

        csms = self

        class Connection(ServerConnection):
            """Made at TCP accept; ``connection_made`` comes only after a TLS handshake that
            succeeded: one collected without it is a refused handshake."""

            def __init__(self, *a, **kw):
                super().__init__(*a, **kw)
                self._handshake = {"done": False}
                weakref.finalize(self, csms._connection_gone, self._handshake)

            def connection_made(self, transport):
                self._handshake["done"] = True
                super().connection_made(transport)

        kw = dict(subprotocols=[SUBPROTOCOL], compression=None, create_connection=Connection,
                  max_size=1 << 20)
        if self.config.security_profile == 1:
            log.warning("OCPP security profile 1: plain ws:// without authentication (loopback only)")
        else:
            kw["ssl"] = self._ssl
        if self.config.security_profile == 2:
            kw["process_request"] = basic_auth(realm="EV-Shield CSMS",
                                               check_credentials=self._check_credentials)
        self._server = await serve(self._handler, HOST, self.config.port, **kw)
        self.port = self._server.sockets[0].getsockname()[1]

    def _connection_gone(self, handshake: dict) -> None:
        if self._ssl is not None and not handshake["done"]:
            self.counters["tls_refused"] += 1
            self.refusals.append(dict(station=None, reason="tls handshake failed "
                                      "(certificate unknown, expired or absent)"))

    async def _shutdown(self):
        if self._server is not None:
            self._server.close()
            try:
                await asyncio.wait_for(self._server.wait_closed(), 2.0)
            except asyncio.TimeoutError:
                pass

    # ------------------------------------------------------------------ connections

    def _check_credentials(self, username: str, password: str) -> bool:
        want = self._passwords.get(username)
        ok = want is not None and hmac.compare_digest(want.encode(), password.encode())
        if not ok:
            self.counters["auth_refused"] += 1
            self.refusals.append(dict(station=username, reason="http 401: wrong password"
                                      if want is not None else "http 401: unknown station"))
        return ok

    def _refuse(self, sid, reason):
        self.refusals.append(dict(station=sid, reason=reason))
        self.counters["auth_refused"] += 1

    async def _handler(self, connection):
        sid = connection.request.path.strip("/").split("/")[-1]
        idx = self.index.get(sid)
        if idx is None:
            self._refuse(sid, "unknown station id")
            await connection.close(1008, "unknown station")
            return
        if connection.subprotocol != SUBPROTOCOL:
            self._refuse(sid, f"subprotocol {connection.subprotocol!r}, need {SUBPROTOCOL}")
            await connection.close(1002, "ocpp2.1 required")
            return
        prof = self.config.security_profile
        if prof == 2 and getattr(connection, "username", None) != sid:
            self._refuse(sid, f"basic-auth user {connection.username!r} is not the station in the URL")
            await connection.close(1008, "user does not match the station id")
            return
        if prof == 3:
            cn = _peer_cn(connection)
            if cn != sid:
                self._refuse(sid, f"certificate common name {cn!r} is not the station in the URL")
                await connection.close(1008, "certificate does not match the station id")
                return
        if self.stations[idx] is not None:
            self._refuse(sid, "already connected")
            await connection.close(1008, "already connected")
            return
        station = _station_class()(idx, sid, connection, self)
        self.stations[idx] = station
        self.counters["connections"] += 1
        try:
            await station.start()
        except Exception:                 # ConnectionClosed and anything the peer broke
            pass
        finally:
            if station.inflight is not None:
                station.inflight[2].cancel()
            self.stations[idx] = None
            self.counters["disconnects"] += 1
            self._disconnected(idx)

    def _booted(self, station) -> None:
        self.counters["boots"] += 1
        self._booted_event.set()

    def connected_mask(self) -> np.ndarray:
        """(n_st,) bool: stations connected and booted now (read from any thread)."""
        return np.array([st is not None and st.booted for st in self.stations], dtype=bool)

    # ------------------------------------------------------------------ rounds

    def submit(self, seq: int, stamp_ns: int, payloads: list, order=None) -> None:
        """Send frame ``seq``'s payloads (one per station; None = nothing for that station),
        in ``order`` (station indices; None: channel order).

        Thread-safe; the payload dicts are serialized here, so the caller may reuse them.
        """
        texts = []
        for i, payload in enumerate(payloads):
            if payload is None:
                texts.append(None)
                continue
            payload["customData"] = {"vendorId": VENDOR_ID, "frameSeq": int(seq),
                                     "frameStampNs": int(stamp_ns)}
            self._maybe_validate(2, "SetChargingProfile", payload)
            uid = f"{seq}.{i}.{next(self._uids)}"
            texts.append((uid, json.dumps([2, uid, "SetChargingProfile", payload],
                                          separators=(",", ":"))))
        order = range(self.n) if order is None else [int(i) for i in order]
        self.loop.call_soon_threadsafe(self._start_round, int(seq), int(stamp_ns), texts, order)

    def _start_round(self, seq, stamp_ns, texts, order):
        rnd = _Round(seq, stamp_ns, self.n)
        self._rounds[seq] = rnd
        for i in order:
            st, item = self.stations[i], texts[i]
            if item is None or st is None or not st.booted:
                continue
            rnd.waiting.add(i)
            st.offer(seq, *item)
        if not rnd.waiting:
            self._finish(rnd)
        else:
            rnd.timer = self.loop.call_later(self.config.answer_timeout_s, self._timeout, seq)

    def _sent(self, i, seq):
        rnd = self._rounds.get(seq)
        if rnd is not None:
            rnd.sent_at[i] = time.perf_counter()

    def _drop(self, i, seq):
        rnd = self._rounds.get(seq)
        if rnd is not None and i in rnd.waiting:
            rnd.waiting.discard(i)
            if not rnd.waiting:
                self._finish(rnd)

    def _report(self, i, seq, p_w, q_var, accepted):
        rnd = self._rounds.get(seq)
        if rnd is None or i not in rnd.waiting:
            self.counters["late_reports"] += 1
            return
        now = time.perf_counter()
        self._last_answer[i] = (seq, p_w, q_var)
        r = rnd.result
        r.status[i] = REPORTED if accepted else REJECTED
        r.p_w[i], r.q_var[i] = p_w, q_var
        r.rtt_s[i] = now - rnd.sent_at[i]
        if np.isfinite(r.rtt_s[i]):
            self.rtt_s[i].append(float(r.rtt_s[i]))
        rnd.waiting.discard(i)
        if not rnd.waiting:
            self._finish(rnd)

    def _meter(self, i, seq, payload) -> None:
        """Cross-check a TransactionEvent's meter values with the answer of the same frame."""
        want = self._last_answer.get(i)
        if want is None or seq is None or want[0] != seq:
            return
        try:
            values = {sv.get("measurand"): float(sv["value"])
                      for sv in payload["meterValue"][-1]["sampledValue"]}
        except (KeyError, IndexError, TypeError, ValueError):
            self.counters["bad_reports"] += 1
            return
        p = values.get("Power.Active.Import", 0.0)
        q = values.get("Power.Reactive.Import", 0.0)
        if abs(p - want[1]) > 1e-6 * max(1.0, abs(want[1])) or \
                abs(q - want[2]) > 1e-6 * max(1.0, abs(want[2])):
            self.counters["meter_mismatches"] += 1

    def _call_error(self, i, seq, resp):
        self.counters["call_errors"] += 1
        self._drop(i, seq)

    def _disconnected(self, i):
        for rnd in list(self._rounds.values()):
            if i in rnd.waiting:
                self._drop(i, rnd.seq)

    def _timeout(self, seq):
        rnd = self._rounds.get(seq)
        if rnd is not None and rnd.waiting:
            self.counters["timeouts"] += len(rnd.waiting)
            rnd.waiting.clear()
            self._finish(rnd)

    def _finish(self, rnd: _Round):
        if self._rounds.pop(rnd.seq, None) is None:
            return
        if rnd.timer is not None:
            rnd.timer.cancel()
        self.counters["rounds"] += 1
        self.on_round(rnd.result)

    # ------------------------------------------------------------------ validation

    def _maybe_validate(self, message_type: int, action: str, payload, strict: bool = True) -> bool:
        """Validate the first message of each (type, action) and every ``validate_every``-th after
        it against ocpp's OCPP 2.1 schema.  Invalid: :class:`LinkError` when ``strict`` (what we
        send), else counted and False (what a station sent)."""
        key = (message_type, action)
        k = self._validated.get(key, 0)
        self._validated[key] = k + 1
        every = self.config.validate_every
        if k == 0 or (every and k % every == 0):
            import jsonschema

            self.counters["validated"] += 1
            try:
                _validator(message_type, action).validate(payload)
            except jsonschema.ValidationError as exc:
                if strict:
                    raise LinkError(f"{action} payload invalid: {exc.message}") from None
                self.counters["invalid_messages"] += 1
                log.warning(f"a station's {action} failed validation: {exc.message}")
                return False
        return True

    def _maybe_validate_incoming(self, raw, unpack) -> None:
        try:
            msg = unpack(raw)
        except Exception:
            return                                # ocpp's route_message answers it
        action = getattr(msg, "action", None)
        if action is not None:
            self._maybe_validate(msg.message_type_id, action, msg.payload, strict=False)

    # ------------------------------------------------------------------ statistics

    def stats(self) -> dict:
        """Link statistics: per station rtt p50 / p99 / max (ms) and reports, counters, refusals."""
        self.stats_refusals_gc()
        per = []
        for sid, rtt in zip(self.config.station_ids, self.rtt_s):
            a = np.asarray(rtt) * 1e3
            per.append(dict(station=sid, reports=int(a.size),
                            rtt_p50_ms=float(np.percentile(a, 50)) if a.size else None,
                            rtt_p99_ms=float(np.percentile(a, 99)) if a.size else None,
                            rtt_max_ms=float(a.max()) if a.size else None))
        allr = np.concatenate([np.asarray(r) for r in self.rtt_s]) * 1e3 if self.n else np.zeros(0)
        summary = dict(rtt_p50_ms=float(np.percentile(allr, 50)) if allr.size else None,
                       rtt_p99_ms=float(np.percentile(allr, 99)) if allr.size else None,
                       rtt_max_ms=float(allr.max()) if allr.size else None)
        return dict(security_profile=self.config.security_profile, port=self.port,
                    stations=per, summary=summary, counters=dict(self.counters),
                    refusals=list(self.refusals))


def new_event_loop() -> asyncio.AbstractEventLoop:
    """uvloop's event loop (libuv; the link's per-message cost is mostly the loop's) — the
    standard one with EVSHIELD_UVLOOP=0."""
    import os

    if os.environ.get("EVSHIELD_UVLOOP", "1") != "0":
        import uvloop
        return uvloop.new_event_loop()
    return asyncio.new_event_loop()


def write_text(connection, text: str) -> bool:
    """Send ``text`` as one WebSocket text frame on ``connection`` without awaiting: websockets'
    Sans-I/O protocol frames it, the transport buffers it (at most one call and one answer per
    station are in flight, so the buffer stays small).  False if the connection is not open."""
    proto = connection.protocol
    if proto.state.name != "OPEN":           # websockets.protocol.State (not imported here:
        return False                          # the bridge with transport none never needs it)
    proto.send_text(text.encode())
    for data in proto.data_to_send():
        connection.transport.write(data)
    return True


def _peer_cn(connection) -> str | None:
    cert = connection.transport.get_extra_info("peercert") if connection.transport else None
    if not cert:
        return None
    for rdn in cert.get("subject", ()):
        for key, value in rdn:
            if key == "commonName":
                return value
    return None


_STATION = None


def _station_class():
    global _STATION
    if _STATION is None:
        _STATION = _make_station_class()
    return _STATION


__all__ = ["Csms", "LinkConfig", "LinkError", "HOST", "SUBPROTOCOL", "VENDOR_ID", "write_text"]
