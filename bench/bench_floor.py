"""The floor under a lock-step frame: the contract's graph with nodes that do (almost) nothing.

Six processes on the contract's topics and QoS, as a lock-step run has them, but every node
answers with bytes made once (no unpacking, no core, no packing): a plant publishes the PMU
frame (to the observer, defender, CMS bridge, attacker and recorder) and ``/clock``, works
FINISH ms (the part of an ANDES step that runs while the frame travels), waits for the frame's
applied set-points and attack answer, works CRIT ms (the part the frame waits for) and
publishes the next frame.  The observer answers each frame with an estimate, the defender
each estimate with a command (to the CMS bridge, the observer and the recorder), the CMS
bridge each command with applied set-points, the attacker each frame with an attack load; the
defender and the CMS bridge also take every frame, the observer every command, the recorder
everything, as the nodes do.  Each callback of the four nodes works CALLBACK ms first (the
nodes' own Python: unpacking, checks, core, packing).  The plant, chain and attacker run
``SCHED_FIFO`` 10 (``ros.priority: fifo``) where permitted, the recorder normal.

Per setting it prints the median and p99 of the graph's part of a frame (PMU frame published
-> both answers in) and of the whole frame, and the ratio ``bench_rtf.py`` judges, frame wall
/ plant work (CRIT + FINISH): with CALLBACK 0, no node code can make a real run's ratio lower
than this one at the same plant work; the other settings show what each millisecond of the
nodes' own work costs the frame.

    python bench/bench_floor.py [--frames 3000] [--settings CRIT,FINISH,CALLBACK ...] [--domain-id 63]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np
from _common import REPO, env, fifo_or_normal, ros_env, spin_for, spin_until_stopped

sys.path[:0] = [str(REPO / "evshield_base")]

ROLES = ("recorder", "observer", "defender", "cms", "attacker")
DEFAULT_SETTINGS = ((0.6, 0.6, 0.0), (0.0, 0.0, 0.0), (0.6, 0.6, 0.05), (0.6, 0.6, 0.1))
"""(crit, finish, callback) ms: the ANDES step's split as ``bench_plant_step.py`` measured it
(0.6 ms before the frame goes, 0.6 ms after), no plant work, and 50 / 100 us per callback."""


def _work(ms: float) -> None:
    """Busy for ``ms`` (Python holding its core, as the plant's step and the nodes' code do)."""
    end = time.perf_counter() + ms * 1e-3
    while time.perf_counter() < end:
        pass


def _messages() -> dict[str, bytes]:
    """CDR bytes of one frame's messages, made once: topic name -> bytes."""
    from evshield_base import cdr
    from evshield_base import contract as ct

    gens = [f"G{i}" for i in range(30, 40)]
    ev = list(ct.ev_channel_names(list(range(1, 20))))
    enc = cdr.encode
    return {
        ct.PMU.name: enc(ct.pack_pmu(1, 10_000_000, np.full(len(gens), 60.0), None, gens)),
        ct.STATE_ESTIMATE.name: enc(ct.pack_state_estimate(1, 10_000_000, np.zeros(31),
                                                           [f"x{i}" for i in range(31)])),
        ct.EV_COMMAND.name: enc(ct.pack_ev_command(1, 10_000_000, np.zeros(len(ev)), 0, ev)),
        ct.EV_APPLIED.name: enc(ct.pack_plant_input(1, 10_000_000, np.zeros(len(ev)), 0.0, ev)),
        ct.ATTACK.name: enc(ct.pack_plant_input(1, 10_000_000, np.zeros(1), 0.0, ["bus16_p_mw"])),
    }


