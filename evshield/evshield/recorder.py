"""``evshield_recorder``: records every topic, raw (CDR), into a crash-safe rosbag2/MCAP bag.

The node polls the ROS graph, subscribes with ``raw=True`` to each new topic
(QoS adapted to the offering publishers, as ``ros2 bag record`` does) and
hands the serialized bytes to :class:`evshield.recorder_core.BagWriter`,
which closes an MCAP chunk at least every ``flush_period_s``.  SIGINT and
SIGTERM close the bag cleanly (summary + final ``metadata.yaml``); a SIGKILL
loses at most the last flush period, and ``evshield bag recover`` makes the
rest readable.

Run::

    evshield_recorder --ros-args -p output:=/tmp/run/bag
"""

from __future__ import annotations

import importlib
import time

import rclpy
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from evshield_base import contract as ct
from evshield_base import rosnode as ru
from evshield_base.auth import Authenticator
from evshield_base.rosnode import make_executor
from rclpy.serialization import deserialize_message

from .recorder_core import BagWriter, qos_profile_dict
from .rungraph import LAUNCHER_NODE_NAME

NODE_NAME = "evshield_recorder"
SIGNED_TOPICS = (ct.EV_COMMAND.name, ct.EV_APPLIED.name, ct.ATTACK.name)
"""Control topics whose messages carry an authenticity tag (:mod:`evshield_base.auth`)."""
FORGED_SUFFIX = "/forged"
"""A message with a wrong tag is recorded on ``<topic>/forged``."""


def message_class(msgtype: str):
    """Python class of ``pkg/msg/Type`` (imported from the generated ``pkg.msg`` module)."""
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def _ns(duration) -> int:
    return int(duration.nanoseconds) if duration is not None else 0


def endpoint_qos_dict(qos: QoSProfile) -> dict:
    """A publisher's offered QoS as a rosbag2 v9 ``offered_qos_profiles`` entry."""
    return qos_profile_dict(
        reliability="best_effort" if qos.reliability == ReliabilityPolicy.BEST_EFFORT
        else "reliable",
        durability="transient_local" if qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
        else "volatile",
        history="keep_all" if qos.history == HistoryPolicy.KEEP_ALL else "keep_last",
        depth=qos.depth, deadline_ns=_ns(qos.deadline), lifespan_ns=_ns(qos.lifespan),
        lease_ns=_ns(qos.liveliness_lease_duration))


