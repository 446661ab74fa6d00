"""``evshield run --live`` / ``evshield replay --live``: a Foxglove WebSocket client watches the
running graph; the server listens on loopback only; a port in use is one line and exit 2.

The client speaks the Foxglove WebSocket protocol (``foxglove.websocket.v1``; foxglove-sdk
0.30.3 accepts only its successor ``foxglove.sdk.v1``, so both are offered, as the Foxglove app
does): it reads the server info and the channel advertisements, subscribes to the frequency
JSON channel and the raw PMU channel, and takes binary MessageData frames
(opcode 1, uint32 subscription id, uint64 log time in ns, payload).
"""

from __future__ import annotations

import asyncio
import json
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from itest_support import explain, scenario, subprocess_env

SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
FREQ = "/evshield/live/frequency_dev_hz"
PMU = "/evshield/pmu"
GENS = [f"G{n}" for n in range(30, 40)]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def listeners(port: int) -> list[str]:
    """Local addresses (hex, as in /proc/net/tcp*) of the LISTEN sockets on ``port``."""
    out = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            f = line.split()
            addr, hexport = f[1].rsplit(":", 1)
            if int(hexport, 16) == port and f[3] == "0A":
                out.append(addr)
    return out


def non_loopback_addresses() -> list[str]:
    """This machine's IPv4 addresses other than 127.x (may be empty in a sandbox)."""
    addrs = set()
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.connect(("192.0.2.1", 9))           # TEST-NET: no packet is sent
            addrs.add(s.getsockname()[0])
    except OSError:
        pass
    try:
        addrs.update(socket.gethostbyname_ex(socket.gethostname())[2])
    except OSError:
        pass
    return sorted(a for a in addrs if not a.startswith("127.") and a != "0.0.0.0")


async def watch(port: int, topics: list[str], deadline_s: float, proc=None) -> dict:
    """Connect (retrying while the server starts), subscribe to ``topics`` and return the
    server info, every advertised channel and the first message of each topic."""
    import websockets

    t_end = time.monotonic() + deadline_s
    ws = None
    while ws is None:
        if time.monotonic() > t_end:
            raise AssertionError(f"no Foxglove server on 127.0.0.1:{port}")
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"the command ended (exit {proc.returncode}) before a client "
                                 "could connect")
        try:
            ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS,
                                          open_timeout=2, max_size=None)
        except (OSError, asyncio.TimeoutError, websockets.InvalidHandshake):
            await asyncio.sleep(0.2)
    out = {"subprotocol": ws.subprotocol, "info": None, "channels": {}, "first": {},
           "listen": listeners(port)}
    subs: dict[int, str] = {}
    async with ws:
        while len(out["first"]) < len(topics):
            left = t_end - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no message on {sorted(set(topics) - set(out['first']))} "
                                     f"(channels {sorted(out['channels'])})")
            try:
                msg = await asyncio.wait_for(ws.recv(), min(left, 1.0))
            except asyncio.TimeoutError:
                continue
            if isinstance(msg, str):
                op = json.loads(msg)
                if op["op"] == "serverInfo":
                    out["info"] = op
                elif op["op"] == "advertise":
                    new = []
                    for ch in op["channels"]:
                        out["channels"][ch["topic"]] = ch
                        if ch["topic"] in topics:
                            subs[len(subs) + 1] = ch["topic"]
                            new.append({"id": len(subs), "channelId": ch["id"]})
                    if new:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
            elif msg[0] == 0x01:                  # MessageData
                sub, log_ns = struct.unpack_from("<IQ", msg, 1)
                out["first"].setdefault(subs[sub], (log_ns, bytes(msg[13:])))
    return out


def check_served(got: dict, port: int) -> None:
    """What every live server must have served (see the module docstring)."""
    assert got["subprotocol"] in SUBPROTOCOLS
    assert got["info"] is not None and got["info"]["op"] == "serverInfo"
    assert "time" in got["info"]["capabilities"]
    chans = got["channels"]
    for topic in ("/evshield/live/ev_power", "/evshield/live/attack_mw",
                  "/evshield/live/engagement", "/evshield/live/run_status", FREQ):
        assert chans[topic]["encoding"] == "json", topic
    for topic in (PMU, "/evshield/ev_command", "/evshield/ev_applied", "/evshield/attack",
                  "/evshield/run_status"):
        assert chans[topic]["encoding"] == "cdr" and chans[topic]["schemaEncoding"] == "ros2msg"
    assert chans[PMU]["schemaName"] == "sensor_msgs/msg/JointState"
    assert "MSG: std_msgs/Header" in chans[PMU]["schema"]
    # a frequency message: one field per generator, logged with its frame's sim time
    log_ns, payload = got["first"][FREQ]
    freq = json.loads(payload)
    assert set(GENS) <= set(freq) and all(abs(freq[g]) < 1.0 for g in GENS)
    assert log_ns == round(freq["t_s"] * 1e9)
    # the raw PMU frame: little-endian CDR, its log time = header.stamp
    log_ns, cdr = got["first"][PMU]
    sec, nsec = struct.unpack_from("<iI", cdr, 4)
    assert cdr[:2] == b"\x00\x01" and log_ns == sec * 1_000_000_000 + nsec
    # loopback only: the one listening socket is 127.0.0.1:port
    assert got["listen"] == ["0100007F"], got["listen"]