def role(which: str, frames: int, settings: list[tuple[float, float, float]]) -> None:
    """Run one process of the graph (a subprocess of :func:`main`)."""
    import rclpy
    from rclpy.node import Node

    from evshield_base import contract as ct
    from evshield_base import rosnode as ru

    prio = fifo_or_normal() if which != "recorder" else "normal"
    rclpy.init()
    node = Node(f"bench_floor_{which}", **ru.NODE_OPTIONS)
    ex = ru.make_executor()
    ex.add_node(node)
    msgs = _messages()
    seen = {"pmu": 0}                               # PMU frames taken: which setting runs

    def sub(topic, callback=lambda _data: None):
        if which not in ("plant", "recorder"):
            inner = callback

            def callback(data):
                if topic is ct.PMU:
                    seen["pmu"] += 1
                _work(settings[min((seen["pmu"] - 1) // frames, len(settings) - 1)][2])
                inner(data)
        return node.create_subscription(ct.msg_class(topic), topic.name, callback,
                                        ct.qos_profile(topic), raw=True)

    def answer(topic):
        pub, data = ru.publisher(node, topic), msgs[topic.name]
        return lambda _data: pub.publish(data)

    if which == "recorder":
        for t in (ct.CLOCK, ct.PMU, ct.STATE_ESTIMATE, ct.EV_COMMAND, ct.EV_APPLIED, ct.ATTACK):
            sub(t)
    elif which == "observer":
        sub(ct.PMU, answer(ct.STATE_ESTIMATE))
        sub(ct.EV_COMMAND)
    elif which == "defender":
        sub(ct.PMU)
        sub(ct.STATE_ESTIMATE, answer(ct.EV_COMMAND))
    elif which == "cms":
        sub(ct.PMU)
        sub(ct.EV_COMMAND, answer(ct.EV_APPLIED))
    elif which == "attacker":
        sub(ct.PMU, answer(ct.ATTACK))
    if which != "plant":
        spin_until_stopped(ex, 1800.0)  # until the plant is done (SIGTERM)
        return
    pmu, clock = ru.publisher(node, ct.PMU), ru.publisher(node, ct.CLOCK)
    answers = {"n": 0}

    def got(_data):
        answers["n"] += 1

    sub(ct.EV_APPLIED, got)
    sub(ct.ATTACK, got)
    clock_msg = ct.pack_clock(0)
    t0 = time.monotonic()
    while (pmu.get_subscription_count() < 5 or clock.get_subscription_count() < 1
           or node.count_publishers(ct.EV_APPLIED.name) < 1 or node.count_publishers(ct.ATTACK.name) < 1):
        ex.spin_once(timeout_sec=0.05)
        if time.monotonic() - t0 > 120:
            sys.exit("bench: the graph never matched")
    spin_for(ex, 1.0)  # every reader's side of the matches settles
    data = msgs[ct.PMU.name]
    for crit_ms, finish_ms, callback_ms in settings:
        graph, frame = np.empty(frames), np.empty(frames)
        t_prev = None
        for k in range(frames):
            _work(crit_ms)
            t_out = time.perf_counter()
            if t_prev is not None:
                frame[k - 1] = t_out - t_prev
            t_prev = t_out
            answers["n"] = 0
            pmu.publish(data)
            clock.publish(clock_msg)
            _work(finish_ms)
            while answers["n"] < 2:
                ex.spin_once(timeout_sec=1.0)
            graph[k] = time.perf_counter() - t_out
        frame[-1] = time.perf_counter() + crit_ms * 1e-3 - t_prev
        g, f = graph * 1e3, frame * 1e3
        work = crit_ms + finish_ms
        ratio = f"{np.sum(f) / (work * frames):9.2f}" if work > 0 else f"{'-':>9}"
        print(f"{crit_ms:6.2f} {finish_ms:6.2f} {callback_ms:8.3f}  {prio:<13} {np.median(g):9.3f} "
              f"{np.percentile(g, 99):6.3f} {np.median(f):9.3f} {np.percentile(f, 99):6.3f} {ratio}",
              flush=True)


def _setting(text: str) -> tuple[float, float, float]:
    try:
        crit, finish, callback = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected CRIT,FINISH,CALLBACK in ms, "
                                         "e.g. 0.6,0.6,0") from None
    if min(crit, finish, callback) < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: work cannot be negative")
    return crit, finish, callback


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=3000, help="frames per setting (default 3000)")
    ap.add_argument("--settings", type=_setting, nargs="+", default=list(DEFAULT_SETTINGS),
                    metavar="CRIT,FINISH,CALLBACK",
                    help="plant work before / after the frame goes and each node callback's work, "
                         "ms (default: " + " ".join(",".join(f"{v:g}" for v in s)
                                                    for s in DEFAULT_SETTINGS) + ")")
    ap.add_argument("--domain-id", type=int, default=63)
    ap.add_argument("--role", choices=ROLES + ("plant",), help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.role:
        role(a.role, a.frames, a.settings)
        sys.stdout.flush()
        os._exit(0)                                 # no teardown: the events executor's can spin
    if a.frames < 10:
        sys.exit("bench: --frames must be at least 10")
    e = ros_env(a.domain_id, env())               # localhost only, the run's Fast DDS profile
    print(f"{a.frames} lock-step frames per setting; ms: {'crit':>6} {'finish':>6} {'callback':>8}  "
          f"{'priority':<13} {'graph p50':>9} {'p99':>6} {'frame p50':>9} {'p99':>6} {'wall/work':>9}")
    me = [sys.executable, __file__, "--frames", str(a.frames), "--settings",
          *(",".join(repr(v) for v in s) for s in a.settings)]
    nodes = [subprocess.Popen(me + ["--role", r], env=e) for r in ROLES]
    try:
        subprocess.run(me + ["--role", "plant"], env=e, check=True, timeout=3600)
    finally:
        for p in nodes:
            p.terminate()
        for p in nodes:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
