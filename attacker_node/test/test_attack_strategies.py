"""Switching and estimator attack strategies in closed loop with the linear 39-bus model."""

from importlib import resources

import numpy as np
import pytest

from attacker_node.core import (AttackError, DynamicAttackStrategy, SwitchingAttack,
                                make_strategy)
from offline_synthesis.linear import LinearModel, c2d_zoh

PERIOD_NS = 10_000_000
DT_S = 0.01


@pytest.fixture(scope="module")
def model():
    return LinearModel.load(resources.files("offline_synthesis") / "case" / "ieee39_linear.npz")


def run_closed_loop(model, strategy, n_frames, buses):
    """Frame-by-frame: frame k -> attack answer -> ZOH over [t_k, t_k+1). Returns (w, df)."""
    cols = [model.input_names.index(f"P_EV{b}_MW") for b in buses]
    Ad, Bw = c2d_zoh(model.A, model.B[:, cols], DT_S)
    x = np.zeros(model.n_states)
    W, Y = np.empty((n_frames, len(buses))), np.empty((n_frames, model.n_outputs))
    for k in range(n_frames):
        Y[k] = model.C @ x
        W[k] = strategy.answer(k, k * PERIOD_NS, PERIOD_NS, 60.0 + Y[k]).p_mw
        x = Ad @ x + Bw @ W[k]
    return W, Y


def test_switching_with_given_frequency_is_a_square_wave():
    a = SwitchingAttack((3, 4, 24, 29), total_mw=800.0, start_s=1.0, freq_hz=0.5)
    w = np.array([a.answer(k, k * PERIOD_NS, PERIOD_NS, None).p_mw for k in range(800)])
    assert np.all(w[:100] == 0.0)
    assert set(np.unique(w[100:].sum(axis=1))) == {0.0, 800.0}
    on = w[100:, 0] > 0
    edges = np.flatnonzero(np.diff(on.astype(int)) == 1)
    assert np.diff(edges).tolist() == [200, 200]  # one switching period = 2 s


def test_reconnaissance_finds_the_resonance_in_closed_loop(model):
    buses = (3, 4, 24, 29)
    a = SwitchingAttack(buses, total_mw=800.0, start_s=61.0, recon_s=60.0)
    W, Y = run_closed_loop(model, a, 6150, buses)
    assert a.freq_hz is not None
    # the recon load stays small; the attack starts at 61 s at the identified frequency
    assert np.abs(W[:6000].sum(axis=1)).max() <= 40.0 + 1e-9
    assert W[6100:].sum(axis=1).max() == pytest.approx(800.0)
    f = np.linspace(0.4, 3.0, 261)
    b = model.B[:, [model.input_names.index(f"P_EV{x}_MW") for x in buses]] @ np.full(4, 0.25)
    g = [np.linalg.norm(model.C @ np.linalg.solve(2j * np.pi * fi * np.eye(model.n_states) - model.A, b))
         for fi in f]
    assert a.freq_hz == pytest.approx(f[int(np.argmax(g))], rel=0.10)


@pytest.mark.parametrize("buses, weights, lam", [
    ((3, 4, 24, 29), None, 0.2),
    ((3, 4, 18, 39), [322.0, 500.0, 158.0, 1104.0], 0.5),
], ids=["attack3", "attack4"])
def test_estimator_attack_grows_until_saturation(model, buses, weights, lam):
    total = 800.0 if weights is None else 0.19 * sum(weights)
    a = make_strategy("dynamic_estimator", buses, model=model, total_mw=total, start_s=1.0,
                      weights=weights, lambda_att=lam)
    assert isinstance(a, DynamicAttackStrategy)
    W, Y = run_closed_loop(model, a, 3000, buses)
    limit = a.limit_mw
    assert np.all(np.abs(W) <= limit + 1e-9)
    assert np.all(W[:100] == 0.0)
    # the first second of the attack, before it saturates (attack 4 on the 169-state model
    # saturates 2.1 s after its start), against the last 5 s
    saturated = np.isclose(np.abs(W), limit).any(axis=1)
    assert np.argmax(saturated) > 200
    early = np.abs(Y[100:200]).max()
    late = np.abs(Y[2500:]).max()
    assert late > 3 * early          # growing oscillation ...
    assert np.any(np.isclose(np.abs(W[2500:]), limit))  # ... bounded by the saturation
    # the loads need not oscillate in phase
    assert np.any(np.sign(W[2500:, 0]) != np.sign(W[2500:, 1]))


def test_bad_attack_configuration(model):
    with pytest.raises(AttackError, match="must end"):
        SwitchingAttack((3, 4), start_s=5.0, recon_s=60.0)
    with pytest.raises(AttackError, match="no load at bus"):
        DynamicAttackStrategy((3, 5), model)
    with pytest.raises(AttackError, match="total_mw"):
        make_strategy("switching", (3, 4), total_mw=-1.0, freq_hz=1.0)
