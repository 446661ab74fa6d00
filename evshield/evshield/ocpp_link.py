"""A run over a real OCPP link (``ocpp.transport: websocket``): PKI, port, stations, results.

:func:`prepare` runs before the nodes start.  It makes the run's CA and certificates
(``<run>/pki``, keys 0600; or checks a PKI folder of the user's), picks a free port on
127.0.0.1, adds the link parameters to the CMS bridge's, writes the station configurations
(``<run>/pki/stations-<k>.json``, 0600: they hold the passwords) and returns the
``evcs_sim`` process specs.  :func:`collect` afterwards merges the CSMS's link statistics
(``<run>/link.json``) and the stations' reports (``<run>/evcs-<k>.json``) into one summary
for ``run.json`` and ``metrics.json``: delay per station (p50 / p99 / max), refused stations
named with their reason, rejections, reconnects.
"""

from __future__ import annotations

import json
import os
import socket
import sys
from pathlib import Path

import numpy as np

from .launcher import NodeSpec


class LinkSetupError(ValueError):
    """The link cannot be set up (a missing certificate, ...): one line, exit status 2."""


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _write_private(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)


def check_pki(sc):
    """The user's PKI folder (``ocpp.pki_dir``) as a :class:`~cms_ocpp_bridge.pki.Pki`, every
    file the security profile needs present.

    Raises
    ------
    LinkSetupError
        A certificate, key or the password file is missing.
    """
    from cms_ocpp_bridge.link import station_ids
    from cms_ocpp_bridge.pki import Pki

    profile = sc["ocpp.security_profile"]
    pki = Pki(sc.resolve("ocpp.pki_dir"))
    if profile == 1:
        return pki
    need = [pki.ca_file, pki.server_cert, pki.server_key]
    if profile == 3:
        need += [p for sid in station_ids(sc.case.ev_buses, sc["ocpp.stations_per_bus"])
                 for p in (pki.station_cert(sid), pki.station_key(sid))]
    if profile == 2:
        need.append(pki.passwords_file)
    missing = [str(p) for p in need if not p.is_file()]
    if missing:
        raise LinkSetupError(f"ocpp.pki_dir: certificate or key not found: {missing[0]}"
                             + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""))
    return pki


