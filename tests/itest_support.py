"""Helpers of the integration tests (imported by conftest.py and the tests).

Every test gets its own ``ROS_DOMAIN_ID`` (``domain_id`` fixture, from
``EVSHIELD_TEST_DOMAIN_BASE``, default 64, upwards) with localhost-only
discovery, runs ``evshield run`` (or single nodes) as subprocesses, waits on
matched endpoint counts (the launcher and the plant count them) and reopens
the recorded bag afterwards.

Tests that judge mitigation numbers, or need a working defender, use the
committed gain file ``offline_synthesis/offline_synthesis/gains/mixed_robust``
and linear model ``offline_synthesis/offline_synthesis/case/ieee39_linear.npz``;
they are skipped, saying so, while those files are missing.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("evshield", "evshield_base", "offline_synthesis", "grid_sim_node", "observer_node", "defender_node",
            "cms_ocpp_bridge", "evcs_sim", "attacker_node")
GAIN_FILE = Path(os.environ.get("EVSHIELD_TEST_GAIN_FILE") or
                 REPO / "offline_synthesis" / "offline_synthesis" / "gains" / "mixed_robust")
"""The committed gain file; ``EVSHIELD_TEST_GAIN_FILE`` points elsewhere (development stand-ins)."""
LINEAR_MODEL = REPO / "offline_synthesis" / "offline_synthesis" / "case" / "ieee39_linear.npz"

class _Domains:
    """Test ROS domains ``EVSHIELD_TEST_DOMAIN_BASE`` (default 64) .. 101, handed out in turn
    and then again from the first: tests run one after another, and a domain comes back only
    after every other one was used, long after its previous test's nodes (and their discovery
    leases) are gone."""

    def __init__(self, base: int, last: int = 101):
        self.base, self.last = base, last
        self._next = base

    def take(self, n: int = 1) -> int:
        """First of ``n`` consecutive domains."""
        if n > self.last - self.base + 1:
            raise ValueError(f"only {self.last - self.base + 1} test domains")
        if self._next + n - 1 > self.last:
            self._next = self.base
        first, self._next = self._next, self._next + n
        return first

    def __iter__(self):
        return self

    def __next__(self) -> int:
        return self.take(1)


DOMAINS = _Domains(int(os.environ.get("EVSHIELD_TEST_DOMAIN_BASE", "64")))


def subprocess_env(domain_id: int | None = None) -> dict:
    """Environment of a subprocess: the repo's packages importable, the venv's ament index."""
    env = dict(os.environ)
    paths = [str(REPO / p) for p in PACKAGES]
    if env.get("PYTHONPATH"):
        paths.append(env["PYTHONPATH"])
    env["PYTHONPATH"] = os.pathsep.join(paths)
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    return env


def gain_file_present(p: Path = GAIN_FILE) -> bool:
    return p.exists() or any(p.with_name(p.name + e).exists() for e in (".npz", ".json"))


def scenario(domain: int, gain: Path, **over) -> dict:
    """The paper's attack 1 on the linear plant, shortened; ``over`` = nested overrides."""
    sc = {
        "name": "itest",
        "duration_s": 15.0,
        "ros": {"domain_id": domain, "mode": "lockstep", "startup_timeout_s": 90.0},
        "plant": {"type": "linear", "model": str(LINEAR_MODEL)},
        "controller": {"gain_file": str(gain)},
        "attack": {"type": "static", "start_s": 5.0, "magnitude_mw": 800.0,
                   "buses": [3, 4, 24, 29]},
    }
    for key, value in over.items():
        d = sc
        parts = key.split("__")
        for p in parts[:-1]:
            d = d.setdefault(p, {})
        d[parts[-1]] = value
    return sc


