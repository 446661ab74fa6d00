"""Short nonlinear (ANDES) runs of the switching attack and of a line trip through the graph."""

import json

import numpy as np
import pytest

from evshield import metrics as mt
from itest_support import explain, run_evshield, scenario


@pytest.mark.parametrize("over, label", [
    (dict(attack__type="switching", attack__freq_hz=0.76, attack__start_s=1.0), "switching"),
    (dict(attack__type="none", nodes={"grid_sim": {"events": ["trip_line 4 5 at 1.0"]}}),
     "line-trip"),
], ids=["switching", "line-trip"])
def test_short_nonlinear_run(tmp_path, domain_id, real_gains, over, label):
    sc = scenario(domain_id, real_gains, duration_s=6.0, plant={"type": "andes", "pss": True},
                  compare_no_mitigation=True, **over)
    proc, run_dir = run_evshield(sc, tmp_path, "--quiet", timeout=300)
    assert proc.returncode == 0, explain(proc, run_dir)
    m = json.loads((run_dir / "metrics.json").read_text())
    assert m["missed_deadlines"] == 0
    base = mt.load_series(run_dir / "no_mitigation" / "bag")
    dev = np.abs(base.dev_hz)
    assert dev[base.t_s < 0.99].max() < 1e-6          # at rest before the attack / event
    assert dev[base.t_s > 1.5].max() > 1e-3           # the attack / trip moved the machines
    assert m["overall"]["max_abs_dev_hz"] < 0.1       # the grid stays near 60 Hz
    if label == "switching":
        assert m["reduction_pct"]["max"] > 0          # the mixed controller helps
    else:  # the trip stays below the 0.03 Hz threshold: the defender must not engage
        assert m["overall"]["max_abs_dev_hz"] < 0.03
        assert m["ev"]["peak_mw"] == 0.0
