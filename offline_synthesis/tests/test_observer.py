"""Riccati observer, continuous and on PMU frames."""

import numpy as np
import pytest
import scipy.linalg

from offline_synthesis.errors import DimensionError, SynthesisError
from offline_synthesis.linear import c2d_zoh
from offline_synthesis.observer import (augment_disturbance, discrete_observer, disturbance_model,
                                        lqr_observer)


def test_riccati_residual_and_stability(small_model):
    A, C = small_model.A, small_model.C
    Q, R = 2.0 * np.eye(10), 0.5 * np.eye(3)
    L = lqr_observer(A, C, Q, R)
    # paper eq. (4) with A_o = A^T, B_o = C^T: S A^T + A S - S C^T R^-1 C S + Q = 0, L = S C^T R^-1
    S = scipy.linalg.solve_continuous_are(A.T, C.T, Q, R)
    res = S @ A.T + A @ S - S @ C.T @ np.linalg.solve(R, C @ S) + Q
    assert np.abs(res).max() < 1e-9 * max(1, np.abs(S).max())
    np.testing.assert_allclose(L, S @ C.T @ np.linalg.inv(R), rtol=1e-10)
    assert np.max(np.linalg.eigvals(A - L @ C).real) < 0


def test_matches_control_lqe(small_model):
    """Two methods: python-control's lqe with G = I gives the same (Kalman) gain."""
    import control
    A, C = small_model.A, small_model.C
    L_ref, _, _ = control.lqe(A, np.eye(10), C, np.eye(10), np.eye(3))
    np.testing.assert_allclose(lqr_observer(A, C), L_ref, rtol=1e-7, atol=1e-10)


def test_undetectable_raises():
    A = np.diag([1.0, -1.0])  # unstable mode not seen by C
    C = np.array([[0.0, 1.0]])
    with pytest.raises(SynthesisError, match="no stabilizing"):
        lqr_observer(A, C)


@pytest.mark.parametrize("kwargs, exc, match", [
    (dict(C=np.ones((2, 3))), DimensionError, "C: expected shape"),
    (dict(Q=-np.eye(10)), ValueError, "Q: expected a symmetric positive semi"),
    (dict(R=np.zeros((3, 3))), ValueError, "R: expected a symmetric positive definite"),
    (dict(R=np.eye(2)), DimensionError, "R: expected shape 3x3"),
], ids=["C-shape", "Q-negative", "R-singular", "R-shape"])
def test_bad_inputs(small_model, kwargs, exc, match):
    args = dict(A=small_model.A, C=small_model.C)
    args.update(kwargs)
    with pytest.raises(exc, match=match):
        lqr_observer(**args)


@pytest.mark.parametrize("dt_s", [0.002, 0.01], ids=["2ms", "10ms"])
def test_discrete_eigenvalues_close_to_exp(small_model, dt_s):
    A, B, C = small_model.A, small_model.B, small_model.C
    L = lqr_observer(A, C)
    obs = discrete_observer(A, B, C, L, dt_s)
    z = np.linalg.eigvals(obs.error_matrix)
    z_ref = np.exp(np.linalg.eigvals(A - L @ C) * dt_s)
    assert np.max(np.abs(z)) < 1
    # match each reference eigenvalue to its nearest discrete one
    dist = np.abs(z_ref[:, None] - z[None, :]).min(axis=1)
    assert dist.max() < 0.05 * dt_s / 0.01 * np.abs(1 - z_ref).max()
    Ad, Bd = c2d_zoh(A, B, dt_s)
    np.testing.assert_allclose(obs.Ad, Ad)
    np.testing.assert_allclose(obs.Bd, Bd)


