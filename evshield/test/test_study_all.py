"""The rows of `evshield study all` as data: unique keys, baselines present, files that exist,
and report tables that show the paper's figure beside ours (or '-' for a row not run)."""

from pathlib import Path

import pytest

from evshield import scenario as scn
from evshield import study_all as sa
from evshield import studies as st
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
    for key in ("controller.gain_file", "plant.case", "plant.model", "attack.model"):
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


def test_the_static_exciter_rows_run_on_their_own_case_model_and_gain():
    rows = {r.key: r for r in st.case_list(("static_exciters",))}
    assert set(rows) == {f"se_cs1_a{n}" for n in (1, 2, 3)} | {
        f"se_cs{s}_a{n}" for s in ("2", "4_mixed") for n in (1, 2, 3, 4)}
    for r in rows.values():
        plant = r.values["plant"]
        assert plant["case"].endswith("ieee39_static_exciters.xlsx") and r.grid == "static_exciters"
        assert plant["model"].endswith("ieee39_linear_static_exciters.npz")
        assert plant.get("pss", True) is (not r.key.startswith("se_cs1"))
        assert r.baseline is None or (r.baseline in rows and r.baseline == r.key.replace(
            "cs4_mixed", "cs2"))
        ctl = r.values["controller"]
        assert ctl["enabled"] is False or ctl["gain_file"].endswith("mixed_robust_static_exciters")
    assert all(r.grid == "new_england" for r in st.case_list(("new_england",)))


def grid_result(key, max_hz, left_s=None, red=None):
    case = next(r for r in st.case_list() if r.key == key)
    m = {"overall": {"max_abs_dev_hz": max_hz, "mean_abs_dev_hz": max_hz / 4},
         "trip_band": {"band_hz": [57.5, 61.5], "left_s": left_s},
         "reduction_pct": {"max": red, "mean": red} if red is not None else None}
    return CaseResult(case, Path("/tmp") / key, m)


def test_grids_table_and_checks_show_instability_and_the_2x_goal():
    res = [grid_result("se_cs1_a3", 1.9, left_s=12.34), grid_result("se_cs1_a1", 0.8),
           grid_result("se_cs2_a3", 0.5), grid_result("cs2_a3", 0.2),
           grid_result("se_cs2_a2", 0.3), grid_result("cs2_a2", 0.2),
           grid_result("se_cs4_mixed_a3", 0.004, red=99.2)]
    md = st.grids_table(res, {"static_exciters": 0.711})
    row3 = next(line for line in md.splitlines() if line.startswith("| 3 |"))
    assert "unstable: left the band at 12.34 s" in row3 and "0.5000 / 0.1250" in row3
    assert "0.0040 / 0.0010" in row3 and "74 Hz" in row3 and "0.711 Hz" in md
    text = " ".join(st.checks(res))
    assert "attack 3 leaves the trip band at 12.34 s (meets" in text
    assert "attack 3 unmitigated: max |Δf| 0.5000 Hz = 2.50 x" in text and "(meets the 2 x goal)" in text
    assert "attack 2 unmitigated: max |Δf| 0.3000 Hz = 1.50 x" in text and "(below the 2 x goal)" in text
    assert "Robust mixed on New England, static exciters (SEXS, TGOV1, IEEEST), attack 3: max |Δf| " \
           "reduced by 99.2 % (meets the 97 % goal)" in text
    assert "0.8000 (unstable" not in st.results_table(res) and \
        "1.9000 (unstable: left 57.5-61.5 Hz at 12.34 s)" in st.results_table(res)


@pytest.mark.parametrize("key", ["se_cs2_a3", "se_cs2_a4"])
def test_the_static_exciter_grid_dynamic_attacks_can_be_designed(key):
    """The attacker designs attacks 3 and 4 on the static-exciter model (attack 4 targeting one
    mode there: with more, an untargeted mode goes unstable and the design refuses)."""
    from evshield.cmd_run import preflight

    row = next(r for r in st.case_list(("static_exciters",)) if r.key == key)
    preflight(scn.from_dict(_merge(BASE, row.values), base_dir=Path(".")))
    if key.endswith("a4"):
        with pytest.raises(ValueError, match="untargeted mode"):
            bad = _merge(BASE, row.values, {"nodes": {"attacker": {"target_modes": "inter-area"}}})
            preflight(scn.from_dict(bad, base_dir=Path(".")))