def check_not_reachable_elsewhere(port: int) -> None:
    for addr in non_loopback_addresses():
        with socket.socket() as s:
            s.settimeout(2.0)
            assert s.connect_ex((addr, port)) != 0, f"the live server answers on {addr}:{port}"


def write_scenario(tmp_path: Path, sc: dict) -> Path:
    tmp_path.mkdir(parents=True, exist_ok=True)
    path = tmp_path / f"{sc['name']}.yaml"
    path.write_text(yaml.safe_dump(sc), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def live_run(tmp_path_factory, real_gains):
    """``evshield run --live`` of a 20 s linear run, watched by a client while it runs."""
    from itest_support import DOMAINS

    tmp = tmp_path_factory.mktemp("live_run")
    domain = next(DOMAINS)
    path = write_scenario(tmp, scenario(domain, real_gains, name="live", duration_s=20.0))
    port = free_port()
    run_dir = tmp / "run"
    proc = subprocess.Popen([sys.executable, "-m", "evshield.cli", "run", str(path), "-o",
                             str(run_dir), "--quiet", "--live", "--port", str(port)],
                            env=subprocess_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=tmp)
    try:
        got = asyncio.run(watch(port, [FREQ, PMU], 150.0, proc))
        check_not_reachable_elsewhere(port)
        out, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return got, port, subprocess.CompletedProcess(proc.args, proc.returncode, out, err), run_dir


def test_run_live_serves_foxglove_on_loopback(live_run):
    got, port, proc, run_dir = live_run
    assert proc.returncode == 0, explain(proc, run_dir)
    check_served(got, port)
    assert listeners(port) == []                          # stopped with the run
    log = (run_dir / "logs" / "live.log").read_text()
    assert "subscribed to /evshield/pmu" in log and "unusable" in log


def test_replay_live_serves_the_recording(live_run, tmp_path, domain_id):
    _, _, proc, run_dir = live_run
    assert proc.returncode == 0, explain(proc, run_dir)
    port = free_port()
    # --wait-subscribers 1: the replay starts once the live node takes the PMU frames,
    # i.e. once a client watches a channel made from them
    rep = subprocess.Popen([sys.executable, "-m", "evshield.cli", "replay", str(run_dir),
                            "--live", "--port", str(port), "--domain-id", str(domain_id),
                            "--rate", "4", "--wait-subscribers", "1", "--quiet"],
                           env=subprocess_env(domain_id), stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    try:
        got = asyncio.run(watch(port, [FREQ, PMU], 90.0, rep))
        out, err = rep.communicate(timeout=120)
    finally:
        if rep.poll() is None:
            rep.kill()
            rep.communicate()
    assert rep.returncode == 0, err
    check_served(got, port)
    assert 0.0 <= json.loads(got["first"][FREQ][1])["t_s"] <= 20.0


def test_run_live_on_a_port_in_use_is_one_line_and_exit_2(tmp_path, domain_id, real_gains):
    path = write_scenario(tmp_path, scenario(domain_id, real_gains, name="busy", duration_s=6.0))
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        proc = subprocess.run([sys.executable, "-m", "evshield.cli", "run", str(path), "-o",
                               str(tmp_path / "run"), "--quiet", "--live", "--port", str(port)],
                              env=subprocess_env(), capture_output=True, text=True, timeout=120,
                              cwd=tmp_path)
        live = subprocess.run([sys.executable, "-m", "evshield.live", "--port", str(port)],
                              env=subprocess_env(domain_id), capture_output=True, text=True,
                              timeout=60)
    for p in (proc, live):
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2, p.stderr
        assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
        assert f"port {port}" in lines[0] and "in use" in lines[0]
    assert not (tmp_path / "run" / "bag" / "metadata.yaml").exists()   # nothing was started


@pytest.mark.parametrize("argv,match", [
    (["--port", "70000"], "0..65535"),
    (["--port", "x"], "invalid int"),
    (["--max-rate-hz", "0"], "1..200"),
    (["--priority", "high"], "invalid choice"),
], ids=["port-range", "port-type", "rate", "priority"])
def test_live_process_bad_options_are_one_line(argv, match, domain_id):
    p = subprocess.run([sys.executable, "-m", "evshield.live", *argv],
                       env=subprocess_env(domain_id), capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and match in p.stderr, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr
