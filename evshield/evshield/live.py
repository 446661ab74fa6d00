"""``evshield_live``: serves a running (or replayed) control room to Foxglove, on loopback only.

A separate process next to the run's nodes, like the recorder.  It starts a
Foxglove WebSocket server (foxglove-sdk) on ``127.0.0.1:<port>`` -- never on
another address -- and advertises every channel at once.  It subscribes to a
contract topic of :data:`evshield.live_core.RAW_TOPICS` (PMU frames, EV
command, applied EV set-points, attack load, run status) only while a client
watches a channel that needs it (:class:`evshield.live_core.Watchers`), so a
live server nobody looks at costs the run nothing per frame.  Subscriptions
are ``raw=True`` and BEST_EFFORT: a best-effort reader never makes a RELIABLE
writer wait, so the live view cannot hold up the lock-step chain; if the
process falls behind, it drops messages.  The run status alone is read
RELIABLE + TRANSIENT_LOCAL (depth 1), so a client that connects late still
gets the last state; its keep-last-1 writer never waits for a reader, and it
is not on the frame path.

What a client gets (:mod:`evshield.live_core`):

* every contract topic, as raw CDR with its ``ros2msg`` schema (the bytes as
  received, not deserialized), logged with the frame's sim time;
* plot-ready JSON channels under ``/evshield/live/``: ``frequency_dev_hz``
  (one field per generator, Hz), ``ev_power`` (applied, total and per bus,
  MW / Mvar), ``ev_command``, ``attack_mw``, ``engagement`` (the defender's
  flag word) and ``run_status``, at most ``--max-rate-hz`` messages per wall
  second each (a change of the engagement flags or run state is sent at the
  first poll that sees it), built only while a client subscribes to them;
* the server time (``time`` capability) = the latest frame's sim time.

Costs, on a 2-core machine running a lock-step graph at 4x real time: nothing
spins the node; :func:`run_loop` polls its readers ``--max-rate-hz`` times
per wall second, taking the newest message of a topic only JSON channels
need (reader depth 1) or every message of one whose raw channel is watched
(depth 200), so the process wakes ~30 times per second instead of once per
message.  It lowers its own CPU priority (``--priority``): ``idle`` (the
default, Linux ``SCHED_IDLE``) runs it only on CPU time the lock-step nodes
leave, ``low`` is niceness 10, ``normal`` leaves it.  ``bench/bench_live.py``
measures the slowdown.

``evshield/layouts/evshield.foxglove.json`` is a Foxglove layout (Layouts >
Import from file) with the paper-style plots: frequency deviation per
generator, EV power (applied and commanded), attack load, defender flags.

Run (by ``evshield run --live`` / ``evshield replay --live``, or by hand)::

    python -m evshield.live --port 8765 [--max-rate-hz 30] [--priority idle|low|normal]
                            [--ros-args ...]

Exit status: 0 after SIGINT/SIGTERM, 2 for bad options or a port in use
(one line on stderr).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Sequence

# Importing this module stays cheap (the `evshield` command builds its parsers with
# add_live_arguments at every start): evshield.live_core, which imports the contract, is
# imported where it is used, and takes these constants from here.
HOST = "127.0.0.1"
"""The only address the live server binds (loopback: never reachable from another machine)."""
DEFAULT_PORT = 8765
"""Foxglove's default WebSocket port."""
DEFAULT_MAX_RATE_HZ = 30.0
"""Polls of the readers and most JSON messages per wall second per channel."""
NODE_NAME = "evshield_live"

PRIORITIES = ("idle", "low", "normal")
"""``--priority`` choices: SCHED_IDLE, niceness 10, unchanged."""

DEFAULT_PRIORITY = "idle"


# --------------------------------------------------------------------------- integration helpers

def live_argv(port: int = DEFAULT_PORT, *, python: str = sys.executable,
              max_rate_hz: float = DEFAULT_MAX_RATE_HZ,
              priority: str = DEFAULT_PRIORITY) -> list[str]:
    """Command line of the live process (started like the nodes, through ``evshield.noderun``)."""
    from .live_core import validate_port

    validate_port(port)
    return [python, "-m", "evshield.noderun", "evshield.live", "--port", str(int(port)),
            "--max-rate-hz", repr(float(max_rate_hz)), "--priority", priority]