def prepare(sc, run_dir: Path, cms: dict, *, python: str = sys.executable) -> list[NodeSpec]:
    """Set up the link of a websocket run; updates ``cms`` (the bridge's parameters) in place.

    Raises
    ------
    LinkSetupError
        A PKI folder of the user's lacks a file, or the station settings are inconsistent.
    """
    from cms_ocpp_bridge.link import station_ids
    from cms_ocpp_bridge.pki import PkiError, make_pki

    per_bus = sc["ocpp.stations_per_bus"]
    profile = sc["ocpp.security_profile"]
    ev_buses = cms["ev_buses"]
    ids = station_ids(ev_buses, per_bus)
    faults = {f["station"]: f for f in sc["ocpp.station_faults"]}
    cred = {sid: f["credential"] for sid, f in faults.items() if "credential" in f}
    run_dir = Path(run_dir)
    pki_root = run_dir / "pki"
    if sc["ocpp.pki_dir"]:
        pki = check_pki(sc)
        pki_root.mkdir(parents=True, exist_ok=True)
    else:
        pki = make_pki(pki_root, ids, expired=[s for s, c in cred.items() if c == "expired_cert"])
    foreign = [s for s, c in cred.items() if c == "foreign_cert"]
    other = make_pki(run_dir / "pki-foreign", foreign, ca_name="Unknown CA") if foreign else None
    try:
        passwords = pki.passwords() if profile == 2 else {}
    except PkiError as exc:
        raise LinkSetupError(str(exc)) from None
    port = free_port()
    cms.update(transport="websocket", port=port, security_profile=profile,
               pki_dir=str(pki.root.resolve()), stations_per_bus=per_bus,
               answer_timeout_s=sc["ocpp.answer_timeout_s"],
               validate_every=sc["ocpp.validate_every"],
               link_stats_file=str((run_dir / "link.json").resolve()),
               stations_timeout_s=min(60.0, sc["ros.startup_timeout_s"]))
    cap_p = np.asarray(cms["ev_capacity_mw"], float)
    cap_q = np.asarray(cms.get("ev_capacity_mvar") or cap_p, float)
    stations = []
    for i, sid in enumerate(ids):
        b = i // per_bus
        f = faults.get(sid, {})
        st = {"id": sid, "bus": int(ev_buses[b]), "index": i,
              "limit_w": float(cap_p[b] / per_bus * 1e6), "limit_var": float(cap_q[b] / per_bus * 1e6),
              "baseline_w": 0.0, "password": None, "cert_file": None, "key_file": None,
              "reject_every": int(f.get("reject_every", 0)),
              "disconnect_after": int(f.get("disconnect_after", 0)),
              "offline_s": float(f.get("offline_s", 0.0))}
        if profile == 2:
            st["password"] = passwords.get(sid, "")
            if cred.get(sid) == "wrong_password":
                st["password"] = "wrong-password-" + "x" * 16
        if profile == 3:
            src = other if sid in foreign else pki
            st["cert_file"], st["key_file"] = str(src.station_cert(sid)), str(src.station_key(sid))
        stations.append(st)
    base = {"url": f"{'ws' if profile == 1 else 'wss'}://127.0.0.1:{port}",
            "security_profile": profile,
            "ca_file": str(pki.ca_file.resolve()) if profile > 1 else None,
            "passwords_file": None,
            "cluster_evs": int(cms.get("cluster_evs", 0)), "ev_rate_kw": float(cms.get("ev_rate_kw", 24.0)),
            "uncertainty": float(cms.get("uncertainty", 0.0)),
            "uncertainty_per_frame": bool(cms.get("uncertainty_per_frame", True)),
            "seed": int(cms.get("seed", 0)), "validity_s": 0.5, "expiry_ramp_s": 0.5,
            "reconnect_initial_s": 0.05, "reconnect_max_s": 2.0, "max_refusals": 3,
            "validate_every": sc["ocpp.validate_every"],
            "meter_report_delay_s": sc["ocpp.meter_report_delay_s"]}
    specs = []
    n_proc = min(sc["ocpp.processes"], len(stations))
    for k in range(n_proc):
        cfg = pki_root / f"stations-{k}.json"
        _write_private(cfg, json.dumps(dict(base, stations=stations[k::n_proc]), indent=1))
        specs.append(NodeSpec(f"evcs_sim{k}" if n_proc > 1 else "evcs_sim",
                              [python, "-m", "evcs_sim", "--config", str(cfg.resolve()),
                               "--report", str((run_dir / f"evcs-{k}.json").resolve())],
                              priority=sc["ros.priority"]))
    return specs


def collect(run_dir: Path) -> dict | None:
    """The link summary of a finished websocket run (None: not a websocket run).

    Returns
    -------
    dict with ``security_profile``, ``delay_ms`` (p50 / p99 / max over all reports),
    ``stations`` (per station: reports, rtt p50 / p99 / max ms, rejected, reconnects,
    fallbacks), ``refused`` (station, reason, who saw it), ``counters`` (the CSMS's).
    """
    run_dir = Path(run_dir)
    link_file = run_dir / "link.json"
    reports = sorted(run_dir.glob("evcs-*.json"))
    if not link_file.exists() and not reports:
        return None
    link = json.loads(link_file.read_text()) if link_file.exists() else {}
    st_reports = {}
    for r in reports:
        try:
            for st in json.loads(r.read_text()).get("stations", []):
                st_reports[st["id"]] = st
        except (OSError, ValueError):
            continue
    rejected = link.get("rejected_by_station", {})
    per = []
    for row in link.get("stations", []):
        sid = row["station"]
        rep = st_reports.get(sid, {})
        per.append(dict(row, rejected=int(rejected.get(sid, 0)),
                        reconnects=rep.get("reconnects"), fallbacks=rep.get("fallbacks"),
                        connected_at_end=rep.get("connected")))
    refused = [dict(r, seen_by="csms") for r in link.get("refusals", [])]
    for sid, rep in st_reports.items():
        for r in rep.get("refusals", []):
            refused.append(dict(station=sid, reason=r.get("reason", ""), seen_by="station"))
    return {"security_profile": link.get("security_profile"),
            "delay_ms": link.get("summary", {}), "stations": per, "refused": refused,
            "refused_stations": sorted({r["station"] for r in refused if r.get("station")}),
            "counters": link.get("counters", {}), "link_counters": link.get("link_counters", {})}


__all__ = ["check_pki", "prepare", "collect", "free_port", "LinkSetupError"]
