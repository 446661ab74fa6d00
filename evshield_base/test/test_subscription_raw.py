"""rosnode.subscription takes raw CDR and deserializes it itself: a message that does not
decode is counted in ``node.undecodable_messages`` and dropped, never raised out of spin.

In-process rclpy only (private Context, domain 63, localhost): one node, no other process.
"""

import sys
import time
from pathlib import Path

import pytest
from hypothesis import given, strategies as st

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ros_fuzz import FUZZ, cdr_bytes, joint_states, ros_context  # noqa: E402

from evshield_base import cdr  # noqa: E402
from evshield_base import contract as ct  # noqa: E402
from evshield_base import rosnode as ru  # noqa: E402


@pytest.fixture(scope="module")
def node():
    from rclpy.node import Node

    with ros_context() as ctx:
        n = Node("subscription_raw_test", context=ctx, **ru.NODE_OPTIONS)
        yield n
        n.destroy_node()


def test_a_node_starts_with_no_undecodable_message(node):
    ru.subscription(node, ct.STATE_ESTIMATE, lambda msg: None)
    assert node.undecodable_messages == 0


@pytest.mark.parametrize("kind", ["single", "events"])
def test_garbage_on_the_wire_is_counted_and_the_next_message_still_arrives(node, kind):
    topic = ct.Topic(f"/evshield_test/raw_{kind}", ct.PMU.msg_type, ct.PMU.qos, "", "", "", "")
    got = []
    sub = ru.subscription(node, topic, got.append)
    pub = node.create_publisher(ct.msg_class(topic), topic.name, ct.qos_profile(topic))
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor

    executor = (EventsExecutor if kind == "events" else SingleThreadedExecutor)(context=node.context)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 10.0
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        good = ct.pack_pmu(7, 70_000_000, [60.0, 60.01], [0, 0], ["G1", "G2"])
        before = node.undecodable_messages
        pub.publish(b"\x00\x01\x00\x00\xff\xff\xff\x7fgarbage!")       # a raw publish: bad CDR
        pub.publish(cdr.encode(good)[:-9])                               # truncated
        pub.publish(cdr.encode(good))
        while len(got) < 1 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)                         # must not raise
        assert [m.header.frame_id for m in got] == ["7"]
        assert list(got[0].position) == [60.0, 60.01]
        assert node.undecodable_messages - before == 2
    finally:
        executor.remove_node(node)
        executor.shutdown()
        node.destroy_subscription(sub)
        node.destroy_publisher(pub)


@pytest.mark.parametrize("topic", [ct.PMU, ct.RUN_CONTROL], ids=lambda t: t.name)
def test_fuzzed_bytes_never_raise_out_of_the_subscription_callback(node, topic):
    from rclpy.serialization import deserialize_message

    cls = ct.msg_class(topic)
    got = []
    sub = ru.subscription(node, topic, got.append)
    if topic.msg_type == ct.PMU.msg_type:
        messages = joint_states()
    else:
        messages = st.text(max_size=40).map(lambda s: cls(data=s))

    @FUZZ
    @given(cdr_bytes(messages))
    def check(data):
        n_got, n_bad = len(got), node.undecodable_messages
        try:
            expected = deserialize_message(data, cls)
        except Exception:
            expected = None
        sub.callback(data)                       # what the executor calls with raw=True: never raises
        # each message is either delivered or counted, never both, never neither
        assert (len(got) - n_got, node.undecodable_messages - n_bad) in ((1, 0), (0, 1))
        if expected is None:
            assert len(got) == n_got                # what rclpy cannot decode never reaches it

    try:
        check()
    finally:
        node.destroy_subscription(sub)
