"""PMU-frame-to-applied-set-point latency, p50 / p99, in realtime mode.

Goal: p99 <= 2 ms.  Runs ``evshield run`` with the plant paced to the wall
clock (``ros.mode: realtime``) and takes, for every frame k, the recorder's
receive time of ``/evshield/ev_applied`` for k minus its receive time of PMU
frame k -- both stamped by the same process and clock, so the recorder's
own receive delay cancels to first order.  Chain: grid_sim -> PMU ->
observer -> estimate -> defender -> command -> CMS bridge -> applied.

    python bench/bench_latency.py [--plant linear|andes] [--duration 20] [--domain-id 61]
"""

from __future__ import annotations

import numpy as np
from _common import LINEAR_MODEL, gain_file, run, run_arguments

GOAL_P99_MS = 2.0


def latencies_ms(bag_dir) -> np.ndarray:
    from rosbags.typesys import Stores, get_typestore

    from evshield_base import contract
    from evshield.recorder_core import iter_raw

    ts = get_typestore(Stores.ROS2_JAZZY)
    pmu, applied = {}, {}
    for topic, msgtype, log_ns, data in iter_raw(bag_dir, {contract.PMU.name,
                                                           contract.EV_APPLIED.name}):
        msg = ts.deserialize_cdr(data, msgtype)
        if topic == contract.PMU.name:
            pmu[contract.unpack_pmu(msg, names=False).seq] = log_ns
        else:
            applied[contract.unpack_plant_input(msg, names=False).seq] = log_ns
    both = sorted(set(pmu) & set(applied))
    return np.array([(applied[s] - pmu[s]) / 1e6 for s in both])


def main() -> int:
    ap = run_arguments(__doc__, plant="linear", duration_s=20.0, domain_id=61)
    ap.add_argument("--bag", help="only analyse this existing bag (no run)")
    a = ap.parse_args()
    if a.bag:
        lat = latencies_ms(a.bag)
        p50, p99 = np.percentile(lat, [50, 99])
        print(f"{lat.size} frames: p50 {p50:.3f} ms, p99 {p99:.3f} ms, max {lat.max():.3f} ms")
        return 0
    sc = {"name": f"bench-latency-{a.plant}", "duration_s": a.duration,
          "ros": {"domain_id": a.domain_id, "mode": "realtime", "startup_timeout_s": 180.0},
          "plant": {"type": a.plant, "model": str(LINEAR_MODEL)},
          "controller": {"gain_file": gain_file(a.gain_file)},
          "attack": {"type": "static", "start_s": 5.0, "magnitude_mw": 800.0},
          # no chunk compression: the recorder's receive times are the clock here
          "nodes": {"recorder": {"compression": "none"}}}
    run_dir, info = run(sc, a.out)
    lat = latencies_ms(run_dir / "bag")
    if lat.size == 0:
        raise SystemExit("bench: no frame has both a PMU and an applied set-point in the bag")
    p50, p99 = np.percentile(lat, [50, 99])
    print()
    print(f"plant {a.plant}, realtime, {lat.size} frames: PMU -> applied set-point latency "
          f"p50 {p50:.3f} ms, p99 {p99:.3f} ms, max {lat.max():.3f} ms")
    print(f"goal p99 <= {GOAL_P99_MS:g} ms: {'met' if p99 <= GOAL_P99_MS else 'NOT met'}; "
          f"missed deadlines {info.get('counters', {}).get('missed_deadlines', '?')}")
    print(f"run folder: {run_dir}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
