"""Independent verification of gains."""

import json
from types import SimpleNamespace

import control
import numpy as np
import pytest
import scipy.linalg

from offline_synthesis.errors import DimensionError
from offline_synthesis.lmi import synthesize
from offline_synthesis.observer import disturbance_model, lqr_observer
from offline_synthesis.reduction import balanced_truncation
from offline_synthesis.verify import (closed_loop_h2, closed_loop_hinf, discrete_loop_matrix,
                                      observer_loop_matrix, verify_gain)

from synthetic_systems import synthetic_model


@pytest.fixture(scope="module")
def design():
    full = synthetic_model(n=14, m=6, q=2, p=3, seed=4)
    red = balanced_truncation(full, 10)
    res = synthesize(red.reduced, "mixed", True)
    L = lqr_observer(red.reduced.A, red.reduced.C, np.eye(10), 1e-4 * np.eye(3))
    return full, red, res, L


def test_h2_norm_two_methods(small_model):
    """SLICOT AB13BD (control.norm) vs trace(C P C^T) from a Lyapunov solve."""
    m = small_model
    K = np.zeros((6, 10))
    h2 = closed_loop_h2(m.A, m.B, m.Bd, m.C, m.D, K)
    P = scipy.linalg.solve_continuous_lyapunov(m.A, -m.Bd @ m.Bd.T)
    assert h2**2 == pytest.approx(np.trace(m.C @ P @ m.C.T), rel=1e-8)


def test_hinf_norm_two_methods(small_model):
    """AB13DD vs a dense frequency sweep (a lower bound that must come close)."""
    m = small_model
    K = np.zeros((6, 10))
    hinf = closed_loop_hinf(m.A, m.B, m.Bd, m.C, m.D, m.Dd, K)
    w = np.logspace(-2, 2, 4000)
    resp = control.ss(m.A, m.Bd, m.C, m.Dd)(1j * w)
    sweep = max(np.linalg.svd(resp[:, :, k], compute_uv=False)[0] for k in range(len(w)))
    assert sweep <= hinf * (1 + 1e-9)
    assert sweep == pytest.approx(hinf, rel=1e-3)


def test_unstable_loop_has_infinite_norms():
    A, B = np.array([[1.0]]), np.array([[1.0]])
    K = np.array([[0.5]])
    assert closed_loop_h2(A, B, B, B, np.zeros((1, 1)), K) == np.inf
    assert closed_loop_hinf(A, B, B, B, np.zeros((1, 1)), np.zeros((1, 1)), K) == np.inf


def test_robust_design_passes_with_full_model(design):
    full, red, res, L = design
    ver = verify_gain(red.reduced, res.K, res, full_model=full, L=L, frame_period_s=0.01)
    assert ver.passed, ver.failures
    assert ver.mc_fraction_stable == (1.0, 1.0) and ver.mc_draws == 200
    assert ver.spectral_abscissa <= -res.lam + 1e-4
    assert ver.h2_norm**2 <= res.gamma2 * (1 + 1e-3)
    assert ver.hinf_norm <= res.rho * (1 + 1e-3)
    assert ver.full_loop_abscissa < 0 and ver.discrete_loop_radius < 1
    json.dumps(ver.to_dict(), allow_nan=False)


def test_same_seed_same_figures(design):
    full, red, res, L = design
    a = verify_gain(red.reduced, res.K, res, seed=3, full_norms=False)
    b = verify_gain(red.reduced, res.K, res, seed=3, full_norms=False)
    assert a.mc_worst_abscissa == b.mc_worst_abscissa


@pytest.mark.parametrize("field, claim, match", [
    ("gamma2", lambda v: 0.99 * v.h2_norm**2, "H2 norm"),
    ("rho", lambda v: 0.99 * v.hinf_norm, "H-inf norm"),
    ("lam", lambda v: -1.01 * v.spectral_abscissa, "spectral abscissa"),
], ids=["gamma2-below-actual", "rho-below-actual", "lam-beyond-actual"])
def test_false_claims_fail(design, field, claim, match):
    """A claim 1 % better than the true figure must be caught."""
    full, red, res, L = design
    actual = verify_gain(red.reduced, res.K, res, n_draws=10)
    assert actual.passed
    claims = SimpleNamespace(**{k: getattr(res, k) for k in (
        "controller", "robust", "gamma2", "rho", "lam", "r_weight", "hinf_effort", "eps")})
    setattr(claims, field, claim(actual))
    ver = verify_gain(red.reduced, res.K, claims, n_draws=10)
    assert not ver.passed
    assert any(match in f for f in ver.failures)


