"""A small test CSMS (OCPP 2.1 server side) on 127.0.0.1 for the evcs_sim tests."""

from __future__ import annotations

import asyncio
import dataclasses
import datetime as dt
import itertools
import time

from ocpp.messages import Call
from ocpp.routing import on
from ocpp.v21 import ChargePoint, call_result
from websockets.asyncio.server import serve
from websockets.exceptions import ConnectionClosed

from cms_ocpp_bridge.core import build_request, request_payload


def _now():
    return dt.datetime.now(dt.timezone.utc).isoformat()


class CsmsChargePoint(ChargePoint):
    """One station's connection, as the CSMS sees it; every call is logged."""

    def __init__(self, sid, ws, server, conn_no):
        super().__init__(sid, ws)
        self.server = server
        self.conn_no = conn_no
        self._uid = itertools.count(1)

    def _log(self, action, kw):
        self.server.log.append((self.conn_no, self.id, action, kw, time.monotonic()))

    @on("BootNotification")
    def on_boot(self, **kw):
        self._log("BootNotification", kw)
        return call_result.BootNotification(current_time=_now(), interval=60,
                                            status=self.server.boot_status)

    @on("StatusNotification")
    def on_status(self, **kw):
        self._log("StatusNotification", kw)
        return call_result.StatusNotification()

    @on("Heartbeat")
    def on_heartbeat(self, **kw):
        self._log("Heartbeat", kw)
        return call_result.Heartbeat(current_time=_now())

    @on("TransactionEvent")
    async def on_tx(self, **kw):
        self._log("TransactionEvent", kw)
        if self.server.tx_delay_s and kw["event_type"] == "Updated":
            await asyncio.sleep(self.server.tx_delay_s)     # slow CSMS: reports queue up
        return call_result.TransactionEvent()

    async def setpoint(self, frame_seq, p_w, q_var, limit_w=2.0e7):
        """A SetChargingProfile (as cms_ocpp_bridge builds it, with customData) via ocpp's call()."""
        req = dataclasses.replace(build_request(0, 1, p_w, q_var, limit_w), custom_data={
            "vendor_id": "org.evshield", "frame_seq": frame_seq, "frame_stamp_ns": time.time_ns()})
        return await self.call(req)

    def _raw(self, frame_seq, p_w, q_var, limit_w):
        payload = request_payload(build_request(0, 1, p_w, q_var, limit_w))
        payload["customData"] = {"vendorId": "org.evshield", "frameSeq": frame_seq,
                                 "frameStampNs": time.time_ns()}
        return Call(f"raw-{next(self._uid)}", "SetChargingProfile", payload)

    async def setpoint_nowait(self, frame_seq, p_w, q_var, limit_w=2.0e7):
        """Send a SetChargingProfile without waiting for its answer (answers are discarded)."""
        await self._send(self._raw(frame_seq, p_w, q_var, limit_w).to_json())

    async def setpoint_raw(self, frame_seq, p_w, q_var, limit_w=2.0e7):
        """The same request from a prebuilt dict, without dataclasses or validation (benchmark)."""
        msg = self._raw(frame_seq, p_w, q_var, limit_w)
        async with self._call_lock:
            await self._send(msg.to_json())
            resp = await self._get_specific_response(msg.unique_id, 10)
        return resp.payload


class TestCsms:
    """Serves OCPP 2.1 on 127.0.0.1 (port 0); ``log`` holds (conn_no, id, action, kwargs, t)."""

    __test__ = False

    def __init__(self, ssl=None, process_request=None, boot_status="Accepted", tx_delay_s=0.0):
        self.ssl = ssl
        self.tx_delay_s = tx_delay_s
        self.process_request = process_request
        self.boot_status = boot_status
        self.log: list[tuple] = []
        self.cps: dict[str, CsmsChargePoint] = {}
        self.conns = 0
        self._server = None

    async def _handler(self, ws):
        self.conns += 1
        sid = ws.request.path.strip("/")
        cp = CsmsChargePoint(sid, ws, self, self.conns)
        self.cps[sid] = cp
        try:
            await cp.start()
        except ConnectionClosed:
            pass

    async def __aenter__(self):
        self._server = await serve(self._handler, "127.0.0.1", 0, subprotocols=["ocpp2.1"],
                                   ssl=self.ssl, process_request=self.process_request,
                                   compression=None)
        port = self._server.sockets[0].getsockname()[1]
        self.url = f"{'wss' if self.ssl else 'ws'}://127.0.0.1:{port}"
        return self

    async def __aexit__(self, *exc):
        self._server.close()
        await self._server.wait_closed()

    def actions(self, sid=None, conn_no=None):
        return [(a, kw) for c, s, a, kw, _ in self.log
                if (sid is None or s == sid) and (conn_no is None or c == conn_no)]

    def tx_events(self, sid=None, event_type="Updated", conn_no=None):
        return [kw for a, kw in self.actions(sid, conn_no)
                if a == "TransactionEvent" and kw["event_type"] == event_type]


async def until(pred, timeout=5.0, what="condition"):
    """Poll ``pred`` every 5 ms until true; fail after ``timeout`` s."""
    t_end = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > t_end:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.005)


def power(tx_kwargs):
    """(P_W, Q_var) of a TransactionEvent's meter value, as the CSMS handler receives it."""
    sv = tx_kwargs["meter_value"][0]["sampled_value"]
    got = {s["measurand"]: s["value"] for s in sv}
    return got["Power.Active.Import"], got["Power.Reactive.Import"]
