"""The launcher's own ROS participant: discovery wait, start/stop, progress (the ROS shell).

It joins the run's domain (localhost discovery only) with its own rclpy
context, so several runs can follow each other in one process.  It

* counts publishers and subscribers of every topic of the run's graph until
  each reaches the expected number, and both ends of every endpoint pair
  report (on ``/diagnostics``) that they have matched each other
  (:meth:`RunGraph.wait_ready`) -- no sleeps.  Discovery seen from a third
  participant is not enough: a reliable message passes only once writer and
  reader have both matched, and at start-up that can lag by a few hundred ms;
* latches ``start`` / ``stop`` on ``/evshield/run_control``;
* follows ``/evshield/run_status`` (plant state, sim time, missed deadlines;
  optionally ``/clock`` too, for finer progress).
"""

from __future__ import annotations

import os
import time
from typing import Callable

from evshield_base import contract

from .launcher import dds_env


class GraphTimeout(RuntimeError):
    """The graph did not reach the expected endpoint counts in time."""


LAUNCHER_NODE_NAME = "evshield_launcher"
"""The launcher's own ROS node (run control, status and diagnostics of a run)."""


class RunGraph:
    """Launcher-side participant of one run.

    Parameters
    ----------
    domain_id : int
        ROS domain of the run.
    node_name : str
    follow_clock : bool
        Also subscribe to ``/clock`` (finer progress, one wake-up per frame).
    """

    def __init__(self, domain_id: int, node_name: str = LAUNCHER_NODE_NAME,
                 follow_clock: bool = False):
        dds_env(domain_id, os.environ)
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions

        self._rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, domain_id=int(domain_id),
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(node_name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.sim_ns = 0              # last /clock, sim ns
        self.state = ""              # last run_status message (waiting|running|finished|failed)
        self.level = 0
        self.counters: dict[str, str] = {}
        self.matched: dict[str, dict[str, int]] = {}   # node -> {topic: matched subscriptions}
        self.matched_pubs: dict[str, dict[str, int]] = {}  # node -> {topic: matched publishers}
        self.diagnostics: dict[str, dict[str, str]] = {}   # node -> its last /diagnostics values
        self.control_pub = self.node.create_publisher(
            contract.msg_class(contract.RUN_CONTROL), contract.RUN_CONTROL.name,
            contract.qos_profile(contract.RUN_CONTROL))
        if follow_clock:
            # best effort depth 1 matches the RELIABLE clock writer and never backs it up; off
            # by default: one wake-up per frame costs the lock-step CPU, and the run status
            # (every status_period_s of sim time) is enough for progress
            self.node.create_subscription(
                contract.msg_class(contract.CLOCK), contract.CLOCK.name, self.clock_callback,
                QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        self.status_sub = self.node.create_subscription(
            contract.msg_class(contract.RUN_STATUS), contract.RUN_STATUS.name,
            self.status_callback, contract.qos_profile(contract.RUN_STATUS))
        self.node.create_subscription(
            contract.msg_class(contract.DIAGNOSTICS), contract.DIAGNOSTICS.name,
            self.diagnostics_callback, contract.qos_profile(contract.DIAGNOSTICS))

    # -- callbacks -------------------------------------------------------------
    def clock_callback(self, msg) -> None:
        self.sim_ns = max(self.sim_ns, contract.unpack_clock(msg))

    def diagnostics_callback(self, msg) -> None:
        from evshield_base.rosnode import MATCHED_KEY, MATCHED_PUBS_KEY

        for st in msg.status:
            name, _, _, values = contract.unpack_status(st)
            self.diagnostics[name] = values
            for key, table in ((MATCHED_KEY, self.matched), (MATCHED_PUBS_KEY, self.matched_pubs)):
                counts = {k[len(key):]: int(v) for k, v in values.items()
                          if k.startswith(key) and v.isdigit()}
                if counts:
                    table[name] = counts

    def status_callback(self, msg) -> None:
        _, self.state, self.level, self.counters = contract.unpack_status(msg)
        t = self.counters.get("t_s")
        if t not in (None, ""):
            try:
                self.sim_ns = max(self.sim_ns, contract.s_to_ns(float(t)))
            except ValueError:
                pass

    # -- graph -------------------------------------------------------------------
    def spin(self, timeout_s: float) -> None:
        self.executor.spin_once(timeout_sec=timeout_s)

    def counts(self, topic: str) -> tuple[int, int]:
        """(publishers, subscribers) of ``topic`` known to discovery."""
        return self.node.count_publishers(topic), self.node.count_subscribers(topic)

    def endpoint_nodes(self, topic: str) -> tuple[list[str], list[str]]:
        pubs = [i.node_name for i in self.node.get_publishers_info_by_topic(topic)]
        subs = [i.node_name for i in self.node.get_subscriptions_info_by_topic(topic)]
        return pubs, subs

    def missing(self, expected: dict[str, tuple[int, int]],
                reporting: set[str] | frozenset = frozenset()) -> list[str]:
        """Human-readable shortfalls of ``expected`` = {topic: (min pubs, min subs)}: endpoint
        counts, writers' own match counts, and those of the readers in ``reporting``."""
        out = []
        for topic, (npub, nsub) in expected.items():
            pub, sub = self.counts(topic)
            pubs, subs = self.endpoint_nodes(topic)
            if pub < npub or sub < nsub:
                out.append(f"{topic}: {pub}/{npub} publishers {sorted(set(pubs))}, "
                           f"{sub}/{nsub} subscribers {sorted(set(subs))}")
                continue
            me = self.node.get_name()
            for writer in sorted(set(pubs)):
                n = (self.control_pub.get_subscription_count() if writer == me
                     else self.matched.get(writer, {}).get(topic))
                if n is None or n < nsub:
                    out.append(f"{topic}: publisher {writer} has matched "
                               f"{'?' if n is None else n}/{nsub} subscribers itself")
            for reader in sorted(set(subs) & (set(reporting) | {me})):
                n = (self.status_sub.get_publisher_count() if reader == me
                     else self.matched_pubs.get(reader, {}).get(topic))
                if n is None or n < npub:
                    out.append(f"{topic}: subscriber {reader} has matched "
                               f"{'?' if n is None else n}/{npub} publishers itself")
        return out

    def wait_ready(self, expected: dict[str, tuple[int, int]], timeout_s: float,
                   check: Callable[[], None] | None = None,
                   reporting: set[str] | frozenset = frozenset(),
                   exclusive: dict[str, tuple[int, int]] | None = None) -> float:
        """Spin until every topic has its expected endpoint counts; returns seconds waited.

        Every writer of an expected topic, and every reader among ``reporting`` (the run's
        own ROS node names), must also report its own match counts on /diagnostics.
        ``exclusive`` (default ``expected``) bounds the publishers of the single-writer
        topics (:meth:`check_exclusive`).  ``check`` is called on every turn (it raises to abort, e.g. when a
        node process died).

        Raises
        ------
        GraphTimeout
            Listing what is still missing.
        """
        t0 = time.monotonic()
        while True:
            if check:
                check()
            if not self.missing(expected, reporting):
                self.check_exclusive(exclusive or expected)
                return time.monotonic() - t0
            if time.monotonic() - t0 > timeout_s:
                raise GraphTimeout("the nodes did not all connect within "
                                   f"{timeout_s:g} s: " + "; ".join(self.missing(expected, reporting)))
            self.spin(0.05)

    def check_exclusive(self, expected: dict[str, tuple[int, int]],
                        single: tuple[str, ...] = (contract.PMU.name, contract.EV_COMMAND.name)
                        ) -> None:
        """Fail if another run shares the domain: a single-writer topic has extra publishers."""
        for topic in single:
            # the count is cheap; the endpoints' names (with their QoS) only for the message
            if topic in expected and self.node.count_publishers(topic) > expected[topic][0]:
                pubs, _ = self.endpoint_nodes(topic)
                if len(pubs) > expected[topic][0]:
                    raise GraphTimeout(
                        f"ROS domain {os.environ.get('ROS_DOMAIN_ID')} is shared with another run: "
                        f"{topic} has {len(pubs)} publishers {sorted(pubs)}; choose another "
                        "ros.domain_id (or --domain-id); the results of both runs are void")

    def wait_state(self, states: set[str], timeout_s: float,
                   check: Callable[[], None] | None = None) -> str:
        """Spin until the plant reports one of ``states``; returns it."""
        t0 = time.monotonic()
        while self.state not in states:
            if check:
                check()
            if time.monotonic() - t0 > timeout_s:
                raise GraphTimeout(f"the plant did not report {'/'.join(sorted(states))} within "
                                   f"{timeout_s:g} s (last state {self.state or 'none'!r})")
            self.spin(0.05)
        return self.state

    # -- control -------------------------------------------------------------------
    def send(self, command: str) -> None:
        self.control_pub.publish(contract.pack_run_control(command))

    def close(self, timeout_s: float = 10.0) -> None:
        """Leave the domain.  Fast DDS has been seen (once, after a run whose nodes had all
        exited) to block for good inside the run-control writer's deletion; the participant
        is therefore torn down in a daemon thread, and a teardown that does not finish in
        ``timeout_s`` is abandoned with a warning so that the next run (and the results)
        still come."""
        import sys
        import threading

        def teardown():
            try:
                self.executor.shutdown(timeout_sec=1.0)
                self.node.destroy_node()
            finally:
                self._rclpy.try_shutdown(context=self.context)

        t = threading.Thread(target=teardown, name="rungraph-close", daemon=True)
        t.start()
        t.join(timeout_s)
        if t.is_alive():
            print(f"evshield: warning: the launcher's ROS participant did not shut down within "
                  f"{timeout_s:g} s (Fast DDS writer deletion blocked); continuing without it",
                  file=sys.stderr)
