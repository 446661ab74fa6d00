"""evcs_sim against a small test CSMS on 127.0.0.1: boot, set-points, faults, security profiles, CLI."""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from ocpp.messages import Call
from websockets.asyncio.server import basic_auth

from cms_ocpp_bridge import pki as P
from cms_ocpp_bridge.core import ClusterQuantizer
from evcs_sim import main as cli
from evcs_sim.station import (NS_PER_S, EvcsConfigError, SetpointLogic, Simulator,
                              ValidationPolicy, parse_config)
from evcs_test_csms import TestCsms, power, until

REPO = Path(__file__).resolve().parents[2]
PYTHONPATH = os.pathsep.join(str(REPO / p) for p in
                             ("evcs_sim", "offline_synthesis", "evshield_base", "cms_ocpp_bridge"))
SID = "EVCS-B03-1"
UNIT = 10 * 24e3            # one cluster of 10 EVs x 24 kW, W


def station(sid=SID, index=0, **kw):
    return dict({"id": sid, "bus": 3, "index": index, "limit_w": 2.0e7, "limit_var": 2.0e7,
                 "baseline_w": 0.0}, **kw)


def config(url, stations=None, profile=1, **kw):
    obj = dict({"url": url, "security_profile": profile, "stations": stations or [station()],
                "reconnect_initial_s": 0.02, "reconnect_max_s": 0.1}, **kw)
    return parse_config(obj)


def run(coro, timeout=20.0):
    return asyncio.run(asyncio.wait_for(coro, timeout))


@contextlib.asynccontextmanager
async def simulator(cfg, report=None):
    sim = Simulator(cfg, report, report_period_s=0.1)
    await sim.start()
    try:
        yield sim
    finally:
        await sim.stop()


async def booted(csms, sid=SID, n=1):
    await until(lambda: len(csms.tx_events(sid, "Started")) >= n, what=f"{sid} boot {n}")
    return csms.cps[sid]


async def answered(csms, sid, frame_seq):
    """The TransactionEvent Updated reporting ``frame_seq``."""
    def find():
        return [kw for kw in csms.tx_events(sid) if kw["custom_data"].get("frame_seq") == frame_seq]
    await until(lambda: find(), what=f"report of frame {frame_seq}")
    return find()[0]


# --------------------------------------------------------------------------
# boot and set-points


def test_boot_sequence_order_and_fields():
    async def body():
        async with TestCsms() as csms:
            async with simulator(config(csms.url)) as sim:
                await booted(csms)
                rep = sim.report()
        acts = csms.actions(SID)
        assert [a for a, _ in acts[:4]] == ["BootNotification", "StatusNotification", "Heartbeat",
                                            "TransactionEvent"]
        boot, status, _, started = (kw for _, kw in acts[:4])
        assert boot["reason"] == "PowerUp"
        assert boot["charging_station"] == {"model": "EVShield-EVCS", "vendor_name": "EV-Shield",
                                            "serial_number": SID}
        assert (status["connector_status"], status["evse_id"], status["connector_id"]) == \
            ("Available", 1, 1)
        assert started["trigger_reason"] == "CablePluggedIn" and started["seq_no"] == 0
        assert started["transaction_info"] == {"transaction_id": f"{SID}-tx"}
        assert started["evse"] == {"id": 1}
        st = rep["stations"][0]
        assert st["connected"] and st["boots"] == 1 and st["reconnects"] == 0
        assert not st["gave_up"] and st["refusals"] == []
        # first message of each of the 4 kinds validated (request + response)
        assert rep["validated_messages"] == 8
    run(body())


@pytest.mark.parametrize("validate_every", [0, 1], ids=["fast-path", "ocpp-validated-path"])
def test_setpoint_accepted_and_reported_quantized(validate_every):
    base = 1.0e6

    async def body():
        async with TestCsms() as csms:
            cfg = config(csms.url, cluster_evs=10, ev_rate_kw=24.0, validate_every=validate_every,
                         stations=[station(baseline_w=base)])
            async with simulator(cfg) as sim:
                cp = await booted(csms)
                resp = await cp.setpoint(7, base + 500e3, 130e3)      # -> 2 clusters, 1 cluster
                tx = await answered(csms, SID, 7)
                resp2 = await cp.setpoint(8, base - 1.3e6, -10e3)     # -> -5 clusters, 0
                tx2 = await answered(csms, SID, 8)
                rep = sim.report()["stations"][0]
                validated = sim.report()["validated_messages"]
        assert resp.status == "Accepted" and resp2.status == "Accepted"
        assert tx["trigger_reason"] == "ChargingRateChanged" and tx["seq_no"] == 1
        assert tx["transaction_info"] == {"transaction_id": f"{SID}-tx"} and tx["evse"] == {"id": 1}
        assert tx["custom_data"] == {"vendor_id": "org.evshield", "frame_seq": 7, "accepted": True}
        assert power(tx) == pytest.approx((base + 2 * UNIT, UNIT))
        assert power(tx2) == pytest.approx((base - 5 * UNIT, 0.0))
        assert tx2["seq_no"] == 2
        assert rep["setpoints_accepted"] == 2 and rep["last_frame_seq"] == 8
        # boot: 4 kinds; then SetChargingProfile (first, or every one) and the reports
        assert validated == (10 if validate_every == 0 else 8 + 2 * 2 + 2 * 2)
    run(body())


