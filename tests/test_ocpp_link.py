"""The OCPP link on the wire: the CMS bridge's CSMS and real evcs_sim station processes.

The CSMS (:class:`cms_ocpp_bridge.csms.Csms`) runs in the test process, as in the node; the
stations are one ``python -m evcs_sim`` process set up by :func:`evshield.ocpp_link.prepare`
exactly as ``evshield run`` sets them up (PKI, passwords, certificates, station faults).
The last tests run the whole graph with ``ocpp.transport: websocket``.
"""

from __future__ import annotations

import json
import subprocess
import threading
import time

import numpy as np
import psutil
import pytest

from cms_ocpp_bridge.core import CmsBridge, CmsConfig
from cms_ocpp_bridge.csms import HOST, Csms, LinkConfig
from cms_ocpp_bridge.link import MISSING, REJECTED, REPORTED, LinkSession, station_ids
from evshield import ocpp_link
from evshield import scenario as scn
from evshield_base import contract
from itest_support import (GAIN_FILE, explain, gain_file_present, run_evshield, scenario,
                           subprocess_env)

MS = 1_000_000
N_EV = len(contract.EV_BUSES)


class Link:
    """CSMS here, the stations of ``ocpp`` (scenario overrides) in an evcs_sim process."""

    def __init__(self, tmp_path, boot=True, **ocpp):
        self.sc = scn.from_dict({"ocpp": {"transport": "websocket", **ocpp}})
        self.cms = {"ev_buses": list(contract.EV_BUSES),
                    "ev_capacity_mw": [float(c) for c in contract.default_ev_capacity_mw()]}
        specs = ocpp_link.prepare(self.sc, tmp_path, self.cms)
        per_bus = self.sc["ocpp.stations_per_bus"]
        self.ids = station_ids(contract.EV_BUSES, per_bus)
        cap = contract.default_ev_capacity_mw()
        self.session = LinkSession(CmsBridge(CmsConfig(
            capacity_p_mw=cap, capacity_q_mvar=cap, clusters_per_bus=np.full(N_EV, per_bus))),
            reject_hold_frames=5)
        self.rounds = {}
        self.cond = threading.Condition()
        self.csms = Csms(LinkConfig(tuple(self.ids), security_profile=self.cms["security_profile"],
                                    pki_dir=self.cms["pki_dir"], port=self.cms["port"],
                                    answer_timeout_s=0.5), self._on_round)
        self.csms.start()
        self.report = tmp_path / "evcs-0.json"
        self.proc = subprocess.Popen(specs[0].argv, env=subprocess_env(), stderr=subprocess.PIPE,
                                     text=True)
        self.missing = self.csms.wait_booted(30.0) if boot else None

    def _on_round(self, rnd):
        with self.cond:
            self.rounds[rnd.seq] = rnd
            self.cond.notify_all()

    def round(self, seq, stamp_ns, u):
        """Send frame ``seq`` and wait for its round."""
        self.csms.submit(seq, stamp_ns, *self.session.payloads(seq, stamp_ns, u,
                                                              self.csms.connected_mask()))
        with self.cond:
            assert self.cond.wait_for(lambda: seq in self.rounds, 5.0), f"round {seq} never ended"
        return self.rounds[seq], self.session.result(self.rounds[seq])

    def station_report(self):
        return {s["id"]: s for s in json.loads(self.report.read_text())["stations"]}

    def close(self):
        self.csms.stop()
        if self.proc.poll() is None:
            self.proc.terminate()
        self.proc.wait(10)


@pytest.fixture
def link(tmp_path):
    made = []

    def make(**ocpp):
        made.append(Link(tmp_path / f"link{len(made)}", **ocpp))
        return made[-1]
    yield make
    for lk in made:
        lk.close()


def u_bus(mw_per_bus: float) -> np.ndarray:
    u = np.zeros(2 * N_EV)
    u[0::2] = mw_per_bus
    return u


