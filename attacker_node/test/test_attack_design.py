"""Attack design on the linear 39-bus model: chirp reconnaissance and dynamic LMI attack."""

from importlib import resources

import numpy as np
import pytest

from attacker_node.dynamic import attack_step, design_dynamic_attack, modal_model
from attacker_node.recon import chirp_mw, estimate_response, square_wave_mw
from offline_synthesis.linear import LinearModel, c2d_zoh

DT_S = 0.01


@pytest.fixture(scope="module")
def model():
    return LinearModel.load(resources.files("offline_synthesis") / "case" / "ieee39_linear.npz")


def true_gain_peak_hz(model, band_hz=(0.4, 3.0)):
    """Peak of the RMS-over-generators |H(jw)| for equal load on every attacked bus."""
    f = np.linspace(*band_hz, 521)
    b = model.Bd @ np.full(model.Bd.shape[1], 1.0 / model.Bd.shape[1])
    g = [np.sqrt(np.mean(np.abs(model.C @ np.linalg.solve(
        2j * np.pi * fi * np.eye(model.n_states) - model.A, b)) ** 2)) for fi in f]
    return f[int(np.argmax(g))]


def test_chirp_identifies_the_resonance_within_10_percent(model):
    t = np.arange(0.0, 60.0, DT_S)
    u = chirp_mw(t, 40.0, 0.1, 3.0, 60.0)
    Ad, Bw = c2d_zoh(model.A, model.Bd, DT_S)
    x = np.zeros(model.n_states)
    y = np.empty((t.size, model.n_outputs))
    share = np.full(model.Bd.shape[1], 1.0 / model.Bd.shape[1])
    for k in range(t.size):
        y[k] = model.C @ x
        x = Ad @ x + Bw @ (share * u[k])
    est = estimate_response(u, y, DT_S)
    assert est.peak_hz == pytest.approx(true_gain_peak_hz(model), rel=0.10)


def test_chirp_and_square_wave_shapes():
    t = np.arange(0.0, 10.0, 0.001)
    c = chirp_mw(t, 5.0, 0.1, 3.0, 10.0)
    assert np.abs(c).max() == pytest.approx(5.0, rel=1e-3)
    assert chirp_mw(11.0, 5.0, duration_s=10.0) == 0.0
    s = square_wave_mw(t, 800.0, 0.5)
    assert set(np.unique(s)) == {0.0, 800.0}
    assert s.mean() == pytest.approx(400.0, rel=0.01)


@pytest.mark.parametrize("lambda_att", [0.2, 0.5], ids=["attack3", "attack4"])
def test_dynamic_attack_moves_modes_into_target_region(model, lambda_att):
    att = design_dynamic_attack(model, lambda_att=lambda_att, n_modes=3)
    assert att.closed_loop_eigenvalues.real.min() > lambda_att * 0.999
    eig = np.linalg.eigvals(att.interconnection(model))
    unstable = eig[eig.real > 0]
    # the six targeted eigenvalues (three pairs) are in the target region
    assert np.sum(eig.real > lambda_att * 0.999) >= 6
    assert unstable.size == 6
    assert np.linalg.eigvals(model.A).real.max() < 0  # the grid alone is stable


def test_modal_projection_is_exact(model):
    m = modal_model(model, 2)
    np.testing.assert_allclose(m.T @ model.A, m.A @ m.T, atol=1e-8 * np.abs(model.A).max())
    np.testing.assert_allclose(m.T @ model.Bd, m.B, atol=1e-12)


def test_attack_step_saturates(model):
    att = design_dynamic_attack(model, lambda_att=0.2, n_modes=3)
    r = att.modal.A.shape[0]
    limit = np.full(model.Bd.shape[1], 200.0)
    z, w = attack_step(att, np.full(r, 1e3), np.zeros(model.n_outputs),
                       np.zeros(model.Bd.shape[1]), DT_S, limit)
    assert np.all(np.abs(w) <= limit + 1e-12)
    assert np.any(np.abs(w) == 200.0)


def test_dynamic_attack_rejects_stable_target(model):
    with pytest.raises(ValueError, match="positive"):
        design_dynamic_attack(model, lambda_att=-0.1)
