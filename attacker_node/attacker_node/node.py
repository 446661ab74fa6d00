"""attacker node: answers every PMU frame with the attack load per bus.

Thin shell over :mod:`attacker_node.core`.  One answer per frame (also when
the load is zero) so the grid's lock-step waits for it; feedback attacks will
use the frame's frequencies.
"""

from __future__ import annotations

import os

# One BLAS thread: the per-frame matrices are small, and on a 2-core machine extra BLAS threads
# compete with the other nodes of the lock-step chain (measured: ANDES step 4.2 -> 3.2 ms/frame).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from evshield import contract as ct
from rclpy.node import Node

from evshield import rosnode as ru
from .core import make_strategy


class AttackerNode(Node):

    def __init__(self):
        super().__init__(ct.NODE_NAMES["attacker_node"], **ru.NODE_OPTIONS)
        d = lambda *a: ru.declare(self, *a)  # noqa: E731
        strategy = d("strategy", "static", "'static' or 'none'")
        buses = d("attack_buses", list(ct.ATTACK_BUSES), "attacked buses (channel order)")
        total_mw = d("total_mw", 800.0, "static attack: step size, MW (split over the buses)")
        start_s = d("start_s", 5.0, "static attack: step time, s")
        stop_s = d("stop_s", -1.0, "static attack: end of the step, s (< 0: never)")
        weights = d("weights", [], "static attack: split weights per bus ([] = equal)")
        frame_period_s = d("frame_period_s", ct.FRAME_PERIOD_S, "PMU frame period, s")
        kwargs = {} if strategy == "none" else dict(
            total_mw=total_mw, start_s=start_s, weights=weights,
            stop_s=stop_s if stop_s >= 0 else float("inf"))
        self.core = make_strategy(strategy, buses, **kwargs)
        self.period_ns = ct.s_to_ns(frame_period_s)
        self.names = list(ct.attack_channel_names(buses))
        self.pub = self.create_publisher(ct.msg_class(ct.ATTACK), ct.ATTACK.name, ct.qos_profile(ct.ATTACK))
        self.create_subscription(ct.msg_class(ct.PMU), ct.PMU.name, self.pmu_callback,
                                 ct.qos_profile(ct.PMU))
        self._msg = ct.msg_class(ct.ATTACK)()
        self.get_logger().info(f"attack {strategy} on buses {buses}")

    def pmu_callback(self, msg) -> None:
        ru.trace("att_pmu_in", -1)
        try:
            frame = ct.unpack_pmu(msg, names=False)
        except ct.ContractError as exc:
            self.get_logger().warning(f"PMU frame unreadable: {exc}", throttle_duration_sec=1.0)
            return
        ans = self.core.answer(frame.seq, frame.stamp_ns, self.period_ns, frame.f_hz)
        self.pub.publish(ct.pack_plant_input(frame.seq, frame.stamp_ns, ans.p_mw, ans.delay_s,
                                             self.names, self._msg))
        ru.trace("att_out", frame.seq)


def main(args=None) -> int:
    return ru.run(AttackerNode, "attacker", args)


if __name__ == "__main__":
    raise SystemExit(main())
