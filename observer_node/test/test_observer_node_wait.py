"""The observer node's wait for the command a frame's update needs (callbacks driven in-process).

Frame k's time update needs command k-1.  When frame k comes first, the frame waits for the
command, and the command, the next frame or frame k sent again ends the wait; only when frame
k-1 came twice (the plant sent it again: its answers went missing) is there nothing to wait for.
Nothing is spun here, so the node's wall-clock timer cannot end a wait: what a test sees is
decided by the order of the messages alone, as in a lock-step run.
"""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "evshield_base" / "test"))
from ros_fuzz import GAIN_FILE, build_node, ros_context  # noqa: E402

from evshield_base import contract as ct  # noqa: E402
from observer_node.node import ObserverNode  # noqa: E402

GENERATORS = [f"G{i}" for i in range(30, 40)]
CHANNELS = list(ct.ev_channel_names())
PERIOD_NS = 10_000_000


@pytest.fixture(scope="module")
def ctx():
    with ros_context() as c:
        yield c


@pytest.fixture
def node(ctx):
    n = build_node(ObserverNode, ctx, gain_file=GAIN_FILE, input_wait_s=10.0)
    n.sent = []                                    # seq of every estimate published

    class Sink:
        def publish(self, msg):
            n.sent.append(int(msg.header.frame_id.split("#")[0]))
    n.answer.pub = Sink()
    yield n
    n.destroy_node()


def pmu(node, seq, dev_hz=0.0):
    node.pmu_callback(ct.pack_pmu(seq, seq * PERIOD_NS, np.full(10, 60.0 + dev_hz), None,
                                  GENERATORS))


def command(node, seq, p_mw=0.0):
    node.command_callback(ct.pack_ev_command(seq, seq * PERIOD_NS, np.full(len(CHANNELS), p_mw),
                                             0, CHANNELS))


def test_a_frame_waits_for_its_command_until_the_command_comes(node):
    pmu(node, 0)
    command(node, 0)
    pmu(node, 1)
    assert node.sent == [0, 1]                     # command 0 was there: no wait
    pmu(node, 2, 0.01)                             # command 1 held up (a stalled defender)
    assert node.sent == [0, 1]
    command(node, 1, 5.0)
    assert node.sent == [0, 1, 2]
    assert node.core.counters.missing_inputs == 0  # frame 2's update had command 1


def test_the_next_frame_or_the_frame_again_ends_a_wait(node):
    pmu(node, 0)
    pmu(node, 1)                                   # command 0 never comes
    assert node.sent == [0]
    pmu(node, 1)                                   # the plant sends frame 1 again
    assert node.sent == [0, 1] and node.core.counters.missing_inputs == 1
    command(node, 1)
    pmu(node, 2)
    pmu(node, 3)                                   # command 2 missing: frame 3 waits ...
    assert node.sent == [0, 1, 2]
    pmu(node, 4)                                   # ... until frame 4 (the plant went on)
    assert node.sent == [0, 1, 2, 3] and node.core.counters.missing_inputs == 2


def test_a_frame_after_one_sent_again_does_not_wait(node):
    pmu(node, 0)
    command(node, 0)
    pmu(node, 1)                                   # answered at once, but command 1 is lost:
    pmu(node, 1)                                   # the plant sends frame 1 again (answer resent)
    assert node.sent == [0, 1, 1]
    pmu(node, 2)                                   # its command is lost: frame 2 goes on
    assert node.sent == [0, 1, 1, 2] and node.core.counters.missing_inputs == 1
    command(node, 2)
    pmu(node, 3)
    assert node.sent[-1] == 3 and node.core.counters.missing_inputs == 1
