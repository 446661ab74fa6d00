"""Node processes forked from a warm interpreter instead of started from scratch (no rclpy import).

Every node of a run is ``python -m evshield.noderun MODULE --ros-args ...``.  Started from
scratch, each one is a new interpreter that imports numpy, rclpy and the contract (about
0.3 s of CPU each) before it does anything of its own, six or more at once on the cores the
graph is about to run on.  A fork server is one interpreter that has imported those modules
(:data:`PRELOAD`) once; a node is then a fork of it that imports only its own package and
runs ``noderun`` as the fresh interpreter would.  ``ros.node_start: fork`` in a scenario
(the default) starts the run's nodes this way; ``exec`` starts each from scratch.

The server (``python -m evshield.forkserver``) is started by the launcher with
:mod:`subprocess`, in its own session, and is the parent of every node it forks.  One JSON
line per request on its stdin, one JSON line per answer or event on its stdout::

    request  {"id": 3, "argv": ["observer_node.node", "--ros-args", ...], "env": {...},
              "log": "/run/logs/observer.log", "cwd": "/work", "rt_priority": 0,
              "cpus": [], "title": "python -m evshield.noderun observer_node.node --ros-args ..."}
    answer   {"id": 3, "pid": 4711}          or  {"id": 3, "error": "why"}
    event    {"exit": 4711, "rc": -2}        (rc as subprocess gives it: -N for signal N)

A forked node starts in a new session, with ``PR_SET_PDEATHSIG`` = SIGTERM, stdin from
``/dev/null`` and stdout and stderr appended to its log, the request's environment and
working directory, the command line it would have had as its process title
(``setproctitle``), and ``SCHED_FIFO`` if asked (a restart during a run).  When the server's
stdin closes (the launcher has ended, however it ended) the server exits and each node it
forked gets SIGTERM, as a node started from scratch does when its launcher dies.

The server is shared by every run of one launcher process with the same interpreter and the
same start-up environment (:data:`START_ENV_PREFIXES`: what the interpreter and the preloaded
modules read when they start); a server for another environment is started beside it.  The
only threads a server has are LTTng-UST's two listeners (rclpy's libraries load it), and it
forks inside LTTng-UST's own fork protocol.  A server that finds any other thread after its
imports answers every request with an error, and the launcher starts that node from scratch
(its log says why).
"""

from __future__ import annotations

import importlib
import json
import os
import select
import signal
import subprocess
import sys
import threading

#: Modules the server imports once: what every node imports before its own package (about
#: 0.25 s of a node's 0.3 s start-up, ``python -X importtime``).  Third-party modules and the
#: project's base modules that read no environment when imported.
PRELOAD = ("numpy", "yaml", "rclpy", "rclpy.node", "rclpy.qos", "rclpy.executors",
           "rclpy.experimental", "rclpy.serialization", "rclpy.clock", "rcl_interfaces.msg",
           "std_msgs.msg", "evshield_base.contract", "offline_synthesis.case_spec",
           "offline_synthesis.gainfile", "setproctitle", "evshield.launcher")

#: Modules the server imports once it has served a run and all of that run's nodes have ended
#: (for :data:`IDLE_S`): what the plant imports when it loads its case (ANDES, the grid model:
#: 1.3 s of its start-up), what the feedback attacks import, and the OCPP library the CMS bridge
#: builds its requests with (0.25 s of its start-up).  Only a launcher that starts more
#: than one run (a study, a run with its unmitigated twin) gets them; importing them before the
#: first run would hold every node of it back, and during a run would take CPU from it.
PRELOAD_IDLE = ("andes", "offline_synthesis.grid", "scipy.signal", "scipy.optimize",
                "ocpp.v21", "ocpp.messages", "ocpp.charge_point", "jsonschema")

#: Seconds without a request or a live node after which the server imports :data:`PRELOAD_IDLE`.
IDLE_S = 0.5

#: Environment variables read when the interpreter or a preloaded module starts (thread pools,
#: the import path, the dynamic loader): a node whose environment differs in any of them is
#: not forked from a server started with other values.
START_ENV_PREFIXES = ("PYTHON", "LD_", "OPENBLAS_", "OMP_", "MKL_", "NUMEXPR_", "VIRTUAL_ENV")