def test_study_cases_selects_the_rows_of_the_grid_it_is_given():
    from evshield.cmd_study import select_rows

    quick = [c.key for c in select_rows("cases", None, True, None)]
    assert sorted(quick) == sorted(st.QUICK)                       # New England's subset
    se = [c.key for c in select_rows("cases", "static_exciters", True, None)]
    assert sorted(se) == sorted("se_" + k for k in st.QUICK)
    every = select_rows("cases", "static_exciters", False, None)
    assert every and all(c.grid == "static_exciters" for c in every)
    assert {c.key for c in select_rows("cases", None, False, ["se_cs4_mixed_a3"])} == {
        "se_cs4_mixed_a3", "se_cs2_a3"}                            # with its baseline
    with pytest.raises(ValueError, match="unknown rows"):
        select_rows("cases", "new_england", False, ["se_cs2_a1"])


def test_link_rows_are_judged_against_their_own_no_network_rows():
    """Each OCPP link row beside the no-network row it runs as (the 10 ms lock-step row also
    beside the Gaussian-delay row, the paper's deployment condition)."""
    res = [fake("d_mixed_0ms", 0.0015), fake("d_mixed_gauss", 0.0020, 99.0),
           fake("d_lin_mixed_rt_20ms", 0.004)]
    for key, mx in (("d_mixed_ocpp", 0.0018), ("d_mixed_ocpp_rt20", 0.005)):
        r = fake(key, mx)
        r.metrics["ocpp_link"] = {"delay_ms": {"rtt_p50_ms": 3.9, "rtt_p99_ms": 9.1, "rtt_max_ms": 17.0},
                                  "link_counters": {"reports": 57000, "missing_reports": 19}}
        res.append(r)
    lines = st.delay_table_markdown(res).splitlines()
    lock = next(line for line in lines if line.startswith("| lock-step |"))
    assert "| 0.0018 | +20.0 % (0.0015) | -10.0 % (0.0020) | 3.9 / 9.1 / 17.0 | 19 of 57019 |" in lock
    rt20 = next(line for line in lines if "frames every 20 ms" in line)
    assert "| 0.0050 | +25.0 % (0.0040) | - |" in rt20
    assert not any("frames every 10 ms" in line for line in lines)       # not run
    rows = {r.key: r for r in st.delay_case_list()}
    for key, (_, ref) in st.OCPP_ROWS.items():     # the no-network row, over the link
        link, own = rows[key].values, rows[ref].values
        assert link["ocpp"] == st.OCPP_LINK and "ocpp" not in own
        assert {k: v for k, v in link.items() if k != "ocpp"} == own
        assert rows[key].baseline == rows[ref].baseline
    for key in ("d_lin_nomit_20ms", "d_lin_mixed_rt_20ms"):
        v = rows[key].values
        assert v["plant"] == {"type": "linear", "frame_period_s": st.SLOW_FRAME_S}
        assert v["controller"]["gain_file"] == st.SLOW_GAIN     # the observer's too, unmitigated
    assert rows["d_lin_mixed_rt_20ms"].baseline == "d_lin_nomit_20ms"
    assert rows["d_lin_mixed_rt"].values["ros"]["mode"] == "realtime"


@pytest.mark.parametrize("grid", ["npcc", "wecc"])
def test_the_bigger_grids_rows_use_their_own_case_gain_and_attacks(grid):
    from offline_synthesis.case_spec import load_case_spec
    from evshield.cmd_study import select_rows
    spec = load_case_spec(grid)
    rows = select_rows("cases", grid, True, None)
    assert {r.key for r in rows} == {f"{grid}_{k}" for k in st.QUICK}
    for r in rows:
        sc = scn.from_dict(_merge(BASE, r.values), base_dir=Path("."))
        assert sc.case.name == grid and sc.attack_buses == list(spec.attack_buses)
        assert sc["attack.magnitude_mw"] == spec.attack_mw
        assert Path(sc["controller.gain_file"]).name == f"mixed_robust_{grid}"   # mitigated or not
    assert grid not in {r.grid for r in st.case_list()}          # not in the default study
