"""Process management for ``evshield run`` (core: no rclpy import).

Each node runs as its own process (``python -m <pkg>.node --ros-args
--params-file ...``) with its stdout and stderr captured to
``<run>/logs/<name>.log``, in its own session so that a Ctrl-C at the
terminal reaches only the launcher, which then shuts the nodes down in
order: SIGINT, wait, SIGTERM, wait, SIGKILL -- always by PID.

A node that exits while the run is under way is a failure: the launcher
stops the run and names the node, its exit status and its last log lines
(:meth:`NodeProcess.describe_exit`).

Fast DDS leaves shared-memory segments in ``/dev/shm`` when a participant
is killed; :class:`ShmJanitor` removes only those that appeared during the
run and whose lock file no live process holds.
"""

from __future__ import annotations

import dataclasses
import fcntl
import os
import signal
import subprocess
import sys
import time
from collections import deque
from pathlib import Path
from typing import Callable, Iterable

from . import forkserver


class LaunchError(RuntimeError):
    """A node could not be started, or died while the run was under way."""


#: Fast DDS profile of a run's processes: participants announce themselves every 0.3 s (the
#: default is seconds), so nodes that missed each other's first announcements while starting
#: on a loaded machine meet within 0.3 s, and reliable writers send a heartbeat every 0.1 s
#: (default 3 s), so a sample that did not reach a reader is sent again within 0.1 s.  Timing
#: only; the file says why.
FASTDDS_PROFILE = Path(__file__).with_name("fastdds_profile.xml")


def dds_env(domain_id: int, env) -> None:
    """Set, in the mapping ``env`` (a dict or ``os.environ``), localhost-only discovery in
    ``domain_id`` and the run's Fast DDS profile (:data:`FASTDDS_PROFILE`, unless
    ``FASTRTPS_DEFAULT_PROFILES_FILE`` names one already)."""
    env["ROS_DOMAIN_ID"] = str(int(domain_id))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)  # deprecated; conflicts with the range in Jazzy
    if not env.get("FASTRTPS_DEFAULT_PROFILES_FILE"):
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(FASTDDS_PROFILE)


def ros_env(domain_id: int, base: dict | None = None, extra: dict | None = None) -> dict:
    """Environment of a node process: localhost-only discovery in ``domain_id`` (:func:`dds_env`).

    ``AMENT_PREFIX_PATH`` defaults to the interpreter's prefix (the venv holds
    the ament index of the rclpy wheels).
    """
    env = dict(os.environ if base is None else base)
    dds_env(domain_id, env)
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("RCUTILS_LOGGING_BUFFERED_STREAM", "0")
    env.update(extra or {})
    return env


def tail_lines(path: Path, n: int = 15) -> list[str]:
    """Last ``n`` lines of a text file (empty list if it does not exist)."""
    try:
        with open(path, "r", encoding="utf-8", errors="replace") as fh:
            return [line.rstrip("\n") for line in deque(fh, maxlen=n)]
    except OSError:
        return []


def describe_returncode(rc: int | None) -> str:
    if rc is None:
        return "still running"
    if rc < 0:
        try:
            return f"killed by {signal.Signals(-rc).name}"
        except ValueError:
            return f"killed by signal {-rc}"
    return f"exited with status {rc}"


PRIORITIES = ("fifo", "normal")
"""CPU scheduling of a node process.  ``fifo``: ``SCHED_FIFO`` at its spec's ``rt_priority``
(:data:`FIFO_PRIORITY`, or :data:`OFF_CHAIN_FIFO_PRIORITY` for a process off the control chain)
for the run: the process starts with the normal policy (its imports, the plant's ANDES set-up and
the attack designs share the cores fairly with the recorder and the launcher, which a
real-time start-up starved for seconds) and :meth:`NodeProcess.raise_priority` moves every
thread it has (Fast DDS's receive threads, the executor) when the run starts.  That needs root
or ``CAP_SYS_NICE``; without them the process stays normal, and
:meth:`NodeProcess.applied_priority` says so.  A real-time thread takes a core from normal
threads at once when it wakes up, which is what each hop of the lock-step chain waits for
(``bench/bench_profile.py``).  ``normal``: unchanged."""

FIFO_PRIORITY = 10
"""``SCHED_FIFO`` priority of ``fifo`` processes (:attr:`NodeSpec.rt_priority`'s default): low
among real-time priorities (1-99), so the kernel's own real-time threads come first; the
kernel's real-time throttling (95 % of each second by default) still leaves every core to
normal processes for a while each second."""

