"""Realtime mode: every frame, the first included, gets a whole frame period for its
answers before the plant integrates past it.  The plant's frame timer used to run from the
node's creation, so frame 1 followed frame 0 after whatever was left of a period (0.9 ms
of 10 ms, measured): every realtime run missed the deadline of frame 0.  Resetting the running
timer at the start was not enough: when it was due at that moment, the events executor had its
call queued already and ran it at once (frame 1 0.9-1.5 ms after frame 0, in 3 of 6 runs); the
timer is now created stopped and started at the run's start (10 of 10)."""

from __future__ import annotations

import sys
import time

import numpy as np
from itest_support import subprocess_env

from evshield.launcher import NodeSpec, ProcessGroup, ShmJanitor, ros_env

PERIOD_S = 0.01


def test_frame_0_gets_a_whole_period(tmp_path, domain_id, linear_model):
    trace = tmp_path / "trace"
    trace.mkdir()
    py = sys.executable
    specs = [
        NodeSpec("recorder", [py, "-m", "evshield.noderun", "evshield.recorder", "--ros-args",
                              "-p", f"output:={tmp_path / 'bag'}"]),
        NodeSpec("grid_sim", [py, "-m", "evshield.noderun", "grid_sim_node.node", "--ros-args",
                              "-p", "plant:=linear", "-p", f"linear_model_path:={linear_model}",
                              "-p", "realtime:=true", "-p", "expect_ev:=false",
                              "-p", "expect_attack:=false", "-p", "wait_for_start:=false",
                              "-p", "min_subscribers:=1", "-p", "end_time_s:=0.5"]),
    ]
    janitor = ShmJanitor(domain_id=domain_id)
    janitor.snapshot()
    group = ProcessGroup(specs, tmp_path / "logs",
                         ros_env(domain_id, subprocess_env(), extra={"EVSHIELD_TRACE": str(trace)}))
    group.start()
    try:
        plant = group["grid_sim"]
        t0 = time.monotonic()
        while plant.poll() is None:
            assert time.monotonic() - t0 < 120, plant.tail()
            time.sleep(0.1)                   # waiting for the plant's own end (0.5 s of frames)
        assert plant.poll() == 0, plant.tail()
    finally:
        group.shutdown()
        janitor.clean()
    out = {}
    for line in (trace / "grid_sim.trace").read_text().splitlines():
        t, tag, seq = line.split()
        if tag == "grid_pmu_out":
            out.setdefault(int(seq), float(t))
    sent = np.array([out[k] for k in sorted(out)])
    assert sent.size >= 40, sorted(out)[:5]
    # a timer can be late, never early: each frame starts one period after the one before
    # at the earliest, up to the clock's granularity
    assert sent[1] - sent[0] >= 0.9 * PERIOD_S, f"frame 1 {1e3 * (sent[1] - sent[0]):.2f} ms after frame 0"