def subscription_qos(offered: list[QoSProfile], depth: int) -> QoSProfile:
    """Request QoS compatible with every offering publisher (rosbag2's adaptive rule).

    Reliable only when all publishers are reliable; transient-local only when
    all are (so late-joined latched data is received).
    """
    reliable = bool(offered) and all(q.reliability == ReliabilityPolicy.RELIABLE
                                     for q in offered)
    latched = bool(offered) and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL
                                    for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class RecorderNode(Node):
    """Subscribe raw to every topic and write it to a bag."""

    def __init__(self):
        super().__init__(NODE_NAME)
        self.declare_parameter("output", "bag")            # bag folder (created)
        self.declare_parameter("topics", [""])             # only these ([""] = every topic)
        self.declare_parameter("exclude", ["/parameter_events"])
        self.declare_parameter("discovery_period_s", 0.1)  # graph poll period, s
        self.declare_parameter("flush_period_s", 0.5)      # longest time data stays in RAM, s
        self.declare_parameter("chunk_size", 256 * 1024)   # bytes
        self.declare_parameter("depth", 1000)              # subscription queue depth
        self.declare_parameter("compression", "zstd")
        self.declare_parameter("diag_period_s", 1.0)     # wall time between /diagnostics, s
        self.declare_parameter("faults", "")               # the run's injected faults (JSON), kept
        self.declare_parameter("faults_seed", 0)           # in the bag's metadata
        self.declare_parameter("case_hash", "")            # the grid case of the run, kept too
        self.add_on_set_parameters_callback(self.on_set_parameters_callback)

        gp = self.get_parameter
        self.only = {t for t in gp("topics").value if t}
        self.exclude = set(gp("exclude").value) - {""}
        self.depth = int(gp("depth").value)
        self.writer = BagWriter(
            gp("output").value, chunk_size=int(gp("chunk_size").value),
            flush_period_ns=int(gp("flush_period_s").value * 1e9),
            compression=gp("compression").value,
            custom={"recorder": NODE_NAME, **({"faults": gp("faults").value,
                                              "faults_seed": str(gp("faults_seed").value)}
                                             if gp("faults").value else {}),
                    **({"case_hash": gp("case_hash").value} if gp("case_hash").value else {})})
        self.subs = {}
        self._report_at: int | None = None   # PMU count to report at once (the plant's last)
        self.pub_diag = ru.publisher(self, ct.DIAGNOSTICS)
        self.create_timer(float(gp("diag_period_s").value), self.diag_callback,
                          clock=ru.steady_clock())
        self.create_timer(float(gp("discovery_period_s").value), self.discovery_callback)
        self.create_timer(float(gp("flush_period_s").value), self.flush_callback)
        self.discovery_callback()
        self.get_logger().info(f"recording to {self.writer.bag_dir}")

    def on_set_parameters_callback(self, params):
        for p in params:
            if p.name in ("discovery_period_s", "flush_period_s", "diag_period_s") and not p.value > 0:
                return SetParametersResult(successful=False, reason=f"{p.name} must be > 0")
            if p.name in ("chunk_size", "depth") and not p.value > 0:
                return SetParametersResult(successful=False, reason=f"{p.name} must be > 0")
        return SetParametersResult(successful=True)

    def discovery_callback(self):
        for topic, types in self.get_topic_names_and_types():
            if topic in self.subs or topic in self.exclude or (self.only and topic not in self.only):
                continue
            if len(types) != 1:
                self.get_logger().warn(f"{topic} has several types {types}; not recorded")
                self.subs[topic] = None
                continue
            infos = [i for i in self.get_publishers_info_by_topic(topic)
                     if i.node_name != NODE_NAME]
            if not infos:
                continue  # only subscribers so far; wait for a publisher
            offered = [i.qos_profile for i in infos]
            try:
                cls = message_class(types[0])
                self.writer.add_topic(topic, types[0], [endpoint_qos_dict(q) for q in offered])
            except (ImportError, AttributeError, LookupError, ValueError) as exc:
                self.get_logger().error(f"{topic}: cannot record {types[0]}: {exc}")
                self.subs[topic] = None
                continue
            self.subs[topic] = self.create_subscription(
                cls, topic, self._make_callback(topic),
                subscription_qos(offered, self.depth), raw=True,
                event_callbacks=ru.matched_events(self, "subscription"))
            self.get_logger().info(f"recording {topic} [{types[0]}]")

    def diag_callback(self) -> None:
        """Its reader-side match counts, so the launcher starts only when the bag will get
        every message (every second, and at once when a match changes)."""
        counters = dict(topics=len([s for s in self.subs.values() if s is not None]),
                        forged_recorded=sum(self.writer.topics[t + FORGED_SUFFIX].count
                                            for t in SIGNED_TOPICS
                                            if t + FORGED_SUFFIX in self.writer.topics),
                        pmu_recorded=(self.writer.topics[ct.PMU.name].count
                                      if ct.PMU.name in self.writer.topics else 0),
                        **ru.node_counters(self))
        self.pub_diag.publish(ct.pack_diagnostics(time.time_ns(), [
            ct.pack_status(NODE_NAME, "recording", counters)]))

    def _make_callback(self, topic: str):
        write = self.writer.write
        if topic == ct.RUN_STATUS.name:
            # report pmu_recorded at once on the plant's status, and again when the PMU count
            # reaches that of the plant's last status (finished or failed): the launcher and
            # the plant, which wait for the last frames to reach the bag, then need not wait
            # for the next diagnostics period
            status_cls = ct.msg_class(ct.RUN_STATUS)

            def status_callback(data: bytes) -> None:
                write(topic, data, time.time_ns())
                _, state, _, counters = ct.unpack_status(deserialize_message(data, status_cls))
                published = counters.get("pmu_published", "")
                self._report_at = (int(published) if state in ("finished", "failed")
                                   and published.isdigit() else None)
                self.diag_callback()
            return status_callback
        if topic == ct.PMU.name:
            def pmu_callback(data: bytes) -> None:
                write(topic, data, time.time_ns())
                if self._report_at is not None and self.writer.topics[topic].count >= self._report_at:
                    self._report_at = None
                    self.diag_callback()
            return pmu_callback
        if topic not in SIGNED_TOPICS or not Authenticator(topic).enabled:
            def message_callback(data: bytes) -> None:
                write(topic, data, time.time_ns())
            return message_callback
        # a control topic of a run with a key: a message with a wrong tag (a forger's) is kept
        # too, on '<topic>/forged', so readers of the contract topics see the genuine traffic
        # (a message that does not decode cannot carry a valid tag either)
        auth = Authenticator(topic)
        quarantine = topic + FORGED_SUFFIX

        def signed_callback(data: bytes) -> None:
            now = time.time_ns()
            if auth.check_cdr(data):
                write(topic, data, now)
                return
            if quarantine not in self.writer.topics:
                self.writer.add_topic(quarantine, "sensor_msgs/msg/JointState", [])
            write(quarantine, data, now)
        return signed_callback

    def others_publishing(self) -> bool:
        """Does a node other than this one and the launcher still publish on a recorded topic?
        (The launcher outlives the recorder; it said stop before the nodes were stopped.)"""
        return any(i.node_name not in (NODE_NAME, LAUNCHER_NODE_NAME)
                   for topic, sub in self.subs.items() if sub is not None
                   for i in self.get_publishers_info_by_topic(topic))

    def flush_callback(self):
        self.writer.flush()

    def close(self):
        self.writer.close()