_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
_SPAWN_TIMEOUT_S = 60.0


class ForkServerError(RuntimeError):
    """The server could not fork a node (the launcher then starts it from scratch)."""


def start_env_key(env: dict) -> tuple:
    """The part of ``env`` a server must share with a node it forks (sorted name-value pairs)."""
    return tuple(sorted((k, v) for k, v in env.items() if k.startswith(START_ENV_PREFIXES)))


def noderun_module(argv: list[str]) -> list[str] | None:
    """``[MODULE, args...]`` if ``argv`` is ``[PYTHON, "-m", "evshield.noderun", MODULE, ...]``,
    else None (not a node a server can fork)."""
    if len(argv) >= 4 and list(argv[1:3]) == ["-m", "evshield.noderun"]:
        return list(argv[3:])
    return None


class ForkedProcess:
    """A node forked by a :class:`ForkServer`: the part of :class:`subprocess.Popen` the
    launcher uses (``pid``, ``returncode``, ``poll``, ``wait``)."""

    def __init__(self, server: "ForkServer", pid: int, argv: list[str]):
        self.server, self.pid, self.args, self.returncode = server, pid, argv, None

    def poll(self) -> int | None:
        if self.returncode is None:
            self.returncode = self.server.returncode(self.pid, 0.0)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if self.returncode is None:
            self.returncode = self.server.returncode(self.pid, timeout)
        if self.returncode is None:
            raise subprocess.TimeoutExpired(self.args, timeout)
        return self.returncode


