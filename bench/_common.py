"""Shared by the benchmarks: run a scenario through ``evshield run`` in a subprocess."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("evshield", "evshield_base", "offline_synthesis", "grid_sim_node", "observer_node", "defender_node",
            "cms_ocpp_bridge", "attacker_node")
GAIN_FILE = REPO / "offline_synthesis" / "offline_synthesis" / "gains" / "mixed_robust"
LINEAR_MODEL = REPO / "offline_synthesis" / "offline_synthesis" / "case" / "ieee39_linear.npz"

for _p in PACKAGES:          # the benchmark reads bags with evshield itself
    if str(REPO / _p) not in sys.path:
        sys.path.append(str(REPO / _p))

from evshield.launcher import PLANT_CPU_CHOICES, PRIORITIES, STARTS, ros_env  # noqa: E402, F401 - after the path set-up above; ros_env is for the benches


def env() -> dict:
    e = dict(os.environ)
    e["PYTHONPATH"] = os.pathsep.join([str(REPO / p) for p in PACKAGES]
                                      + ([e["PYTHONPATH"]] if e.get("PYTHONPATH") else []))
    e.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    return e


def run(sc: dict, out: Path | None) -> tuple[Path, dict]:
    """Run ``sc``; returns (run folder, run.json). Exits with the launcher's message on failure."""
    out = Path(out) if out else Path(tempfile.mkdtemp(prefix="evshield-bench-"))
    out.mkdir(parents=True, exist_ok=True)
    path = out / "scenario.in.yaml"
    path.write_text(yaml.safe_dump(sc), encoding="utf-8")
    run_dir = out / "run"
    proc = subprocess.run([sys.executable, "-m", "evshield.cli", "run", str(path), "-o",
                           str(run_dir)], env=env())
    info = json.loads((run_dir / "run.json").read_text()) if (run_dir / "run.json").exists() else {}
    if proc.returncode != 0:
        sys.exit(f"bench: the run failed (exit {proc.returncode}); see {run_dir}")
    return run_dir, info


def gain_file(arg: str | None) -> str:
    g = Path(arg) if arg else GAIN_FILE
    if not (g.exists() or any(g.with_name(g.name + e).exists() for e in (".npz", ".json"))):
        sys.exit(f"bench: gain file {g} does not exist (pass --gain-file)")
    return str(g)


def run_arguments(doc: str, plant: str, duration_s: float, domain_id: int) -> argparse.ArgumentParser:
    """The options every run benchmark takes: plant, duration, ROS domain, gain file, output."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--plant", choices=("andes", "linear"), default=plant)
    ap.add_argument("--duration", type=float, default=duration_s)
    ap.add_argument("--domain-id", type=int, default=domain_id)
    ap.add_argument("--gain-file")
    ap.add_argument("--priority", choices=PRIORITIES, default="fifo",
                    help="ros.priority of the run (default fifo: SCHED_FIFO for the chain)")
    ap.add_argument("--node-start", choices=STARTS, default="fork",
                    help="ros.node_start of the run (default fork: nodes forked from the "
                         "launcher's fork server)")
    ap.add_argument("--plant-cpu", type=lambda v: v if v in PLANT_CPU_CHOICES else int(v),
                    default="last", help="ros.plant_cpu of the run (default last: the plant on "
                                         "the highest CPU; none: any; or a CPU number)")
    ap.add_argument("--out", help="keep the run here (default: a temporary folder)")
    return ap


def attack1_scenario(a: argparse.Namespace, name: str, mode: str, priority: str) -> dict:
    """The run benchmarks' scenario: the paper's attack 1 (800 MW static on the case's attack
    buses at t = 5 s) against the gain file, no unmitigated twin, from the options of
    :func:`run_arguments` (plant, duration, ROS domain, gain file, node start, plant CPU)."""
    return {"name": name, "duration_s": a.duration, "compare_no_mitigation": False,
            "ros": {"domain_id": a.domain_id, "mode": mode, "startup_timeout_s": 180.0,
                    "priority": priority, "node_start": a.node_start, "plant_cpu": a.plant_cpu},
            "plant": {"type": a.plant, "model": str(LINEAR_MODEL)},
            "controller": {"gain_file": gain_file(a.gain_file)},
            "attack": {"type": "static", "start_s": 5.0, "magnitude_mw": 800.0}}


def add_priorities(ap: argparse.ArgumentParser) -> None:
    """``--priorities``: the ros.priority values a benchmark runs one after the other."""
    ap.add_argument("--priorities", default="normal,fifo",
                    help="comma-separated ros.priority values to run, in order")


def priority_list(text: str) -> list[str]:
    """``--priorities`` ("normal,fifo") as a list of ros.priority values; exits on a bad one."""
    out = [p.strip() for p in text.split(",") if p.strip()]
    if not out or any(p not in PRIORITIES for p in out):
        sys.exit(f"bench: --priorities takes fifo and/or normal, comma-separated, got {text!r}")
    return out


def machine_speed_ms() -> float:
    """Wall ms of a fixed pure-Python loop (best of 5): how fast this machine runs the
    interpreter right now.  This 2-core VM was seen to vary 2-3x within minutes, so each
    benchmark prints it beside its figures."""
    import time

    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        s = 0
        for i in range(300_000):
            s += i * i
        best = min(best, time.perf_counter() - t0)
    return best * 1e3



_WAKEUP_PROBE = r"""
import json, os, sys, time
period_s, n = float(sys.argv[1]), int(sys.argv[2])
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(sys.argv[3])))
    got = "SCHED_FIFO " + sys.argv[3]
except (OSError, AttributeError):
    got = "normal"
late, t = [], time.monotonic() + period_s
for _ in range(n):
    wait = t - time.monotonic()
    if wait > 0:
        time.sleep(wait)
    late.append((time.monotonic() - t) * 1e3)
    t += period_s
print(json.dumps({"got": got, "late_ms": late}))
"""


def wakeup_latency_ms(n: int = 2000, period_s: float = 0.01, priority: int = 10):
    """How late a bare thread wakes up on this machine: a process at ``SCHED_FIFO priority``
    (as the chain's nodes run; normal where not permitted) sleeps to ``n`` deadlines
    ``period_s`` apart and records its lateness.  The floor under any latency a graph of
    processes can show here: one wake-up, no message, no work.

    Returns (lateness ms, shape (n,); the scheduling it got).
    """
    import numpy as np

    out = subprocess.run([sys.executable, "-c", _WAKEUP_PROBE, str(period_s), str(n),
                          str(priority)], capture_output=True, text=True, check=True).stdout
    probe = json.loads(out)
    return np.array(probe["late_ms"]), probe["got"]


def fifo_or_normal(priority: int = 10) -> str:
    """Put this process at ``SCHED_FIFO priority`` (as ``ros.priority: fifo`` runs the chain)
    where permitted; returns the scheduling it got."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return f"SCHED_FIFO {priority}"
    except (OSError, AttributeError):
        return "normal"


def spin_for(executor, seconds: float) -> None:
    """Spin ``executor`` for ``seconds`` of wall time (both sides of new matches settle)."""
    import time

    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        executor.spin_once(timeout_sec=0.05)


def spin_until_stopped(executor, limit_s: float) -> None:
    """Spin ``executor`` until the process is told to stop (SIGINT / SIGTERM), at most ``limit_s``."""
    import time

    import rclpy
    from rclpy.executors import ExternalShutdownException

    deadline = time.monotonic() + limit_s
    try:
        while rclpy.ok() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
    except ExternalShutdownException:
        pass
