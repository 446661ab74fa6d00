"""The observer node: its PMU and EV-command callbacks never raise, whatever the message.

Hypothesis-made ``sensor_msgs/JointState`` messages (any frame_id, names, float arrays of any
length with NaN / inf) go straight to the callbacks, fuzzed CDR bytes through each
subscription's deserialize-and-callback path; the node is built in-process (private Context,
domain 63) and its state restored before each example.
"""

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings, strategies as st

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "evshield_base" / "test"))
import ros_fuzz  # noqa: E402
from ros_fuzz import (deliver, fuzz_subscriptions, FUZZ, GAIN_FILE, build_node, joint_state, joint_states,  # noqa: E402
                      ros_context)

from evshield_base import contract as ct  # noqa: E402
from observer_node.node import ObserverNode  # noqa: E402


@pytest.fixture(scope="module")
def ctx():
    with ros_context() as c:
        yield c


CALLBACKS = ("pmu_callback", "command_callback")
TOPICS = (ct.PMU.name, ct.EV_COMMAND.name)
BASE = [((10,), (60.0,)), ((38,), (0.0,))]


class TooMuchWork(Exception):
    pass


class BoundedAd(np.ndarray):
    """The observer's ``Ad``: counts the time-update products of an example and stops one that
    would not end (a huge seq gap, see test_observer_properties) instead of hanging the test."""

    calls = 0

    def __matmul__(self, other):
        BoundedAd.calls += 1
        if BoundedAd.calls > 100_000:
            raise TooMuchWork("more than 100000 time-update steps for the messages of one example")
        return np.asarray(self) @ other


class Pristine(ros_fuzz.Pristine):
    def restore(self):
        super().restore()
        BoundedAd.calls = 0


@pytest.fixture
def node(ctx):
    n = build_node(ObserverNode, ctx, gain_file=GAIN_FILE)
    n.core.m = dataclasses.replace(n.core.m, Ad=n.core.m.Ad.view(BoundedAd))
    yield n
    n.destroy_node()


def messages(well_formed):
    pmu = joint_states((10,), (60.0,), well_formed=well_formed).map(lambda m: ("pmu_callback", m))
    cmd = joint_states((38,), (0.0,), effort=st.sampled_from([0.0, 1.0, 5.0, 13.0]),
                       well_formed=well_formed).map(lambda m: ("command_callback", m))
    return st.lists(st.one_of(pmu, cmd), min_size=1, max_size=8)


def test_callbacks_never_raise_for_well_formed_messages(node):
    pristine = Pristine(node)
    FUZZ(given(messages(True))(lambda msgs: deliver(node, pristine, CALLBACKS, msgs)))()


def test_callbacks_never_raise_for_any_message(node):
    pristine = Pristine(node)

    @settings(FUZZ, report_multiple_bugs=False)      # report one failure, shrunk
    @given(messages(False))
    @example([("pmu_callback", joint_state("0", 0, 0, (), [60.0] * 10, [0.0] * 10, [0.0] * 10)),
              ("pmu_callback", joint_state("1000000000000", 1, 0, (), [60.0] * 10, [0.0] * 10,
                                           [0.0] * 10))])
    def check(msgs):
        deliver(node, pristine, CALLBACKS, msgs)
    check()


def test_fuzzed_cdr_into_each_subscription_never_raises(node):
    pristine = Pristine(node)
    fuzz_subscriptions(node, pristine, TOPICS, BASE)