@pytest.mark.parametrize("delay_s", [0.0, 0.2], ids=["at-once", "delayed"])
def test_meter_report_goes_out_its_delay_after_the_answer_and_the_newest_wins(delay_s):
    async def body():
        async with TestCsms() as csms:
            async with simulator(config(csms.url, meter_report_delay_s=delay_s)):
                cp = await booted(csms)
                t0 = time.monotonic()
                answers = [await cp.setpoint(k, k * 1e5, 0.0) for k in (1, 2, 3)]
                t3 = time.monotonic()
                last = await answered(csms, SID, 3)
                await asyncio.sleep(delay_s + 0.1)               # nothing else comes
        sent = [(kw, t) for _, s, a, kw, t in csms.log
                if s == SID and a == "TransactionEvent" and kw["event_type"] == "Updated"]
        return t0, t3, answers, last, sent

    t0, t3, answers, last, sent = run(body())
    assert all(a.status == "Accepted" for a in answers)
    frames = [kw["custom_data"]["frame_seq"] for kw, _ in sent]
    if delay_s == 0:
        assert frames == [1, 2, 3]
    else:
        assert t3 - t0 < delay_s                # the three answers came within one delay ...
        assert frames == [3]                    # ... so only the newest report went out,
        assert sent[0][1] - t0 >= delay_s       # a delay after the first answer
    assert [kw["seq_no"] for kw, _ in sent] == list(range(1, len(sent) + 1))
    assert power(last) == pytest.approx((3e5, 0.0))


@pytest.mark.parametrize("validate_every", [0, 1], ids=["fast-path", "ocpp-validated-path"])
def test_malformed_setpoint_is_rejected_not_fatal(validate_every):
    async def body():
        async with TestCsms() as csms:
            # every set-point's own report (none replaced by the next answer's)
            cfg = config(csms.url, validate_every=validate_every, meter_report_delay_s=0)
            async with simulator(cfg) as sim:
                cp = await booted(csms)
                await cp.setpoint(4, 2e5, 0.0)          # the first of its kind is validated
                payload = {"evseId": 0, "chargingProfile": {"id": 1},
                           "customData": {"vendorId": "org.evshield", "frameSeq": 5}}
                await cp._send(Call("bad-1", "SetChargingProfile", payload).to_json())
                ok = await cp.setpoint(6, 1e5, 0.0)     # the station still serves
                await answered(csms, SID, 6)
                rep = sim.report()["stations"][0]
                return ok, rep, csms.tx_events(SID)
    ok, rep, txs = run(body())
    assert ok.status == "Accepted" and rep["connected"]
    assert rep["setpoints_accepted"] == 2
    frames = [(t["custom_data"]["frame_seq"], t["custom_data"]["accepted"]) for t in txs]
    if validate_every:      # schema violation: ocpp answers a CallError, nothing applied
        assert rep["setpoints_rejected"] == 0
        assert frames == [(4, True), (6, True)]
    else:                   # fast path: Rejected (InvalidValue) and reported
        assert rep["setpoints_rejected"] == 1
        assert frames == [(4, True), (5, False), (6, True)]
        assert power(txs[1]) == pytest.approx((2e5, 0.0))   # frame 4's set-point kept


@settings(max_examples=300, deadline=None)
@given(x=st.floats(-3e7, 3e7), y=st.floats(-3e7, 3e7), half=st.integers(-90, 90),
       lim=st.sampled_from([1e6, 1.2e6, 2e7]))