OFF_CHAIN_FIFO_PRIORITY = 5
"""``SCHED_FIFO`` priority of a ``fifo`` process whose answer the plant needs in the frame but
that is not on the control chain (the attacker): below the chain, so its callbacks never
hold a chain node's wake-up back, and above every normal process."""


@dataclasses.dataclass
class NodeSpec:
    """How to start one node process.

    Attributes
    ----------
    name : str          label used in messages and the log file name
    argv : list of str  full command line
    ros_node : str      the ROS node name it creates (for graph checks)
    priority : str      CPU scheduling of the process, one of :data:`PRIORITIES`
    rt_priority : int   its ``SCHED_FIFO`` priority when ``priority`` is ``fifo``
    start : str         how it starts, one of :data:`STARTS`
    cpus : tuple of int the CPUs every thread of the process runs on during the run
                        (``()``: any; :meth:`NodeProcess.pin_cpus`)
    """

    name: str
    argv: list[str]
    ros_node: str = ""
    priority: str = "normal"
    rt_priority: int = FIFO_PRIORITY
    start: str = "exec"
    cpus: tuple[int, ...] = ()


STARTS = ("fork", "exec")
"""How a node process starts.  ``fork``: a fork of the launcher's fork server, which has
imported what every node imports (:mod:`evshield.forkserver`; only for
``python -m evshield.noderun ...`` command lines, and where the server cannot fork, from
scratch); ``exec``: a new interpreter from scratch."""


def _set_fifo(tid: int, rt_priority: int) -> None:
    os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(rt_priority))


def _child_setup(rt_priority: int, cpus: tuple[int, ...] = ()) -> None:  # pragma: no cover - runs in the child before exec
    """In the child before ``exec`` (or in a node forked by :mod:`evshield.forkserver`, where the
    parent is the server): SIGTERM if the launcher dies (Linux PR_SET_PDEATHSIG, so
    a killed launcher leaves no nodes behind and the recorder closes its bag cleanly),
    ``SCHED_FIFO`` at ``rt_priority`` unless it is 0, and the CPUs ``cpus`` unless empty (a
    node restarted while the run goes on comes back at the run's priority and CPUs; not
    permitted: left as it is)."""
    try:
        import ctypes
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, int(signal.SIGTERM), 0, 0, 0)
    except (OSError, AttributeError):
        pass
    if rt_priority:
        try:
            _set_fifo(0, rt_priority)
        except (OSError, AttributeError):
            pass
    if cpus:
        try:
            os.sched_setaffinity(0, cpus)
        except (OSError, AttributeError):
            pass


PLANT_CPU_CHOICES = ("last", "none")
"""The named values of ``ros.plant_cpu`` (:func:`plant_cpus`); any other is a CPU number."""


def plant_cpus(choice: str | int, allowed: set[int] | None = None) -> tuple[int, ...]:
    """The CPUs the plant process is pinned to for ``ros.plant_cpu`` = ``choice``: ``"last"``
    the highest-numbered of the CPUs the launcher may use (``allowed``, default its own
    affinity), none on a machine where it may use only one; ``"none"`` none; a number that
    CPU.

    Raises
    ------
    LaunchError
        ``choice`` is a CPU the launcher may not use.
    """
    allowed = set(os.sched_getaffinity(0)) if allowed is None else set(allowed)
    if choice == "none" or (choice == "last" and len(allowed) < 2):
        return ()
    if choice == "last":
        return (max(allowed),)
    if choice not in allowed:
        raise LaunchError(f"ros.plant_cpu: CPU {choice} is not one this process may run on "
                          f"({', '.join(map(str, sorted(allowed)))})")
    return (int(choice),)


CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"
NO_CPU_LATENCY_LIMIT_US = 2_000_000_000
"""What :data:`CPU_LATENCY_DEVICE` reads when nobody holds a limit (the kernel's default)."""


def cpu_latency_us(device: str = CPU_LATENCY_DEVICE) -> int | None:
    """The CPU latency limit the kernel applies now (the lowest over all holders of ``device``),
    microseconds (:data:`NO_CPU_LATENCY_LIMIT_US`: none); None if the file cannot be read."""
    try:
        with open(device, "rb") as f:
            raw = f.read(4)
    except OSError:
        return None
    return int.from_bytes(raw, sys.byteorder, signed=True) if len(raw) == 4 else None


