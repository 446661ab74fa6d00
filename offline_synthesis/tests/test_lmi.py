"""LMI synthesis: every gain is checked against norms computed independently."""

import dataclasses

import numpy as np
import pytest

from offline_synthesis.errors import DimensionError, SynthesisError
from offline_synthesis.lmi import SynthesisOptions, synthesize
from offline_synthesis.verify import (closed_loop_h2, closed_loop_hinf, perturbed_abscissae,
                                      spectral_abscissa)

CASES = [(c, r) for r in (False, True) for c in ("h2", "hinf", "mixed")]
IDS = [f"{c}-{'robust' if r else 'nominal'}" for c, r in CASES]


@pytest.fixture(scope="module")
def model():
    from synthetic_systems import synthetic_model
    return synthetic_model(n=10, m=6, q=2, p=3, seed=1)


@pytest.fixture(scope="module")
def results(model):
    return {case: synthesize(model, *case) for case in CASES}


def _channels(model, res):
    m, n = model.n_inputs, model.n_states
    Cz = np.vstack([model.C, np.zeros((m, n))])
    Dz = np.vstack([model.D, res.r_weight * np.eye(m)])
    return Cz, Dz


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_gain_meets_its_bounds(model, results, case):
    res = results[case]
    A, B, Bd = model.A, model.B, model.Bd
    assert res.K.shape == (6, 10) and res.status == "optimal"
    assert spectral_abscissa(A + B @ res.K) <= -res.lam + 1e-5
    Cz, Dz = _channels(model, res)
    if res.gamma2 is not None:
        assert closed_loop_h2(A, B, Bd, Cz, Dz, res.K) ** 2 <= res.gamma2 * (1 + 1e-4)
    if res.rho is not None:
        if res.hinf_effort:
            hinf = closed_loop_hinf(A, B, Bd, Cz, Dz, np.zeros((9, 2)), res.K)
        else:
            hinf = closed_loop_hinf(A, B, Bd, model.C, model.D, model.Dd, res.K)
        assert hinf <= res.rho * (1 + 1e-4)
        assert hinf < res.rho_open_loop  # the controller attenuates the attack
    assert max(res.residuals.values()) <= 1e-6
    assert (res.alpha is not None) == res.robust


@pytest.mark.parametrize("case", [c for c in CASES if c[1]], ids=[i for i in IDS if "robust" in i])
def test_robust_gain_stable_for_design_uncertainty(model, results, case):
    res = results[case]
    rng = np.random.default_rng(1)
    a = perturbed_abscissae(model.A, model.B, res.K, res.eps, 300, rng)
    assert np.all(a < 0)
    # vertices too: the LMI covers every |delta_j| <= eps
    for sign in (-1, 1):
        assert spectral_abscissa(model.A + model.B * (1 + sign * res.eps) @ res.K) < 0


def test_robust_costs_performance(results):
    """The robust bound covers more plants, so it cannot be lower than the nominal one."""
    assert results[("h2", True)].gamma2 >= results[("h2", False)].gamma2 * (1 - 1e-4)
    assert results[("mixed", True)].objective >= results[("mixed", False)].objective * (1 - 1e-4)


def test_scs_and_clarabel_agree(model):
    """Two solvers (first-order vs interior point) reach the same optimum."""
    a = synthesize(model, "mixed", True, SynthesisOptions(solver="SCS"))
    b = synthesize(model, "mixed", True, SynthesisOptions(solver="CLARABEL"))
    assert a.gamma2 == pytest.approx(b.gamma2, rel=2e-3)
    assert a.rho == pytest.approx(b.rho, rel=2e-3)


def test_compact_equals_literal_blocks(model):
    """The n x n Schur bounds are exact: same optimum as the paper's block matrices."""
    a = synthesize(model, "mixed", True, SynthesisOptions(compact=True, solver="CLARABEL"))
    b = synthesize(model, "mixed", True, SynthesisOptions(compact=False, solver="CLARABEL"))
    assert a.objective == pytest.approx(b.objective, rel=1e-5)
    assert "(35)" in a.residuals and "(35)" not in b.residuals


