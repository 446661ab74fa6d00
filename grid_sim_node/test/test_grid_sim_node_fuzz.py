"""The grid_sim node (plant linear, running): its applied-set-point and attack callbacks never
raise, whatever the message.

Hypothesis-made ``sensor_msgs/JointState`` messages (any frame_id, names, float arrays of any
length with NaN / inf) go straight to the callbacks, fuzzed CDR bytes through each
subscription's deserialize-and-callback path; the node is built in-process (private Context,
domain 63) and its state restored before each example.
"""

import sys
from pathlib import Path

import pytest
from hypothesis import given, strategies as st

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "evshield_base" / "test"))
from ros_fuzz import (deliver, fuzz_subscriptions, FUZZ, LINEAR_MODEL, Pristine, build_node, joint_states,  # noqa: E402
                      ros_context)

from evshield_base import contract as ct  # noqa: E402
from grid_sim_node.node import GridSimNode  # noqa: E402


@pytest.fixture(scope="module")
def ctx():
    with ros_context() as c:
        yield c


CALLBACKS = ("applied_callback", "attack_callback")
TOPICS = (ct.EV_APPLIED.name, ct.ATTACK.name)
BASE = [((38,), (0.0,)), ((4,), (0.0, 100.0))]


@pytest.fixture
def node(ctx):
    n = build_node(GridSimNode, ctx, plant="linear", linear_model_path=LINEAR_MODEL,
                   end_time_s=1000.0)
    n.start()                                  # running: answers advance the plant
    yield n
    n.destroy_node()


def unchanging(node):
    """The linear plant's model and ZOH matrices: made once, never changed."""
    return node.core.plant.model, node.core.plant._zoh, node.core.plant._BB, node.core.plant._DD


def messages(well_formed):
    validity = st.sampled_from([0.5, 0.0, -1.0, 0.02])
    ev = joint_states((38,), (0.0,), effort=validity, seqs=st.integers(-2, 4),
                      well_formed=well_formed).map(lambda m: ("applied_callback", m))
    att = joint_states((4,), (0.0, 100.0), effort=validity, seqs=st.integers(-2, 4),
                       well_formed=well_formed).map(lambda m: ("attack_callback", m))
    return st.lists(st.one_of(ev, att), min_size=1, max_size=8)


def test_callbacks_never_raise_for_well_formed_messages(node):
    pristine = Pristine(node, share=unchanging(node))
    FUZZ(given(messages(True))(lambda msgs: deliver(node, pristine, CALLBACKS, msgs)))()


def test_callbacks_never_raise_for_any_message(node):
    pristine = Pristine(node, share=unchanging(node))
    FUZZ(given(messages(False))(lambda msgs: deliver(node, pristine, CALLBACKS, msgs)))()


def test_fuzzed_cdr_into_each_subscription_never_raises(node):
    pristine = Pristine(node, share=unchanging(node))
    fuzz_subscriptions(node, pristine, TOPICS, BASE)
