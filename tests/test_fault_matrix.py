"""``evshield study faults --quick``: the quick subset of the fault matrix through the real graph."""

from __future__ import annotations

import json
import subprocess
import sys

from itest_support import subprocess_env


def test_quick_fault_matrix_passes_every_row(tmp_path, domain_id, real_gains):
    out, work = tmp_path / "report", tmp_path / "work"
    p = subprocess.run([sys.executable, "-m", "evshield.cli", "study", "faults", "--quick", "--quiet",
                        "--out", str(out), "--work", str(work), "--domain-id", str(domain_id)],
                       env=subprocess_env(), capture_output=True, text=True, timeout=900, cwd=tmp_path)
    rows = {r["key"]: r for r in json.loads((out / "rows.json").read_text())}
    failed = {k: {f: r[f] for f in ("criterion", "note", "lost", "published", "recorded",
                                     "readable", "detected_ms", "max_hz", "error")}
              for k, r in rows.items() if not r["ok"]}
    assert not failed, failed
    assert p.returncode == 0, p.stderr[-3000:]
    assert set(rows) == {"none", "loss5", "dup", "kill_defender", "forge_cmd", "restart_defender"}
    ref = rows["none"]["max_hz"]
    # detected when the next frame after a lost one arrives: the first gap is a frame or two
    assert rows["loss5"]["max_hz"] <= 1.1 * ref and 10.0 <= rows["loss5"]["detected_ms"] <= 50.0
    assert rows["dup"]["detected_ms"] == 0.0
    # the safe state within validity + ramp of the first frame the killed defender did not
    # answer (the judge's measure: the launcher's kill lands late in sim time on a loaded machine)
    assert rows["kill_defender"]["safe_ms"] - rows["kill_defender"]["detected_ms"] <= 1050.0
    assert "0 accepted" in rows["forge_cmd"]["note"]
    assert all(r["lost"] == 0 and r["readable"] for r in rows.values())
    report = (out / "REPORT.md").read_text()
    assert "| PMU loss 5 % |" in report and (out / "faults.png").stat().st_size > 10_000