def test_scalar_quantizer_equals_cluster_quantizer(x, y, half, lim):
    cfg = config("ws://127.0.0.1:9", cluster_evs=10, ev_rate_kw=24.0,
                 stations=[station(limit_w=lim, limit_var=lim)])
    logic = SetpointLogic(cfg.stations[0], cfg)
    ref = ClusterQuantizer(10, 24.0)
    for dp, dq in ((x, y), (half * UNIT / 2, -half * UNIT / 2), (lim, -lim)):
        if abs(dp) > lim or abs(dq) > lim:
            continue
        want = ref.quantize(np.array([dp]), np.array([dq]), lim, lim)
        assert logic.quantizer.quantize_one(dp, dq, lim, lim) == (float(want[0][0]), float(want[1][0]))


@pytest.mark.parametrize("per_frame", [True, False], ids=["per-frame", "once"])
def test_uncertainty_within_bounds(per_frame):
    u = 0.1

    async def body():
        async with TestCsms() as csms:
            cfg = config(csms.url, cluster_evs=10, uncertainty=u, uncertainty_per_frame=per_frame,
                         seed=3)
            async with simulator(cfg):
                cp = await booted(csms)
                out = []
                for k in range(6):
                    await cp.setpoint(k, 4 * UNIT, -2 * UNIT)
                    out.append(power(await answered(csms, SID, k)))
        p = np.array([o[0] for o in out]) / (4 * UNIT)
        q = np.array([o[1] for o in out]) / (-2 * UNIT)
        for f in (p, q):
            assert np.all((f >= 1 - u) & (f <= 1 + u))
            assert np.all(f != 1.0)
        assert not np.allclose(p, q)                       # separate factors for P and Q
        if per_frame:
            assert np.unique(p).size == p.size             # redrawn per set-point
        else:
            assert np.ptp(p) == 0 and np.ptp(q) == 0       # drawn once
    run(body())


def test_rejected_by_reject_every_and_by_limit_keeps_previous():
    async def body():
        async with TestCsms() as csms:
            cfg = config(csms.url, stations=[station(limit_w=1e6, limit_var=5e5, reject_every=3)],
                         meter_report_delay_s=0)        # every set-point's own report
            async with simulator(cfg) as sim:
                cp = await booted(csms)
                r = [await cp.setpoint(1, 1e5, 1e4), await cp.setpoint(2, 2e5, 2e4),
                     await cp.setpoint(3, 3e5, 3e4),          # 3rd: fault injection
                     await cp.setpoint(4, 2e6, 0.0),          # beyond limit_w
                     await cp.setpoint(5, 0.0, -6e5)]         # beyond limit_var
                txs = [await answered(csms, SID, k) for k in range(1, 6)]
                rep = sim.report()["stations"][0]
        assert [x.status for x in r] == ["Accepted", "Accepted", "Rejected", "Rejected", "Rejected"]
        assert [x.status_info["reason_code"] for x in r[2:]] == \
            ["FaultInjection", "InvalidValue", "InvalidValue"]
        assert [t["custom_data"]["accepted"] for t in txs] == [True, True, False, False, False]
        for t in txs[1:]:
            assert power(t) == pytest.approx((2e5, 2e4))     # the 2nd set-point stays
        assert rep["setpoints_accepted"] == 2 and rep["setpoints_rejected"] == 3
        assert rep["last_frame_seq"] == 2                    # the last accepted
    run(body())


def test_fallback_ramps_to_baseline_after_validity():
    base = 5e5

    async def body():
        async with TestCsms() as csms:
            cfg = config(csms.url, validity_s=0.2, expiry_ramp_s=0.1,
                         stations=[station(baseline_w=base, limit_w=1e6)])
            async with simulator(cfg) as sim:
                cp = await booted(csms)
                t0 = time.monotonic()
                await cp.setpoint(1, base + 4e5, 1e5)
                await cp.setpoint(2, base + 9e9, 0.0)               # rejected: reports what holds
                held = power(await answered(csms, SID, 2))
                held_at = time.monotonic() - t0
                await asyncio.sleep(0.35)                           # > validity + ramp
                fallbacks = sim.report()["stations"][0]["fallbacks"]
                await cp.setpoint(3, base + 9e9, 0.0)
                after = power(await answered(csms, SID, 3))
        assert held_at < 0.2
        assert held == pytest.approx((base + 4e5, 1e5))
        assert after == pytest.approx((base, 0.0))
        assert fallbacks == 1
    run(body())