def test_profile2_rounds_carry_what_the_stations_report_and_the_measured_delay(link):
    lk = link(security_profile=2)
    assert lk.missing == []
    rnd, res = lk.round(0, 0, u_bus(2.0))    # within every bus's capacity (bus 12: 2.86 MW)
    assert (rnd.status == REPORTED).all()
    np.testing.assert_allclose(res.applied[0::2], 2.0, atol=1e-9)
    assert np.all(res.delay_s > 0) and np.all(res.delay_s < 0.5)
    np.testing.assert_allclose(res.delay_s[0::2], np.nanmax(rnd.rtt_s.reshape(N_EV, -1), axis=1))
    # each answer's power is repeated in a TransactionEvent's meter values, and they agree
    deadline = time.monotonic() + 3.0
    while lk.csms.counters["meter_reports"] < N_EV and time.monotonic() < deadline:
        time.sleep(0.02)
    assert lk.csms.counters["meter_reports"] >= N_EV
    assert lk.csms.counters["meter_mismatches"] == 0


def test_the_csms_listens_on_loopback_only(link):
    lk = link(security_profile=1)
    mine = [c for c in psutil.Process().net_connections(kind="inet")
            if c.status == psutil.CONN_LISTEN and c.laddr.port == lk.csms.port]
    assert mine and all(c.laddr.ip == HOST == "127.0.0.1" for c in mine)
    with pytest.raises(OSError):
        import socket
        with socket.create_connection((_non_loopback_address(), lk.csms.port), timeout=1.0):
            pass


def _non_loopback_address() -> str:
    for addrs in psutil.net_if_addrs().values():
        for a in addrs:
            if a.family.name == "AF_INET" and not a.address.startswith("127."):
                return a.address
    pytest.skip("no non-loopback IPv4 address on this machine")


def test_a_wrong_password_is_refused_counted_and_named(link):
    bad = "EVCS-B04-1"
    lk = link(security_profile=2, station_faults=[{"station": bad, "credential": "wrong_password"}])
    assert lk.missing == [bad]
    assert any(r["station"] == bad and "401" in r["reason"] for r in lk.csms.stats()["refusals"])
    rnd, _ = lk.round(0, 0, u_bus(1.0))
    assert rnd.status[lk.ids.index(bad)] == MISSING
    time.sleep(1.2)                                        # the stations' report (every 1 s)
    rep = lk.station_report()[bad]
    assert rep["refusals"] and "401" in rep["refusals"][0]["reason"] and not rep["connected"]


@pytest.mark.parametrize("credential", ["foreign_cert", "expired_cert"])
def test_an_unknown_or_expired_certificate_is_refused(link, credential):
    bad = "EVCS-B16-1"
    lk = link(security_profile=3, station_faults=[{"station": bad, "credential": credential}])
    assert lk.missing == [bad]
    stats = lk.csms.stats()
    assert stats["counters"]["tls_refused"] >= 1
    assert stats["counters"]["connections"] == N_EV - 1
    time.sleep(1.2)
    rep = lk.station_report()[bad]
    assert rep["refusals"] and "tls" in rep["refusals"][0]["reason"].lower()


def test_a_disconnect_expires_the_set_point_and_the_bus_share_moves(link):
    st = "EVCS-B03-2"
    lk = link(security_profile=2, stations_per_bus=2,
              station_faults=[{"station": st, "disconnect_after": 3, "offline_s": 30.0}])
    i = lk.ids.index(st)
    seq, t = 0, 0
    for _ in range(3):                                    # 3 accepted set-points: 2 MW each
        rnd, res = lk.round(seq, t, u_bus(4.0))
        seq, t = seq + 1, t + 10 * MS
    deadline = time.monotonic() + 5.0
    while lk.csms.connected_mask()[i] and time.monotonic() < deadline:
        time.sleep(0.02)
    assert not lk.csms.connected_mask()[i]
    rnd, res = lk.round(seq, t, u_bus(4.0))
    assert rnd.status[i] == MISSING
    # the disconnected station still applies its 2 MW (valid 0.5 s): its partner takes 2 MW
    assert res.applied[0] == pytest.approx(4.0)
    # 1.2 s later (validity 0.5 s + ramp 0.5 s) it has fallen back: the partner takes all 4 MW
    rnd, res = lk.round(seq + 1, t + 1200 * MS, u_bus(4.0))
    assert rnd.status[i] == MISSING
    assert res.applied[0] == pytest.approx(4.0)
    assert rnd.p_w[i - 1] == pytest.approx(4e6)