def run_evshield(sc: dict, tmp_path: Path, *extra: str, timeout: float = 420.0
                 ) -> tuple[subprocess.CompletedProcess, Path]:
    """``evshield run`` on ``sc`` into ``tmp_path/run``; returns (process, run folder)."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    path = tmp_path / f"{sc['name']}.yaml"
    path.write_text(yaml.safe_dump(sc), encoding="utf-8")
    run_dir = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "evshield.cli", "run", str(path), "-o",
                           str(run_dir), *extra], env=subprocess_env(), capture_output=True, text=True,
                          timeout=timeout, cwd=tmp_path)
    return proc, run_dir


def explain(proc: subprocess.CompletedProcess, run_dir: Path) -> str:
    """Output and node logs, for assertion messages."""
    logs = []
    for log in sorted((run_dir / "logs").glob("*.log")) if (run_dir / "logs").exists() else []:
        logs.append(f"--- {log.name}\n" + "\n".join(log.read_text(errors="replace").splitlines()[-15:]))
    return (f"exit {proc.returncode}\n--- stdout\n{proc.stdout[-3000:]}\n--- stderr\n"
            f"{proc.stderr[-3000:]}\n" + "\n".join(logs))


#: The counters by which a node says a lock-step frame went on without one of its inputs
#: (after a wall-clock wait, a resend or the CMS's held set-points): any of them non-zero in
#: a run without faults means the run is not the deterministic lock-step result.
IRREGULAR = {"observer": ("missing_inputs",),
             "grid_sim": ("resent_frames", "missed_deadlines", "late_inputs"),
             "cms_ocpp_bridge": ("stale_answers", "late_commands")}


def irregular_counters(run_dir: Path) -> dict[str, int]:
    """``{"node.counter": n}`` of :data:`IRREGULAR` that are not zero in a run's run.json
    (an open-loop run has no control room: only the plant's)."""
    import json
    run = json.loads((Path(run_dir) / "run.json").read_text())
    nodes = run["node_counters"]
    roles = [n for n in IRREGULAR if n in run["pids"]]          # the nodes the run started
    return {f"{n}.{k}": int(nodes[n][k]) for n in roles for k in IRREGULAR[n]
            if int(nodes[n][k])}


class Bag:
    """A recorded run read back with rosbags' AnyReader (after a recovery when needed)."""

    def __init__(self, bag_dir: Path):
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        self.path = bag_dir
        self.messages: dict[str, list] = {}
        self.raw: dict[str, list[bytes]] = {}
        with AnyReader([bag_dir], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
            for conn, _, data in r.messages():
                self.messages.setdefault(conn.topic, []).append(r.deserialize(data, conn.msgtype))
                self.raw.setdefault(conn.topic, []).append(bytes(data))

    def pmu(self):
        """(seq, t_s, f_hz (T, g)) of the PMU frames, sorted by seq."""
        from evshield_base import contract
        frames = sorted((contract.unpack_pmu(m, names=False)
                         for m in self.messages.get(contract.PMU.name, [])), key=lambda f: f.seq)
        return (np.array([f.seq for f in frames]), np.array([f.stamp_ns for f in frames]) / 1e9,
                np.vstack([f.f_hz for f in frames]) if frames else np.zeros((0, 0)))

    def commands(self):
        from evshield_base import contract
        return sorted((contract.unpack_ev_command(m, names=False)
                       for m in self.messages.get(contract.EV_COMMAND.name, [])),
                      key=lambda c: c.seq)

    def applied(self):
        from evshield_base import contract
        return sorted((contract.unpack_plant_input(m, names=False)
                       for m in self.messages.get(contract.EV_APPLIED.name, [])),
                      key=lambda c: c.seq)



def replay_and_listen(bag, domain_id: int, rate: float, expected: int, timeout_s: float = 120.0
                      ) -> tuple[subprocess.CompletedProcess, list[tuple[float, int]]]:
    """``evshield replay BAG --rate R`` of /clock and the PMU frames, heard by a listener node
    in this process; returns (the replay's process result, [(arrival monotonic s, seq)]).

    The listener uses the contract's QoS with a deep reader history: it spins in Python at
    several times real time, and with depth 10 a momentary stall of its executor dropped
    frames (seen in CI).  It waits for ``expected`` frames (at most 1 s) after the replay ends.
    """
    import time

    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from evshield_base import contract

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("replay_listener", context=ctx)
    got: list[tuple[float, int]] = []
    qos = contract.qos_profile(contract.PMU)
    qos.depth = max(2000, 2 * expected)
    node.create_subscription(contract.msg_class(contract.PMU), contract.PMU.name,
                             lambda m: got.append((time.monotonic(),
                                                   contract.unpack_pmu(m, names=False).seq)), qos)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    rep = subprocess.Popen([sys.executable, "-m", "evshield.cli", "replay", str(bag),
                            "--domain-id", str(domain_id), "--rate", str(rate),
                            "--topics", contract.CLOCK.name, contract.PMU.name,
                            "--wait-subscribers", "1", "--quiet"],
                           env=subprocess_env(domain_id), stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + timeout_s
        while rep.poll() is None and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end and len(got) < expected:
            ex.spin_once(timeout_sec=0.05)
        out, err = rep.communicate(timeout=10)
    finally:
        if rep.poll() is None:
            rep.kill()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return subprocess.CompletedProcess(rep.args, rep.returncode, out, err), got
