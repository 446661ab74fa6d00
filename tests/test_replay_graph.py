"""``evshield replay``: republishing on the recorded timeline, and ``--evaluate`` with the cores."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
from itest_support import explain, replay_and_listen, subprocess_env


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


def test_republish_follows_the_recorded_clock(static_run, domain_id):
    proc, run_dir = static_run
    assert proc.returncode == 0, explain(proc, run_dir)
    rate = 4.0
    rep, got = replay_and_listen(run_dir, domain_id, rate, expected=1501)
    assert rep.returncode == 0, rep.stderr
    assert "replayed" in rep.stdout
    seqs = [s for _, s in got]
    assert seqs == list(range(1501))
    span = got[-1][0] - got[0][0]
    assert 15.0 / rate * 0.9 <= span <= 15.0 / rate * 1.5, f"took {span:.2f} s"
    # frames are evenly spread along the timeline (not bunched)
    gaps = np.diff([t for t, _ in got])
    assert np.median(gaps) < 3 * 0.01 / rate + 0.002