def spin_and_drain(executor, node: "RecorderNode", drain_quiet_s: float = 0.3,
                   drain_max_s: float = 3.0, alone_quiet_s: float = 0.02) -> str:
    """Spin until SIGINT / SIGTERM, then keep taking what is still queued (until no message
    came for ``drain_quiet_s``, at most ``drain_max_s``), so a stopped recorder keeps every
    message published before its stop.  When no other node publishes on a recorded topic any
    more (the launcher stops the recorder after every other node, and a node leaves only once
    the recorder has acknowledged what it published, ``rosnode.wait_for_acks``: their writes
    are in its queues already), ``alone_quiet_s`` without a message is enough.

    Returns how the drain ended: ``"alone"``, ``"quiet"``, ``"at most"`` (``drain_max_s``) or
    ``"shutdown"`` (the context was shut down)."""
    stop = ru.StopSignal()
    stop.wake(executor)
    try:
        ru.spin_until_shutdown(executor, keep_going=lambda: not stop.requested)
        last, t_last = node.writer.message_count, time.monotonic()
        t0 = t_last
        while rclpy.ok():
            executor.spin_once(timeout_sec=alone_quiet_s / 2)
            count, now = node.writer.message_count, time.monotonic()
            if count != last:
                last, t_last = count, now
            elif now - t_last >= drain_quiet_s:
                return "quiet"
            elif now - t_last >= alone_quiet_s and not node.others_publishing():
                return "alone"
            if now - t0 >= drain_max_s:
                return "at most"
        return "shutdown"
    finally:
        stop.restore()


def main(args=None):
    import sys

    from rclpy.signals import SignalHandlerOptions

    # the recorder handles SIGINT / SIGTERM itself: it drains its queues before closing the bag
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = RecorderNode()
        executor = make_executor()
        executor.add_node(node)
        with ru.profiled(NODE_NAME):
            ended = spin_and_drain(executor, node)
        node.get_logger().info(f"stopped; drain ended: {ended}, "
                               f"{node.writer.message_count} messages")
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (OSError, ValueError, RuntimeError) as exc:
        if node is None:            # bad output folder / parameters: one line, exit 1
            print(f"{NODE_NAME}: error: {exc}", file=sys.stderr)
            rclpy.try_shutdown()
            return 1
        raise
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
