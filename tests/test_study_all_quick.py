"""`evshield study all --quick`: one row of every family of the paper's studies, the report and
its figures, then the same command again, which reuses every finished run.  It tests the
study's machinery (rows, parameters reaching the nodes, report, cache), so its rows run on the
full-order linear plant, as `test_study_quick.py` runs the case and delay studies."""

import json
import re

import pytest
import yaml
from test_study_quick import run_quick_study


def metrics(out, key):
    return json.loads((out / key / "metrics.json").read_text())


def max_hz(out, key):
    return metrics(out, key)["overall"]["max_abs_dev_hz"]


def test_quick_all_report_figures_and_cache(tmp_path, domain_id):
    out = run_quick_study("all", tmp_path, domain_id, plant="linear")
    report = (out / "REPORT.md").read_text()
    for section in ("Table 2", "Table 3", "Table 4", "Fig. 26", "Clustering", "normal fluctuations",
                    "Operating points", "EV fleet", "EV range and cost"):
        assert f"## {section}" in report or section in report, section
    for png in ("fig26_resources.png", "fig23_fluctuations.png", "fig3_fleet.png"):
        assert (out / png).stat().st_size > 4_000, png
        assert f"]({png})" in report
    # Table 2 row: the mixed controller cuts the 400 MW dynamic attack
    assert max_hz(out, "t2_a3_400_mixed") < max_hz(out, "t2_a3_400_nomit")
    # half the resources still helps against the switching attack, but less than the full fleet
    assert max_hz(out, "res_50") < max_hz(out, "cs2_a2")
    cms = yaml.safe_load((out / "res_50" / "params" / "cms_ocpp_bridge.yaml").read_text())
    assert cms["/**"]["ros__parameters"]["resource_cap_mw"] == 400.0
    # clustering and the fleet at 03:30 reach the CMS / defender parameters
    cms = yaml.safe_load((out / "cluster_a2" / "params" / "cms_ocpp_bridge.yaml").read_text())
    assert cms["/**"]["ros__parameters"]["cluster_evs"] == 10
    dfd = yaml.safe_load((out / "fleet_0330_a2" / "params" / "defender.yaml").read_text())
    assert 0.8 * 1196 < sum(dfd["/**"]["ros__parameters"]["ev_capacity_mw"]) < 1.2 * 1196
    # the operating point runs on its own case and gain, and the gain mitigates
    assert "ieee39_op8214" in json.dumps(json.loads((out / "op8214_a3_own" / "scenario.json").read_text()))
    assert metrics(out, "op8214_a3_own")["reduction_pct"]["max"] > 50.0
    # the threshold row uses the threshold the fluctuation study found (its run is shared with
    # the mixed attack-3 row when that threshold is the default 0.03 Hz)
    found = re.search(r"threshold \*\*([0-9.]+) Hz\*\*", report)
    run = re.search(r"engaged above [0-9.]+ Hz: .*\(\[figure\]\(([^/]+)/frequencies.png\)\)", report)
    assert found and run, "threshold section incomplete"
    thr = yaml.safe_load((out / run.group(1) / "params" / "defender.yaml").read_text())
    assert thr["/**"]["ros__parameters"]["threshold_hz"] == pytest.approx(float(found.group(1)))
    assert 0.0 < float(found.group(1)) < 0.2
    # again: every row comes from the cache, and the report is written again
    run_quick_study("all", tmp_path, domain_id, expect_cached=True, plant="linear")
    assert "## Table 2" in (out / "REPORT.md").read_text()