def test_discrete_observer_tracks_sampled_plant(small_model):
    """Estimation error of the frame observer decays on a ZOH-driven plant."""
    A, B, C = small_model.A, small_model.B, small_model.C
    L = lqr_observer(A, C, Q=10 * np.eye(10))
    obs = discrete_observer(A, B, C, L, 0.01)
    Phi, Gam = c2d_zoh(A, B, 0.01)
    rng = np.random.default_rng(0)
    x = rng.normal(size=10)
    xh = np.zeros(10)
    e0 = np.linalg.norm(x - xh)
    for k in range(3000):
        u = np.sin(0.01 * k) * np.ones(6)
        y = C @ x
        x, xh = Phi @ x + Gam @ u, obs.step(xh, u, y)
    assert np.linalg.norm(x - xh) < 1e-3 * e0


def test_discrete_observer_rejects_too_long_frames():
    A = np.array([[1.0]])  # unstable plant, A - L C = -0.5 1/s
    C = np.array([[1.0]])
    L = np.array([[1.5]])
    # e^1 - 1.5 (1 - e^-0.5) / 0.5 = 1.54: not Schur at 1 s frames, fine at 10 ms
    with pytest.raises(SynthesisError, match="not Schur"):
        discrete_observer(A, np.ones((1, 1)), C, L, 1.0)
    assert abs(discrete_observer(A, np.ones((1, 1)), C, L, 0.01).error_matrix[0, 0]) < 1
    with pytest.raises(ValueError, match="positive"):
        discrete_observer(A, np.ones((1, 1)), C, L, 0.0)


def test_augment_disturbance_shapes_and_blocks(small_model):
    m = small_model
    E = m.B[:, 0::2].sum(axis=1, keepdims=True) / 3
    A_o, B_o, C_o = augment_disturbance(m.A, m.B, m.C, E)
    assert (A_o.shape, B_o.shape, C_o.shape) == ((11, 11), (11, 6), (3, 11))
    np.testing.assert_array_equal(A_o[:10, :10], m.A)
    np.testing.assert_array_equal(A_o[:10, 10:], E)
    np.testing.assert_array_equal(A_o[10], 0.0)
    np.testing.assert_array_equal(B_o[:10], m.B)
    np.testing.assert_array_equal(B_o[10], 0.0)
    np.testing.assert_array_equal(C_o, np.hstack([m.C, np.zeros((3, 1))]))
    two = augment_disturbance(m.A, m.B, m.C, np.hstack([E, m.B[:, :1]]))
    assert two[0].shape == (12, 12) and two[2].shape == (3, 12)
    om = disturbance_model(m, E)
    assert om.n_states == 11 and om.Bd.shape == (11, 2) and om.state_names[-1] == "d0"
    np.testing.assert_array_equal(om.A, A_o)


def test_augment_disturbance_rejects_wrong_E(small_model):
    m = small_model
    with pytest.raises(DimensionError, match="E: expected shape 10x"):
        augment_disturbance(m.A, m.B, m.C, np.ones((9, 1)))


def test_disturbance_observer_estimates_a_constant_load(small_model):
    """A constant d along E: the sampled augmented observer's d_hat converges to it."""
    m, dt = small_model, 0.01
    E = m.B[:, 0::2].sum(axis=1, keepdims=True) / 3
    A_o, B_o, C_o = augment_disturbance(m.A, m.B, m.C, E)
    L = lqr_observer(A_o, C_o, np.diag([1.0] * 10 + [3000.0]), 1e-6 * np.eye(3))
    obs = discrete_observer(A_o, B_o, C_o, L, dt)
    assert np.max(np.abs(np.linalg.eigvals(obs.error_matrix))) < 1
    Phi, Gam = c2d_zoh(A_o, np.hstack([B_o, np.zeros((11, 1))]), dt)
    z = np.zeros(11)
    z[10] = 5.0                                    # 5 MW imbalance, constant
    xh = np.zeros(11)
    for _ in range(3000):
        u = np.zeros(6)
        xh = obs.step(xh, u, C_o @ z)
        z = Phi @ z
    assert xh[10] == pytest.approx(5.0, rel=1e-3)
