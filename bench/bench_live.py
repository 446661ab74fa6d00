"""Slowdown of a lock-step run by the live Foxglove view (``evshield run --live``).

Goal: the run with ``--live`` takes at most 10 % more wall time than without.
Runs the linear plant (the fastest graph, so the largest relative cost) in
lock-step, alternately without and with ``--live``, ``--repeats`` times each,
and prints both wall times (the launcher's ``run.json``: start to finish,
discovery not counted), their medians, the ratio and the live process's CPU
seconds.  With ``--client json`` (the default) a WebSocket client in this
process subscribes to every JSON channel, as the layout's plots do; ``all``
also takes the raw CDR topics, ``none`` connects no client.  The client is
a viewer, not the live view: on the same two cores its CPU would be charged
to the live view, so it runs at idle priority (``SCHED_IDLE``, like the live
process itself) unless ``--client-priority normal``.

    python bench/bench_live.py [--duration 30] [--repeats 3] [--client json|all|none]
                               [--client-priority idle|normal] [--port 18765] [--domain-id 62]
"""

from __future__ import annotations

import asyncio
import json
import os
import statistics
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path

import yaml
from _common import LINEAR_MODEL, env, gain_file, run_arguments

GOAL = 1.10


class Client(threading.Thread):
    """A Foxglove WebSocket client: subscribes to the channels it is told and counts messages."""

    def __init__(self, port: int, mode: str, priority: str = "idle"):
        super().__init__(daemon=True)
        self.port, self.mode, self.priority = port, mode, priority
        self.counts: Counter = Counter()
        self.stop_event = threading.Event()
        self.error = ""

    def wanted(self, channel: dict) -> bool:
        return self.mode == "all" or channel["topic"].startswith("/evshield/live/")

    def run(self) -> None:
        if self.priority == "idle":      # this thread only (Linux: per-thread policy)
            try:
                os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
            except (AttributeError, OSError):
                pass
        try:
            asyncio.run(self._main())
        except Exception as exc:  # noqa: BLE001 - reported by the benchmark
            self.error = f"{type(exc).__name__}: {exc}"

    async def _main(self) -> None:
        import websockets

        while not self.stop_event.is_set():
            try:
                ws = await websockets.connect(
                    f"ws://127.0.0.1:{self.port}", open_timeout=2,
                    subprotocols=["foxglove.websocket.v1", "foxglove.sdk.v1"])
            except (OSError, asyncio.TimeoutError, websockets.InvalidHandshake):
                await asyncio.sleep(0.1)
                continue
            async with ws:
                await self._follow(ws)

    async def _follow(self, ws) -> None:
        import websockets

        topics: dict[int, str] = {}
        next_id = 0
        while not self.stop_event.is_set():
            try:
                msg = await asyncio.wait_for(ws.recv(), 0.2)
            except asyncio.TimeoutError:
                continue
            except websockets.ConnectionClosed:
                return
            if isinstance(msg, str):
                op = json.loads(msg)
                if op.get("op") == "advertise":
                    subs = []
                    for ch in op["channels"]:
                        if self.wanted(ch):
                            next_id += 1
                            topics[next_id] = ch["topic"]
                            subs.append({"id": next_id, "channelId": ch["id"]})
                    if subs:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            elif msg[:1] == b"\x01":
                (sub,) = struct.unpack_from("<I", msg, 1)
                self.counts[topics.get(sub, "?")] += 1


def scenario(a, tag: str) -> dict:
    return {"name": f"bench-live-{tag}", "duration_s": a.duration,
            "ros": {"domain_id": a.domain_id, "mode": "lockstep", "startup_timeout_s": 180.0,
                  "priority": a.priority},
            "plant": {"type": "linear", "model": str(LINEAR_MODEL)},
            "controller": {"gain_file": gain_file(a.gain_file)},
            "attack": {"type": "static", "start_s": 5.0, "magnitude_mw": 800.0}}