def test_a_reconnect_replays_nothing_stale(link):
    st = "EVCS-B20-1"
    lk = link(security_profile=2, station_faults=[{"station": st, "disconnect_after": 2,
                                                   "offline_s": 0.5}])
    i = lk.ids.index(st)
    seq = 0
    for _ in range(2):
        lk.round(seq, seq * 10 * MS, u_bus(1.0))
        seq += 1
    while lk.csms.connected_mask()[i]:
        time.sleep(0.01)
    offline = []
    while not lk.csms.connected_mask()[i]:                # rounds while it is away
        rnd, _ = lk.round(seq, seq * 10 * MS, u_bus(1.0))
        assert rnd.status[i] == MISSING
        offline.append(seq)
        seq += 1
        time.sleep(0.02)
    assert offline
    back = seq
    seen = []
    for _ in range(5):
        rnd, _ = lk.round(seq, seq * 10 * MS, u_bus(1.0))
        if rnd.status[i] != MISSING:
            seen.append(seq)
        seq += 1
    assert seen and min(seen) >= back
    assert lk.csms.counters["late_reports"] == 0           # no answer to an old frame came
    time.sleep(1.2)
    rep = lk.station_report()[st]
    assert rep["reconnects"] >= 1 and rep["boots"] >= 2
    assert rep["last_frame_seq"] >= back                     # (it drops again every 2)


def test_a_rejecting_station_is_counted_and_its_share_redispatched(link):
    st = "EVCS-B08-1"
    lk = link(security_profile=1, stations_per_bus=2,
              station_faults=[{"station": st, "reject_every": 1}])
    i = lk.ids.index(st)
    rnd, res = lk.round(0, 0, u_bus(2.0))
    assert rnd.status[i] == REJECTED
    assert lk.session.link.rejected_by_station[i] == 1
    rnd, res = lk.round(1, 10 * MS, u_bus(2.0))            # in the hold: its partner takes 2 MW
    assert rnd.status[i] == MISSING and rnd.p_w[i + 1] == pytest.approx(2e6)
    assert lk.session.link.counters.redispatched >= 1
    assert res.applied[2 * contract.EV_BUSES.index(8)] == pytest.approx(2.0)


# --------------------------------------------------------------------------- whole graph

needs_gain = pytest.mark.skipif(not gain_file_present(), reason=f"gain file {GAIN_FILE} missing")


@needs_gain
def test_a_lockstep_run_over_the_link_mitigates_and_records_the_link(tmp_path, domain_id):
    sc = scenario(domain_id, GAIN_FILE, duration_s=8.0, attack__start_s=2.0,
                  ocpp={"transport": "websocket", "security_profile": 2,
                        "station_faults": [{"station": "EVCS-B39-1", "credential": "wrong_password"}]})
    proc, run_dir = run_evshield(sc, tmp_path)
    assert proc.returncode in (0, 1), explain(proc, run_dir)
    run = json.loads((run_dir / "run.json").read_text())
    # the refused station is named, the run goes on with the other 18
    assert "EVCS-B39-1" in run["ocpp"]["refused_stations"], run["ocpp"]
    assert run["state"] == "finished", explain(proc, run_dir)
    m = json.loads((run_dir / "metrics.json").read_text())
    link = m["ocpp_link"]
    assert link["delay_ms"]["rtt_p50_ms"] > 0
    assert len([s for s in link["stations"] if s["reports"]]) == N_EV - 1
    assert m["overall"]["max_abs_dev_hz"] < 0.1          # unmitigated: about 0.3 Hz


def test_a_missing_certificate_or_a_bad_station_count_is_one_line_and_exit_2(tmp_path, domain_id):
    pki = tmp_path / "mypki"
    pki.mkdir()
    sc = scenario(domain_id, GAIN_FILE, ocpp={"transport": "websocket", "pki_dir": str(pki)})
    proc, _ = run_evshield(sc, tmp_path / "a", "--check")
    assert proc.returncode == 2 and "certificate or key not found" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    sc = scenario(domain_id, GAIN_FILE, ocpp={"transport": "websocket", "stations_per_bus": 0})
    proc, _ = run_evshield(sc, tmp_path / "b", "--check")
    assert proc.returncode == 2 and "stations_per_bus" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
