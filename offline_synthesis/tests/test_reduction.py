"""Hankel singular values and balanced truncation."""

import control
import numpy as np
import pytest
import scipy.linalg

from offline_synthesis.errors import SynthesisError
from offline_synthesis.reduction import (balanced_truncation, energy_share,
                                         hankel_singular_values, step_response_error)

from synthetic_systems import synthetic_model


def test_hsv_matches_slycot_ab13ad(medium_model):
    """Two methods: our square-root HSVs vs python-control's hsvd (SLICOT AB13AD)."""
    m = medium_model
    ours = hankel_singular_values(m)
    ref = control.hsvd(control.ss(m.A, np.hstack([m.B, m.Bd]), m.C, 0))
    np.testing.assert_allclose(ours, ref, rtol=1e-8, atol=1e-12 * ref[0])
    assert np.all(np.diff(ours) <= 0)


def test_reduced_model_is_balanced(medium_model):
    """Residual check: both reduced Gramians equal diag(hsv[:r])."""
    bt = balanced_truncation(medium_model, order=8)
    r = bt.reduced
    Bj = np.hstack([r.B, r.Bd])
    P = scipy.linalg.solve_continuous_lyapunov(r.A, -Bj @ Bj.T)
    Q = scipy.linalg.solve_continuous_lyapunov(r.A.T, -r.C.T @ r.C)
    np.testing.assert_allclose(P, np.diag(bt.hsv[:8]), atol=1e-10 * bt.hsv[0])
    np.testing.assert_allclose(Q, np.diag(bt.hsv[:8]), atol=1e-10 * bt.hsv[0])
    np.testing.assert_allclose(bt.T @ bt.Ti, np.eye(8), atol=1e-10)
    np.testing.assert_allclose(bt.T @ medium_model.A @ bt.Ti, r.A, atol=1e-12)
    assert r.state_names == tuple(f"z{i}" for i in range(1, 9))
    assert r.input_names == medium_model.input_names
    assert r.output_names == medium_model.output_names


def test_reduced_matches_balred(medium_model):
    """Two methods: same transfer function as control.balred (SLICOT AB09AD)."""
    m = medium_model
    bt = balanced_truncation(m, order=8)
    ref = control.balred(control.ss(m.A, np.hstack([m.B, m.Bd]), m.C, 0), 8)
    ours = control.ss(bt.reduced.A, np.hstack([bt.reduced.B, bt.reduced.Bd]), bt.reduced.C, 0)
    w = np.logspace(-2, 2, 50)
    np.testing.assert_allclose(ours(1j * w), ref(1j * w), rtol=1e-6, atol=1e-9)


def test_error_bound_and_step_error(medium_model):
    m = medium_model
    bt = balanced_truncation(m, order=10)
    err = control.ss(m.A, m.Bd, m.C, 0) - control.ss(bt.reduced.A, bt.reduced.Bd, bt.reduced.C, 0)
    assert control.linfnorm(err)[0] <= bt.error_bound * (1 + 1e-6)
    full = step_response_error(m, m)
    assert full.worst == 0.0
    coarse = step_response_error(m, balanced_truncation(m, 2).reduced).worst
    fine = step_response_error(m, balanced_truncation(m, 20).reduced).worst
    assert fine < coarse
    assert fine < 0.05


@pytest.mark.parametrize("squared, expected", [
    (False, [0.0, 4 / 7, 6 / 7, 1.0]),
    (True, [0.0, 16 / 21, 20 / 21, 1.0]),
], ids=["plain-sum", "sum-of-squares"])
def test_energy_share(squared, expected):
    np.testing.assert_allclose(energy_share([1, 2, 4], [0, 1, 2, 3], squared=squared), expected)


@pytest.mark.parametrize("hsv, orders, match", [
    ([], [1], "non-empty"),
    ([1, -1], [1], "non-negative"),
    ([3, 2, 1], [4], r"in \[0, 3\]"),
], ids=["empty", "negative", "order-too-big"])
def test_energy_share_bad_input(hsv, orders, match):
    with pytest.raises(ValueError, match=match):
        energy_share(hsv, orders)


@pytest.mark.parametrize("order, exc, match", [
    (0, ValueError, "integer in"),
    (25, ValueError, "integer in"),
    (2.5, ValueError, "integer in"),
], ids=["zero", "above-n", "float"])
def test_balanced_truncation_bad_order(medium_model, order, exc, match):
    with pytest.raises(exc, match=match):
        balanced_truncation(medium_model, order)


def test_unstable_model_rejected():
    m = synthetic_model(n=6, m=2, q=1, p=2, seed=5)
    unstable = type(m)(**{**m.__dict__, "A": m.A + 5 * np.eye(6)})
    with pytest.raises(SynthesisError, match="not Hurwitz"):
        hankel_singular_values(unstable)