def test_robust_claim_fails_for_fragile_gain():
    """x' = x + u, u = -1.1 x: stable nominally, unstable once the gain drops 10 %."""
    A, B = np.array([[1.0]]), np.array([[1.0]])
    from offline_synthesis.linear import LinearModel
    m = LinearModel(A=A, B=B, Bd=B, C=B, D=np.zeros((1, 1)), Dd=np.zeros((1, 1)),
                    state_names=("x",), input_names=("u",), disturbance_names=("w",),
                    output_names=("y",))
    claims = SimpleNamespace(controller="h2", robust=True, gamma2=None, rho=None, lam=None,
                             r_weight=0.0, hinf_effort=False, eps=0.2)
    ver = verify_gain(m, [[-1.1]], claims, n_draws=200)
    assert ver.mc_fraction_stable[0] == 1.0  # +-5 %: 1 - 1.1 * 0.95 < 0
    assert 0 < ver.mc_fraction_stable[1] < 1
    assert not ver.passed and "unstable in" in ver.failures[0]


def test_separation_principle(design):
    """With the full model equal to the design model, the loop's eigenvalues are
    eig(A + B K) together with eig(A - L C)."""
    _, red, res, L = design
    m = red.reduced
    ev = np.sort_complex(np.linalg.eigvals(observer_loop_matrix(m, m, res.K, L)))
    ref = np.sort_complex(np.concatenate([np.linalg.eigvals(m.A + m.B @ res.K),
                                          np.linalg.eigvals(m.A - L @ m.C)]))
    np.testing.assert_allclose(ev, ref, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("kwargs, exc, match", [
    (dict(K=np.zeros((3, 3))), DimensionError, "K: expected shape 6x10"),
    (dict(n_draws=0), ValueError, "n_draws"),
    (dict(levels=(1.5,)), ValueError, "levels"),
    (dict(full_model="x"), ValueError, "needs both"),
], ids=["K-shape", "no-draws", "level>1", "full-without-L"])
def test_bad_inputs(design, kwargs, exc, match):
    _, red, res, _ = design
    args = dict(model=red.reduced, K=res.K, bounds=res)
    args.update(kwargs)
    with pytest.raises(exc, match=match):
        verify_gain(**args)


def test_augmented_observer_loop_verification(design):
    """Design checks on (model, K); loop checks on the disturbance observer and [K, K_d]."""
    full, red, res, _ = design
    model = red.reduced
    E = model.B[:, 0::2].sum(axis=1, keepdims=True) / 3
    om = disturbance_model(model, E)
    L_o = lqr_observer(om.A, om.C, np.diag([1.0] * 10 + [3000.0]), 1e-4 * np.eye(3))
    K_d = np.zeros((6, 1))
    K_d[0::2] = -1 / 3
    K_o = np.hstack([res.K, K_d])
    plain = verify_gain(model, res.K, res, n_draws=50, full_norms=False)
    ver = verify_gain(model, res.K, res, full_model=full, L=L_o, frame_period_s=0.01,
                      n_draws=50, observer_model=om, K_loop=K_o)
    assert ver.passed, ver.failures
    # the design-model figures are K's own
    assert ver.spectral_abscissa == plain.spectral_abscissa and ver.h2_norm == plain.h2_norm
    assert ver.mc_worst_abscissa == plain.mc_worst_abscissa
    # the loop figures are those of the augmented loop (n + r + 1 states)
    F = discrete_loop_matrix(full, om, K_o, L_o, 0.01)
    assert F.shape == (14 + 11, 14 + 11)
    assert ver.discrete_loop_radius == pytest.approx(np.max(np.abs(np.linalg.eigvals(F))))
    assert ver.full_loop_abscissa == pytest.approx(
        np.max(np.linalg.eigvals(observer_loop_matrix(full, om, K_o, L_o)).real))
    # a constant imbalance on the EV buses is cancelled: the DC frequency deviation is a
    # small fraction of the plain observer loop's
    n = full.n_states
    bw = full.B[:, 0::2].sum(axis=1, keepdims=True) / 3

    def dc(F):
        w = np.vstack([bw * 0.01, np.zeros((F.shape[0] - n, 1))])  # ~ZOH of a 1 MW step
        return np.abs(full.C @ np.linalg.solve(np.eye(F.shape[0]) - F, w)[:n]).max()
    L = lqr_observer(model.A, model.C, np.eye(10), 1e-4 * np.eye(3))
    assert dc(F) < 0.05 * dc(discrete_loop_matrix(full, model, res.K, L, 0.01))


@pytest.mark.parametrize("kwargs, match", [
    (dict(K_loop=np.zeros((6, 11))), "observer_model and K_loop go together"),
], ids=["K_loop-alone"])
def test_augmented_bad_inputs(design, kwargs, match):
    full, red, res, _ = design
    with pytest.raises(ValueError, match=match):
        verify_gain(red.reduced, res.K, res, n_draws=1, **kwargs)
