"""PMU-frame-to-applied-set-point latency in realtime mode, under each CPU priority.

Goals (issue 14): p99 <= 2 ms and max <= 5 ms over 2,000 frames with no missed deadline on
the linear plant; on ANDES at most 0.5 % of the frames missing their deadline (its latency
is printed, not judged).  Runs the
attack-1 scenario in realtime mode (``ros.mode: realtime``, the plant paced to the wall
clock) once per ``--priorities`` entry (default: ``normal`` then ``fifo``, so the reference
is measured in the same invocation), with the nodes' trace points on
(:func:`bench_profile.traced_run`).  The latency of frame k is the plant's own clock from the
moment frame k is ready to be sent (``grid_pmu_out``) to the arrival of the applied
set-points answering it (``grid_applied_in``): one process, one clock, the whole chain
grid_sim -> PMU -> observer -> estimate -> defender -> command -> CMS bridge -> applied.
A missed deadline is a frame the plant integrated without its answers (run.json).  Each
priority runs under each ``--cpu-latency-us`` value (``ros.cpu_latency_us``; default ``0`` then
``-1``: the run's PM QoS limit on the cores' wake-up latency, and the kernel's own; the
"cpu latency" column is what the kernel applied, from run.json).  Before the runs it measures
the machine's own floor (:func:`_common.wakeup_latency_ms`) under each of those limits: how
late a bare process at the chain's ``SCHED_FIFO`` priority wakes up for the same number of
10 ms deadlines, with no graph running.  A chain of hops cannot be faster than one wake-up.

    python bench/bench_latency.py [--plant linear|andes] [--duration 20]
                                  [--priorities normal,fifo] [--cpu-latency-us 0,-1]
                                  [--domain-id 61] [--out DIR]
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np
from _common import (add_priorities, attack1_scenario, machine_speed_ms, priority_list,
                     run_arguments, wakeup_latency_ms)
from evshield.launcher import NO_CPU_LATENCY_LIMIT_US, CpuLatencyRequest, cpu_latency_us
from bench_profile import stages, traced_run

GOAL_P99_MS = 2.0
GOAL_MAX_MS = 5.0
GOAL_MISSED = {"linear": 0.0, "andes": 0.005}     # share of the frames
CHAIN = "control chain, PMU out -> applied in"


def latency_list(text: str) -> list[int]:
    """``--cpu-latency-us`` ("0,-1") as a list of ros.cpu_latency_us values; exits on a bad one."""
    try:
        out = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        out = []
    if not out or min(out) < -1:
        sys.exit(f"bench: --cpu-latency-us takes integers >= -1, comma-separated, got {text!r}")
    return out


def floor_ms(n_frames: int, limit_us: int) -> tuple[np.ndarray, str, str]:
    """The bare wake-up probe with ``limit_us`` held (-1: none): (lateness ms, the scheduling
    it got, the CPU latency limit the kernel applied)."""
    req = CpuLatencyRequest(limit_us) if limit_us >= 0 else None
    why = req.hold() if req else ""
    try:
        applied = cpu_latency_us()
        late, got = wakeup_latency_ms(n_frames)
    finally:
        if req:
            req.release()
    return late, got, (f"not held: {why}" if why else describe_limit(applied))


def describe_limit(us: int | None) -> str:
    """A CPU latency limit as the table shows it: "0 us", "none" (the kernel's default, 2e9 us:
    no limit), "?" (unreadable)."""
    return "?" if us is None else "none" if us >= NO_CPU_LATENCY_LIMIT_US else f"{us} us"


def main() -> int:
    ap = run_arguments(__doc__, plant="linear", duration_s=20.0, domain_id=61)
    add_priorities(ap)
    ap.add_argument("--cpu-latency-us", default="0,-1",
                    help="comma-separated ros.cpu_latency_us values to run each priority under")
    a = ap.parse_args()
    priorities = priority_list(a.priorities)
    limits = latency_list(a.cpu_latency_us)
    speed = [machine_speed_ms()]
    out = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="evshield-bench-latency-"))
    n_frames = int(round(a.duration / 0.01))
    floors = [(limit, *floor_ms(n_frames, limit)) for limit in limits]
    results = []
    for i, (prio, limit) in enumerate((p, lim) for p in priorities for lim in limits):
        sc = attack1_scenario(a, f"bench-latency-{a.plant}-{prio}", "realtime", prio)
        sc["ros"]["cpu_latency_us"] = limit
        info, traces = traced_run(sc, out / f"{i}-{prio}-{limit}")
        lat = dict(stages(traces)[0])[CHAIN]
        lat = lat[np.isfinite(lat)] * 1e3
        c = info.get("counters", {})
        frames, missed = int(c.get("frames", 0)), int(c.get("missed_deadlines", 0))
        held = info.get("cpu_latency") or {}
        applied = (describe_limit(held["effective_us"]) if "effective_us" in held else
                   "not held" if held else "none asked")
        results.append((prio, applied, lat, frames, missed,
                        info.get("cpu_priority", {}).get("grid_sim", "?")))
    speed.append(machine_speed_ms())
    goal_missed = GOAL_MISSED[a.plant]
    goals = (f"p99 <= {GOAL_P99_MS:g}, max <= {GOAL_MAX_MS:g}, " if a.plant == "linear" else "")
    print(f"\nplant {a.plant}, realtime, {a.duration:g} s: PMU frame -> applied set-point at the "
          f"plant, ms (goals: {goals}missed deadlines <= {goal_missed:.1%})")
    print(f"{'ros.priority':<14} {'cpu latency':<12} {'plant got':<14} {'frames':>6} {'p50':>7} "
          f"{'p99':>7} {'max':>7} {'missed':>7}  goals")
    for prio, applied, lat, frames, missed, got in results:
        p50, p99 = np.percentile(lat, [50, 99])
        share = missed / max(frames, 1)
        met = share <= goal_missed and (a.plant != "linear" or (p99 <= GOAL_P99_MS and
                                                               lat.max() <= GOAL_MAX_MS))
        print(f"{prio:<14} {applied:<12} {got:<14} {lat.size:>6} {p50:7.3f} {p99:7.3f} "
              f"{lat.max():7.3f} {missed:>7}  {'met' if met else 'NOT met'}")
    for limit, floor, got, applied in floors:
        p50, p99 = np.percentile(floor, [50, 99])
        print(f"{'bare wake-up':<14} {applied:<12} {got:<14} {floor.size:>6} {p50:7.3f} "
              f"{p99:7.3f} {floor.max():7.3f}        (the machine's floor: how late a process "
              f"wakes, no graph)")
    print(f"machine speed (bench/_common.machine_speed_ms, lower is faster): {speed[0]:.1f} ms "
          f"before, {speed[1]:.1f} ms after")
    print(f"runs and traces: {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
