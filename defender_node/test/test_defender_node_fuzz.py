"""The defender node: its PMU and state-estimate callbacks never raise, whatever the message.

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
from ros_fuzz import (deliver, fuzz_subscriptions, FUZZ, GAIN_FILE, Pristine, build_node, joint_state,  # noqa: E402
                      joint_states, ros_context)

from defender_node.node import DefenderNode  # noqa: E402
from evshield_base import contract as ct  # noqa: E402
from offline_synthesis.gainfile import load_gain_file  # noqa: E402

N_STATES = load_gain_file(GAIN_FILE).K.shape[1]         # estimate size the defender takes


@pytest.fixture(scope="module")
def ctx():
    with ros_context() as c:
        yield c


CALLBACKS = ("pmu_callback", "estimate_callback")
TOPICS = (ct.PMU.name, ct.STATE_ESTIMATE.name)
BASE = [((10,), (60.0,)), ((N_STATES,), (0.0,))]


@pytest.fixture
def node(ctx):
    n = build_node(DefenderNode, ctx, gain_file=GAIN_FILE)
    yield n
    n.destroy_node()


def messages(well_formed):
    pmu = joint_states((10,), (60.0,), well_formed=well_formed).map(lambda m: ("pmu_callback", m))
    est = joint_states((N_STATES,), (0.0,), well_formed=well_formed).map(lambda m: ("estimate_callback", m))
    return st.lists(st.one_of(pmu, est), min_size=1, max_size=8)


def test_callbacks_never_raise_for_well_formed_messages(node):
    pristine = Pristine(node)
    FUZZ(given(messages(True))(lambda msgs: deliver(node, pristine, CALLBACKS, msgs)))()


def test_callbacks_never_raise_for_any_message(node):
    pristine = Pristine(node)

    @settings(FUZZ, report_multiple_bugs=False)      # report one failure, shrunk
    @given(messages(False))
    @example([("pmu_callback", joint_state("0", -1, 0, (), [60.0] * 10, [0.0] * 10, [0.0] * 10))])
    @example([("pmu_callback", joint_state("0"))])
    @example([("pmu_callback", joint_state("0", 0, 0, (), [60.1] * 10, [0.0] * 10, [0.0] * 10)),
              ("estimate_callback", joint_state("0", 0, 0, (), [1e307] * N_STATES))])
    def check(msgs):
        deliver(node, pristine, CALLBACKS, msgs)
    check()


def test_fuzzed_cdr_into_each_subscription_never_raises(node):
    pristine = Pristine(node)
    fuzz_subscriptions(node, pristine, TOPICS, BASE)
