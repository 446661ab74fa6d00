"""The OCPP link alone: set-point rounds over WebSocket + TLS, beside the no-network bridge.

For 19 and for 76 stations (1 and 4 per EV bus), in one invocation: the CSMS of
``cms_ocpp_bridge`` (in this process, its own thread, as in the node) and the stations of
``evcs_sim`` (one separate process, as ``evshield run`` starts them) on 127.0.0.1.

* **back-to-back**: the next round is sent when the last one's reports are in (lock-step):
  set-point requests/s and the round's p50 / p99 / max, command in -> every report back;
* **paced**: rounds sent at a fixed cadence (realtime): 100, 50, 25 rounds/s; a cadence is
  sustained when >= 99 % of the rounds complete with every station's report and the round
  p99 stays within the period;
* **no network**: the bridge's own modelled path (``CmsBridge.process``: split, quantize,
  build the OCPP payloads) per frame, the reference;
* **station round trip** (19 stations): each station's request-out -> answer-in time, the
  delay a lock-step run stamps on its set-point, averaged over the round's stations; rounds
  8 ms apart (a plant step), CSMS and stations at ``SCHED_FIFO`` as in a run (where
  permitted), the stations in 1 and in 2 processes.

    python bench/bench_ocpp_link.py [--profile 2] [--rounds 500] [--seconds 5]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from cms_ocpp_bridge.core import CmsBridge, CmsConfig
from cms_ocpp_bridge.csms import Csms, LinkConfig
from cms_ocpp_bridge.link import LinkSession, station_ids
from cms_ocpp_bridge.pki import make_pki
from evshield.launcher import FIFO_PRIORITY
from evshield_base import contract

CADENCES_HZ = (100, 50, 25)


def bridge(per_bus: int) -> CmsBridge:
    cap = contract.default_ev_capacity_mw()
    return CmsBridge(CmsConfig(capacity_p_mw=cap, capacity_q_mvar=cap,
                               clusters_per_bus=np.full(cap.size, per_bus)))


def no_network_ms(per_bus: int, frames: int = 2000) -> np.ndarray:
    b = bridge(per_bus)
    rng = np.random.default_rng(0)
    u = rng.uniform(-5, 5, (frames, 2 * len(contract.EV_BUSES)))
    out = np.empty(frames)
    for k in range(frames):
        t0 = time.perf_counter()
        b.process(u[k])
        out[k] = time.perf_counter() - t0
    return out * 1e3


class Link:
    """CSMS here + one evcs_sim process with every station."""

    def __init__(self, per_bus: int, profile: int, work: Path, processes: int = 1):
        self.ids = station_ids(contract.EV_BUSES, per_bus)
        self.session = LinkSession(bridge(per_bus))
        pki = make_pki(work / "pki", self.ids)
        self.done = threading.Event()
        self.rounds: dict[int, float] = {}
        self.results: dict[int, object] = {}
        self.csms = Csms(LinkConfig(tuple(self.ids), security_profile=profile,
                                    pki_dir=str(pki.root), answer_timeout_s=1.0), self._on_round)
        port = self.csms.start()
        pw = pki.passwords()
        cap = contract.default_ev_capacity_mw()
        stations = [{"id": sid, "bus": contract.EV_BUSES[i // per_bus], "index": i,
                     "limit_w": cap[i // per_bus] / per_bus * 1e6,
                     "limit_var": cap[i // per_bus] / per_bus * 1e6, "baseline_w": 0.0,
                     "password": pw[sid] if profile == 2 else None,
                     "cert_file": str(pki.station_cert(sid)) if profile == 3 else None,
                     "key_file": str(pki.station_key(sid)) if profile == 3 else None}
                    for i, sid in enumerate(self.ids)]
        self.procs = []
        for k in range(processes):          # as evshield run splits them
            cfg = work / f"stations-{k}.json"
            cfg.write_text(json.dumps({"url": f"{'ws' if profile == 1 else 'wss'}://127.0.0.1:{port}",
                                       "security_profile": profile, "ca_file": str(pki.ca_file),
                                       "stations": stations[k::processes]}))
            os.chmod(cfg, 0o600)
            self.procs.append(subprocess.Popen([sys.executable, "-m", "evcs_sim", "--config",
                                                str(cfg)], stderr=subprocess.DEVNULL))
        missing = self.csms.wait_booted(60.0)
        if missing:
            self.close()
            raise SystemExit(f"bench_ocpp_link: {len(missing)} stations did not boot")

    def _on_round(self, rnd):
        self.rounds[rnd.seq] = time.perf_counter()
        self.results[rnd.seq] = rnd
        self.done.set()

    def send(self, seq: int, u: np.ndarray) -> float:
        t0 = time.perf_counter()
        self.csms.submit(seq, seq * 10_000_000, *self.session.payloads(
            seq, seq * 10_000_000, u, self.csms.connected_mask()))
        return t0

    def fifo(self) -> bool:
        """Every thread of this process and of the station processes at ``SCHED_FIFO`` 10, as
        ``ros.priority: fifo`` runs them; False where not permitted."""
        try:
            for pid in [os.getpid()] + [p.pid for p in self.procs]:
                for tid in os.listdir(f"/proc/{pid}/task"):
                    os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
            return True
        except (OSError, AttributeError):
            return False

    def close(self):
        self.csms.stop()
        for p in self.procs:
            p.terminate()
            p.wait(10)


def back_to_back(link: Link, rounds: int, seq0: int) -> tuple[np.ndarray, float]:
    rng = np.random.default_rng(1)
    lat = []
    t_start = time.perf_counter()
    for k in range(rounds):
        link.done.clear()
        t0 = link.send(seq0 + k, rng.uniform(-5, 5, 2 * len(contract.EV_BUSES)))
        link.done.wait(5.0)
        lat.append(link.rounds[seq0 + k] - t0)
    wall = time.perf_counter() - t_start
    return np.array(lat) * 1e3, rounds * len(link.ids) / wall


def station_rtt(link: Link, rounds: int, seq0: int, gap_s: float = 0.008) -> np.ndarray:
    """(rounds,) mean over the stations of each round's request-out -> answer-in time, ms."""
    rng = np.random.default_rng(3)
    for k in range(rounds):
        link.done.clear()
        link.send(seq0 + k, rng.uniform(-5, 5, 2 * len(contract.EV_BUSES)))
        link.done.wait(5.0)
        time.sleep(gap_s)
    return np.array([np.nanmean(link.results[seq0 + k].rtt_s) for k in range(rounds)]) * 1e3