class ForkServer:
    """Client of one server process (thread-safe): a reader thread takes the server's answers
    and exit events as they come."""

    def __init__(self, python: str, env: dict):
        self._proc = subprocess.Popen(
            [python, "-m", "evshield.forkserver"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=None, env=env, start_new_session=True, bufsize=0)
        self._python = python
        self._answers: dict[int, dict] = {}
        self._exits: dict[int, int] = {}
        self._cond = threading.Condition()
        self._next_id = 0
        self.broken = ""          # why it cannot serve (then every start falls back to exec)
        threading.Thread(target=self._read, name="forkserver-reader", daemon=True).start()

    @property
    def pid(self) -> int:
        return self._proc.pid

    def spawn(self, argv: list[str], env: dict, log_path: str, rt_priority: int,
              cpus: tuple[int, ...] = ()) -> ForkedProcess:
        """Fork ``noderun argv`` with ``env`` in the launcher's working directory, output
        appended to ``log_path``, at ``SCHED_FIFO`` ``rt_priority`` (0: the normal policy), on
        the CPUs ``cpus`` (empty: any).

        Raises
        ------
        ForkServerError
            The server has ended, refused, or did not answer within 60 s.
        """
        with self._cond:
            if self.broken:
                raise ForkServerError(self.broken)
            self._next_id += 1
            rid = self._next_id
            title = " ".join([self._python, "-m", "evshield.noderun", *argv])
            line = json.dumps({"id": rid, "argv": argv, "env": env, "log": str(log_path),
                               "cwd": os.getcwd(), "rt_priority": rt_priority, "cpus": list(cpus),
                               "title": title}).encode() + b"\n"
            try:
                self._proc.stdin.write(line)
            except OSError as exc:
                self.broken = f"fork server (pid {self.pid}) is gone: {exc}"
                raise ForkServerError(self.broken) from exc
            if not self._cond.wait_for(lambda: rid in self._answers or self.broken,
                                       _SPAWN_TIMEOUT_S):
                self.broken = (f"fork server (pid {self.pid}) did not answer within "
                               f"{_SPAWN_TIMEOUT_S:.0f} s")
            answer = self._answers.pop(rid, None)
        if answer is None:
            raise ForkServerError(self.broken)
        if "pid" not in answer:
            raise ForkServerError(f"fork server (pid {self.pid}) refused: {answer.get('error')}")
        return ForkedProcess(self, int(answer["pid"]), argv)

    def returncode(self, pid: int, timeout: float | None) -> int | None:
        """Exit status of a forked node, waiting up to ``timeout`` s (None: no limit)."""
        with self._cond:
            self._cond.wait_for(lambda: pid in self._exits or self.broken, timeout)
            if pid in self._exits:
                return self._exits[pid]
        return _gone_status(pid) if self.broken else None

    def _read(self) -> None:
        buf, fd = b"", self._proc.stdout.fileno()
        while True:
            try:
                data = os.read(fd, 65536)
            except OSError:
                data = b""
            if not data:
                with self._cond:
                    self.broken = self.broken or f"fork server (pid {self.pid}) has ended"
                    self._cond.notify_all()
                return
            *lines, buf = (buf + data).split(b"\n")
            with self._cond:
                for raw in lines:
                    msg = json.loads(raw)
                    if "exit" in msg:
                        self._exits[int(msg["exit"])] = int(msg["rc"])
                    else:
                        self._answers[int(msg["id"])] = msg
                self._cond.notify_all()


def _gone_status(pid: int) -> int | None:
    """A node whose server ended: -SIGTERM once it has gone (its PDEATHSIG), None while alive."""
    try:
        os.kill(pid, 0)
        return None
    except ProcessLookupError:
        return -int(signal.SIGTERM)
    except PermissionError:
        return None


_servers: dict[tuple, ForkServer] = {}
_servers_lock = threading.Lock()


def server_for(python: str, env: dict) -> ForkServer | None:
    """The launcher process's server for ``python`` and ``env``'s start-up environment,
    started on first use; None where fork is not available."""
    if not hasattr(os, "fork") or not sys.platform.startswith("linux"):
        return None
    key = (os.getpid(), python, start_env_key(env))
    with _servers_lock:
        server = _servers.get(key)
        if server is None or server.broken:
            server = _servers[key] = ForkServer(python, env)
        return server


# ---------------------------------------------------------------------------------------------
# The server process


def _set_title(title: str) -> None:
    """Show the node's own command line (``ps``, ``/proc/PID/cmdline``) instead of the
    server's: tools and people find a node by its module name."""
    try:
        import setproctitle
    except ImportError:                         # optional: the node runs the same
        return
    setproctitle.setproctitle(title)


def _child(req: dict, server_pid: int) -> None:  # pragma: no cover - runs in the forked node
    rc = 1
    try:
        from .launcher import _child_setup
        os.setsid()
        _child_setup(req.get("rt_priority", 0), tuple(req.get("cpus", ())))   # as for an exec
        if os.getppid() != server_pid:          # the server ended before the PDEATHSIG was set
            os._exit(1)
        signal.set_wakeup_fd(-1)
        signal.signal(signal.SIGCHLD, signal.SIG_DFL)
        log = os.open(req["log"], os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        os.dup2(log, 1)
        os.dup2(log, 2)
        os.closerange(3, 1 << 16)
        _set_title(req["title"])                # before the environment is replaced: it
        os.environ.clear()                      # finds its space from the process's environ
        os.environ.update(req["env"])
        os.chdir(req["cwd"])
        from . import noderun
        sys.argv = ["noderun"] + list(req["argv"])
        rc = noderun.main()
    except SystemExit as exc:
        rc = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except BaseException:                       # noqa: BLE001 - the node's traceback, then exit 1
        import traceback
        traceback.print_exc()
        rc = 1
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(int(rc) & 0xFF)


_LTTNG_THREADS = 2
"""Threads LTTng-UST starts when rclpy's libraries load (its listeners for a global and a
per-user session daemon): the only threads of a server after its imports."""


def _lttng_fork_hooks():
    """LTTng-UST's own fork protocol (what its ``liblttng-ust-fork.so`` wraps ``fork`` with):
    ``ust_before_fork`` takes its locks and blocks signals so that no listener thread holds one
    across the fork, ``ust_after_fork_child`` releases them and restarts the listeners in the
    child.  None if the library is not loaded (then any extra thread makes the server refuse)."""
    import ctypes
    try:
        with open("/proc/self/maps", encoding="utf-8") as fh:
            paths = {line.split()[-1] for line in fh if "liblttng-ust-" in line
                     and "tracepoint" not in line and line.rstrip().endswith((".so", ".0"))}
    except OSError:
        return None
    for path in sorted(paths):
        try:
            lib = ctypes.CDLL(path)
            return lib.ust_before_fork, lib.ust_after_fork_parent, lib.ust_after_fork_child
        except (OSError, AttributeError):
            continue
    return None


def _fork(hooks) -> int:
    """``os.fork`` inside LTTng-UST's fork protocol (when its library is loaded)."""
    import ctypes
    import warnings
    if hooks is None:
        return os.fork()
    before, parent, child = hooks
    sigset = ctypes.create_string_buffer(128)          # a sigset_t
    before(sigset)
    with warnings.catch_warnings():                    # the listeners are parked by ``before``
        warnings.simplefilter("ignore", DeprecationWarning)
        try:
            pid = os.fork()
        except OSError:
            parent(sigset)
            raise
    (child if pid == 0 else parent)(sigset)
    return pid


def _import_all(names, warm_up: bool = False) -> None:
    """Import ``names`` (a failure is left to the node that needs the module) and freeze what
    is loaded.  With ``warm_up`` also compile the New England models' functions
    (:func:`offline_synthesis.grid.compile_models`, 0.4 s from numba's disk cache), which the
    plant forked later would load again otherwise (0.8 s of its start-up)."""
    for name in names:
        try:
            importlib.import_module(name)
        except Exception:                       # noqa: BLE001 - a node imports what it needs
            pass
    if warm_up:
        try:
            from offline_synthesis.grid import compile_models
            compile_models()
        except Exception:                       # noqa: BLE001 - the plant compiles them itself
            pass
    from evshield_base.rosnode import freeze_setup
    freeze_setup()                              # no copy-on-write of the preloaded objects


def _refusal(hooks) -> str:
    """Why the server may not fork now ("" if it may): a thread other than LTTng-UST's
    listeners (which ``hooks``, :func:`_lttng_fork_hooks`, park across a fork)."""
    threads = len(os.listdir("/proc/self/task"))
    allowed = 1 + (_LTTNG_THREADS if hooks else 0)
    return (f"the server has {threads} threads after its imports (at most {allowed} can be "
            f"forked safely)" if threads > allowed else "")


def _serve() -> int:  # pragma: no cover - the server process (tests drive it through the client)
    proto_in, proto_out = os.dup(0), os.dup(1)
    os.dup2(2, 1)                               # stray prints go to stderr, not the protocol
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    os.close(null)
    for var in _THREAD_VARS:                    # as every node sets before importing numpy
        os.environ.setdefault(var, "1")
    _import_all(PRELOAD)
    hooks = _lttng_fork_hooks()                 # rclpy's libraries have loaded LTTng-UST
    refuse = _refusal(hooks)
    idle_pending = True                         # PRELOAD_IDLE not imported yet
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_r, False)
    os.set_blocking(wake_w, False)
    signal.set_wakeup_fd(wake_w)
    signal.signal(signal.SIGCHLD, lambda *_: None)
    me = os.getpid()
    live: set[int] = set()
    served = False

    def send(msg: dict) -> None:
        data = json.dumps(msg).encode() + b"\n"
        while data:
            data = data[os.write(proto_out, data):]

    def reap() -> None:
        while True:
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                return
            if pid == 0:
                return
            live.discard(pid)
            send({"exit": pid, "rc": os.waitstatus_to_exitcode(status)})

    buf = b""
    while True:
        # between runs (it has served a run whose nodes have all ended): the second stage
        idle = idle_pending and served and not live and not refuse
        ready, _, _ = select.select([proto_in, wake_r], [], [], IDLE_S if idle else None)
        if not ready and idle:
            _import_all(PRELOAD_IDLE, warm_up=True)
            refuse = _refusal(hooks)
            idle_pending = False
            continue
        if wake_r in ready:
            try:
                while os.read(wake_r, 512):
                    pass
            except BlockingIOError:
                pass
            reap()
        if proto_in not in ready:
            continue
        data = os.read(proto_in, 1 << 20)
        if not data:
            return 0                            # the launcher has ended: so do we (and our nodes)
        buf += data
        *lines, buf = buf.split(b"\n")
        for raw in lines:
            req = json.loads(raw)
            if refuse:
                send({"id": req["id"], "error": refuse})
                continue
            sys.stdout.flush()
            sys.stderr.flush()
            try:
                pid = _fork(hooks)
            except OSError as exc:
                send({"id": req["id"], "error": f"fork: {exc}"})
                continue
            if pid == 0:
                _child(req, me)
            live.add(pid)
            served = True
            send({"id": req["id"], "pid": pid})


if __name__ == "__main__":
    os._exit(_serve())