def test_fallback_ramp_law():
    cfg = config("ws://127.0.0.1:9", validity_s=0.2, expiry_ramp_s=0.1,
                 stations=[station(baseline_w=100.0)])
    logic = SetpointLogic(cfg.stations[0], cfg)
    assert logic.offer(1100.0, -50.0, now_ns=0) is None
    t_until = int(0.2 * NS_PER_S)
    assert logic.applied(t_until) == pytest.approx((1100.0, -50.0))
    assert logic.applied(t_until + int(0.025 * NS_PER_S)) == pytest.approx((850.0, -37.5))
    assert logic.applied(t_until + int(0.1 * NS_PER_S)) == pytest.approx((100.0, 0.0))


# --------------------------------------------------------------------------
# connection loss


def test_disconnect_after_reconnects_and_sends_nothing_stale():
    offline = 0.3

    async def body():
        # three set-points back to back and a CSMS that answers reports slowly: the report of
        # frame 2 is still queued behind frame 1's when the station closes after frame 3
        async with TestCsms(tx_delay_s=0.1) as csms:
            cfg = config(csms.url, stations=[station(disconnect_after=3, offline_s=offline)])
            async with simulator(cfg) as sim:
                cp = await booted(csms)
                for k in (1, 2, 3):                     # 3rd accepted: station closes
                    await cp.setpoint_nowait(k, k * 1e5, 0.0)
                await until(lambda: sim.stations[0].counters.setpoints_accepted == 3,
                            what="3 set-points")
                t_closed = time.monotonic()
                cp2 = await booted(csms, n=2)
                t_reboot = [t for c, s, a, kw, t in csms.log if c == 2][0]
                await asyncio.sleep(0.1)                # anything stale would arrive now
                r3 = await cp2.setpoint(4, 4e5, 0.0)
                tx3 = await answered(csms, SID, 4)
                rep = sim.report()["stations"][0]
        assert cp2 is not cp and csms.conns == 2
        assert t_reboot - t_closed >= offline * 0.95
        conn2 = csms.actions(SID, conn_no=2)
        assert [a for a, _ in conn2[:4]] == ["BootNotification", "StatusNotification", "Heartbeat",
                                             "TransactionEvent"]
        frames2 = [kw["custom_data"]["frame_seq"] for kw in csms.tx_events(SID, conn_no=2)]
        assert frames2 == [4]                           # nothing from the first connection
        assert csms.tx_events(SID, "Started", conn_no=2)[0]["seq_no"] == 0
        assert tx3["seq_no"] == 1 and r3.status == "Accepted"
        assert power(tx3)[0] == pytest.approx(4e5)
        frames1 = [kw["custom_data"]["frame_seq"] for kw in csms.tx_events(SID, conn_no=1)]
        assert set(frames1) <= {1}                      # 2 was queued, 3 closed the connection
        assert rep["boots"] == 2 and rep["reconnects"] == 1 and rep["connected"]
        assert rep["setpoints_accepted"] == 4
    run(body())


def test_station_waits_for_csms_then_connects():
    """Connection refused (no CSMS yet) is retried with backoff and is not a refusal."""
    async def body():
        async with TestCsms() as csms:
            url = csms.url
        async with simulator(config(url, max_refusals=1)) as sim:
            await asyncio.sleep(0.3)
            rep = sim.report()["stations"][0]
        assert not rep["connected"] and not rep["gave_up"] and rep["refusals"] == []
    run(body())


# --------------------------------------------------------------------------
# security profiles 2 and 3


GOOD, BAD = "EVCS-B03-1", "EVCS-B04-1"


def test_profile2_wrong_password_refused_and_gives_up(tmp_path):
    pki = P.make_pki(tmp_path / "pki", [GOOD, BAD])
    passwords = pki.passwords()

    async def body():
        auth = basic_auth(realm="ocpp", check_credentials=lambda u, p: passwords.get(u) == p)
        async with TestCsms(ssl=P.server_ssl_context(pki, mutual=False), process_request=auth) as csms:
            cfg = config(csms.url, profile=2, ca_file=str(pki.ca_file),
                         passwords_file=str(pki.passwords_file), max_refusals=2,
                         stations=[station(GOOD, 0), station(BAD, 1, password="x" * 20)])
            async with simulator(cfg) as sim:
                await booted(csms, GOOD)
                await until(lambda: sim.stations[1].counters.gave_up, what="give up")
                rep = sim.report()["stations"]
        good, bad = rep
        assert good["connected"] and good["boots"] == 1 and good["refusals"] == []
        assert bad["gave_up"] and not bad["connected"] and bad["boots"] == 0
        assert len(bad["refusals"]) == 2
        assert all("http 401" in r["reason"] and "password" in r["reason"] for r in bad["refusals"])
        assert all(abs(r["t_wall"] - time.time()) < 30 for r in bad["refusals"])
        assert csms.actions(BAD) == []
    run(body())


