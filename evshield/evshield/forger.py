"""A forger: a second publisher on a control topic sending forged set-points (fault ``forge``).

Started by the launcher's fault driver without the run's key.  For every PMU
frame it answers like the real publisher would -- same frame ids, same
channels -- but with forged values (every EV channel at ``+ev_mw``, or every
attacked bus at ``attack_mw``) and a tag it cannot make right.  The plant,
the CMS bridge and the observer must refuse every one of them
(``forged_refused`` in their ``/diagnostics`` and in ``run.json``).
"""

from __future__ import annotations

import secrets

import numpy as np
from evshield_base import contract as ct
from evshield_base import rosnode as ru
from evshield_base.auth import TAG_SEP
from rclpy.node import Node

TOPICS = {"ev_command": ct.EV_COMMAND, "attack": ct.ATTACK}


class ForgerNode(Node):

    def __init__(self):
        super().__init__("evshield_forger", **ru.NODE_OPTIONS)
        d = lambda *a: ru.declare(self, *a)  # noqa: E731
        topic = d("topic", "ev_command", "forged topic: 'ev_command' or 'attack'")
        self.ev_mw = d("ev_mw", 400.0, "forged EV command per channel, MW / Mvar")
        self.attack_mw = d("attack_mw", 1000.0, "forged attack load per bus, MW")
        self.attack_buses = d("attack_buses", list(ct.ATTACK_BUSES), "buses of the forged attack")
        self.from_ns = ct.s_to_ns(d("from_s", 0.0, "send from this sim time on, s"))
        if topic not in TOPICS:
            raise ValueError(f"topic must be one of {', '.join(TOPICS)}, got {topic!r}")
        self.topic = TOPICS[topic]
        self.pub_diag = ru.publisher(self, ct.DIAGNOSTICS)
        self.pub = ru.publisher(self, self.topic)
        ru.subscription(self, ct.PMU, self.pmu_callback)
        self.sent = 0
        self.create_timer(1.0, self.diag_callback, clock=ru.steady_clock())
        self.get_logger().info(f"forging {self.topic.name}")

    def pmu_callback(self, msg) -> None:
        frame = ct.unpack_pmu(msg, names=False)
        if frame.stamp_ns < self.from_ns:
            return
        if self.topic is ct.EV_COMMAND:
            names = ct.ev_channel_names()
            out = ct.pack_ev_command(frame.seq, frame.stamp_ns, np.full(len(names), self.ev_mw),
                                     ct.CMD_ENGAGED, names)
        else:
            names = ct.attack_channel_names(self.attack_buses)
            out = ct.pack_plant_input(frame.seq, frame.stamp_ns, np.full(len(names), self.attack_mw),
                                      0.0, names)
        out.header.frame_id += TAG_SEP + secrets.token_hex(16)      # a guess: never right
        self.pub.publish(out)
        self.sent += 1

    def diag_callback(self) -> None:
        st = ct.pack_status(self.get_name(), "forging", dict(forged_sent=self.sent,
                                                             **ru.node_counters(self)))
        self.pub_diag.publish(ct.pack_diagnostics(0, [st]))


def main(args=None) -> int:
    return ru.run(ForgerNode, "forger", args)


if __name__ == "__main__":
    raise SystemExit(main())
