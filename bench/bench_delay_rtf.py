"""Real-time factor of a nonlinear lock-step run with Gaussian per-channel CMS delays, beside the
same run without delays, in one invocation (issue goal: the delay run >= 2x real time).

Attack 3 (the dynamic frequency-feedback attack) against the robust mixed gain, defender always
engaged, 30 s on the ANDES plant: without delays; with Gaussian 0-10 ms delays per channel
(mean 5 ms, sd 2.5 ms, as the Table 4 row) and ``plant.input_timing: average`` (the default:
one plant step per frame); and, unless ``--skip-exact``, the same with ``exact`` (the
integration split at every effect time, as before).  Prints each run's wall time, real-time
factor, plant steps and max |df|, and the largest frequency difference between the two delay
runs.

    python bench/bench_delay_rtf.py [--duration 30] [--domain-id 61] [--skip-exact]
"""

from __future__ import annotations

import numpy as np
from _common import gain_file, run, run_arguments

from evshield import metrics as mt

GOAL = 2.0
DELAYS = {"type": "gaussian", "mean_ms": 5.0, "std_ms": 2.5, "max_ms": 10.0, "per": "channel"}


def main() -> int:
    ap = run_arguments(__doc__, plant="andes", duration_s=30.0, domain_id=61)
    ap.add_argument("--skip-exact", action="store_true", help="no run with input_timing: exact")
    a = ap.parse_args()
    cases = [("no delay", {}, "average"), ("Gaussian per channel", DELAYS, "average")]
    if not a.skip_exact:
        cases.append(("Gaussian per channel", DELAYS, "exact"))
    rows, traces = [], []
    for i, (label, delays, timing) in enumerate(cases):
        sc = {"name": f"bench-delay-{i}", "duration_s": a.duration, "compare_no_mitigation": False,
              "ros": {"domain_id": a.domain_id, "mode": "lockstep", "startup_timeout_s": 180.0,
                  "priority": a.priority},
              "plant": {"type": a.plant, "input_timing": timing},
              "controller": {"gain_file": gain_file(a.gain_file), "always_engaged": True},
              "attack": {"type": "dynamic", "start_s": 5.0, "magnitude_mw": 800.0},
              "nodes": {"attacker": {"lambda_att": 0.3}}}
        if delays:
            sc["delays"] = delays
        run_dir, info = run(sc, (a.out and f"{a.out}/{i}") or None)
        s = mt.load_series(run_dir / "bag")
        traces.append(s.f_hz)
        rows.append((label, timing, info["wall_s"], info["rtf"],
                     info.get("counters", {}).get("steps", "?"),
                     float(np.abs(s.f_hz - 60.0).max())))
    print()
    print(f"{'delays':<22} {'input_timing':<13} {'wall s':>7} {'RTF':>6} {'steps':>7} {'max |df| Hz':>12}")
    for label, timing, wall, rtf, steps, mx in rows:
        print(f"{label:<22} {timing:<13} {wall:7.2f} {rtf:6.2f} {steps:>7} {mx:12.6f}")
    rtf = rows[1][3]
    print(f"delay run real-time factor {rtf:.2f}x, no-delay run {rows[0][3]:.2f}x "
          f"(goal >= {GOAL:g}x: {'met' if rtf >= GOAL else 'NOT met'})")
    if len(traces) == 3:
        print(f"average vs exact, same delays: max |f| difference "
              f"{np.abs(traces[1] - traces[2]).max():.3g} Hz")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