def live_node_spec(port: int = DEFAULT_PORT, *, python: str = sys.executable,
                   max_rate_hz: float = DEFAULT_MAX_RATE_HZ, priority: str = DEFAULT_PRIORITY):
    """The :class:`evshield.launcher.NodeSpec` of the live process (role ``live``, ROS node
    ``evshield_live``); its log goes to ``<run>/logs/live.log``."""
    from .launcher import NodeSpec

    return NodeSpec("live", live_argv(port, python=python, max_rate_hz=max_rate_hz,
                                      priority=priority), ros_node=NODE_NAME)


def add_live_arguments(parser: argparse.ArgumentParser) -> None:
    """``--live`` and ``--port`` for ``evshield run`` / ``evshield replay``."""
    parser.add_argument("--live", action="store_true",
                        help=f"serve the graph to Foxglove (WebSocket on {HOST} only; layout "
                             "evshield/layouts/evshield.foxglove.json)")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT,
                        help=f"--live: WebSocket port on {HOST} (default {DEFAULT_PORT})")


def check_live_arguments(args) -> None:
    """Before anything starts: with ``--live``, ``--port`` must be free on 127.0.0.1.

    Raises
    ------
    LiveError
        (a ``ValueError``: the ``evshield`` command prints it as one line, exit 2)
        e.g. ``port 8765 on 127.0.0.1 is in use; choose another --port``.
    """
    if getattr(args, "live", False):
        from .live_core import check_port_free

        check_port_free(args.port)


def start_live_process(port: int, domain_id: int, log_dir, *, python: str = sys.executable,
                       timeout_s: float = 30.0):
    """Start the live process alone (``evshield replay --live``) and wait until it listens.

    Returns the :class:`evshield.launcher.ProcessGroup` (stop it with
    ``group.shutdown()``); its log is ``<log_dir>/live.log``.

    Raises
    ------
    evshield.live_core.LiveError
        If it exits or does not listen on ``127.0.0.1:port`` within ``timeout_s``
        (the message carries its last log line).
    """
    from .launcher import ProcessGroup, ros_env

    group = ProcessGroup([live_node_spec(port, python=python)], log_dir, ros_env(domain_id))
    group.start()
    try:
        wait_listening(port, group["live"], timeout_s)
    except BaseException:
        group.shutdown()
        raise
    return group


def wait_listening(port: int, proc, timeout_s: float = 30.0) -> None:
    """Wait until ``127.0.0.1:port`` accepts a TCP connection while ``proc`` (a
    :class:`evshield.launcher.NodeProcess`) runs; :class:`LiveError` if it ends or times out."""
    import socket

    from .live_core import LiveError

    t_end = time.monotonic() + timeout_s
    while True:
        if not proc.alive():
            from .launcher import describe_returncode

            last = (proc.tail(1) or ["(no output)"])[-1]
            raise LiveError(f"the live server {describe_returncode(proc.poll())}: {last}")
        with socket.socket() as s:
            s.settimeout(0.5)
            if s.connect_ex((HOST, port)) == 0:
                return
        if time.monotonic() > t_end:
            raise LiveError(f"the live server does not listen on {HOST}:{port} after "
                            f"{timeout_s:g} s (log {proc.log_path})")
        time.sleep(0.1)


# --------------------------------------------------------------------------- options

def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    """Options of the live process (``--ros-args ...`` removed before)."""

    from .live_core import LiveError, validate_port

    class _Parser(argparse.ArgumentParser):
        def error(self, message):                 # one line, exit 2 (argparse prints usage too)
            raise LiveError(message)

    ap = _Parser(prog=NODE_NAME, description=__doc__.splitlines()[0])
    ap.add_argument("--port", type=int, default=DEFAULT_PORT,
                    help=f"WebSocket port on {HOST} (0: any free one; default {DEFAULT_PORT})")
    ap.add_argument("--max-rate-hz", type=float, default=DEFAULT_MAX_RATE_HZ,
                    help="polls of the readers and most JSON messages per wall second per "
                         f"channel (1..200, default {DEFAULT_MAX_RATE_HZ:g})")
    ap.add_argument("--priority", choices=PRIORITIES, default=DEFAULT_PRIORITY,
                    help="CPU priority: idle (SCHED_IDLE, default), low (nice 10), normal")
    a = ap.parse_args(list(argv))
    a.port = validate_port(a.port, allow_ephemeral=True)
    if not 1.0 <= a.max_rate_hz <= 200.0:
        raise LiveError(f"--max-rate-hz must be in 1..200, got {a.max_rate_hz:g}")
    return a


