"""Faults on the full graph: killed nodes (the run goes on), an injected NaN PMU frame, a lost answer."""

from __future__ import annotations

import json

import numpy as np
import pytest
from itest_support import Bag, explain, run_evshield, scenario

from evshield_base import contract


def test_observer_killed_defender_holds_then_ramps_and_the_run_goes_on(tmp_path, domain_id, real_gains):
    sc = scenario(domain_id, real_gains,
                  faults__inject=[{"kind": "kill", "node": "observer", "at_s": 8.0}])
    proc, run_dir = run_evshield(sc, tmp_path, "--quiet")
    # killed on purpose: the run goes on to its end, and says what it did
    assert proc.returncode == 0, explain(proc, run_dir)
    run = json.loads((run_dir / "run.json").read_text())
    assert run["ok"] and run["ended_on_purpose"] == ["observer"] and run["died"] == []
    fault = run["faults"][0]
    assert fault["kind"] == "kill" and fault["node"] == "observer" and fault["pid"] > 0
    t_kill = fault["injected_sim_s"]
    assert 8.0 <= t_kill < 8.5

    bag = Bag(run_dir / "bag")
    cmds = bag.commands()
    assert cmds[-1].stamp_ns / 1e9 == pytest.approx(15.0), "the run did not reach its end"
    # when the observer really died: its last estimate.  The launcher kills when the plant's
    # run status shows at_s (injected_sim_s), and the lock-step plant runs on while it acts
    # (about 20 frames with the chain at SCHED_FIFO and the launcher at normal priority)
    ests = [contract.unpack_state_estimate(m, names=False).stamp_ns / 1e9
            for m in bag.messages.get(contract.STATE_ESTIMATE.name, [])]
    t_dead = max(ests)
    assert t_kill <= t_dead < 8.5
    held = [i for i, c in enumerate(cmds) if c.stamp_ns / 1e9 >= t_kill
            and int(c.flags[0]) & contract.CMD_HOLD]
    assert held, "the defender never flagged HOLD after the observer died"
    first = held[0]
    last_good = cmds[first - 1]
    tail = cmds[first:]
    assert tail[0].stamp_ns / 1e9 - t_dead < 0.1, "HOLD came late"
    assert np.array_equal(tail[0].values, last_good.values)      # held ...
    for c in tail:
        assert np.all(np.isfinite(c.values))
        assert int(c.flags[0]) & contract.CMD_HOLD, f"frame {c.seq} not flagged HOLD"
    mags = np.array([np.abs(c.values).max() for c in tail])
    assert np.all(np.diff(mags) <= 1e-9), "the command grew after the observer died"
    assert mags[-1] < 1e-9                                        # ... then ramped to zero
    seq, _, f = bag.pmu()
    assert np.all(np.isfinite(f)) and seq.max() == 1500


def test_unplanned_death_of_a_node_is_named_and_the_run_goes_on(tmp_path, domain_id, real_gains):
    """The attacker crashes (SIGKILL by PID from outside the launcher, as a crash would): the
    plant stops waiting for it, the run goes to its end, and the launcher names the node and
    fails the run."""
    import signal
    import subprocess
    import sys
    import threading
    import time

    from itest_support import subprocess_env
    import yaml

    sc = scenario(domain_id, real_gains)
    path = tmp_path / "sc.yaml"
    path.write_text(yaml.safe_dump(sc))
    run_dir = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "evshield.cli", "run", str(path), "-o", str(run_dir),
                             "--quiet"], env=subprocess_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=tmp_path)

    def crash_attacker():
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and "run started" not in (
                (run_dir / "logs" / "grid_sim.log").read_text(errors="replace")
                if (run_dir / "logs" / "grid_sim.log").exists() else ""):
            time.sleep(0.05)
        # early in the run: its 15 s of lock-step take about 1.5 s of wall time now (6 s when
        # this test was written), so a kill 1 s in left little margin
        time.sleep(0.3)
        import psutil
        for child in psutil.Process(proc.pid).children(recursive=True):
            if "attacker_node.node" in " ".join(child.cmdline()):
                child.send_signal(signal.SIGKILL)

    t = threading.Thread(target=crash_attacker)
    t.start()
    out, err = proc.communicate(timeout=400)
    t.join()
    assert proc.returncode == 1, err
    assert "node attacker" in err and "SIGKILL" in err and "went on to its end" in err, err
    run = json.loads((run_dir / "run.json").read_text())
    assert run["died"] == ["attacker"] and run["sim_s"] == pytest.approx(15.0)
    assert int(run["counters"]["absent_attack_frames"]) > 0


