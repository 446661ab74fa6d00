"""Operating points (paper section 5.5): scaled cases, their linear models and gain files.

The committed files under ``case/`` and ``gains/`` are checked against fresh
computations.  Cost on 2 shared cores: about 3 s per operating point to
load, solve, initialize and linearize (module fixture), 1-2 s per scaled
case written; about 25 s in all.  No test re-runs a synthesis (10-20 s
each): the gain files are checked by their hashes, digests and recorded
verification instead.
"""

import hashlib

import numpy as np
import pytest

from offline_synthesis import operating_points as op
from offline_synthesis.errors import CaseError, GainFileError
from offline_synthesis.gainfile import ARRAYS, load_gain_file, save_gain_file
from offline_synthesis.grid import DEFAULT_CASE, LOAD_BUSES, GridCase, case_digest
from offline_synthesis.linear import LinearModel
from step_check import assert_same_system

POINTS = op.OPERATING_POINTS_MW
IDS = [f"op{int(p)}" for p in POINTS]
BASE_CASE = str(DEFAULT_CASE)
BASE_LINEAR = DEFAULT_CASE.parent / "ieee39_linear.npz"


@pytest.fixture(scope="module", params=POINTS, ids=IDS)
def point(request):
    """(target MW, files, initialized GridCase, its check, fresh linearization)."""
    target = request.param
    files = op.operating_point_files(target)
    grid = GridCase(files.case, pss=True)
    check = op.check_operating_point(grid)
    return target, files, grid, check, grid.linearize()


def test_operating_points_are_the_papers():
    assert POINTS == (5897.0, 6968.0, 8214.0)
    assert op.AVERAGE_LOAD_MW == 6968.0
    assert op.case_total_load(BASE_CASE)[0] == pytest.approx(op.BASE_LOAD_MW, abs=1e-6)


@pytest.mark.parametrize("target", POINTS, ids=IDS)
def test_scale_case_rule_and_reproducible_bytes(target, tmp_path):
    """Loads, dispatch and ratings times k, network untouched; equal to the committed file."""
    out = op.scale_case(target, tmp_path / "scaled.xlsx")
    p_mw, q_mvar = op.case_total_load(out)
    assert p_mw == pytest.approx(target, abs=0.1)
    k = target / op.BASE_LOAD_MW
    base, scaled = op.load_system(DEFAULT_CASE), op.load_system(out)
    assert q_mvar == pytest.approx(k * op.case_total_load(BASE_CASE)[1], abs=0.1)
    for name in ("PV", "Slack"):
        for pname in ("p0",) + op.STATIC_GEN_RATINGS:
            np.testing.assert_allclose(getattr(getattr(scaled, name), pname).v,
                                       k * np.asarray(getattr(getattr(base, name), pname).v),
                                       rtol=1e-12, err_msg=f"{name}.{pname}")
        np.testing.assert_array_equal(getattr(scaled, name).v0.v, getattr(base, name).v0.v)
    np.testing.assert_allclose(scaled.GENROU.Sn.v, k * np.asarray(base.GENROU.Sn.v), rtol=1e-12)
    for name, pname in (("GENROU", "M"), ("GENROU", "xd1"), ("TGOV1N", "R"), ("TGOV1N", "VMAX"),
                        ("IEEEX1", "KA"), ("IEEEST", "KS"), ("Line", "x"), ("Line", "b"),
                        ("Shunt", "b")):
        np.testing.assert_array_equal(getattr(getattr(scaled, name), pname).v,
                                      getattr(getattr(base, name), pname).v,
                                      err_msg=f"{name}.{pname}")
    # rebuilding gives the committed bytes, hence the committed case hash
    committed = op.operating_point_files(target).case
    assert hashlib.sha256(out.read_bytes()).digest() == hashlib.sha256(
        committed.read_bytes()).digest()


