"""Real-time factor of a 30 s run of the nonlinear plant with every node in lock-step.

Goal: >= 3x (30 s simulated in <= 10 s wall, discovery not counted).  Runs
``evshield run`` on the paper's attack 1 (800 MW static, buses 3, 4, 24, 29,
t = 5 s) with the ANDES plant, reads the launcher's ``run.json`` and prints
the real-time factor, the plant's own integration time and each node's CPU
seconds (the machine has 2 cores: the sum over nodes bounds the speed).

    python bench/bench_rtf.py [--plant andes|linear] [--duration 30] [--domain-id 60]
"""

from __future__ import annotations

from _common import LINEAR_MODEL, gain_file, run, run_arguments

GOAL = 3.0


def main() -> int:
    ap = run_arguments(__doc__, plant="andes", duration_s=30.0, domain_id=60)
    a = ap.parse_args()
    sc = {"name": f"bench-rtf-{a.plant}", "duration_s": a.duration,
          "ros": {"domain_id": a.domain_id, "mode": "lockstep", "startup_timeout_s": 180.0,
                  "priority": a.priority},
          "plant": {"type": a.plant, "model": str(LINEAR_MODEL)},
          "controller": {"gain_file": gain_file(a.gain_file)},
          "attack": {"type": "static", "start_s": 5.0, "magnitude_mw": 800.0}}
    run_dir, info = run(sc, a.out)
    c = info.get("counters", {})
    rtf = info["rtf"]
    print()
    print(f"plant {a.plant}, lock-step, {info['sim_s']:.2f} s simulated in {info['wall_s']:.2f} s "
          f"wall (discovery {info['ready_s']:.2f} s not counted)")
    print(f"real-time factor {rtf:.2f}x  (goal >= {GOAL:g}x: {'met' if rtf >= GOAL else 'NOT met'})")
    print(f"plant integration {float(c.get('plant_wall_s', 'nan')):.2f} s wall, "
          f"missed deadlines {c.get('missed_deadlines', '?')}")
    cpu = info.get("cpu_s", {})
    if cpu:
        print("CPU s per node (incl. start-up): " + ", ".join(f"{k} {v:.2f}" for k, v in cpu.items()))
    print(f"run folder: {run_dir}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