def run_once(a, out: Path, tag: str, live: bool) -> dict:
    """One ``evshield run``; returns its run.json plus ``live_cpu_s`` and ``client`` counts."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / "scenario.in.yaml"
    path.write_text(yaml.safe_dump(scenario(a, tag)), encoding="utf-8")
    run_dir = out / "run"
    cmd = [sys.executable, "-m", "evshield.cli", "run", str(path), "-o", str(run_dir), "--quiet"]
    client = None
    if live:
        cmd += ["--live", "--port", str(a.port)]
        if a.client != "none":
            client = Client(a.port, a.client, a.client_priority)
            client.start()
    try:
        proc = subprocess.run(cmd, env=env(), stdout=subprocess.DEVNULL)
    finally:
        if client is not None:
            client.stop_event.set()
            client.join(5)
    info = json.loads((run_dir / "run.json").read_text()) if (run_dir / "run.json").exists() else {}
    if proc.returncode != 0 or not info.get("ok"):
        sys.exit(f"bench: the {tag} run failed (exit {proc.returncode}); see {run_dir}")
    info["live_cpu_s"] = info.get("cpu_s", {}).get("live")
    info["client"] = dict(client.counts) if client else {}
    info["client_error"] = client.error if client else ""
    return info


def main() -> int:
    ap = run_arguments(__doc__, plant="linear", duration_s=30.0, domain_id=62)
    ap.add_argument("--repeats", type=int, default=3, help="runs of each kind (default 3)")
    ap.add_argument("--client", choices=("json", "all", "none"), default="json",
                    help="what a WebSocket client subscribes to during the live runs")
    ap.add_argument("--client-priority", choices=("idle", "normal"), default="idle",
                    help="CPU priority of the client thread (default idle)")
    ap.add_argument("--port", type=int, default=18765, help="live server port on 127.0.0.1")
    a = ap.parse_args()
    if a.plant != "linear":
        print("bench: note: --plant is ignored, the linear plant is the worst case",
              file=sys.stderr)
    if a.repeats < 1:
        sys.exit("bench: --repeats must be >= 1")
    root = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="evshield-bench-live-"))
    walls: dict[bool, list[float]] = {False: [], True: []}
    cpus, clients = [], []
    for k in range(a.repeats):
        for live in (False, True):
            tag = f"{'live' if live else 'base'}{k}"
            info = run_once(a, root / tag, tag, live)
            walls[live].append(float(info["wall_s"]))
            if live:
                cpus.append(info["live_cpu_s"])
                clients.append(info["client"])
                if info["client_error"]:
                    print(f"bench: client error: {info['client_error']}", file=sys.stderr)
            print(f"{tag:>6}: {info['sim_s']:.2f} s simulated in {info['wall_s']:.2f} s wall "
                  f"({info['rtf']:.2f}x)" + (f", live CPU {info['live_cpu_s']:.2f} s"
                                             if live and info["live_cpu_s"] is not None else "")
                  + (f", client got {sum(info['client'].values())} messages"
                     if live and a.client != "none" else ""), flush=True)
    base, live = statistics.median(walls[False]), statistics.median(walls[True])
    ratio = live / base
    print()
    print(f"linear plant, lock-step, {a.duration:g} s simulated, {a.repeats} runs each, "
          f"client: {a.client} ({a.client_priority} priority)")
    print(f"wall time without --live: {', '.join(f'{w:.2f}' for w in walls[False])} s "
          f"(median {base:.2f} s)")
    print(f"wall time with    --live: {', '.join(f'{w:.2f}' for w in walls[True])} s "
          f"(median {live:.2f} s)")
    print(f"slowdown {100 * (ratio - 1):+.1f} %  (goal <= {100 * (GOAL - 1):.0f} %: "
          f"{'met' if ratio <= GOAL else 'NOT met'})")
    known = [c for c in cpus if c is not None]
    if known:
        print(f"live process CPU: {statistics.median(known):.2f} s per run "
              f"({100 * statistics.median(known) / live:.0f} % of one core over the run, "
              "incl. start-up)")
    if clients and a.client != "none":
        last = clients[-1]
        print("client messages (last run): "
              + ", ".join(f"{t} {n}" for t, n in sorted(last.items())))
    print(f"run folders: {root}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
