"""Helpers of the in-process ROS fuzz tests (imported by name from the test folders).

* :func:`ros_context` -- a private rclpy Context on ROS domain 63, localhost discovery, set in
  this process's environment only while it is open; no run key (nothing signed or checked).
* :func:`build_node` -- a node class of the project built in that context with parameter
  overrides (the node shells take no constructor arguments: ``rosnode.NODE_OPTIONS`` carries
  them for the time of the call).
* strategies: :func:`joint_states` (arbitrary or plausible ``sensor_msgs/JointState``) and
  :func:`cdr_bytes` (random bytes, truncated / mutated / extended valid CDR).
"""

from __future__ import annotations

import array
import contextlib
import copy
import os
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings, strategies as st

from evshield_base import contract as ct
from evshield_base import rosnode as ru

DOMAIN_ID = 63
REPO = Path(__file__).resolve().parents[2]
GAIN_FILE = REPO / "offline_synthesis" / "offline_synthesis" / "gains" / "mixed_robust"
LINEAR_MODEL = REPO / "offline_synthesis" / "offline_synthesis" / "case" / "ieee39_linear.npz"

FUZZ = settings(max_examples=200, deadline=None, database=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

INT32 = (-(2**31), 2**31 - 1)
UINT32 = (0, 2**32 - 1)


@contextlib.contextmanager
def ros_context():
    """rclpy initialized in a private Context (domain 63, localhost only); yields the context."""
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    env = {"ROS_DOMAIN_ID": str(DOMAIN_ID), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
           "EVSHIELD_RUN_KEY": None}
    saved = {k: os.environ.get(k) for k in env}
    for k, v in env.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v
    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN_ID, signal_handler_options=SignalHandlerOptions.NO)
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def build_node(cls, ctx, **params):
    """``cls()`` in ``ctx`` with ``params`` as parameter overrides."""
    from rclpy.parameter import Parameter

    saved = dict(ru.NODE_OPTIONS)
    ru.NODE_OPTIONS.update(context=ctx, parameter_overrides=[
        Parameter(k, value=str(v) if isinstance(v, Path) else v) for k, v in params.items()])
    try:
        return cls()
    finally:
        ru.NODE_OPTIONS.clear()
        ru.NODE_OPTIONS.update(saved)


class Pristine:
    """The node's own plain-Python state as built (its core, counters, kept answers), restored
    before each example so that every example starts from a fresh node and a failure can be
    replayed; rclpy entities (publishers, timers, ...) are left as they are.  The state is
    copied as one whole, so objects shared between attributes stay shared; ``share`` lists
    objects that never change (e.g. precomputed matrices), used as they are instead of copied."""

    def __init__(self, node, share=()):
        from rclpy.node import Node

        probe = Node("pristine_probe", context=node.context, **ru.NODE_OPTIONS)
        base = set(vars(probe))                 # what every rclpy Node has
        probe.destroy_node()
        self.node = node
        self.answers = {k: v for k, v in vars(node).items() if isinstance(v, ru.FrameAnswer)}
        own = {}
        for k, v in vars(node).items():
            if k in base or k in self.answers or type(v).__module__.startswith("rclpy"):
                continue
            try:
                copy.deepcopy(v)
            except Exception:           # an rclpy handle inside: not ours to reset
                continue
            own[k] = v
        self.share = tuple(share)
        self.state = copy.deepcopy((own, {k: (a.seq, a.msg) for k, a in self.answers.items()}),
                                   self._memo())

    def _memo(self) -> dict:
        return {id(o): o for o in self.share}

    def restore(self) -> None:
        own, kept = copy.deepcopy(self.state, self._memo())
        for k, v in own.items():
            setattr(self.node, k, v)
        for k, (seq, msg) in kept.items():
            self.answers[k].seq, self.answers[k].msg = seq, msg


def joint_state(frame_id="", sec=0, nanosec=0, name=(), position=(), velocity=(), effort=()):
    msg = ct.msg_class(ct.PMU)()
    msg.header.frame_id = frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    msg.name = list(name)
    msg.position, msg.velocity, msg.effort = (array.array("d", v) for v in (position, velocity, effort))
    return msg


any_float = st.floats(allow_nan=True, allow_infinity=True)


