"""The rows of `evshield study all` as data: unique keys, baselines present, files that exist,
and report tables that show the paper's figure beside ours (or '-' for a row not run)."""

from pathlib import Path

import pytest

from evshield import scenario as scn
from evshield import study_all as sa
from evshield.studies import CaseResult, _merge

BASE = {"plant": {"type": "andes"}, "duration_s": 30.0, "attack": {"type": "static"}}


def test_rows_have_unique_keys_and_their_baselines():
    rows = sa.all_case_list() + [sa.threshold_case(0.035)]
    keys = [r.key for r in rows]
    assert len(keys) == len(set(keys))
    assert {r.baseline for r in rows if r.baseline} <= set(keys)
    assert set(sa.QUICK_ALL) <= set(keys)


@pytest.mark.parametrize("row", sa.all_case_list(), ids=lambda r: r.key)
def test_every_row_is_a_valid_scenario_with_existing_files(row):
    sc = scn.from_dict(_merge(BASE, row.values), base_dir=Path("."))
    for key in ("controller.gain_file", "plant.case", "attack.model"):
        if sc[key]:
            path = sc.resolve(key)
            assert path.with_suffix(".npz").exists() or path.exists(), f"{row.key}: {key} {path}"


def test_operating_point_rows_cross_gains_on_purpose():
    rows = {r.key: r for r in sa.operating_point_case_list()}
    avg = rows["op8214_a3_avg"].values["controller"]
    assert avg["case_check"] is False and avg["gain_file"].endswith("op6968")
    own = rows["op8214_a3_own"].values
    assert own["controller"]["gain_file"].endswith("op8214") and "case_check" not in own["controller"]
    assert own["plant"]["case"].endswith("ieee39_op8214.xlsx")
    assert own["attack"]["model"].endswith("ieee39_linear_op8214.npz")
    assert "model" not in rows["op8214_a1_own"].values["attack"]       # static: no attacker model


def fake(key, max_hz, red=None):
    case = next(r for r in sa.all_case_list() if r.key == key)
    m = {"overall": {"max_abs_dev_hz": max_hz, "mean_abs_dev_hz": max_hz / 2},
         "reduction_pct": {"max": red, "mean": red} if red is not None else None, "ev": {}}
    return CaseResult(case, Path("/tmp") / key, m)


def test_table2_shows_ours_beside_the_paper_and_dashes_for_missing_rows():
    res = {r.case.key: r for r in (fake("t2_a2_800_nomit", 0.35), fake("t2_a2_800_mixed", 0.04, 88.6))}
    md = sa.table2_markdown(res)
    row800 = next(line for line in md.splitlines() if line.startswith("| 800 |"))
    assert "0.3500 (1.08)" in row800 and "0.0400 (0.006), 88.6 % less" in row800
    assert "- (1.58)" in row800
    assert "| 100 | - (0.17) |" in md


def test_table3_reads_the_committed_gain_margins():
    md = sa.table3_markdown()
    assert md.count("| robust ") == 3 and "(0.18/5.45)" in md