def test_scale_case_rejects_bad_input(tmp_path):
    for bad in (0.0, -100.0, float("nan"), float("inf")):
        with pytest.raises(CaseError, match="positive load"):
            op.scale_case(bad, tmp_path / "x.xlsx")
    with pytest.raises(CaseError, match="base case not found"):
        op.scale_case(6000.0, tmp_path / "x.xlsx", base_case=tmp_path / "missing.xlsx")
    assert not (tmp_path / "x.xlsx").exists()


def test_dispatch_only_scaling_at_peak_violates_limits(tmp_path):
    """Why the ratings are scaled: dispatch alone starts G31 and G32 beyond VMAX at 8,214 MW."""
    case = op.scale_case(op.PEAK_LOAD_MW, tmp_path / "dispatch_only.xlsx", scale_ratings=False)
    check = op.check_operating_point(GridCase(case))
    assert check.converged and check.initialized and not check.passed
    text = "\n".join(check.violations)
    assert "ANDES adjusted TGOV1N.VMAX of TGOV1_2" in text
    assert "ANDES adjusted TGOV1N.VMAX of TGOV1_3" in text
    assert "G39: P 1175.7 MW above its maximum 1100.0" in text
    assert "G32: " in text and "% of its 844 MVA rating" in text


def test_power_flow_converges_within_limits(point):
    target, files, grid, check, _ = point
    assert check.converged and check.initialized, check.violations
    assert check.violations == ()
    assert check.load_mw == pytest.approx(target, abs=0.1)
    assert 0 < check.losses_mw < 0.02 * check.load_mw
    assert check.generation_mw == pytest.approx(check.load_mw + check.losses_mw)
    # ratings scale with dispatch: no machine more loaded than a few % over the base case's 87.5 %
    assert max(check.gen_loading.values()) < 0.92
    assert check.residual_f < 1e-9 and check.residual_g < 1e-6
    assert grid.case_hash == case_digest(files.case, pss=True, ev_buses=LOAD_BUSES)


def test_linear_model_file_matches_fresh_linearization(point):
    _, files, _, _, fresh = point
    saved = LinearModel.load(files.linear)
    assert_same_system(saved, fresh)
    assert np.linalg.eigvals(saved.A).real.max() < 0
    base = LinearModel.load(BASE_LINEAR)
    assert saved.A.shape == base.A.shape
    assert not np.allclose(saved.A, base.A, rtol=1e-3, atol=1e-6)  # really another point


def test_no_disturbance_run_stays_flat(point):
    _, _, grid, _, _ = point
    assert op.flat_run_drift_hz(grid, 1.0) < 1e-6
    assert grid.t_s == pytest.approx(1.0)


def test_gain_file_case_hash_and_round_trip(point, tmp_path):
    target, files, _, _, fresh = point
    own = case_digest(files.case, pss=True, ev_buses=LOAD_BUSES)
    base = case_digest(BASE_CASE, pss=True, ev_buses=LOAD_BUSES)
    assert own != base
    gain = load_gain_file(files.gain_stem, expected_case_hash=own)
    with pytest.raises(GainFileError, match="made for case"):
        load_gain_file(files.gain_stem, expected_case_hash=base)
    assert (gain.controller, gain.robust, gain.order) == ("mixed", True, 30)
    assert gain.model_digest == LinearModel.load(files.linear).digest()
    assert gain.verification["passed"] and gain.status == "optimal"
    assert gain.extra["operating_point_mw"] == target
    assert gain.input_names == fresh.input_names and gain.output_names == fresh.output_names
    assert gain.T.shape == (30, fresh.n_states)
    # save / load round trip
    save_gain_file(tmp_path / "copy", gain)
    again = load_gain_file(tmp_path / "copy", expected_case_hash=own)
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(again, name), getattr(gain, name), err_msg=name)
    for name in ("case_hash", "model_digest", "gamma2", "rho", "alpha", "verification",
                 "margins", "extra", "created_utc", "eps", "lam"):
        assert getattr(again, name) == getattr(gain, name), name