class CpuLatencyRequest:
    """A limit on how long an idle CPU may take to wake up, held for a run (Linux's PM QoS
    interface: the limit, a 32-bit count of microseconds written to :data:`CPU_LATENCY_DEVICE`,
    holds while the file stays open; the kernel applies the lowest limit over all holders and
    drops this one when the file is closed, also when the holder dies).

    0 keeps idle cores in their polling state instead of halting them.  In a virtual machine a
    halted vCPU leaves the guest, and waking it up takes an interrupt through the host: on this
    project's 2-core VM a bare ``SCHED_FIFO`` process woke 0.05 ms late at the median without
    the limit and 0.017 ms with it, and every hop of the realtime chain pays such a wake-up
    (``bench/bench_latency.py``).  The cores then spin while idle.  Real-time test tools hold
    the same limit while they measure (cyclictest's ``/dev/cpu_dma_latency`` = 0).

    Parameters
    ----------
    limit_us : int      the limit, microseconds (>= 0)
    device : str        the PM QoS file (default :data:`CPU_LATENCY_DEVICE`)
    """

    def __init__(self, limit_us: int, device: str = CPU_LATENCY_DEVICE):
        if limit_us < 0:
            raise ValueError(f"limit_us must be >= 0, got {limit_us}")
        self.limit_us = int(limit_us)
        self.device = device
        self._fd: int | None = None

    def hold(self) -> str:
        """Ask for the limit: "" if it holds now, else why not (no such file, not permitted)."""
        if self._fd is not None:
            return ""
        try:
            fd = os.open(self.device, os.O_WRONLY | os.O_CLOEXEC)
        except OSError as exc:
            return f"cannot open {self.device}: {exc.strerror}"
        try:
            os.write(fd, self.limit_us.to_bytes(4, sys.byteorder, signed=True))
        except OSError as exc:
            os.close(fd)
            return f"cannot write {self.device}: {exc.strerror}"
        self._fd = fd
        return ""

    @property
    def held(self) -> bool:
        return self._fd is not None

    def effective_us(self) -> int | None:
        """:func:`cpu_latency_us` of this request's device."""
        return cpu_latency_us(self.device)

    def release(self) -> None:
        """Drop the limit (a no-op if it is not held)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


class NodeProcess:
    """One node process with its log file."""

    def __init__(self, spec: NodeSpec, log_dir: Path, env: dict):
        self.spec = spec
        self.name = spec.name
        self.log_path = Path(log_dir) / f"{spec.name}.log"
        self.env = env
        self.proc: subprocess.Popen | None = None
        self.expected_exit = False

    def start(self, append: bool = False) -> None:
        """Start the process (``append``: a restart, its output goes on in the same log, and
        it starts at its ``fifo`` priority: the run is under way)."""
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        log = open(self.log_path, "ab" if append else "wb")
        rt = self.spec.rt_priority if append and self.spec.priority == "fifo" else 0
        cpus = self.spec.cpus if append else ()
        if self.spec.start == "fork":
            why = self._fork(rt, cpus)
            if why is None:
                log.close()
                return
            if why:
                log.write(f"[launcher] {self.name} starts from scratch: {why}\n".encode())
                log.flush()
        try:
            self.proc = subprocess.Popen(
                self.spec.argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                env=self.env, start_new_session=True,
                preexec_fn=((lambda: _child_setup(rt, cpus))
                            if sys.platform.startswith("linux") else None))
        except OSError as exc:
            raise LaunchError(f"cannot start {self.name}: {exc}") from exc
        finally:
            log.close()

    def _fork(self, rt_priority: int, cpus: tuple[int, ...]) -> str | None:
        """Fork the node from the fork server: None if it was forked, else why not ("" for a
        command line no server forks: not ``python -m evshield.noderun``, or no fork here)."""
        tail = forkserver.noderun_module(self.spec.argv)
        server = forkserver.server_for(self.spec.argv[0], self.env) if tail else None
        if server is None:
            return ""
        try:
            self.proc = server.spawn(tail, self.env, str(self.log_path), rt_priority, cpus)
        except forkserver.ForkServerError as exc:
            return str(exc)
        return None

    @property
    def started_by(self) -> str:
        """How the process was started: ``"fork"``, ``"exec"`` ("" before it was)."""
        if self.proc is None:
            return ""
        return "fork" if isinstance(self.proc, forkserver.ForkedProcess) else "exec"

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc else None

    def poll(self) -> int | None:
        return self.proc.poll() if self.proc else None

    def raise_priority(self) -> None:
        """Give every thread of the live process ``SCHED_FIFO`` at its spec's ``rt_priority``
        (a no-op for ``normal``, and where not permitted)."""
        if self.spec.priority == "fifo":
            self._each_thread(lambda tid: _set_fifo(tid, self.spec.rt_priority))

    def pin_cpus(self) -> None:
        """Keep every thread of the live process on its spec's ``cpus`` (a no-op without them,
        and where not permitted).  Done when the run starts, like :meth:`raise_priority`: the
        start-up keeps every core."""
        if self.spec.cpus:
            self._each_thread(lambda tid: os.sched_setaffinity(tid, self.spec.cpus))

    def _each_thread(self, apply: Callable[[int], None]) -> None:
        """``apply(tid)`` to every thread of the live process; stops where not permitted (the
        process is left as it is)."""
        if not self.alive():
            return
        try:
            tids = [int(t) for t in os.listdir(f"/proc/{self.proc.pid}/task")]
        except OSError:
            tids = [self.proc.pid]
        for tid in tids:
            try:
                apply(tid)
            except ProcessLookupError:        # a thread that has just ended
                continue
            except (OSError, AttributeError):  # not permitted
                return

    def applied_cpus(self) -> str:
        """The CPUs the live process's main thread may run on, as a list (``"1"``, ``"0,1"``;
        "" if it is not running)."""
        if not self.alive():
            return ""
        try:
            return ",".join(map(str, sorted(os.sched_getaffinity(self.proc.pid))))
        except OSError:
            return ""

    def applied_priority(self) -> str:
        """The scheduling the live process runs with: ``"SCHED_FIFO 10"``, ``"normal"``
        (``SCHED_OTHER``), ``"SCHED_IDLE"``, ... ("" if it is not running)."""
        if not self.alive():
            return ""
        try:
            policy = os.sched_getscheduler(self.proc.pid)
            prio = os.sched_getparam(self.proc.pid).sched_priority
        except (OSError, AttributeError):
            return ""
        names = {getattr(os, n): n for n in ("SCHED_OTHER", "SCHED_FIFO", "SCHED_RR",
                                               "SCHED_BATCH", "SCHED_IDLE") if hasattr(os, n)}
        name = names.get(policy, f"policy {policy}")
        return "normal" if name == "SCHED_OTHER" else (f"{name} {prio}" if prio else name)

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def signal(self, sig: int) -> None:
        if self.alive():
            try:
                os.kill(self.proc.pid, sig)
            except ProcessLookupError:
                pass

    def wait(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for the process to end; True if it ended."""
        if self.proc is None:
            return True
        try:
            self.proc.wait(timeout=max(0.0, timeout_s))
            return True
        except subprocess.TimeoutExpired:
            return False

    def tail(self, n: int = 15) -> list[str]:
        return tail_lines(self.log_path, n)

    def describe_exit(self, n: int = 15) -> str:
        """``node X (pid N) killed by SIGKILL; last log lines: ...`` for error messages."""
        lines = self.tail(n)
        body = "\n".join(f"    | {line}" for line in lines) if lines else "    | (no output)"
        return (f"node {self.name} (pid {self.pid}) {describe_returncode(self.poll())}; "
                f"last log lines from {self.log_path}:\n{body}")


