"""The launcher's part of fault injection: process faults at a sim time, by PID.

The nodes apply the data faults themselves (:mod:`evshield_base.faults`);
the launcher applies those that act on processes, when the plant's sim time
(``/clock``) reaches the fault's ``at_s``:

* ``kill``: SIGKILL the node; with ``restart_after_s`` start it again (same
  command line, log appended) that many wall seconds later, like launch's
  ``respawn``;
* ``signal``: SIGINT / SIGTERM / SIGKILL to the recorder (its bag must stay
  readable);
* ``stall``: SIGSTOP the plant for ``duration_s`` wall seconds, then SIGCONT
  (realtime mode: the other nodes see no frames meanwhile);
* ``forge``: a second publisher on ``/evshield/ev_command`` or
  ``/evshield/attack`` (:mod:`evshield.forger`), started with the other nodes
  but without the run's key, sends forged set-points from ``at_s`` on.

Every action is recorded (:attr:`FaultDriver.log`) for ``run.json``.
"""

from __future__ import annotations

import signal
import sys
import time

from .launcher import NodeProcess, NodeSpec, ProcessGroup

#: Roles whose death the graph survives (their consumers have a safe state); the
#: plant's or the recorder's death ends the run.
SURVIVABLE = ("observer", "defender", "cms_ocpp_bridge", "attacker")


class FaultDriver:
    """Applies the process faults of a run (``Fault`` objects of kinds kill, signal, stall, forge).

    Parameters
    ----------
    faults : sequence of evshield_base.faults.Fault
    group : ProcessGroup
    python : str            interpreter for the forger
    note : callable         progress messages
    """

    def __init__(self, faults, group: ProcessGroup, python: str = sys.executable, note=print):
        self.pending = sorted((f for f in faults if f.kind in ("kill", "signal", "stall", "forge")),
                              key=lambda f: f.start_s)
        self.group = group
        self.python = python
        self.note = note
        self.log: list[dict] = []
        self._later: list[tuple[float, str, object]] = []   # (wall time, action, arg)
        self.on_purpose: set[str] = set()                   # roles ended by a fault
        self.forgers: list[NodeProcess] = []

    @property
    def forged_topics(self) -> list[str]:
        return [f["topic"] for f in self.pending if f.kind == "forge"] + [
            e["topic"] for e in self.log if e["kind"] == "forge"]

    def restarts(self, role: str) -> int:
        """How many times a fault restarts ``role`` (extra publishers the graph may show)."""
        return sum(1 for f in self.pending + [e.get("_fault") for e in self.log]
                   if f is not None and f.kind == "kill" and f["node"] == role
                   and f["restart_after_s"] is not None)

    def _record(self, fault, sim_s: float, **extra) -> dict:
        entry = {"kind": fault.kind, **fault.keys, "injected_sim_s": round(sim_s, 6),
                 "wall_ns": time.time_ns(), **extra}
        self.log.append(entry)
        entry["_fault"] = fault
        return entry

    def tick(self, sim_s: float) -> None:
        """Apply what is due at sim time ``sim_s`` (and wall-delayed restarts / resumes)."""
        now = time.monotonic()
        for item in [x for x in self._later if x[0] <= now]:
            self._later.remove(item)
            _, action, arg = item
            if action == "restart":
                node, entry = arg
                node.expected_exit = False
                node.start(append=True)
                entry["restarted_pid"] = node.pid
                entry["restarted_wall_ns"] = time.time_ns()
                self.on_purpose.discard(node.name)
                self.note(f"fault injection: restarted {node.name} (pid {node.pid})")
            elif action == "cont":
                arg.signal(signal.SIGCONT)
                self.note(f"fault injection: resumed {arg.name}")
        while self.pending and self.pending[0].start_s <= sim_s:
            self._apply(self.pending.pop(0), sim_s, now)

    def _apply(self, fault, sim_s: float, now: float) -> None:
        if fault.kind in ("kill", "signal"):
            victim = self.group[fault["node"]]
            sig = signal.SIGKILL if fault.kind == "kill" else getattr(signal, fault["signal"])
            entry = self._record(fault, sim_s, pid=victim.pid)
            victim.expected_exit = True
            self.on_purpose.add(victim.name)
            victim.signal(sig)
            victim.wait(2.0 if sig == signal.SIGKILL else 10.0)
            self.note(f"fault injection: {sig.name} to {victim.name} (pid {victim.pid}) at "
                      f"t = {sim_s:.2f} s")
            if fault.kind == "kill" and fault["restart_after_s"] is not None:
                self._later.append((now + fault["restart_after_s"], "restart", (victim, entry)))
        elif fault.kind == "stall":
            plant = self.group["grid_sim"]
            self._record(fault, sim_s, pid=plant.pid)
            plant.signal(signal.SIGSTOP)
            self._later.append((now + fault["duration_s"], "cont", plant))
            self.note(f"fault injection: plant stopped for {fault['duration_s']:g} s at "
                      f"t = {sim_s:.2f} s")
        elif fault.kind == "forge":
            proc = self.group[f"forger_{fault['topic']}"]
            self._record(fault, sim_s, pid=proc.pid)
            self.note(f"fault injection: forger on {fault['topic']} sends from t = {sim_s:.2f} s")

    def start_forgers(self) -> None:
        """Start the forgers of the run now (they send from their ``at_s`` on)."""
        for fault in self.pending:
            if fault.kind != "forge":
                continue
            spec = NodeSpec(f"forger_{fault['topic']}", [
                self.python, "-m", "evshield.noderun", "evshield.forger", "--ros-args",
                "-p", f"topic:={fault['topic']}", "-p", f"from_s:={float(fault['at_s'])}"],
                ros_node="evshield_forger")
            proc = NodeProcess(spec, self.group.nodes[0].log_path.parent,
                               _without_key(self.group.nodes[0].env))
            proc.start()
            self.forgers.append(proc)
            self.group.nodes.append(proc)

    def records(self) -> list[dict]:
        """The log without internal fields (for run.json)."""
        return [{k: v for k, v in e.items() if not k.startswith("_")} for e in self.log]


def _without_key(env: dict) -> dict:
    from evshield_base.auth import KEY_ENV
    return {k: v for k, v in env.items() if k != KEY_ENV}


__all__ = ["FaultDriver", "SURVIVABLE"]