def lower_priority(priority: str) -> str:
    """Lower this process's CPU priority before any thread starts (threads inherit it).

    ``idle``: ``SCHED_IDLE`` (runs only when a core has nothing else to do),
    niceness 19 where that is not allowed; ``low``: niceness 10; ``normal``:
    unchanged.  Returns what was applied.
    """
    if priority == "normal":
        return "normal"
    if priority == "idle":
        try:
            os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
            return "SCHED_IDLE"
        except (AttributeError, OSError):
            os.nice(19)
            return "nice 19"
    if priority == "low":
        os.nice(10)
        return "nice 10"
    from .live_core import LiveError

    raise LiveError(f"--priority must be one of {', '.join(PRIORITIES)}, got {priority!r}")


# --------------------------------------------------------------------------- server

class _Listener:
    """foxglove ``ServerListener``: client subscriptions -> ``Watchers`` (server thread)."""

    def __init__(self, watchers):
        self.watchers = watchers

    def on_subscribe(self, client, channel) -> None:
        self.watchers.subscribe(client.id, channel.topic)

    def on_unsubscribe(self, client, channel) -> None:
        self.watchers.unsubscribe(client.id, channel.topic)


class LiveServer:
    """The Foxglove side: a WebSocket server on :data:`HOST` and a :class:`LiveRouter` onto it.

    Parameters
    ----------
    port : int
        TCP port on 127.0.0.1 (0: the OS picks one; see :attr:`port`).
    max_rate_hz : float
        JSON messages per wall second per channel.
    decode : callable
        ``decode(topic, data) -> message`` for the JSON channels.

    Raises
    ------
    LiveError
        One line when the port cannot be bound (in use, not allowed).
    """

    def __init__(self, port: int, max_rate_hz: float, decode):
        import foxglove
        from foxglove import Channel, Context, Schema
        from foxglove.websocket import Capability

        from .live_core import RAW_TOPICS, LiveError, LiveRouter, Watchers, describe_bind_error
        from .msgdefs import message_definition

        definitions = {t.msg_type: message_definition(t.msg_type) for t in RAW_TOPICS}
        self.context = Context()          # own context: nothing else logs into this server
        self.watchers = Watchers()
        try:
            self.server = foxglove.start_server(
                name="EV-Shield control room", host=HOST, port=port,
                capabilities=[Capability.Time], server_listener=_Listener(self.watchers),
                context=self.context)
        except RuntimeError as exc:       # foxglove raises RuntimeError('FoxgloveError: ...')
            raise LiveError(describe_bind_error(exc, port)) from None
        self.port = self.server.port

        def open_channel(spec):
            return Channel(spec.topic, message_encoding=spec.message_encoding,
                           schema=Schema(name=spec.schema_name, encoding=spec.schema_encoding,
                                         data=spec.schema),
                           context=self.context)

        self.router = LiveRouter(open_channel, decode, definitions, max_rate_hz,
                                 broadcast_time=self.server.broadcast_time)

    def stop(self) -> None:
        self.server.stop()


# --------------------------------------------------------------------------- node

def _make_node(server: LiveServer):
    """The ``evshield_live`` rclpy node: raw subscriptions to what clients watch, polled."""
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    from evshield_base import contract as ct
    from evshield_base import rosnode as ru

    from .live_core import LIVE_PREFIX, RAW_TOPICS, subscription_plan

    def qos(topic: str, depth: int) -> QoSProfile:
        if topic == ct.RUN_STATUS.name:
            # keep-last-1 writer off the frame path: reliable + transient-local costs it
            # nothing and gives a late client the last state
            return ct.qos_profile(ct.RUN_STATUS)
        # BEST_EFFORT + VOLATILE matches every contract writer and never makes a reliable
        # writer wait for this reader
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                          reliability=ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.VOLATILE)

    class LiveNode(Node):
        """Takes the watched contract topics, raw, and routes them to the live server.

        Nothing spins it: :meth:`poll` takes what the readers hold, a few dozen
        times per second, so the process wakes at the poll rate and not once per
        message (one frame is 4 messages; at 4x real time that is 1,600/s).
        """

        def __init__(self):
            super().__init__(NODE_NAME, **ru.NODE_OPTIONS)
            self.topics = {t.name: t for t in RAW_TOPICS}
            self.subs: dict[str, tuple] = {}           # topic -> (subscription, depth)
            self.version = -1
            self.get_logger().info(
                f"serving on ws://{HOST}:{server.port}; takes {', '.join(self.topics)} "
                f"while a client watches them (JSON under {LIVE_PREFIX}/)")

        def reconcile(self) -> None:
            """Subscribe to what clients watch now (:func:`subscription_plan`), drop the rest."""
            w = server.watchers
            if w.version == self.version:
                return
            self.version = w.version
            plan = subscription_plan(w.channels())
            for name in list(self.subs):
                if plan.get(name) != self.subs[name][1]:
                    self.destroy_subscription(self.subs.pop(name)[0])
                    self.get_logger().info(f"unsubscribed from {name}")
            for name in sorted(set(plan) - set(self.subs)):
                sub = self.create_subscription(ct.msg_class(self.topics[name]), name,
                                               _unused_callback, qos(name, plan[name]),
                                               raw=True)
                self.subs[name] = (sub, plan[name])
                self.get_logger().info(f"subscribed to {name} (takes "
                                       f"{'every message' if plan[name] > 1 else 'the newest'})")

        def poll(self, now_ns: int) -> int:
            """Take every message the readers hold and route it; returns how many."""
            handle = server.router.handle
            n = 0
            for name, (sub, depth) in self.subs.items():
                for _ in range(depth):
                    with sub.handle:
                        got = sub.handle.take_message(sub.msg_type, True)
                    if got is None:
                        break
                    handle(name, got[0], now_ns)
                    n += 1
            return n

    return LiveNode()