class ProcessGroup:
    """The node processes of one run."""

    def __init__(self, specs: Iterable[NodeSpec], log_dir: Path, env: dict):
        self.nodes = [NodeProcess(s, log_dir, env) for s in specs]

    def __iter__(self):
        return iter(self.nodes)

    def __getitem__(self, name: str) -> NodeProcess:
        for n in self.nodes:
            if n.name == name:
                return n
        raise KeyError(name)

    def start(self) -> None:
        for node in self.nodes:
            node.start()

    def dead(self) -> list[NodeProcess]:
        """Nodes that have exited without being asked to."""
        return [n for n in self.nodes if n.proc is not None and n.poll() is not None
                and not n.expected_exit]

    def shutdown(self, order: Iterable[str] | None = None, *, sigint_s: float = 5.0,
                 sigterm_s: float = 3.0) -> dict[str, str]:
        """Stop every node: SIGINT, then SIGTERM, then SIGKILL, by PID.

        ``order`` names nodes to stop one at a time first (e.g. the plant
        before the others, the recorder last); the rest are stopped together
        between.  Returns ``{name: how it ended}``.
        """
        order = list(order or [])
        first = [self[n] for n in order[:-1] if n in self.names()] if order else []
        last = [self[order[-1]]] if order and order[-1] in self.names() else []
        middle = [n for n in self.nodes if n not in first and n not in last]
        outcome: dict[str, str] = {}
        for batch in [[n] for n in first] + [middle] + [last]:
            outcome.update(self._stop_batch(batch, sigint_s, sigterm_s))
        return outcome

    def names(self) -> list[str]:
        return [n.name for n in self.nodes]

    @staticmethod
    def _stop_batch(batch: list[NodeProcess], sigint_s: float, sigterm_s: float
                    ) -> dict[str, str]:
        out = {}
        for n in batch:
            n.expected_exit = True
        steps = ((signal.SIGINT, sigint_s, "stopped by SIGINT"),
                 (signal.SIGTERM, sigterm_s, "stopped by SIGTERM"),
                 (signal.SIGKILL, 2.0, "killed (SIGKILL)"))
        pending = [n for n in batch if n.alive()]
        for n in batch:
            if not n.alive() and n.proc is not None:
                out[n.name] = f"had already ended: {describe_returncode(n.poll())}"
        for sig, wait_s, label in steps:
            if not pending:
                break
            for n in pending:
                n.signal(sig)
            deadline = time.monotonic() + wait_s
            for n in pending:
                n.wait(deadline - time.monotonic())
            for n in pending:
                if not n.alive():
                    out[n.name] = label
            pending = [n for n in pending if n.alive()]
        return out


