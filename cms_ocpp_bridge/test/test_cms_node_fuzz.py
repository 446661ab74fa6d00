"""The CMS bridge node: its EV-command and PMU callbacks never raise, whatever the message.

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

from cms_ocpp_bridge.node import CmsBridgeNode  # noqa: E402
from evshield_base import contract as ct  # noqa: E402


@pytest.fixture(scope="module")
def ctx():
    with ros_context() as c:
        yield c


CALLBACKS = ("command_callback", "pmu_callback")
TOPICS = (ct.EV_COMMAND.name, ct.PMU.name)
BASE = [((38,), (0.0,)), ((10,), (60.0,))]


@pytest.fixture
def node(ctx):
    # resend_gap_s 0: a repeated PMU frame always counts as the plant's resend (no wall clock)
    n = build_node(CmsBridgeNode, ctx, resend_gap_s=0.0, stale_frames=1)
    yield n
    n.destroy_node()


def messages(well_formed):
    cmd = joint_states((38,), (0.0, 50.0), effort=st.sampled_from([0.0, 1.0, 5.0, 13.0]),
                       well_formed=well_formed).map(lambda m: ("command_callback", m))
    pmu = joint_states((10,), (60.0,), well_formed=well_formed).map(lambda m: ("pmu_callback", m))
    return st.lists(st.one_of(cmd, pmu), min_size=1, max_size=8)


def test_callbacks_never_raise_for_well_formed_messages(node):
    pristine = Pristine(node)
    FUZZ(given(messages(True))(lambda msgs: deliver(node, pristine, CALLBACKS, msgs)))()


def test_callbacks_never_raise_for_any_message(node):
    pristine = Pristine(node)

    @settings(FUZZ, report_multiple_bugs=False)      # report one failure, shrunk
    @given(messages(False))
    @example([("command_callback", joint_state("0", -1, 0, (), [0.0] * 38, [], [0.0] * 38))])
    @example([("command_callback", joint_state("0", 0, 0, (), [1e303] * 38, [], [0.0] * 38))])
    def check(msgs):
        deliver(node, pristine, CALLBACKS, msgs)
    check()


def test_fuzzed_cdr_into_each_subscription_never_raises(node):
    pristine = Pristine(node)
    fuzz_subscriptions(node, pristine, TOPICS, BASE)