def joint_states(sizes=(10,), near=(60.0, 0.0), effort=st.integers(0, 0xFFFF).map(float),
                 seqs=st.integers(-2, 60), well_formed=False):
    """``JointState`` messages: half arbitrary, half plausible for a topic.

    Parameters
    ----------
    sizes : value counts a plausible message has (others are drawn too)
    near : values a plausible message's entries lie near
    effort : strategy of a plausible ``effort`` entry (STAT word, validity, flag)
    seqs : strategy of a plausible frame seq
    well_formed : stamps within ``set_stamp``'s range (sec >= 0, nanosec < 1e9), frame ids
        with plausible seqs only, at least one value, finite values bounded by 1e6 (NaN and inf
        still drawn): the variant the nodes survive today (see the xfail tests for the rest)
    """
    if well_formed:
        sec, nanosec = st.integers(0, 2**31 - 2), st.integers(0, 10**9 - 1)
    else:
        sec = st.one_of(st.integers(0, 100), st.integers(*INT32))
        nanosec = st.one_of(st.integers(0, 10**9 - 1), st.integers(*UINT32))
    frame_id = st.one_of(
        seqs.map(str),
        st.builds(lambda s, t: f"{s}:{t}", seqs, st.integers(-10**9, 10**12)),
        st.builds(lambda s, tag: f"{s}#{tag}", seqs, st.text("0123456789abcdef#", max_size=34)))
    if not well_formed:
        frame_id = st.one_of(frame_id, st.text(max_size=24), st.integers(-10**20, 10**20).map(str))
    size = st.one_of(st.sampled_from(sizes), st.integers(int(well_formed), max(sizes) + 2))
    wild = (st.one_of(st.floats(-1e6, 1e6), st.sampled_from([float("nan"), float("inf"), -float("inf")]))
            if well_formed else any_float)
    value = st.one_of(*(st.floats(c - 0.3, c + 0.3) for c in near), wild)

    @st.composite
    def plausible(draw):
        n = draw(size)

        def vec(elem, least=0):
            """A vector near one drawn value, with a few entries drawn on their own (cheap to
            draw, so an example can carry many messages)."""
            m = draw(st.one_of(st.just(n), st.integers(least, n + 2)))
            v = np.full(m, draw(elem))
            if m and draw(st.booleans()):
                rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
                with np.errstate(all="ignore"):
                    v = v + rng.standard_normal(m) * draw(st.sampled_from([1e-3, 0.05, 10.0]))
            for _ in range(draw(st.integers(0, 2)) if m else 0):
                v[draw(st.integers(0, m - 1))] = draw(st.one_of(elem, wild))
            return v.tolist()

        return joint_state(draw(frame_id), draw(sec), draw(nanosec),
                           draw(st.lists(st.text(max_size=6), max_size=3)),
                           vec(value, int(well_formed)), vec(st.one_of(st.floats(-0.01, 0.01), wild)),
                           vec(st.one_of(effort, wild)))

    arbitrary = st.builds(joint_state, frame_id, sec, nanosec,
                          st.lists(st.text(max_size=6), max_size=4),
                          *(st.lists(wild, min_size=int(well_formed), max_size=8) for _ in range(3)))
    return st.one_of(plausible(), arbitrary)


def cdr_bytes(messages):
    """Bytes for a subscription: random, or a valid CDR of one of ``messages`` truncated,
    with bytes overwritten, or with bytes appended."""
    from rclpy.serialization import serialize_message

    @st.composite
    def mutated(draw):
        data = bytearray(serialize_message(draw(messages)))
        how = draw(st.sampled_from(["truncate", "overwrite", "append", "as_is"]))
        if how == "truncate":
            del data[draw(st.integers(0, len(data))):]
        elif how == "overwrite":
            for _ in range(draw(st.integers(1, 4))):
                data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
        elif how == "append":
            data += draw(st.binary(min_size=1, max_size=16))
        return bytes(data)

    return st.one_of(st.binary(max_size=96), mutated())


def deliver(node, pristine, callbacks, msgs):
    """Fresh node state (``pristine.restore()``), then each ``(callback name, message)`` of
    ``msgs`` to that callback of ``node`` (one of ``callbacks``); nothing may raise."""
    pristine.restore()
    handlers = {name: getattr(node, name) for name in callbacks}
    with np.errstate(all="ignore"):
        for which, msg in msgs:
            handlers[which](msg)


def fuzz_subscriptions(node, pristine, topics, base):
    """Fuzzed CDR bytes (:func:`cdr_bytes` of JointStates shaped like ``base``, a list of
    ``(sizes, near)``) through each subscription of ``node`` on ``topics``: deserialized by
    the raw wrapper, then the node's callback; nothing may raise."""
    subs = [s for s in node.subscriptions if s.topic_name in topics]
    assert len(subs) == len(topics)
    messages = st.one_of(*(joint_states(sizes, near, well_formed=True) for sizes, near in base))

    @FUZZ
    @given(st.integers(0, len(subs) - 1), cdr_bytes(messages))
    def check(i, data):
        pristine.restore()
        with np.errstate(all="ignore"):
            subs[i].callback(data)           # deserialize (raw=True), then the node's callback
    check()