def test_tuple_input_and_M_floor(model):
    """X >= M I floors gamma2 at M ||C||_F^2 (LMI bound) -- the documented side effect."""
    M = 1e-3
    res = synthesize((model.A, model.B, model.Bd, model.C), "h2", False, SynthesisOptions(M=M))
    assert res.gamma2 >= M * np.linalg.norm(model.C, "fro") ** 2 * (1 - 1e-6)
    assert res.gamma2 > synthesize(model, "h2").gamma2


def test_effort_weight_trades_gain(model):
    lo = synthesize(model, "h2", False, SynthesisOptions(r_rel=0.03))
    hi = synthesize(model, "h2", False, SynthesisOptions(r_rel=0.3))
    assert np.linalg.norm(lo.K) > np.linalg.norm(hi.K)
    assert hi.r_weight == pytest.approx(0.3 * hi.rho_open_loop)


def test_infeasible_pole_placement_raises():
    """A mode at -0.05 1/s that no input reaches cannot be moved to <= -0.1."""
    A = np.diag([-0.05, -1.0, -2.0])
    B = np.array([[0.0], [1.0], [1.0]])
    Bd = np.ones((3, 1))
    C = np.ones((1, 3))
    with pytest.raises(SynthesisError, match="status|violated"):
        synthesize((A, B, Bd, C), "h2", False, SynthesisOptions(lam=0.1, r_weight=0.1))
    # the same plant is fine without the unreachable requirement
    assert synthesize((A, B, Bd, C), "h2", False, SynthesisOptions(lam=0.01, r_weight=0.1))


def test_inaccurate_solve_raises(model):
    loose = SynthesisOptions(solver_options={"eps_abs": 1e-2, "eps_rel": 1e-2}, retry=False)
    with pytest.raises(SynthesisError, match="violated|status"):
        synthesize(model, "mixed", True, loose)


def test_auto_sends_a_solve_scs_did_not_finish_to_clarabel(model):
    """SCS's budget is in iterations (the same on any machine): a solve cut off by it goes to
    Clarabel."""
    stalled = synthesize(model, "mixed", True, SynthesisOptions(solver_options={"max_iters": 5}))
    assert (stalled.solver, stalled.n_solves) == ("CLARABEL", 2)
    assert max(stalled.residuals.values()) <= 1e-6
    assert synthesize(model, "mixed", True).n_solves == 1


@pytest.mark.parametrize("kwargs, match", [
    (dict(eps=1.0), "eps: expected"),
    (dict(lam=-0.1), "lam: expected"),
    (dict(M=-1.0), "M: expected"),
    (dict(a1=0.0, a2=0.0), "not both zero"),
    (dict(solver="MOSEK"), "solver: expected"),
    (dict(r_weight=-1.0), "r_weight"),
], ids=["eps>=1", "lam<0", "M<0", "weights-zero", "solver", "r-negative"])
def test_bad_options(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SynthesisOptions(**kwargs)


@pytest.mark.parametrize("arg, controller, exc, match", [
    ("model", "lqr", ValueError, "controller: expected"),
    ((np.eye(2), np.ones((3, 1)), np.ones((2, 1)), np.ones((1, 2))), "h2", DimensionError,
     "B: expected shape 2x"),
    ((np.eye(2), np.ones((2, 1))), "h2", DimensionError, "4 or 6 matrices"),
    ((-np.eye(2), np.ones((2, 1)), np.ones((2, 1)), np.ones((1, 2)), np.zeros((1, 1)),
      np.ones((1, 1))), "h2", ValueError, "Dd = 0"),
], ids=["controller", "B-shape", "too-few", "h2-with-Dd"])
def test_bad_inputs(model, arg, controller, exc, match):
    with pytest.raises(exc, match=match):
        synthesize(model if arg == "model" else arg, controller)


def test_result_is_frozen(results):
    res = results[("h2", False)]
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.K = None