def rtt_rows(profile: int, rounds: int) -> list[tuple[int, bool, np.ndarray]]:
    """Station round trips with the 19 stations in 1 and in 2 processes (in a child process
    each, so that SCHED_FIFO ends with it)."""
    out = []
    for n in (1, 2):
        r = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--rtt-only", str(n),
                            "--profile", str(profile), "--rounds", str(rounds)],
                           capture_output=True, text=True)
        if r.returncode != 0:
            raise SystemExit(f"bench_ocpp_link: the station round-trip run failed: {r.stderr.strip()[-300:]}")
        d = json.loads(r.stdout)
        out.append((n, d["fifo"], np.array(d["rtt_ms"])))
    return out


def _rtt_only(processes: int, profile: int, rounds: int) -> int:
    with tempfile.TemporaryDirectory(prefix="bench_ocpp_") as tmp:
        link = Link(1, profile, Path(tmp), processes)
        try:
            fifo = link.fifo()
            station_rtt(link, 50, 0)                            # warm-up
            rtt = station_rtt(link, rounds, 1000)
        finally:
            link.close()
    print(json.dumps({"fifo": fifo, "rtt_ms": rtt.tolist()}))
    return 0


def paced(link: Link, hz: float, seconds: float, seq0: int) -> dict:
    rng = np.random.default_rng(2)
    n = int(hz * seconds)
    period = 1.0 / hz
    sent = {}
    t_next = time.perf_counter()
    for k in range(n):
        now = time.perf_counter()
        if now < t_next:
            time.sleep(t_next - now)
        sent[seq0 + k] = link.send(seq0 + k, rng.uniform(-5, 5, 2 * len(contract.EV_BUSES)))
        t_next += period
    time.sleep(1.5)
    lat = np.array([(link.rounds[s] - t) * 1e3 for s, t in sent.items() if s in link.rounds])
    full = sum(1 for s in sent if s in link.results and (link.results[s].status != 2).all())
    p99 = float(np.percentile(lat, 99)) if lat.size else float("inf")
    return dict(hz=hz, rounds=n, complete=full, p50_ms=float(np.percentile(lat, 50)),
                p99_ms=p99, sustained=full >= 0.99 * n and p99 <= period * 1e3)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", type=int, default=2, choices=(1, 2, 3))
    ap.add_argument("--rounds", type=int, default=500, help="back-to-back rounds per size")
    ap.add_argument("--seconds", type=float, default=5.0, help="paced run per cadence, s")
    ap.add_argument("--rtt-only", type=int, metavar="PROCESSES", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.rtt_only:
        return _rtt_only(args.rtt_only, args.profile, args.rounds)
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_ocpp_") as tmp:
        for per_bus in (1, 4):
            ref = no_network_ms(per_bus)
            work = Path(tmp) / f"n{per_bus}"
            work.mkdir()
            link = Link(per_bus, args.profile, work)
            try:
                back_to_back(link, 50, 0)                       # warm-up
                lat, rps = back_to_back(link, args.rounds, 1000)
                paced_rows = [paced(link, hz, args.seconds, 100_000 * (j + 1))
                              for j, hz in enumerate(CADENCES_HZ)]
                stats = link.csms.stats()["counters"]
            finally:
                link.close()
            rows.append((len(link.ids), ref, lat, rps, paced_rows, stats))
    rtts = rtt_rows(args.profile, args.rounds)
    print(f"OCPP 2.1 link, security profile {args.profile}, CSMS + evcs_sim process(es) on 127.0.0.1, "
          f"{os.cpu_count()} cores")
    print()
    print("| stations | no network: bridge per frame p50 / p99 ms | link: requests/s | round p50 / p99 / max ms "
          "| sustained cadence (rounds/s) |")
    print("|---:|---:|---:|---:|---:|")
    for n, ref, lat, rps, paced_rows, _ in rows:
        ok = [r["hz"] for r in paced_rows if r["sustained"]]
        print(f"| {n} | {np.percentile(ref, 50):.3f} / {np.percentile(ref, 99):.3f} | {rps:,.0f} | "
              f"{np.percentile(lat, 50):.2f} / {np.percentile(lat, 99):.2f} / {lat.max():.2f} | "
              f"{max(ok) if ok else '< ' + str(min(CADENCES_HZ))} |")
    print()
    print("| stations | cadence rounds/s | rounds | complete | round p50 / p99 ms | sustained |")
    print("|---:|---:|---:|---:|---:|:-:|")
    for n, _, _, _, paced_rows, _ in rows:
        for r in paced_rows:
            print(f"| {n} | {r['hz']:g} | {r['rounds']} | {r['complete']} | {r['p50_ms']:.2f} / "
                  f"{r['p99_ms']:.2f} | {'yes' if r['sustained'] else 'no'} |")
    print()
    print("| station processes (19 stations) | scheduling | station round trip, mean of a round: p50 / p90 ms |")
    print("|---:|---|---:|")
    for n, fifo, rtt in rtts:
        print(f"| {n} | {'SCHED_FIFO ' + str(FIFO_PRIORITY) if fifo else 'normal (FIFO not permitted)'} | "
              f"{np.percentile(rtt, 50):.2f} / {np.percentile(rtt, 90):.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
