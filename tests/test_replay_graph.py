"""``evshield replay``: republishing on the recorded timeline, and ``--evaluate`` with the cores."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
from itest_support import explain, subprocess_env

from evshield_base import contract


def test_evaluate_with_the_recorded_controller_reproduces_its_commands(static_run, real_gains,
                                                                       tmp_path):
    proc, run_dir = static_run
    assert proc.returncode == 0, explain(proc, run_dir)
    out = tmp_path / "eval.json"
    ev = subprocess.run([sys.executable, "-m", "evshield.cli", "replay", str(run_dir),
                         "--evaluate", str(real_gains), "--json", str(out)],
                        env=subprocess_env(), capture_output=True, text=True, timeout=300)
    assert ev.returncode == 0, ev.stderr
    res = json.loads(out.read_text())
    assert res["frames"] == 1501 and res["missing"] == 0
    worst = max(max(b["p_max_mw"], b["q_max_mvar"]) for b in res["per_bus"])
    assert worst < 1e-6, f"the cores disagree with the nodes by {worst} MW"
    assert res["engaged_frames"]["mismatch"] == 0
    assert "P rms MW" in ev.stdout and "engaged frames" in ev.stdout


def test_republish_follows_the_recorded_clock(static_run, domain_id, monkeypatch):
    proc, run_dir = static_run
    assert proc.returncode == 0, explain(proc, run_dir)
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id))
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("replay_listener", context=ctx)
    got: list[tuple[float, int]] = []
    # the contract's QoS with a deep reader history: this listener spins in Python at 4x real
    # time, and with depth 10 a momentary stall of its executor dropped frames (seen in CI)
    qos = contract.qos_profile(contract.PMU)
    qos.depth = 2000
    node.create_subscription(contract.msg_class(contract.PMU), contract.PMU.name,
                             lambda m: got.append((time.monotonic(),
                                                   contract.unpack_pmu(m, names=False).seq)),
                             qos)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    rate = 4.0
    rep = subprocess.Popen([sys.executable, "-m", "evshield.cli", "replay", str(run_dir),
                            "--domain-id", str(domain_id), "--rate", str(rate),
                            "--topics", contract.CLOCK.name, contract.PMU.name,
                            "--wait-subscribers", "1", "--quiet"],
                           env=subprocess_env(domain_id), stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while rep.poll() is None and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end and len(got) < 1501:
            ex.spin_once(timeout_sec=0.05)
        out, err = rep.communicate(timeout=10)
    finally:
        if rep.poll() is None:
            rep.kill()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    assert rep.returncode == 0, err
    assert "replayed" in out
    seqs = [s for _, s in got]
    assert seqs == list(range(1501))
    span = got[-1][0] - got[0][0]
    assert 15.0 / rate * 0.9 <= span <= 15.0 / rate * 1.5, f"took {span:.2f} s"
    # frames are evenly spread along the timeline (not bunched)
    gaps = np.diff([t for t, _ in got])
    assert np.median(gaps) < 3 * 0.01 / rate + 0.002