def test_killed_defender_lets_the_ev_set_points_expire(tmp_path, domain_id, real_gains):
    sc = scenario(domain_id, real_gains,
                  faults__inject=[{"kind": "kill", "node": "defender", "at_s": 8.0}])
    proc, run_dir = run_evshield(sc, tmp_path, "--quiet")
    assert proc.returncode == 0, explain(proc, run_dir)
    run = json.loads((run_dir / "run.json").read_text())
    t_kill = run["faults"][0]["injected_sim_s"]
    bag = Bag(run_dir / "bag")
    cmds = bag.commands()
    commanded = {c.seq for c in cmds}
    applied = bag.applied()
    assert applied[-1].seq == 1500, "the run did not go on to its end"
    # when the defender really died: its last command (the lock-step plant runs on for some
    # frames while the launcher, which saw t_kill on the plant's run status, acts; that status
    # followed the applied set-point of the frame before it, so its command existed)
    t_dead = max(c.stamp_ns for c in cmds) / 1e9
    assert t_kill - 0.011 <= t_dead < 8.5, (t_kill, t_dead)
    alone = [a for a in applied if a.seq not in commanded]       # the CMS answering by itself
    assert alone and alone[0].frame_stamp_ns / 1e9 - t_dead < 0.1
    mags = np.array([np.abs(a.values).max() for a in alone])
    assert mags[0] > 10 and np.all(np.diff(mags) <= 1e-9)
    zero_at = next(a.frame_stamp_ns / 1e9 for a, m in zip(alone, mags) if m < 1e-9)
    # validity 0.5 s after the last refresh, then a 0.5 s ramp (plus the frames until detection)
    assert zero_at - t_dead <= 1.0 + 0.05, zero_at - t_dead
    cms = run["node_counters"]["cms_ocpp_bridge"]
    assert int(cms["stale_answers"]) >= len(alone) - 5 and int(cms["expired_answers"]) > 0


def test_nan_frame_never_reaches_the_bridge_or_the_plant(tmp_path, domain_id, real_gains):
    sc = scenario(domain_id, real_gains, faults__nan_frame_s=7.0, duration_s=10.0)
    proc, run_dir = run_evshield(sc, tmp_path, "--quiet")
    assert proc.returncode == 0, explain(proc, run_dir)
    bag = Bag(run_dir / "bag")
    seq, _, f = bag.pmu()
    bad = np.flatnonzero(~np.isfinite(f).all(axis=1))
    assert list(seq[bad]) == [700], "the NaN frame was not injected"
    cmds = {c.seq: c for c in bag.commands()}
    assert len(cmds) == 1001
    assert all(np.all(np.isfinite(c.values)) for c in cmds.values())
    assert int(cmds[700].flags[0]) & contract.CMD_HOLD
    assert np.array_equal(cmds[700].values, cmds[699].values)     # held
    applied = bag.applied()
    assert len(applied) == 1001 and all(np.all(np.isfinite(a.values)) for a in applied)
    # the plant stayed finite after the bad frame, and the run had no missed deadline
    assert np.all(np.isfinite(f[seq > 700]))
    assert json.loads((run_dir / "metrics.json").read_text())["missed_deadlines"] == 0


def test_lost_answer_the_plant_sends_the_frame_again(tmp_path, domain_id, real_gains, static_run):
    """The attacker's answer to frame 600 is lost: the plant sends frame 600 again after
    deadline_s, the attacker repeats its answer, and the run is the same as without the loss."""
    sc = scenario(domain_id, real_gains, nodes__attacker={"drop_answer_seq": 600})
    proc, run_dir = run_evshield(sc, tmp_path, "--quiet")
    assert proc.returncode == 0, explain(proc, run_dir)
    m = json.loads((run_dir / "metrics.json").read_text())
    assert int(m["run_status"]["resent_frames"]) == 1 and m["missed_deadlines"] == 0
    bag = Bag(run_dir / "bag")
    seqs = [contract.unpack_pmu(msg, names=False).seq for msg in bag.messages[contract.PMU.name]]
    assert seqs.count(600) == 2 and len(seqs) == 1502
    seq, _, f = bag.pmu()
    ref_seq, _, ref_f = Bag(static_run[1] / "bag").pmu()
    keep = np.r_[True, np.diff(seq) > 0]                 # the repeated frame once
    assert np.array_equal(seq[keep], ref_seq)
    assert np.array_equal(f[keep], ref_f), "the lost answer changed the run"


def test_node_dying_at_start_stops_the_run_with_its_log(tmp_path, domain_id, linear_model):
    """A corrupt gain file: observer and defender exit at start; the launcher names them."""
    from importlib import resources
    good = resources.files("offline_synthesis") / "gains" / "mixed_robust.json"
    (tmp_path / "corrupt.json").write_text(good.read_text())   # a valid sidecar ...
    bad = tmp_path / "corrupt.npz"
    bad.write_bytes(b"this is not a gain file")                 # ... for damaged arrays
    sc = scenario(domain_id, bad)
    proc, run_dir = run_evshield(sc, tmp_path, "--quiet", timeout=180)
    assert proc.returncode == 1, explain(proc, run_dir)
    assert "stopped: node observer" in proc.stderr or "stopped: node defender" in proc.stderr, \
        proc.stderr
    assert "exited with status" in proc.stderr and "last log lines" in proc.stderr
    assert "corrupt.npz" in proc.stderr           # the node's own error line is quoted
    assert "Traceback" not in proc.stderr.split("last log lines")[0]
    run = __import__("json").loads((run_dir / "run.json").read_text())
    assert run["state"] in ("waiting", "") and not run["ok"]


def test_gain_for_another_case_stops_the_run(tmp_path, domain_id, real_gains):
    """Gains designed with PSS on a plant without PSS: the observer refuses them, clearly."""
    sc = scenario(domain_id, real_gains, duration_s=2.0, plant={"type": "andes", "pss": False},
                  attack__start_s=1.0)
    proc, run_dir = run_evshield(sc, tmp_path, "--quiet", timeout=180)
    assert proc.returncode == 1, explain(proc, run_dir)
    assert "stopped: node observer" in proc.stderr
    assert "gain file" in proc.stderr and "case" in proc.stderr
