"""`evshield study cases|delays --quick`: the study runners end to end, on the full-order linear
plant (these test the study machinery; the nonlinear plant's runs are tested in
test_attacks_nonlinear.py, test_dynamic_attack_loop.py and, against a reference bag, test_bags.py)."""

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_quick_study(which: str, tmp_path, domain_id, expect_cached: bool = False,
                    plant: str = "andes") -> Path:
    """``evshield study WHICH --quick`` on this test's ROS domain; returns the report folder.

    With ``expect_cached``, every row must come from the cache of an earlier run.  ``plant``:
    the base scenario's plant type ('linear': the full-order linear model, for tests of the
    study's machinery rather than of the grid)."""
    base = tmp_path / "base.yaml"
    text = (ROOT / "scenarios" / "cases" / "base.yaml").read_text()
    assert "  type: andes\n" in text
    base.write_text(text.replace("domain_id: 52", f"domain_id: {domain_id}")
                    .replace("  type: andes\n", f"  type: {plant}\n"))
    out = tmp_path / "report"
    proc = subprocess.run([sys.executable, "-m", "evshield.cli", "study", which, "--quick",
                           "--quiet", "--base", str(base), "--out", str(out)],
                          capture_output=True, text=True, timeout=600, cwd=ROOT,
                          env=dict(os.environ))
    assert proc.returncode == 0, proc.stderr[-3000:]
    if expect_cached:
        lines = proc.stderr.splitlines()
        rows = [ln for ln in lines if ln.startswith("[study] ") and " min so far)" in ln]
        reused = [ln for ln in lines if ln.endswith(": cached") or ": same run as " in ln]
        assert rows and len(reused) == len(rows), proc.stderr[-3000:]
    return out


def test_quick_case_study_report(tmp_path, domain_id):
    out = run_quick_study("cases", tmp_path, domain_id, plant="linear")
    report = (out / "REPORT.md").read_text()
    for key in ("cs2_a1", "cs4_mixed_a1", "cs2_a3", "cs4_mixed_a3"):
        assert (out / key / "frequencies.png").stat().st_size > 10_000
        assert f"({key}/frequencies.png)" in report
    m = {k: json.loads((out / k / "metrics.json").read_text()) for k in
         ("cs2_a1", "cs4_mixed_a1", "cs2_a3", "cs4_mixed_a3")}
    for n in (1, 3):
        mitigated, baseline = m[f"cs4_mixed_a{n}"], m[f"cs2_a{n}"]
        # the mixed controller reduces the impact, and the reduction is reported
        assert mitigated["overall"]["max_abs_dev_hz"] < baseline["overall"]["max_abs_dev_hz"]
        assert mitigated["reduction_pct"]["max"] > 50.0
        assert mitigated["ev"]["peak_mw"] > 0 and baseline["ev"]["peak_mw"] == 0
    assert "Robust mixed, attack 1" in report
    # sections 4.3-4.5 as the paper ran them: the defender always engaged
    import yaml
    dfd = yaml.safe_load((out / "cs4_mixed_a3" / "params" / "defender.yaml").read_text())
    assert dfd["/**"]["ros__parameters"]["always_engaged"] is True
    # the frequency-feedback dynamic attack dies out under mitigation, grows without it
    assert m["cs4_mixed_a3"]["tail"]["max_abs_dev_hz"] <= 0.005
    assert m["cs2_a3"]["tail"]["max_abs_dev_hz"] > 10 * m["cs4_mixed_a3"]["tail"]["max_abs_dev_hz"]


def test_quick_delay_study_report(tmp_path, domain_id):
    # the delay's way through the graph
    out = run_quick_study("delays", tmp_path, domain_id, plant="linear")
    report = (out / "REPORT.md").read_text()
    assert "| robust mixed |" in report and "(0.13)" in report   # our figure beside Table 4
    for key in ("d_mixed_0ms", "d_mixed_10ms"):
        m = json.loads((out / key / "metrics.json").read_text())
        assert m["reduction_pct"]["max"] > 50.0
    import yaml
    cms = yaml.safe_load((out / "d_mixed_10ms" / "params" / "cms_ocpp_bridge.yaml").read_text())
    assert cms["/**"]["ros__parameters"]["delay_s"] == 0.01     # the row really has its delay
    assert json.loads((out / "d_mixed_10ms" / "metrics.json").read_text())["missed_deadlines"] == 0