def _unused_callback(_data: bytes) -> None:  # pragma: no cover - the node polls, never spins
    pass


def run_loop(node, rate_hz: float, ok=None) -> None:
    """Reconcile and poll ``node`` ``rate_hz`` times per wall second until ``ok()`` is False
    (default :func:`rclpy.ok`: SIGINT/SIGTERM end it)."""
    import rclpy

    ok = ok or rclpy.ok
    period_ns = int(1e9 / rate_hz)
    next_ns = time.monotonic_ns()
    while ok():
        node.reconcile()
        node.poll(time.monotonic_ns())
        next_ns += period_ns
        now = time.monotonic_ns()
        if next_ns < now:                     # fell behind (descheduled): no catch-up burst
            next_ns = now + period_ns
        time.sleep((next_ns - now) / 1e9)


def _decoder():
    """``decode(topic, data)``: CDR bytes of a contract topic -> its rclpy message."""
    from rclpy.serialization import deserialize_message

    from evshield_base import contract as ct

    from .live_core import RAW_TOPICS

    classes = {t.name: ct.msg_class(t) for t in RAW_TOPICS}

    def decode(topic: str, data: bytes):
        return deserialize_message(data, classes[topic])
    return decode


def main(args: Sequence[str] | None = None) -> int:
    """Run the live server until SIGINT/SIGTERM; 2 (one line) for bad options or a busy port."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.utilities import remove_ros_args

    from .live_core import LiveError

    argv = list(sys.argv if args is None else args)
    try:
        own = remove_ros_args(argv)[1:]
    except Exception as exc:  # bad --ros-args (e.g. an unreadable --params-file): one line
        print(f"{NODE_NAME}: error: {str(exc).strip().splitlines()[0]}", file=sys.stderr,
              flush=True)
        return 2
    try:
        opts = parse_args(own)
        lower_priority(opts.priority)
        server = LiveServer(opts.port, opts.max_rate_hz, _decoder())
    except (LiveError, OSError, LookupError) as exc:   # LookupError: a missing .msg file
        print(f"{NODE_NAME}: error: {exc}", file=sys.stderr, flush=True)
        return 2
    except KeyboardInterrupt:
        return 0
    print(f"{NODE_NAME}: serving Foxglove on ws://{HOST}:{server.port}", file=sys.stderr,
          flush=True)
    try:
        rclpy.init(args=argv)
    except Exception as exc:  # e.g. an unreadable --params-file: one line, not a traceback
        print(f"{NODE_NAME}: error: {str(exc).strip().splitlines()[0]}", file=sys.stderr,
              flush=True)
        server.stop()
        return 2
    node = None
    try:
        node = _make_node(server)
        run_loop(node, opts.max_rate_hz)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        st = server.router.stats
        print(f"{NODE_NAME}: {st.received} messages received, {st.forwarded} forwarded raw, "
              f"{st.json_sent} JSON sent ({st.decoded} decoded), {st.errors} unusable"
              + (f" (last: {st.last_error})" if st.last_error else ""), file=sys.stderr,
              flush=True)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        server.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
