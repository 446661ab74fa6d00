"""Small rclpy helpers shared by the EV-Shield node shells.

* :func:`declare` declares a read-only parameter with a typed default and
  returns its value coerced to that type (an integer given for a double is
  accepted); a value of the wrong type raises :class:`ParamError` with one
  clear line.
* :func:`run` is the Jazzy ``main()``: an executor spun in short turns, clean exit on
  SIGINT/SIGTERM (:class:`StopSignal`) once its subscribers have acknowledged what it
  published (:func:`wait_for_acks`), a bad parameter or configuration printed as one line
  and a non-zero exit code, never a traceback.
* :class:`FrameAnswer` keeps a node's last answer and sends it again when the
  plant repeats that frame.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from typing import Any, Callable

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from . import cdr


NODE_OPTIONS = dict(start_parameter_services=False)
"""Node options: no parameter services (no ros2cli here; each service would be one more
entity the Python executor scans on every wake-up, which costs latency on the lock-step path)."""


class ParamError(ValueError):
    """A parameter has the wrong type or value."""


def _coerce(name: str, value: Any, default: Any) -> Any:
    kind = type(default)
    if value is None:
        return default
    if kind is bool:
        if isinstance(value, bool):
            return value
    elif kind is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif kind is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif kind is str:
        if isinstance(value, str):
            return value
    elif kind in (list, tuple):
        if isinstance(value, (int, float, str)) and not isinstance(value, bool):
            value = [value]                 # a scalar given for a list
        seq = list(value) if isinstance(value, (list, tuple)) or hasattr(value, "tolist") else None
        if seq is not None:
            if hasattr(value, "tolist"):
                seq = value.tolist()
            elem = type(default[0]) if default else None
            if elem is None:
                if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in seq):
                    return [float(v) for v in seq]
                if all(isinstance(v, str) for v in seq):
                    return seq
            elif elem is float and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in seq):
                return [float(v) for v in seq]
            elif elem is int and all(isinstance(v, int) and not isinstance(v, bool) for v in seq):
                return seq
            elif elem is str and all(isinstance(v, str) for v in seq):
                return seq
    raise ParamError(f"parameter {name!r}: expected {_kind_name(default)}, got {value!r}")


def _kind_name(default: Any) -> str:
    if isinstance(default, (list, tuple)):
        elem = type(default[0]).__name__ if default else "float"
        return f"a list of {elem}"
    return {bool: "a bool", int: "an integer", float: "a number", str: "a string"}[type(default)]


def declare(node: Node, name: str, default: Any, description: str) -> Any:
    """Declare read-only parameter ``name`` (type of ``default``) and return its value.

    An empty-list default declares a list of numbers.
    """
    desc = ParameterDescriptor(description=description, read_only=True, dynamic_typing=True)
    wire_default = list(default) if isinstance(default, tuple) else default
    value = node.declare_parameter(name, wire_default, desc).value
    return _coerce(name, value, default)


def steady_clock() -> Clock:
    """Wall-clock (monotonic) clock for deadlines and diagnostics, independent of use_sim_time."""
    return Clock(clock_type=ClockType.STEADY_TIME)


MATCHED_KEY = "matched "            # diagnostics key: "matched /evshield/pmu" -> subscriptions
MATCHED_PUBS_KEY = "matched_pubs "  # diagnostics key: "matched_pubs /evshield/pmu" -> publishers


def publisher(node: Node, topic):
    """A publisher for a :class:`evshield_base.contract.Topic`: its type, name and QoS.

    A ``JointState`` topic's publisher (:class:`JointStatePublisher`) sends each message as
    the CDR bytes of :func:`evshield_base.cdr.encode`.  When the set of subscriptions it is
    matched with changes, the node's ``diag_callback`` (if it has one) runs at once, so the
    launcher learns the writer-side match counts (:func:`matched_counters`) without waiting
    a diagnostics period.
    """
    from . import contract as ct

    pub = node.create_publisher(ct.msg_class(topic), topic.name, ct.qos_profile(topic),
                                event_callbacks=matched_events(node, "publisher"))
    return JointStatePublisher(pub) if topic.msg_type == ct.JOINT_STATE else pub


class JointStatePublisher:
    """An rclpy publisher of ``JointState`` that publishes CDR bytes: a
    :class:`evshield_base.cdr.JointStateMsg` (what the contract's ``pack_*`` build) or an
    rclpy message, encoded by :func:`evshield_base.cdr.encode` (5 us, against 20-30 us for
    rclpy's conversion of the message object), or bytes as they are.  Anything else is the
    rclpy publisher's (``get_subscription_count``, ``topic_name``, ...)."""

    __slots__ = ("pub",)

    def __init__(self, pub):
        self.pub = pub

    def publish(self, msg) -> None:
        self.pub.publish(msg if isinstance(msg, bytes) else cdr.encode(msg))

    def __getattr__(self, name: str):
        return getattr(self.pub, name)


def matched_counters(node: Node) -> dict[str, int]:
    """Match counts of the node's run topics (``/evshield/*``, ``/clock``), as diagnostics values:
    ``{"matched <topic>": subscriptions its publisher has matched, "matched_pubs <topic>":
    publishers its subscription has matched}``.

    These are each endpoint's own counts (``rmw_publisher_count_matched_subscriptions`` and the
    reader's twin), not what discovery shows a third participant: a reliable message passes
    only when the writer has matched the reader *and* the reader the writer, and at start-up
    either can lag by a few hundred ms.  The launcher starts a run only when both sides of
    every endpoint pair report their expected counts.
    """
    from . import contract as ct

    run_topic = lambda name: name.startswith("/evshield/") or name == ct.CLOCK.name  # noqa: E731
    out = {MATCHED_KEY + p.topic_name: p.get_subscription_count() for p in node.publishers
           if run_topic(p.topic_name)}
    out.update({MATCHED_PUBS_KEY + s.topic_name: s.get_publisher_count()
                for s in node.subscriptions if run_topic(s.topic_name)})
    return out


UNDECODABLE_ATTR = "undecodable_messages"
"""Node attribute counting the messages :func:`subscription` could not deserialize."""


def node_counters(node: Node) -> dict[str, int]:
    """What every node reports in its diagnostics besides its own counters: the endpoint match
    counts (:func:`matched_counters`) and the messages it could not decode."""
    return {**matched_counters(node), UNDECODABLE_ATTR: getattr(node, UNDECODABLE_ATTR, 0)}


def subscription(node: Node, topic, callback):
    """A subscription to a :class:`evshield_base.contract.Topic`: its type, name and QoS.

    The message is taken as raw CDR bytes and decoded here: a typed
    subscription deserializes inside the executor, where a message that does
    not decode raises out of ``spin`` and ends the node.  Here such a message
    is dropped, counted in ``node.undecodable_messages`` and logged (throttled);
    ``callback`` gets only decoded messages.  A ``JointState`` is decoded by
    :func:`evshield_base.cdr.decode` into a :class:`evshield_base.cdr.JointStateMsg`
    (8 us, against 25 us for rclpy's ``deserialize_message``; it refuses a string
    without its NUL or not in UTF-8, which rclpy would pass on altered), any other
    type by rclpy.

    Like :func:`publisher`, a change of its matched publishers runs the node's
    ``diag_callback`` at once (the reader side of :func:`matched_counters`).
    """
    from rclpy.serialization import deserialize_message

    from . import contract as ct

    cls = ct.msg_class(topic)
    decoded = (cdr.decode if topic.msg_type == ct.JOINT_STATE
               else lambda data: deserialize_message(data, cls))
    if not hasattr(node, UNDECODABLE_ATTR):
        setattr(node, UNDECODABLE_ATTR, 0)

    def take(data: bytes) -> None:
        try:
            msg = decoded(data)
        except Exception as exc:  # CdrError, rclpy's RMWError, UnicodeDecodeError, ...: never out of spin
            setattr(node, UNDECODABLE_ATTR, getattr(node, UNDECODABLE_ATTR, 0) + 1)
            node.get_logger().warning(
                f"{topic.name}: undecodable message of {len(data)} bytes dropped "
                f"(total {getattr(node, UNDECODABLE_ATTR)}): {str(exc).strip()[:200]}",
                throttle_duration_sec=1.0)
            return
        callback(msg)

    return node.create_subscription(cls, topic.name, take, ct.qos_profile(topic), raw=True,
                                    event_callbacks=matched_events(node, "subscription"))


def matched_events(node: Node, kind: str):
    """Event callbacks that run ``node.diag_callback`` when the endpoint's matches change
    (None when the node has no ``diag_callback``); ``kind`` 'publisher' or 'subscription'."""
    from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks

    report = getattr(node, "diag_callback", None)
    if report is None:
        return None
    cls = PublisherEventCallbacks if kind == "publisher" else SubscriptionEventCallbacks
    return cls(matched=lambda _info: report())


class FrameAnswer:
    """A node's answer to the newest frame it answered, sent again if that frame comes again.

    In lock-step the plant re-publishes a frame whose answers it misses after
    ``deadline_s`` (an answer can be lost while discovery is still matching
    endpoints at start-up).  A node that already answered that frame sends
    the same message again instead of processing the frame twice.

    Parameters
    ----------
    pub : rclpy publisher
    auth : evshield_base.auth.Authenticator, optional
        Signs every answer (the run's key).
    faults : evshield_base.faults.FrameFaults, optional
        Injected faults on this topic (loss, duplication, reordering, lateness).
    """

    def __init__(self, pub, auth=None, faults=None):
        self.pub = pub
        self.auth = auth
        self.faults = faults if faults else None
        self.seq: int | None = None
        self.msg = None

    def keep(self, seq: int, msg) -> None:
        """Keep ``msg`` as the answer to frame ``seq`` (signed, without publishing it)."""
        if self.auth is not None:
            self.auth.sign(msg)
        self.seq, self.msg = seq, msg

    def _send(self, seq: int, msg) -> None:
        if self.faults is None:
            self.pub.publish(msg)
            return
        for m in self.faults.send(seq, msg)[0]:
            self.pub.publish(m)

    def publish(self, seq: int, msg) -> None:
        """Publish ``msg`` as the answer to frame ``seq`` and keep it."""
        self.keep(seq, msg)
        self._send(seq, msg)

    def resend(self, seq: int) -> bool:
        """Publish the kept answer again if frame ``seq`` is the one it answered."""
        if self.seq is None or seq != self.seq:
            return False
        self._send(seq, self.msg)
        return True


def make_executor(kind: str | None = None):
    """rclpy's C++ ``EventsExecutor`` (default) or the ``SingleThreadedExecutor``.

    The events executor costs about a quarter of the CPU per message (measured
    65 vs 230 us) and took the linear lock-step graph from 2.6x to 4.4x real
    time.  ``EVSHIELD_EXECUTOR=single`` selects the other one.
    """
    import os

    kind = kind or os.environ.get("EVSHIELD_EXECUTOR", "events")
    if kind == "events":
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    return SingleThreadedExecutor()


def spin_until_shutdown(executor, poll_s: float = 0.1, keep_going: Callable[[], bool] | None = None) -> None:
    """Spin in short turns until the context shuts down (or ``keep_going()`` is False).

    ``EventsExecutor.spin()`` was seen to ignore SIGINT (and to busy-loop
    after shutdown); checking between turns ends the loop however it is asked to end
    (a :class:`StopSignal`, or rclpy's own signal handler shutting the context down).
    """
    while rclpy.ok() and (keep_going is None or keep_going()):
        executor.spin_once(timeout_sec=poll_s)


class StopSignal:
    """SIGINT and SIGTERM as a request to stop, with the context left up (rclpy's own handler
    shuts the context down at once, and a publisher of a shut-down context can no longer wait
    for its subscribers' acknowledgements: :func:`wait_for_acks`).

    Install it right after ``rclpy.init(signal_handler_options=SignalHandlerOptions.NO)``;
    with :meth:`wake` a signal also wakes the executor at once (the signal's byte on a wake-up
    pipe, read by a small thread that calls the executor's ``wake()``), so stopping is as
    prompt as with rclpy's handler.  :meth:`close` ends that thread, :meth:`restore` also puts
    the previous handlers back.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.requested = False
        self._executor = None
        self._pipe = os.pipe()
        os.set_blocking(self._pipe[1], False)
        self._previous_fd = signal.set_wakeup_fd(self._pipe[1])
        self._previous = {sig: signal.signal(sig, self._handler) for sig in self.SIGNALS}
        self._thread = threading.Thread(target=self._watch, name="stop-signal", daemon=True)
        self._thread.start()

    def _handler(self, signum, frame) -> None:
        self.requested = True

    def _watch(self) -> None:
        while (b := os.read(self._pipe[0], 1)[0]) not in self.SIGNALS:
            if b == 0:
                return
        self.requested = True
        if self._executor is not None:
            self._executor.wake()

    def wake(self, executor) -> None:
        """Wake ``executor`` (its ``spin_once``) when a signal comes."""
        self._executor = executor
        if self.requested:
            executor.wake()

    def close(self) -> None:
        """End the wake-up thread (a signal still sets :attr:`requested`).  Call it before the
        node is destroyed: with the thread still reading the wake-up pipe, a plant that ended
        by itself left its endpoints in the others' graphs after it exited (the recorder's
        drain then waited out its quiet time instead of ending alone; not understood, seen in
        ``tests/test_recorder_crash.py`` every time)."""
        if self._thread.is_alive():
            signal.set_wakeup_fd(self._previous_fd)
            os.write(self._pipe[1], b"\0")
            self._thread.join()
            for fd in self._pipe:
                os.close(fd)

    def restore(self) -> None:
        """:meth:`close`, and the previous SIGINT / SIGTERM handlers back."""
        self.close()
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


#: Longest a stopping node waits for the subscribers of its reliable topics to acknowledge what
#: it published, s (the launcher's SIGINT grace is 5 s).
ACK_WAIT_S = 2.0


def wait_for_acks(node: Node, timeout_s: float = ACK_WAIT_S) -> bool:
    """Wait until every reliable publisher of ``node`` but its ``/diagnostics`` one has had all
    it published acknowledged by its subscribers (at most ``timeout_s`` in all); True if all was.

    A node that leaves at once takes with it what a subscriber has not received yet: a
    reliable sample that did not reach the recorder (its queue overflowed while the run kept
    both cores busy) comes again only from the writer, at its next heartbeat, and every later
    sample of the topic waits behind it.  A study row on a loaded machine lost 418 of 501
    EV answers that way (the recorder held 0-82: no EV energy in the report).

    ``/diagnostics`` is left out: every node publishes it when the plant leaves (its match
    counts change), just before its own stop, so waiting for it held each stop until the
    next heartbeat (25 ms on average, 108 ms at most, of the 0.1-0.13 s a run's stop took
    longer with it), for counters that nobody reads any more (the launcher does not spin
    while it stops the nodes).
    """
    from rclpy.duration import Duration

    from . import contract as ct

    deadline = time.monotonic() + timeout_s
    acked = True
    for pub in list(node.publishers):
        if pub.topic_name == ct.DIAGNOSTICS.name:
            continue
        left = max(0.0, deadline - time.monotonic())
        try:
            acked = pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))) and acked
        except Exception:  # noqa: BLE001 - a publisher already destroyed has nothing to wait for
            pass
    return acked


def freeze_setup() -> None:
    """Collect once and move every object the node's set-up made (its case, model, gains,
    imports) out of the garbage collector's reach: a full collection during the run then scans
    only what the run makes.  Without it, the first full collection of the run scanned them
    all: 40-90 ms in the ANDES plant about 1 s into a realtime run (``perf record`` showed
    ``gc_collect_main``; seen in processes forked from :mod:`evshield.forkserver`, whose
    collector counts start from the server's)."""
    import gc

    gc.collect()
    gc.freeze()


def run(node_factory: Callable[[], Node], prog: str, args=None,
        errors: tuple[type[BaseException], ...] = (ValueError, OSError),
        keep_going: Callable[[Node], bool] | None = None) -> int:
    """Jazzy main(): build the node, spin the executor, shut down cleanly.

    Parameters
    ----------
    node_factory : callable
        Builds the node (parameters are read and validated in its constructor).
    prog : str
        Name in the one-line error message.
    errors : tuple of exception types
        Configuration errors reported as one line with exit code 2.
    keep_going : callable, optional
        ``keep_going(node)`` False ends the spin (exit code from ``node.exit_code``).
    """
    from rclpy.signals import SignalHandlerOptions

    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # e.g. an unreadable --params-file: one line, not a traceback
        print(f"{prog}: error: {str(exc).strip().splitlines()[0]}", file=sys.stderr, flush=True)
        return 2
    stop = StopSignal()
    node = None
    rc = 0
    try:
        node = node_factory()
        freeze_setup()
        executor = make_executor()
        executor.add_node(node)
        stop.wake(executor)
        with profiled(prog):
            spin_until_shutdown(executor, keep_going=lambda: not stop.requested and (
                keep_going is None or keep_going(node)))
        if keep_going is not None:
            rc = int(getattr(node, "exit_code", 0))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except errors as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr, flush=True)
        rc = 2
    except Exception as exc:  # rclpy parameter exceptions and the like: still one line
        if type(exc).__module__.startswith("rclpy"):
            print(f"{prog}: error: {exc}", file=sys.stderr, flush=True)
            rc = 2
        else:
            raise
    finally:
        if node is not None and rclpy.ok():
            wait_for_acks(node)
        stop.close()                                # before the node is destroyed
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        stop.restore()
        _dump_trace(prog)
    return rc