def _profile3(tmp_path, bad_cert, bad_key, ca_file=None):
    pki = P.make_pki(tmp_path / "pki", [GOOD, BAD], expired=[BAD])

    async def body():
        async with TestCsms(ssl=P.server_ssl_context(pki, mutual=True)) as csms:
            cfg = config(csms.url, profile=3, ca_file=str(ca_file or pki.ca_file), max_refusals=2,
                         stations=[station(GOOD, 0, cert_file=str(pki.station_cert(GOOD)),
                                           key_file=str(pki.station_key(GOOD))),
                                   station(BAD, 1, cert_file=str(bad_cert(pki)),
                                           key_file=str(bad_key(pki)))])
            async with simulator(cfg) as sim:
                await until(lambda: sim.stations[1].counters.gave_up, what="give up")
                if ca_file is None:
                    await booted(csms, GOOD)
                rep = sim.report()["stations"]
        assert csms.actions(BAD) == []
        return rep
    return run(body())


def test_profile3_certificate_from_unknown_ca_refused(tmp_path):
    other = P.make_pki(tmp_path / "other", [BAD], ca_name="Unknown CA")
    good, bad = _profile3(tmp_path, lambda p: other.station_cert(BAD), lambda p: other.station_key(BAD))
    assert good["boots"] == 1 and good["refusals"] == []
    assert bad["gave_up"] and bad["boots"] == 0 and len(bad["refusals"]) == 2
    assert all(r["reason"].startswith("tls: certificate verify failed") for r in bad["refusals"])


def test_profile3_expired_certificate_refused(tmp_path):
    good, bad = _profile3(tmp_path, lambda p: p.station_cert(BAD), lambda p: p.station_key(BAD))
    assert good["boots"] == 1
    assert bad["gave_up"] and bad["boots"] == 0
    assert all(r["reason"].startswith("tls: certificate verify failed") for r in bad["refusals"])


def test_untrusted_server_certificate_refused(tmp_path):
    other = P.make_pki(tmp_path / "other", [GOOD, BAD], ca_name="Unknown CA")
    good, bad = _profile3(tmp_path, lambda p: p.station_cert(GOOD), lambda p: p.station_key(GOOD),
                          ca_file=other.ca_file)
    for st in (good, bad):
        assert st["gave_up"] and st["boots"] == 0
        assert all("certificate verify failed (server certificate" in r["reason"]
                   for r in st["refusals"])


# --------------------------------------------------------------------------
# configuration and validation policy


def test_validation_policy_first_then_every_nth():
    pol = ValidationPolicy(3)
    got = [pol.want("A") for _ in range(7)]
    assert got == [True, False, False, True, False, False, True]
    assert pol.want("B") and pol.validated_messages == 8
    pol0 = ValidationPolicy(0)
    assert [pol0.want("A") for _ in range(4)] == [True, False, False, False]


def _write(tmp_path, obj, name="stations.json"):
    p = tmp_path / name
    p.write_text(obj if isinstance(obj, str) else json.dumps(obj))
    return p


def _base(tmp_path, **kw):
    return dict({"url": "ws://127.0.0.1:8000", "security_profile": 1, "stations": [station()]}, **kw)


BAD_CONFIGS = {
    "bad-json": ("{not json", "not valid JSON"),
    "missing-url": ({"security_profile": 1, "stations": [station()]}, "url missing"),
    "missing-limit": ({"url": "ws://127.0.0.1:1", "security_profile": 1,
                       "stations": [{"id": SID, "bus": 3}]}, "limit_w missing"),
    "non-loopback": ({"url": "ws://csms.example:8000", "security_profile": 1,
                      "stations": [station()]}, "loopback"),
    "wrong-scheme": ({"url": "ws://127.0.0.1:8000", "security_profile": 2,
                      "stations": [station(password="p" * 20)]}, "wss://"),
    "short-password": ("PKI2", "16-40 bytes"),
    "missing-cert": ("PKI3", "not found"),
    "bad-uncertainty": ({"url": "ws://127.0.0.1:1", "security_profile": 1, "uncertainty": 1.5,
                         "stations": [station()]}, "uncertainty"),
    "negative-report-delay": ({"url": "ws://127.0.0.1:1", "security_profile": 1,
                               "meter_report_delay_s": -0.1, "stations": [station()]},
                              "meter_report_delay_s"),
    "duplicate-id": ({"url": "ws://127.0.0.1:1", "security_profile": 1,
                      "stations": [station(), station(index=1)]}, "duplicate"),
    "unknown-field": ({"url": "ws://127.0.0.1:1", "security_profile": 1, "validty_s": 1,
                       "stations": [station()]}, "unknown field"),
}


