"""The full graph on the linear plant: mitigation of the paper's attack 1 under injected delays,
the outputs of a run, and lock-step determinism."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from itest_support import Bag, explain, run_evshield, scenario

from evshield_base import contract

DELAYS = [("fixed", 0.0), ("fixed", 4.0), ("fixed", 10.0), ("gaussian", 4.0), ("gaussian", 10.0)]


def delay_over(kind: str, mean_ms: float) -> dict:
    over = {"delays__type": kind, "delays__mean_ms": mean_ms}
    if kind == "gaussian":
        over.update(delays__std_ms=mean_ms / 2, delays__max_ms=2 * mean_ms)
    return over


def check_mitigated(proc, run_dir, limit_hz=0.05):
    assert proc.returncode == 0, explain(proc, run_dir)
    bag = Bag(run_dir / "bag")
    seq, t, f = bag.pmu()
    assert seq.size == 1501 and np.all(np.diff(seq) == 1), explain(proc, run_dir)
    dev = np.abs(f - contract.NOMINAL_FREQ_HZ)
    assert np.all(np.isfinite(dev))
    assert dev.max() < limit_hz, f"max |df| {dev.max():.4f} Hz >= {limit_hz} Hz"
    m = json.loads((run_dir / "metrics.json").read_text())
    assert m["overall"]["max_abs_dev_hz"] == pytest.approx(dev.max(), rel=1e-9)
    assert m["missed_deadlines"] == 0
    assert (run_dir / "frequencies.png").stat().st_size > 10_000
    return bag


def test_static_attack_no_delay(static_run):
    proc, run_dir = static_run
    bag = check_mitigated(proc, run_dir)
    # one command and one applied set-point per frame, never NaN, effect time = frame time
    cmds, applied = bag.commands(), bag.applied()
    assert len(cmds) == len(applied) == 1501
    assert all(np.all(np.isfinite(c.values)) for c in cmds)
    assert all(int(a.effect_ns.min()) == a.frame_stamp_ns for a in applied)
    assert "overall" in proc.stdout and "missed deadlines: 0" in proc.stdout


@pytest.mark.parametrize("kind,mean_ms", DELAYS[1:], ids=[f"{k}-{m:g}ms" for k, m in DELAYS[1:]])
def test_static_attack_with_delay(tmp_path, domain_id, real_gains, kind, mean_ms):
    proc, run_dir = run_evshield(scenario(domain_id, real_gains, **delay_over(kind, mean_ms)),
                                 tmp_path, "--quiet")
    bag = check_mitigated(proc, run_dir)
    # the delay is on the wire: effect times trail the frame by the injected delay
    lag_ms = np.array([(a.effect_ns - a.frame_stamp_ns) / 1e6 for a in bag.applied()])
    if kind == "fixed":
        assert np.allclose(lag_ms, mean_ms, atol=1.0)
    else:
        assert 0.0 <= lag_ms.min() and lag_ms.max() <= 2 * mean_ms + 1.0
        assert lag_ms.std() > 0.1


def test_run_folder_holds_bag_metrics_plot_and_logs(static_run):
    _, run_dir = static_run
    for name in ("bag/metadata.yaml", "bag/bag_0.mcap", "metrics.json", "frequencies.png",
                 "run.json", "scenario.yaml", "logs/grid_sim.log", "logs/recorder.log",
                 "params/defender.yaml"):
        assert (run_dir / name).exists(), name
    m = json.loads((run_dir / "metrics.json").read_text())
    assert [g["name"] for g in m["generators"]] == [f"G{i}" for i in range(30, 40)]
    # ros.priority fifo (the default): the chain's scheduling is on record, the attacker's
    # below it (off the chain), the recorder's normal
    info = json.loads((run_dir / "run.json").read_text())
    prio = info["cpu_priority"]
    assert prio["recorder"] == "normal"
    assert set(prio) == {"recorder", "grid_sim", "observer", "defender", "cms_ocpp_bridge", "attacker"}
    assert len({prio[r] for r in ("grid_sim", "observer", "defender", "cms_ocpp_bridge")}) == 1
    assert (prio["grid_sim"], prio["attacker"]) in (("SCHED_FIFO 10", "SCHED_FIFO 5"),
                                                    ("normal", "normal"))
    # ros.plant_cpu last (the default): the plant on the highest CPU, every other node on all
    mine = sorted(os.sched_getaffinity(0))
    every = ",".join(map(str, mine))
    assert info["cpu_affinity"] == {**{r: every for r in prio},
                                    "grid_sim": str(mine[-1])}, info["cpu_affinity"]
    # the plant's integration, wall and its thread's CPU time (no more than the wall)
    c = info["counters"]
    assert 0 < float(c["plant_cpu_s"]) <= float(c["plant_wall_s"]) + 0.002 < info["wall_s"]
    # ros.cpu_latency_us 0 (the default): held for the run where permitted, and on record
    lat = info["cpu_latency"]
    assert lat["requested_us"] == 0
    assert lat.get("effective_us") == 0 or "not_held" in lat, lat
    assert m["ev"]["peak_mw"] > 0 and m["ev"]["energy_mwh"] > 0
    bag = Bag(run_dir / "bag")
    for topic in contract.TOPICS:
        if topic is not contract.DIAGNOSTICS:
            assert bag.messages.get(topic.name), f"{topic.name} not recorded"


def test_lockstep_runs_are_deterministic(tmp_path, domain_id, real_gains):
    """Same scenario twice (with seeded Gaussian delays and EV uncertainty), the nodes forked
    from the fork server once and started from scratch once: identical PMU data."""
    over = dict(delay_over("gaussian", 4.0), uncertainty__ev_response=0.05, duration_s=8.0)
    p1, r1 = run_evshield(scenario(domain_id, real_gains, **over), tmp_path / "a", "--quiet")
    assert p1.returncode == 0, explain(p1, r1)
    p2, r2 = run_evshield(scenario(domain_id, real_gains, ros__node_start="exec", **over),
                          tmp_path / "b", "--quiet")
    assert p2.returncode == 0, explain(p2, r2)
    for run_dir, how in ((r1, "fork"), (r2, "exec")):
        started = json.loads((run_dir / "run.json").read_text())["node_start"]
        assert set(started.values()) == {how}, started
    a, b = Bag(r1 / "bag"), Bag(r2 / "bag")
    assert len(a.raw[contract.PMU.name]) == len(b.raw[contract.PMU.name]) == 801
    # nothing lost from any stream of the bag: one clock tick, estimate, command, applied
    # set-point and attack answer per frame
    for bag in (a, b):
        for topic in (contract.CLOCK, contract.STATE_ESTIMATE, contract.EV_COMMAND,
                      contract.EV_APPLIED, contract.ATTACK):
            assert len(bag.raw[topic.name]) == 801, (topic.name, len(bag.raw[topic.name]))
    sa, _, fa = a.pmu()
    sb, _, fb = b.pmu()
    assert np.array_equal(sa, sb)
    assert np.array_equal(fa, fb), f"max difference {np.abs(fa - fb).max():.3e} Hz"
    assert a.raw[contract.PMU.name] == b.raw[contract.PMU.name]     # byte for byte, in order
