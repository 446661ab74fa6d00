"""One ``evshield run``: scenario -> node processes -> bag -> metrics, JSON and PNG.

Sequence of :func:`run_once`:

1. write one parameter file per node under ``<run>/params/`` (from the
   scenario, :func:`node_parameters`), make ``<run>/logs`` and ``<run>/bag``;
2. start the recorder, then every node, each its own process
   (:mod:`evshield.launcher`), with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
   and the scenario's ``ROS_DOMAIN_ID``;
3. wait until every topic of the graph has its expected publishers and
   subscribers (:meth:`evshield.rungraph.RunGraph.wait_ready`, counts, no
   sleeps) -- the plant additionally waits for its own matched PMU
   subscribers -- then latch ``start`` on ``/evshield/run_control``;
4. follow ``/clock`` and ``/evshield/run_status`` until the plant reports
   ``finished`` (it has reached ``duration_s``), applying the process faults
   of ``faults.inject`` on the way (:mod:`evshield.fault_driver`).  If the
   plant or the recorder exits before that, the run stops with its name and
   last log lines; the other nodes' consumers have a safe state, so the run
   goes on to its end without them (and fails at the end, naming them,
   unless a fault ended them on purpose);
5. shut down: plant first, the other nodes, the recorder last (SIGINT, then
   SIGTERM, then SIGKILL, by PID); remove the Fast DDS shared-memory files
   of killed participants;
6. read the bag back: metrics JSON and the generator-frequency PNG.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Callable

import yaml

from evshield_base import contract
from . import install_tree
from .fault_driver import SURVIVABLE, FaultDriver
from .launcher import (FIFO_PRIORITY, OFF_CHAIN_FIFO_PRIORITY, CpuLatencyRequest, LaunchError,
                       NodeSpec, ProcessGroup, ShmJanitor, describe_returncode, plant_cpus, ros_env)
from .scenario import Scenario

#: role -> Python module whose ``main()`` runs the node.
NODE_MODULES = {
    "grid_sim": "grid_sim_node.node",
    "observer": "observer_node.node",
    "defender": "defender_node.node",
    "cms_ocpp_bridge": "cms_ocpp_bridge.node",
    "attacker": "attacker_node.node",
    "recorder": "evshield.recorder",
}
#: Order in which the roles' processes start: the recorder first, so it sees every endpoint.
START_ORDER = ("recorder",) + tuple(r for r in NODE_MODULES if r != "recorder")
#: ROS node name of each role (params files are keyed ``/**`` so names are not needed there).
ROS_NODE_NAMES = {**{v: v for v in contract.NODE_NAMES.values()},
                  "recorder": "evshield_recorder"}

#: ``SCHED_FIFO`` priority of a role under ``ros.priority: fifo`` other than :data:`FIFO_PRIORITY`:
#: the attacker's answer is not on the control chain (the plant needs it by the frame's end),
#: so the chain's wake-ups come first (bench/bench_rtf.py: graph wall / plant integration
#: 1.78-1.87x -> 1.75-1.78x, README *Where a frame's time goes*)
RT_PRIORITIES = {"attacker": OFF_CHAIN_FIFO_PRIORITY}

SHUTDOWN_ORDER = ("grid_sim", "recorder")   # plant first, recorder last, the rest together
#: The control room's roles: an open-loop run (``controller.open_loop``) starts none of them.
CONTROL_ROOM = ("observer", "defender", "cms_ocpp_bridge")


def run_roles(sc: Scenario) -> tuple[str, ...]:
    """The roles a run of ``sc`` starts, in :data:`START_ORDER`."""
    return tuple(r for r in START_ORDER if not (sc["controller.open_loop"] and r in CONTROL_ROOM))


class RunFailed(RuntimeError):
    """The run stopped before its end (a node died, the graph never connected, ...)."""


# --------------------------------------------------------------------------- parameters

def node_parameters(sc: Scenario, bag_dir: Path, defender_enabled: bool = True
                    ) -> dict[str, dict]:
    """ROS parameters of every node of a run (role -> {name: value}).

    A disabled defender runs with an unreachable engagement threshold, so it
    still answers every frame (with zeros) and the graph is the same.  An open-loop
    run (``controller.open_loop``) has no control room: the plant waits for the
    attacker only, and its EV set-points stay zero as the disabled defender's are.
    """
    period = sc["plant.frame_period_s"]
    lockstep = sc["ros.mode"] == "lockstep"
    gain = str(sc.resolve("controller.gain_file"))
    case = sc.case
    buses = sc.attack_buses
    # every node takes the grid's channels from the case file (the contract's defaults are
    # New England's): EV buses in channel order and their capacity
    ev = {"ev_buses": list(case.ev_buses)}
    capacity = sc.ev_capacity_mw()
    nan_seq = -1
    if sc["faults.nan_frame_s"] is not None:
        nan_seq = int(round(sc["faults.nan_frame_s"] / period))
    from evshield_base.faults import faults_json
    faults = {"faults": faults_json(sc.faults), "faults_seed": sc["faults.seed"]}
    grid = {
        "plant": sc["plant.type"],
        "pss": sc["plant.pss"],
        "case_path": str(case.source if case.checked else case.andes_case)
        if sc["plant.case"] else "",
        "linear_model_path": str(sc.linear_model_path) if sc["plant.type"] == "linear" else "",
        "frame_period_s": period,
        "input_timing": sc["plant.input_timing"],
        "end_time_s": sc["duration_s"],
        "realtime": not lockstep,
        "attack_buses": buses,
        **ev,
        "inject_nan_seq": nan_seq,
        "wait_for_start": True,
        # the launcher sends 'start' only once every node has reported its own matches
        # (RunGraph.wait_ready): no settling time is needed after it (0.2 s of each run)
        "start_settle_s": 0.0,
        # the plant counts its own matched PMU subscribers (the roles of the run among observer,
        # defender, CMS bridge, attacker and recorder)
        "min_subscribers": len(pmu_subscribers(sc)),
        "expect_ev": not sc["controller.open_loop"],
        "exit_on_finish": True,
        "status_period_s": 0.25,        # launcher progress and fault timing follow the status
        **faults,
    }
    observer = {"gain_file": gain, "frame_period_s": period, **ev}
    if lockstep:
        # the command a frame's update needs is on its way whenever the plant sent the frame
        # (the plant sends the frame again when it is lost): a wall-clock wait of the observer
        # must not decide an estimate, however long the defender is held up between its
        # readers (50 ms of a stalled vCPU would take frame k on without command k-1)
        deadline_s = sc["nodes.grid_sim"].get("deadline_s", contract.LOCKSTEP_DEADLINE_S)
        observer["input_wait_s"] = 2.0 * float(deadline_s)
    defender = {"gain_file": gain, "frame_period_s": period, "ev_fleet_mw": sc.fleet_mw,
                "ev_capacity_mw": capacity, "ev_capacity_mvar": capacity, **ev, **faults}
    case_hash = ""
    if sc["plant.type"] == "andes":
        case_hash = case.digest(pss=sc["plant.pss"])
    if case_hash and defender_enabled and sc["controller.enabled"] and sc["controller.case_check"]:
        # the gain must be for the case in use: the observer refuses another one
        observer["expected_case_hash"] = defender["expected_case_hash"] = case_hash
    defender["threshold_hz"] = sc["controller.threshold_hz"]
    defender["always_engaged"] = sc["controller.always_engaged"]
    if not (defender_enabled and sc["controller.enabled"]):
        defender["threshold_hz"] = 1.0e9          # never engages: commands stay zero
        defender["always_engaged"] = False
    mean_s, std_s = sc["delays.mean_ms"] / 1e3, sc["delays.std_ms"] / 1e3
    max_ms = sc["delays.max_ms"]
    cms = {"delay_mode": sc["delays.type"], "delay_s": mean_s, "delay_mean_s": mean_s,
           "delay_std_s": std_s,
           "delay_max_s": (max_ms / 1e3) if max_ms is not None else mean_s + 3 * std_s,
           "delay_per": sc["delays.per"], "uncertainty": sc["uncertainty.ev_response"],
           "uncertainty_per_frame": sc["uncertainty.per_frame"], "seed": sc["uncertainty.seed"],
           "ev_fleet_mw": sc.fleet_mw, "ev_capacity_mw": capacity, "ev_capacity_mvar": capacity,
           "resource_cap_mw": sc["ev.resource_cap_mw"], **ev,
           "cluster_evs": sc["ev.cluster_evs"], "ev_rate_kw": sc["ev.rate_kw"]}
    attacker = {"strategy": sc["attack.type"], "attack_buses": buses,
                "total_mw": sc["attack.magnitude_mw"], "start_s": sc["attack.start_s"],
                "stop_s": sc["attack.stop_s"] if sc["attack.stop_s"] is not None else -1.0,
                "frame_period_s": period}
    if sc["attack.type"] == "switching":
        attacker["freq_hz"] = sc["attack.freq_hz"]
    elif sc["attack.type"] in ("dynamic", "dynamic_estimator"):
        attacker["linear_model_path"] = str(sc.resolve("attack.model") if sc["attack.model"]
                                            else sc.linear_model_path)
    if sc["ev.time_of_day_h"] is not None:
        from offline_synthesis.case_spec import NEW_ENGLAND
        cap = fleet_capacity_mw(sc["ev.time_of_day_h"], sc["ev.include_private"], sc["uncertainty.seed"],
                                [case.loads_mw[b] for b in case.ev_buses],
                                scale=case.fleet_mw / NEW_ENGLAND.fleet_mw)
        for p in (defender, cms):
            p["ev_capacity_mw"] = p["ev_capacity_mvar"] = cap
    # the bag keeps its case: replay --evaluate refuses a gain file for another one
    recorder = {"output": str(bag_dir), **(faults if sc.faults else {}),
                **({"case_hash": case_hash} if case_hash else {})}
    out = {"grid_sim": grid, "observer": observer, "defender": defender,
           "cms_ocpp_bridge": cms, "attacker": attacker, "recorder": recorder}
    for role in out:
        out[role].update(sc[f"nodes.{role}"])
    return out


def fleet_capacity_mw(hour: float, include_private: bool, seed: int, loads_mw,
                      scale: float = 1.0) -> list[float]:
    """EV capacity per EV bus (MW, in the order of ``loads_mw``, the EV buses' loads) from the
    fleet model's day at ``hour`` (New England's fleet), times ``scale`` (another grid's fleet
    over New England's)."""
    import numpy as np
    from offline_synthesis import fleet

    profile = fleet.simulate_day(fleet.load_fleet_params(), np.random.default_rng(seed))
    return [scale * float(c) for c in fleet.available_capacity_mw(
        profile, hour, np.asarray(loads_mw, float), include_private=include_private)]


class _NoAliasDumper(yaml.SafeDumper):
    """rcl's params-file parser rejects YAML anchors/aliases: write shared values out in full."""

    def ignore_aliases(self, data):
        return True


def write_params_file(path: Path, params: dict) -> Path:
    """A ``--params-file`` applying ``params`` to whatever node the process creates."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.dump({"/**": {"ros__parameters": params}}, Dumper=_NoAliasDumper,
                              sort_keys=False), encoding="utf-8")
    return path


# --------------------------------------------------------------------------- graph

PMU_SUBSCRIBERS = ("observer", "defender", "cms_ocpp_bridge", "attacker", "recorder")


def pmu_subscribers(sc: Scenario) -> tuple[str, ...]:
    """The roles of a run of ``sc`` that subscribe to the PMU frames."""
    return tuple(r for r in PMU_SUBSCRIBERS if r in run_roles(sc))


def expected_graph(open_loop: bool = False) -> dict[str, tuple[int, int]]:
    """{topic: (min publishers, min subscribers)} of a full run (or of an open-loop one:
    no control room), as the launcher sees it.

    The launcher's own endpoints count: it publishes run control and
    subscribes to the run status.
    """
    graph = {
        contract.CLOCK.name: (1, 1),               # grid_sim -> recorder
        contract.PMU.name: (1, len(PMU_SUBSCRIBERS)),
        contract.STATE_ESTIMATE.name: (1, 2),      # observer -> defender, recorder
        contract.EV_COMMAND.name: (1, 3),          # defender -> bridge, observer, recorder
        contract.EV_APPLIED.name: (1, 2),          # bridge -> grid_sim, recorder
        contract.ATTACK.name: (1, 2),              # attacker -> grid_sim, recorder
        contract.RUN_CONTROL.name: (1, 2),         # launcher -> grid_sim, recorder
        contract.RUN_STATUS.name: (1, 2),          # grid_sim -> launcher, recorder
    }
    if open_loop:
        for topic in (contract.STATE_ESTIMATE, contract.EV_COMMAND, contract.EV_APPLIED):
            del graph[topic.name]
        graph[contract.PMU.name] = (1, len([r for r in PMU_SUBSCRIBERS
                                             if r not in CONTROL_ROOM]))
    return graph


# --------------------------------------------------------------------------- run

@dataclasses.dataclass
class RunOutcome:
    """What one run produced.

    Attributes
    ----------
    run_dir, bag_dir : Path
    ok : bool                 reached the end time with every node alive
    error : str               why not (empty when ok)
    wall_s : float            wall time from start to finish
    sim_s : float             sim time reached
    ready_s : float           discovery wait, wall s
    state : str               last plant state
    counters : dict           last plant status counters
    exits : dict              node -> how it ended
    pids : dict               node -> pid
    """

    run_dir: Path
    bag_dir: Path
    ok: bool
    error: str
    wall_s: float
    sim_s: float
    ready_s: float
    state: str
    counters: dict
    exits: dict
    pids: dict

    @property
    def rtf(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s > 0 else 0.0


class Progress:
    """Sim time / end time on one terminal line (or a line every 10 % when not a tty)."""

    def __init__(self, label: str, end_s: float, stream=None, enabled: bool = True):
        self.label, self.end_s = label, end_s
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._last_draw = 0.0
        self._last_decile = -1
        self._t0 = time.monotonic()

    def start(self) -> None:
        """Measure the real-time factor from now (the plant's start)."""
        self._t0 = time.monotonic()

    def update(self, sim_s: float) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        wall = now - self._t0
        rtf = sim_s / wall if wall > 0 else 0.0
        text = f"[{self.label}] sim {sim_s:6.2f} / {self.end_s:.2f} s  ({rtf:4.1f}x real time)"
        if self.tty:
            if now - self._last_draw >= 0.1:
                self.stream.write("\r" + text)
                self.stream.flush()
                self._last_draw = now
        else:
            decile = int(10 * sim_s / self.end_s) if self.end_s else 10
            if decile > self._last_decile:
                self._last_decile = decile
                self.stream.write(text + "\n")
                self.stream.flush()

    def note(self, text: str) -> None:
        if self.enabled:
            self.stream.write(("\r" if self.tty else "") + f"[{self.label}] {text}\n")
            self.stream.flush()

    def done(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()


def new_run_dir(sc: Scenario, output: str | None = None) -> Path:
    """``output`` if given, else ``<output_dir>/<name>-<UTC time>`` (made unique)."""
    if output:
        p = Path(output)
    else:
        stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%d-%H%M%S")
        p = Path(sc["output_dir"]) / f"{sc.name}-{stamp}"
        k = 1
        while p.exists():
            p = Path(sc["output_dir"]) / f"{sc.name}-{stamp}-{k}"
            k += 1
    if (p / "bag" / "metadata.yaml").exists():
        raise RunFailed(f"{p} already holds a run; choose another output folder")
    p.mkdir(parents=True, exist_ok=True)
    return p


def cpu_seconds(group: ProcessGroup) -> dict[str, float]:
    """User + system CPU seconds of each live node process (empty without psutil)."""
    try:
        import psutil
    except ImportError:
        return {}
    out = {}
    for n in group:
        if n.alive():
            try:
                t = psutil.Process(n.pid).cpu_times()
                out[n.name] = round(t.user + t.system, 3)
            except psutil.Error:
                pass
    return out


def run_once(sc: Scenario, run_dir: Path, *, label: str = "run", defender_enabled: bool = True,
             progress: bool = True, python: str = sys.executable,
             on_tick: Callable[["RunGraph", ProcessGroup], None] | None = None,
             from_install: Path | None = None, live_port: int | None = None) -> RunOutcome:
    """Run the scenario's graph once into ``run_dir``; never raises for a node failure.

    The returned :class:`RunOutcome` says whether the run reached its end.
    ``on_tick`` is called on every loop turn (tests and fault hooks).
    ``from_install``: a colcon install tree; every node is then started as
    ``ros2 run`` starts it (:mod:`evshield.install_tree`) instead of by module
    name from the interpreter's packages.

    Raises
    ------
    InstallTreeError
        ``from_install`` is not a usable install tree (before anything starts).
    """
    from .rungraph import GraphTimeout, RunGraph

    run_dir = Path(run_dir)
    bag_dir = run_dir / "bag"
    params = node_parameters(sc, bag_dir.resolve(), defender_enabled)
    from evshield_base.auth import KEY_ENV, new_key
    env = ros_env(sc["ros.domain_id"], extra={KEY_ENV: new_key()})   # never written to a file
    if from_install is not None:
        env = install_tree.install_env(from_install, env)
    specs = []
    pinned = plant_cpus(sc["ros.plant_cpu"])
    if sc["ocpp.transport"] == "websocket":           # CA, port, stations (evcs_sim processes)
        from . import ocpp_link
        specs += ocpp_link.prepare(sc, run_dir, params["cms_ocpp_bridge"], python=python)
    for role in run_roles(sc):
        pfile = write_params_file(run_dir / "params" / f"{role}.yaml", params[role]).resolve()
        argv = (install_tree.node_argv(role, pfile, env) if from_install is not None else
                [python, "-m", "evshield.noderun", NODE_MODULES[role],
                 "--ros-args", "--params-file", str(pfile)])
        specs.append(NodeSpec(role, argv, ros_node=ROS_NODE_NAMES[role],
                              priority="normal" if role == "recorder" else sc["ros.priority"],
                              rt_priority=RT_PRIORITIES.get(role, FIFO_PRIORITY),
                              cpus=pinned if role == "grid_sim" else ()))
    if live_port is not None:               # the Foxglove view (evshield.live), logs/live.log
        from .live import live_node_spec
        specs.append(live_node_spec(live_port, python=python))
    for spec in specs:
        spec.start = sc["ros.node_start"]
    janitor = ShmJanitor(domain_id=sc["ros.domain_id"])
    janitor.snapshot()
    group = ProcessGroup(specs, run_dir / "logs", env)
    prog = Progress(label, sc["duration_s"], enabled=progress)
    graph = RunGraph(sc["ros.domain_id"])
    error, ready_s, t_start, wall = "", 0.0, None, 0.0
    driver = FaultDriver(sc.faults, group, python=python, note=prog.note)
    failure_seen: float | None = None
    failure_sim = 0.0
    expected = expected_graph(open_loop=sc["controller.open_loop"])
    # a restarted node, or a forger, is one more publisher on its topic (a dead participant
    # stays in discovery until its lease ends)
    exclusive = dict(expected)
    for topic, role in ((contract.EV_COMMAND.name, "defender"), (contract.PMU.name, "grid_sim")):
        if topic not in expected:
            continue
        extra = driver.restarts(role) + driver.forged_topics.count(topic.rsplit("/", 1)[-1])
        exclusive[topic] = (expected[topic][0] + extra, expected[topic][1])
    last_exclusive = 0.0
    latency: CpuLatencyRequest | None = None
    cpu_latency: dict | None = None           # what run.json says of it (None: not asked for)
    survivors_dead: dict[str, str] = {}      # role -> how it ended (the run went on)
    started = False

    def check_alive():
        dead = [n for n in group.dead() if not (n.name == "grid_sim" and graph.state == "finished"
                                               and n.poll() == 0)]
        if started:
            for n in [n for n in dead if n.name in SURVIVABLE]:
                if n.name not in survivors_dead:
                    survivors_dead[n.name] = n.describe_exit()
                    prog.note(f"node {n.name} {describe_returncode(n.poll())} at t = "
                              f"{graph.sim_ns / 1e9:.2f} s; the run goes on without it")
                n.expected_exit = True
            dead = [n for n in dead if n.name not in SURVIVABLE]
        if dead:
            raise LaunchError("\n".join(n.describe_exit() for n in dead))

    try:
        group.start()
        driver.start_forgers()
        prog.note(f"started {len(specs)} processes in ROS domain {sc['ros.domain_id']} "
                  f"(logs in {run_dir / 'logs'})")
        ready_s = graph.wait_ready(expected, sc["ros.startup_timeout_s"], check_alive,
                                   reporting={ROS_NODE_NAMES[r] for r in run_roles(sc)},
                                   exclusive=exclusive)
        graph.wait_state({"waiting", "running", "finished"}, sc["ros.startup_timeout_s"],
                         check_alive)
        prog.note(f"graph connected after {ready_s:.2f} s; starting")
        for node in group:
            node.raise_priority()
            node.pin_cpus()
        if sc["ros.cpu_latency_us"] >= 0:
            latency = CpuLatencyRequest(sc["ros.cpu_latency_us"])
            why = latency.hold()
            cpu_latency = {"requested_us": latency.limit_us,
                           **({"not_held": why} if why else {"effective_us": latency.effective_us()})}
        graph.send("start")
        started = True
        t_start = time.monotonic()
        prog.start()
        while True:
            graph.spin(0.05)
            prog.update(graph.sim_ns / 1e9)
            if on_tick:
                on_tick(graph, group)
            driver.tick(graph.sim_ns / 1e9)
            if graph.state in ("finished", "failed") or "grid_sim" in driver.on_purpose:
                break                                  # (a killed plant ends the run)
            if time.monotonic() - last_exclusive > 0.5:
                graph.check_exclusive(exclusive)       # another run joined the domain?
                last_exclusive = time.monotonic()
            try:
                check_alive()
            except LaunchError as exc:
                # keep recording a little (sim and wall time bounded) so the bag shows how the
                # other nodes react, then stop
                if failure_seen is None:
                    failure_seen = time.monotonic()
                    failure_sim = graph.sim_ns / 1e9
                    error = str(exc)
                    prog.note(f"a node died at t = {failure_sim:.2f} s; recording "
                              f"{sc['ros.failure_grace_s']:g} s more, then stopping")
                elif (graph.sim_ns / 1e9 - failure_sim >= sc["ros.failure_grace_s"]
                      or time.monotonic() - failure_seen > 4 * sc["ros.failure_grace_s"] + 5.0):
                    break
        wall = time.monotonic() - t_start
        if (graph.state == "finished" and not wait_for_recorder(graph, group, RECORDER_DRAIN_S)
                and any(n.name == "recorder" and n.alive() for n in group)
                and "recorder" not in driver.on_purpose and not driver.restarts("recorder")):
            # an incomplete bag would give wrong numbers: the run did not succeed
            error = (f"the recorder holds {recorded_pmu(graph) or 'no'} of the "
                     f"{graph.counters.get('pmu_published')} PMU messages the plant published, "
                     f"{RECORDER_DRAIN_S:g} s after the run finished: the bag is incomplete")
        if sc.faults:       # the nodes' final counters (diagnostics come every diag_period_s)
            t_end = time.monotonic()
            while time.monotonic() - t_end < 1.2:
                graph.spin(0.05)
        if survivors_dead and not error:
            error = "\n".join(f"(the run went on to its end without it) {text}"
                              for text in survivors_dead.values())
        if graph.state == "failed" and not error:
            error = (f"the plant reported failure: {graph.counters.get('note', '')}".strip() +
                     "\n" + group["grid_sim"].describe_exit())
    except (LaunchError, GraphTimeout) as exc:
        error = str(exc)
    except KeyboardInterrupt:
        error = "interrupted"
    finally:
        # a second Ctrl-C must not interrupt the shutdown and orphan the nodes (signals can
        # be set in the main thread only: a Dask worker runs rows in its own threads)
        in_main = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if in_main else None
        prog.done()
        if t_start is not None and wall == 0.0:
            wall = time.monotonic() - t_start
        try:
            graph.send("stop")
            graph.spin(0.0)
        except Exception:  # noqa: BLE001 - best effort while shutting down
            pass
        cpu = cpu_seconds(group)
        priority = {n.name: n.applied_priority() for n in group if n.alive()}
        affinity = {n.name: n.applied_cpus() for n in group if n.alive()}
        if latency is not None:
            latency.release()
        # a finished plant publishes nothing more: it stops with the others, the recorder last
        exits = group.shutdown(SHUTDOWN_ORDER if graph.state != "finished" else SHUTDOWN_ORDER[-1:])
        graph.close()
        janitor.clean()
        if in_main:
            signal.signal(signal.SIGINT, previous)
    pids = {n.name: n.pid for n in group}
    outcome = RunOutcome(run_dir, bag_dir, not error, error, wall, graph.sim_ns / 1e9, ready_s,
                         graph.state, dict(graph.counters), exits, pids)
    (run_dir / "run.json").write_text(json.dumps({
        "label": label, "ok": outcome.ok, "error": error, "wall_s": wall,
        "sim_s": outcome.sim_s, "rtf": outcome.rtf, "ready_s": ready_s, "state": graph.state,
        "counters": graph.counters, "exits": exits, "pids": pids, "cpu_s": cpu,
        "cpu_priority": priority, "cpu_affinity": affinity, "cpu_latency": cpu_latency, "node_start": {n.name: n.started_by for n in group},
        "argv": {n.name: n.spec.argv for n in group},
        "from_install": str(Path(from_install).resolve()) if from_install is not None else None,
        "faults": driver.records(), "ended_on_purpose": sorted(driver.on_purpose),
        "died": sorted(survivors_dead), "node_counters": graph.diagnostics,
        "forged_refused": forged_refused(graph.diagnostics),
        "domain_id": sc["ros.domain_id"], "defender_enabled": defender_enabled,
        "open_loop": sc["controller.open_loop"],
        "ocpp": _ocpp_summary(sc, run_dir)},
        indent=2) + "\n", encoding="utf-8")
    return outcome


def _ocpp_summary(sc: Scenario, run_dir: Path) -> dict | None:
    if sc["ocpp.transport"] != "websocket":
        return None
    from .ocpp_link import collect
    return collect(run_dir)


#: Longest wall time a finished run waits for the recorder to hold every PMU message, s.
RECORDER_DRAIN_S = 15.0


def wait_for_recorder(graph: "RunGraph", group: ProcessGroup, timeout_s: float) -> bool:
    """Spin until the recorder reports (``pmu_recorded`` in its ``/diagnostics``, every
    second and at once when it records a run status) as many PMU messages as the plant published (``pmu_published`` of its last
    run status), so a recorder lagging behind a loaded machine is not stopped before the
    last frames reach it.  False if it has not caught up within ``timeout_s`` wall s, or
    there is nothing to wait for (no recorder running, no count)."""
    published = graph.counters.get("pmu_published", "")
    rec = next((n for n in group if n.name == "recorder"), None)
    if not published.isdigit() or rec is None:
        return False
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and rec.poll() is None:
        got = recorded_pmu(graph)
        if got is not None and got >= int(published):
            return True
        graph.spin(0.05)
    return False


def recorded_pmu(graph: "RunGraph") -> int | None:
    """The recorder's last reported count of recorded PMU messages (None before any)."""
    got = graph.diagnostics.get(ROS_NODE_NAMES["recorder"], {}).get("pmu_recorded", "")
    return int(got) if got.isdigit() else None


def forged_refused(diagnostics: dict[str, dict[str, str]]) -> dict[str, int]:
    """{node: messages it refused for a wrong authenticity tag} from the last diagnostics."""
    out = {}
    for node, values in diagnostics.items():
        v = values.get("forged_refused")
        if v is not None and v.isdigit():
            out[node] = int(v)
    return out


def describe_exits(outcome: RunOutcome) -> str:
    return ", ".join(f"{k}: {v}" for k, v in outcome.exits.items())


__all__ = ["run_once", "node_parameters", "expected_graph", "RunOutcome", "RunFailed",
           "new_run_dir", "describe_returncode"]