@pytest.mark.parametrize("case", list(BAD_CONFIGS), ids=list(BAD_CONFIGS))
def test_cli_bad_config_exits_2_with_one_line(tmp_path, capsys, case):
    obj, match = BAD_CONFIGS[case]
    if obj in ("PKI2", "PKI3"):
        pki = P.make_pki(tmp_path / "pki", [SID])
        if obj == "PKI2":
            obj = {"url": "wss://localhost:8000", "security_profile": 2, "ca_file": str(pki.ca_file),
                   "passwords_file": str(pki.passwords_file), "stations": [station(password="short")]}
        else:
            obj = {"url": "wss://127.0.0.1:8000", "security_profile": 3, "ca_file": str(pki.ca_file),
                   "stations": [station(cert_file=str(tmp_path / "nope.pem"),
                                        key_file=str(pki.station_key(SID)))]}
    path = _write(tmp_path, obj)
    assert cli.main(["--config", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("evcs_sim: error: ")
    assert match in err


def test_config_defaults_and_relative_paths(tmp_path):
    pki = P.make_pki(tmp_path / "pki", [SID])
    path = _write(tmp_path, {"url": "wss://localhost:8000/", "security_profile": 3,
                             "ca_file": "pki/ca.pem",
                             "stations": [station(cert_file=f"pki/stations/{SID}.pem",
                                                  key_file=f"pki/stations/{SID}.key")]})
    from evcs_sim.station import load_config
    cfg = load_config(path)
    assert cfg.url == "wss://localhost:8000" and cfg.validity_s == 0.5 and cfg.max_refusals == 3
    assert Path(cfg.ca_file) == tmp_path / "pki" / "ca.pem"
    assert Path(cfg.stations[0].cert_file).is_file()
    with pytest.raises(EvcsConfigError, match="password"):
        parse_config(_base(tmp_path, url="wss://127.0.0.1:1", security_profile=2,
                           ca_file=str(pki.ca_file)))


def _subprocess_env():
    env = dict(os.environ, PYTHONPATH=PYTHONPATH, OPENBLAS_NUM_THREADS="1")
    return env


def test_cli_missing_file_no_traceback(tmp_path):
    r = subprocess.run([sys.executable, "-m", "evcs_sim", "--config", str(tmp_path / "none.json")],
                       capture_output=True, text=True, env=_subprocess_env(), timeout=60)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("evcs_sim: error: cannot read config")
    assert "Traceback" not in r.stderr


def test_cli_sigterm_closes_writes_report_exits_0(tmp_path):
    report = tmp_path / "report.json"

    async def body():
        async with TestCsms() as csms:
            path = _write(tmp_path, _base(tmp_path, url=csms.url))
            proc = await asyncio.create_subprocess_exec(
                sys.executable, "-m", "evcs_sim", "--config", str(path), "--report", str(report),
                env=_subprocess_env(), stderr=asyncio.subprocess.PIPE)
            cp = await booted(csms)
            assert (await cp.setpoint(42, 1e5, 0.0)).status == "Accepted"
            await answered(csms, SID, 42)
            await until(report.is_file, what="periodic report")
            proc.send_signal(signal.SIGTERM)
            rc = await asyncio.wait_for(proc.wait(), 15)
            err = (await proc.stderr.read()).decode()
            await until(lambda: csms.conns == 1 and not _open(csms), what="connection closed")
        return rc, err
    rc, err = run(body(), timeout=40)
    assert rc == 0, err
    assert "Traceback" not in err
    rep = json.loads(report.read_text())
    st = rep["stations"][0]
    assert st["id"] == SID and st["bus"] == 3 and st["connected"] is False
    assert st["boots"] == 1 and st["setpoints_accepted"] == 1 and st["last_frame_seq"] == 42
    assert rep["validated_messages"] >= 10
    assert not list(tmp_path.glob(".report.json.*.tmp"))


def _open(csms):
    from websockets.protocol import State
    return [cp for cp in csms.cps.values() if cp._connection.state is not State.CLOSED]
