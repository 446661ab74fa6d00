"""Lock-step speed of a 30 s run of the nonlinear plant: real-time factor, and graph wall
against the plant's own integration time, under each CPU priority.

Goals (issue 14): graph wall <= 1.5x the plant-alone integration time of the same run, and
>= 3x real time (30 s simulated in <= 10 s wall, discovery not counted).  Runs ``evshield
run`` on the paper's attack 1 (800 MW static, buses 3, 4, 24, 29, t = 5 s) with the ANDES plant
once per ``--priorities`` entry (default ``normal`` then ``fifo``: the reference from the same
invocation), reads each launcher's ``run.json`` and prints the real-time factor, the plant's
integration time (``plant_wall_s``: the plant stepping, the reference the graph is held to),
the same spans' CPU time of the plant's thread (``plant_cpu_s``: unlike the wall time it does
not grow when another thread takes the plant's core mid-step, so a scheduling change that
only slows the plant's step cannot improve the second ratio) and each node's CPU seconds (the
machine has 2 cores: the sum over nodes bounds the speed).

    python bench/bench_rtf.py [--plant andes|linear] [--duration 30] [--priorities normal,fifo]
                              [--domain-id 60] [--out DIR]
"""

from __future__ import annotations

from pathlib import Path

from _common import (add_priorities, attack1_scenario, machine_speed_ms, priority_list, run,
                     run_arguments)

GOAL_RTF = 3.0
GOAL_RATIO = 1.5


def main() -> int:
    ap = run_arguments(__doc__, plant="andes", duration_s=30.0, domain_id=60)
    add_priorities(ap)
    a = ap.parse_args()
    speed = [machine_speed_ms()]
    rows = []
    for i, prio in enumerate(priority_list(a.priorities)):
        sc = attack1_scenario(a, f"bench-rtf-{a.plant}-{prio}", "lockstep", prio)
        run_dir, info = run(sc, Path(a.out) / f"{i}-{prio}" if a.out else None)
        rows.append((prio, run_dir, info))
    speed.append(machine_speed_ms())
    print(f"\nplant {a.plant}, lock-step, {a.duration:g} s simulated (goals: >= {GOAL_RTF:g}x real "
          f"time, graph wall <= {GOAL_RATIO:g}x plant integration)")
    print(f"{'ros.priority':<13} {'wall s':>7} {'rtf':>6} {'plant s':>8} {'wall/plant':>10} "
          f"{'plant cpu s':>11} {'wall/cpu':>8} {'missed':>6}  goals")
    for prio, run_dir, info in rows:
        c = info.get("counters", {})
        plant = float(c.get("plant_wall_s", "nan"))
        plant_cpu = float(c.get("plant_cpu_s", "nan"))
        ratio = info["wall_s"] / plant
        met = info["rtf"] >= GOAL_RTF and ratio <= GOAL_RATIO
        print(f"{prio:<13} {info['wall_s']:7.2f} {info['rtf']:6.2f} {plant:8.2f} {ratio:10.2f} "
              f"{plant_cpu:11.2f} {info['wall_s'] / plant_cpu:8.2f} {c.get('missed_deadlines', '?'):>6}  "
              f"{'met' if met else 'NOT met'}")
    for prio, run_dir, info in rows:
        cpu = info.get("cpu_s", {})
        print(f"{prio}: CPU s per node (incl. start-up) " +
              ", ".join(f"{k} {v:.2f}" for k, v in cpu.items()) + f"; run folder {run_dir}")
    print(f"machine speed (bench/_common.machine_speed_ms, lower is faster): {speed[0]:.1f} ms "
          f"before, {speed[1]:.1f} ms after")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