class ShmJanitor:
    """Remove Fast DDS shared-memory files left by participants of this run that were killed.

    Only files that appeared after :meth:`snapshot` are considered:

    * a segment ``fastrtps_<id>`` is removed when no process holds the lock
      on its ``fastrtps_<id>_el`` file (Fast DDS keeps that lock for the life
      of the participant);
    * a port segment ``fastrtps_port<N>`` (and ``sem.fastrtps_port<N>_mutex``)
      is removed when its port belongs to ``domain_id`` (``7400 + 250 d`` to
      ``7400 + 250 (d + 1)``) and it has no lock file or a free one.
    """

    def __init__(self, shm_dir: str | Path = "/dev/shm", domain_id: int | None = None):
        self.shm_dir = Path(shm_dir)
        self.domain_id = domain_id
        self.before: set[str] = set()

    def snapshot(self) -> None:
        self.before = set(self._names())

    def _names(self) -> list[str]:
        try:
            return [p.name for p in self.shm_dir.iterdir() if "fastrtps_" in p.name]
        except OSError:
            return []

    @staticmethod
    def _lock_free(path: Path) -> bool:
        try:
            fd = os.open(path, os.O_RDWR)
        except OSError:
            return False
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            fcntl.flock(fd, fcntl.LOCK_UN)
            return True
        except OSError:
            return False
        finally:
            os.close(fd)

    def _our_port(self, name: str) -> bool:
        if self.domain_id is None or not name.startswith("fastrtps_port"):
            return False
        try:
            port = int(name[len("fastrtps_port"):])
        except ValueError:
            return False
        base = 7400 + 250 * int(self.domain_id)
        return base <= port < base + 250

    def clean(self) -> list[str]:
        """Remove this run's orphaned segments; returns the names removed."""
        new = set(self._names()) - self.before
        removed = []
        for name in sorted(new):
            if not name.startswith("fastrtps_") or name.endswith("_el"):
                continue
            lock = self.shm_dir / f"{name}_el"
            if lock.exists():
                orphan = self._lock_free(lock)
            else:
                orphan = self._our_port(name)
            if not orphan:
                continue
            for victim in (name, f"{name}_el", f"sem.{name}_mutex"):
                try:
                    (self.shm_dir / victim).unlink()
                    removed.append(victim)
                except FileNotFoundError:
                    pass
        for name in sorted(new):   # a port mutex whose segment is already gone
            if name.startswith("sem.fastrtps_port") and name.endswith("_mutex"):
                seg = name[len("sem."):-len("_mutex")]
                if self._our_port(seg) and not (self.shm_dir / seg).exists():
                    try:
                        (self.shm_dir / name).unlink()
                        removed.append(name)
                    except FileNotFoundError:
                        pass
        return removed