# --------------------------------------------------------------------------
# latency tracing (EVSHIELD_TRACE=<dir>: each process writes <dir>/<prog>.trace at exit)

_TRACE_DIR = os.environ.get("EVSHIELD_TRACE", "")
_trace: list[tuple[float, str, int]] = []


def trace(tag: str, seq: int) -> None:
    """Record (monotonic time, tag, seq) when tracing is on; a no-op otherwise."""
    if _TRACE_DIR:
        _trace.append((time.monotonic(), tag, seq))


@contextlib.contextmanager
def profiled(prog: str):
    """Profile the block with cProfile when ``EVSHIELD_PROFILE=<dir>`` is set, into
    ``<dir>/<prog>.prof`` (read it with ``pstats``); a no-op otherwise.  :func:`run` profiles
    every node's spin, the recorder its own; the functions' own times are inflated by the
    profiler, most for many small Python calls, so compare them with each other."""
    out = os.environ.get("EVSHIELD_PROFILE", "")
    if not out:
        yield
        return
    import cProfile

    prof = cProfile.Profile()
    prof.enable()
    try:
        yield
    finally:
        prof.disable()
        prof.dump_stats(os.path.join(out, f"{prog}.prof"))


def _dump_trace(prog: str) -> None:
    if _TRACE_DIR and _trace:
        with open(os.path.join(_TRACE_DIR, f"{prog}.trace"), "w") as f:
            for t, tag, seq in _trace:
                f.write(f"{t:.9f} {tag} {seq}\n")
