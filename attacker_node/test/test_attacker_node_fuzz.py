"""The attacker node: its PMU callback never raises, whatever the message.

Hypothesis-made ``sensor_msgs/JointState`` messages (any frame_id, names, float arrays of any
length with NaN / inf) go straight to the callbacks, fuzzed CDR bytes through each
subscription's deserialize-and-callback path; the node is built in-process (private Context,
domain 63) and its state restored before each example.
"""

import sys
from pathlib import Path

import pytest
from hypothesis import example, given, settings, strategies as st

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "evshield_base" / "test"))
from ros_fuzz import (deliver, fuzz_subscriptions, FUZZ, Pristine, build_node, joint_state, joint_states,  # noqa: E402
                      ros_context)

from attacker_node.node import AttackerNode  # noqa: E402
from evshield_base import contract as ct  # noqa: E402


@pytest.fixture(scope="module")
def ctx():
    with ros_context() as c:
        yield c


CALLBACKS = ("pmu_callback",)
TOPICS = (ct.PMU.name,)
BASE = [((10,), (60.0,))]


@pytest.fixture
def node(ctx):
    n = build_node(AttackerNode, ctx, start_s=0.05)
    yield n
    n.destroy_node()


def messages(well_formed):
    pmu = joint_states((10,), (60.0,), well_formed=well_formed).map(lambda m: ("pmu_callback", m))
    return st.lists(pmu, min_size=1, max_size=8)


def test_callbacks_never_raise_for_well_formed_messages(node):
    pristine = Pristine(node)
    FUZZ(given(messages(True))(lambda msgs: deliver(node, pristine, CALLBACKS, msgs)))()


def test_callbacks_never_raise_for_any_message(node):
    pristine = Pristine(node)

    @settings(FUZZ, report_multiple_bugs=False)      # report one failure, shrunk
    @given(messages(False))
    @example([("pmu_callback", joint_state("0", -1, 0, (), [60.0] * 10, [0.0] * 10, [0.0] * 10))])
    def check(msgs):
        deliver(node, pristine, CALLBACKS, msgs)
    check()


def test_fuzzed_cdr_into_each_subscription_never_raises(node):
    pristine = Pristine(node)
    fuzz_subscriptions(node, pristine, TOPICS, BASE)
