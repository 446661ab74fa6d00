"""One rclpy hop between two processes, bare and with this project's helpers: the floor under
each hop of the control chain (``bench/bench_profile.py``).

A pinger process publishes a PMU frame on ``/evshield/pmu``; an echo process answers each with
a state estimate on ``/evshield/state_estimate``; the pinger sends the next frame when the
answer arrives.  The round trip over 2,000 frames is two hops.  Variants, in one invocation:

* ``plain``: typed subscriptions, the received message published back as it is;
* ``helpers``: :func:`evshield_base.rosnode.subscription` / ``publisher`` (raw CDR taken and
  deserialized in Python, matched-event callbacks), the frame packed with
  :func:`evshield_base.contract.pack_pmu`, unpacked and answered with ``pack_state_estimate``
  (what the observer does, less its core).

Both processes run ``SCHED_FIFO`` 10 where permitted (as ``ros.priority: fifo`` runs the chain),
in their own ROS domain with localhost-only discovery, on the contract's QoS.

    python bench/bench_hop.py [--frames 2000] [--domain-id 59]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

import numpy as np
from _common import REPO, env, fifo_or_normal, ros_env, spin_for, spin_until_stopped

sys.path[:0] = [str(REPO / "evshield_base")]

VARIANTS = ("plain", "helpers")


def _endpoints(node, variant: str, sub_topic, pub_topic, callback):
    from evshield_base import contract as ct
    from evshield_base import rosnode as ru

    if variant == "helpers":
        return ru.publisher(node, pub_topic), ru.subscription(node, sub_topic, callback)
    pub = node.create_publisher(ct.msg_class(pub_topic), pub_topic.name, ct.qos_profile(pub_topic))
    return pub, node.create_subscription(ct.msg_class(sub_topic), sub_topic.name, callback,
                                         ct.qos_profile(sub_topic))


def role(which: str, variant: str, frames: int) -> None:
    """Run the pinger or the echo (a subprocess of :func:`main`)."""
    import rclpy
    from rclpy.node import Node

    from evshield_base import contract as ct
    from evshield_base import rosnode as ru

    prio = fifo_or_normal()
    rclpy.init()
    node = Node(f"bench_hop_{which}", **ru.NODE_OPTIONS)
    ex = ru.make_executor()
    ex.add_node(node)
    gens = [f"G{i}" for i in range(30, 40)]
    states = [f"x{i}" for i in range(31)]
    if which == "echo":
        out, x = ct.msg_class(ct.STATE_ESTIMATE)(), np.zeros(len(states))

        def answer(msg):
            if variant == "plain":
                pub.publish(msg)
                return
            f = ct.unpack_pmu(msg, names=False)
            pub.publish(ct.pack_state_estimate(f.seq, f.stamp_ns, x, states, out))

        pub, _ = _endpoints(node, variant, ct.PMU, ct.STATE_ESTIMATE, answer)
        spin_until_stopped(ex, 120.0)  # until the pinger is done (SIGTERM)
        return
    rtt, state = [], {"k": 0, "t": 0.0}
    frame, f_hz = ct.msg_class(ct.PMU)(), np.full(len(gens), 60.0)

    def send():
        state["t"] = time.perf_counter()
        pub.publish(ct.pack_pmu(state["k"], state["k"] * 10_000_000, f_hz, None, gens, frame))

    def back(_msg):
        rtt.append(time.perf_counter() - state["t"])
        state["k"] += 1
        if state["k"] < frames:
            send()

    pub, _ = _endpoints(node, variant, ct.STATE_ESTIMATE, ct.PMU, back)
    t0 = time.monotonic()
    while pub.get_subscription_count() < 1 or node.count_publishers(ct.STATE_ESTIMATE.name) < 1:
        ex.spin_once(timeout_sec=0.05)
        if time.monotonic() - t0 > 60:
            sys.exit("bench: the echo process never matched")
    spin_for(ex, 1.0)  # both sides' matching settles
    send()
    while state["k"] < frames:
        ex.spin_once(timeout_sec=0.1)
    r = np.array(rtt) * 1e3
    print(f"{variant:<8} {prio:<14} {np.median(r):8.3f} {np.percentile(r, 99):8.3f} "
          f"{np.median(r) / 2:8.3f}", flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--domain-id", type=int, default=59)
    ap.add_argument("--role", choices=("ping", "echo"), help=argparse.SUPPRESS)
    ap.add_argument("--variant", choices=VARIANTS, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.role:
        role(a.role, a.variant, a.frames)
        return 0
    if a.frames < 10:
        sys.exit("bench: --frames must be at least 10")
    e = ros_env(a.domain_id, env())               # localhost only, the run's Fast DDS profile
    print(f"{a.frames} round trips; ms: {'variant':<8} {'priority':<14} {'RTT p50':>8} "
          f"{'RTT p99':>8} {'one hop':>8}")
    for variant in VARIANTS:
        me = [sys.executable, __file__, "--frames", str(a.frames), "--variant", variant]
        echo = subprocess.Popen(me + ["--role", "echo"], env=e)
        try:
            subprocess.run(me + ["--role", "ping"], env=e, check=True, timeout=300)
        finally:
            echo.terminate()
            echo.wait(10)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
