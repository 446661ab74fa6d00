"""Frequency-feedback attack (paper attacks 3 and 4) on the linear 39-bus model."""

from importlib import resources

import numpy as np
import pytest

from attacker_node.core import AttackError, FrequencyFeedbackStrategy, make_strategy
from attacker_node.dynamic import (design_dynamic_attack, design_frequency_feedback_attack,
                                   estimator_attack_bound)
from offline_synthesis.errors import SynthesisError
from offline_synthesis.linear import LinearModel, c2d_zoh
from offline_synthesis.modes import electromechanical_modes

PERIOD_NS = 10_000_000
DT_S = 0.01
ATTACK4_LOADS_MW = [322.0, 500.0, 158.0, 1104.0]   # evshield.studies.ATTACK4_LOADS_MW


@pytest.fixture(scope="module")
def grid():
    return LinearModel.load(resources.files("offline_synthesis") / "case" / "ieee39_linear.npz")


def attacker_model(grid, buses):
    cols = [grid.input_names.index(f"P_EV{b}_MW") for b in buses]
    return LinearModel(A=grid.A, B=grid.B, Bd=grid.B[:, cols], C=grid.C, D=grid.D,
                       Dd=np.zeros((grid.n_outputs, len(buses))), state_names=grid.state_names,
                       input_names=grid.input_names,
                       disturbance_names=tuple(f"P_ATK{b}_MW" for b in buses),
                       output_names=grid.output_names)


@pytest.fixture(scope="module")
def attack3(grid):
    return design_frequency_feedback_attack(attacker_model(grid, (3, 4, 24, 29)), lambda_att=0.3)


def region_check(model, att):
    """Independent check: targets by frequency match to the open-loop modes, the rest stable."""
    ev = np.linalg.eigvals(model.A - model.Bd @ att.K @ model.C)
    Phi, Gam = c2d_zoh(model.A, model.Bd, DT_S)
    z = np.linalg.eigvals(Phi - Gam @ att.K @ model.C)
    up = ev[ev.imag > 0]
    tgt = [up[np.argmin(np.abs(up.imag - m.imag) + 10 * (up.real < 0))] for m in att.open_loop_modes]
    assert all(t.real > att.lambda_att for t in tgt)
    # exactly the targeted pairs are unstable, in both the continuous and the sampled loop
    assert np.sum(ev.real > 0) == 2 * len(tgt)
    assert np.sum(ev.real > att.lambda_att) == 2 * len(tgt)
    assert np.sum(np.abs(z) >= 1) == 2 * len(tgt)
    assert np.sum(np.abs(z) > np.exp(att.lambda_att * DT_S)) == 2 * len(tgt)


def test_attack3_reaches_the_region_continuous_and_sampled(grid, attack3):
    model = attacker_model(grid, (3, 4, 24, 29))
    region_check(model, attack3)
    # the three inter-area modes, frequencies kept
    np.testing.assert_allclose(np.sort(attack3.targeted.imag), np.sort(attack3.open_loop_modes.imag),
                               rtol=1e-4)
    # every inter-area mode of the model (4 on the 169-state model: mode 4, G32 G31 G34 against
    # G35 G36, counts as inter-area since the stabilizer inputs are no longer frozen; 3 before)
    inter_area = [m for m in electromechanical_modes(model) if m.kind == "inter-area"]
    assert len(attack3.targeted) == len(inter_area) >= 3
    np.testing.assert_array_equal(attack3.sensors, np.arange(10))
    np.testing.assert_allclose(attack3.closed_loop(model.A, model.Bd, model.C),
                               model.A - model.Bd @ attack3.K @ model.C)


def test_design_on_other_buses(grid):
    model = attacker_model(grid, (7, 15, 21, 27))      # EV buses not used by attacks 3 and 4
    region_check(model, design_frequency_feedback_attack(model, lambda_att=0.3))


def test_design_with_a_sensor_subset(grid):
    model = attacker_model(grid, (7, 15, 21, 27))
    att = design_frequency_feedback_attack(model, lambda_att=0.3,
                                           sensors=["G30", "G32", "G34", "G36", "G38", "G39"])
    region_check(model, att)
    unused = [grid.output_names.index(f"df_G{g}_Hz") for g in (31, 33, 35, 37)]
    assert np.all(att.K[:, unused] == 0.0)
    np.testing.assert_array_equal(att.sensors, [0, 2, 4, 6, 8, 9])


def test_untargeted_mode_pushed_unstable_is_caught(grid):
    # without G39's frequency the least-norm gain drives a slow real mode unstable
    with pytest.raises(SynthesisError, match="untargeted mode .* is not stable"):
        design_frequency_feedback_attack(attacker_model(grid, (3, 4, 24, 29)), lambda_att=0.3,
                                         sensors=[f"G{g}" for g in range(30, 39)])


@pytest.mark.parametrize("kw, match", [
    (dict(lambda_att=50.0), "stalled|not the region"),
    (dict(band_hz=(4.0, 5.0)), "no inter-area electromechanical mode"),
    (dict(modes="all"), "stalled|not the region"),
], ids=["absurd-lambda", "empty-band", "all-swing-modes-from-4-buses"])
def test_unreachable_region_raises(grid, kw, match):
    with pytest.raises(SynthesisError, match=match):
        design_frequency_feedback_attack(attacker_model(grid, (3, 4, 24, 29)),
                                         **{"lambda_att": 0.3, **kw})


def test_bad_arguments(grid):
    model = attacker_model(grid, (3, 4, 24, 29))
    with pytest.raises(ValueError, match="positive"):
        design_frequency_feedback_attack(model, lambda_att=-0.1)
    with pytest.raises(ValueError, match="sensor 'G99'"):
        design_frequency_feedback_attack(model, sensors=["G99"])
    with pytest.raises(ValueError, match="modes"):
        design_frequency_feedback_attack(model, modes="local")


def run_linear(grid, strategy, buses, n_frames):
    cols = [grid.input_names.index(f"P_EV{b}_MW") for b in buses]
    Ad, Bw = c2d_zoh(grid.A, grid.B[:, cols], DT_S)
    x = np.zeros(grid.n_states)
    W, Y = np.empty((n_frames, len(buses))), np.empty((n_frames, grid.n_outputs))
    for k in range(n_frames):
        Y[k] = grid.C @ x
        W[k] = strategy.answer(k, k * PERIOD_NS, PERIOD_NS, 60.0 + Y[k]).p_mw
        x = Ad @ x + Bw @ W[k]
    return W, Y


@pytest.mark.parametrize("buses, weights, lam", [
    ((3, 4, 24, 29), None, 0.3),
    ((3, 4, 18, 39), ATTACK4_LOADS_MW, 0.5),
], ids=["attack3", "attack4"])
def test_undefended_linear_run_grows_to_saturation(grid, buses, weights, lam):
    total = 800.0 if weights is None else 0.19 * sum(weights)
    a = make_strategy("dynamic", buses, model=grid, total_mw=total, start_s=5.0, weights=weights,
                      lambda_att=lam)
    assert isinstance(a, FrequencyFeedbackStrategy)
    W, Y = run_linear(grid, a, buses, 2000)            # 20 s
    assert np.all(W[:500] == 0.0)                      # nothing before the start
    np.testing.assert_allclose(W[500:510], np.tile(0.1 * a.limit_mw, (10, 1)))  # the kick
    assert np.all(np.abs(W) <= a.limit_mw + 1e-9)
    saturated = np.isclose(np.abs(W), a.limit_mw)
    assert saturated[510:].any()                       # reaches the per-bus limit ...
    early, late = np.abs(Y[520:620]).max(), np.abs(Y[1500:]).max()
    assert late > 3 * early                            # ... after growing
    assert np.any(np.sign(W[1500:, 0]) != np.sign(W[1500:, 1]))   # not in phase


def test_strategy_holds_on_bad_frames_and_stops(grid):
    a = FrequencyFeedbackStrategy((3, 4, 24, 29), grid, start_s=0.0, stop_s=0.5, kick_s=0.0)
    f = np.full(10, 60.0)
    f[0] = 60.01
    w1 = a.answer(0, 0, PERIOD_NS, f).p_mw
    np.testing.assert_allclose(w1, np.clip(-a.K @ (f - 60.0), -200.0, 200.0))
    assert np.any(w1 != 0.0)
    np.testing.assert_array_equal(a.answer(1, PERIOD_NS, PERIOD_NS, np.full(10, np.nan)).p_mw, w1)
    np.testing.assert_array_equal(a.answer(2, 2 * PERIOD_NS, PERIOD_NS, None).p_mw, w1)
    np.testing.assert_array_equal(a.answer(50, 50 * PERIOD_NS, PERIOD_NS, f).p_mw, 0.0)
    big = np.full(10, 60.0)
    big[0] = 70.0
    w = a.answer(3, 3 * PERIOD_NS, PERIOD_NS, big).p_mw
    np.testing.assert_allclose(np.abs(w), 200.0)       # saturated at 800 / 4


def test_strategy_configuration_errors(grid):
    with pytest.raises(AttackError, match="no load at bus"):
        FrequencyFeedbackStrategy((3, 5), grid)
    with pytest.raises(AttackError, match="design failed.*stalled|design failed.*region"):
        FrequencyFeedbackStrategy((3, 4, 24, 29), grid, lambda_att=50.0)
    with pytest.raises(AttackError, match="kick_fraction"):
        FrequencyFeedbackStrategy((3, 4, 24, 29), grid, kick_fraction=2.0)


def test_estimator_attack_oscillates_by_itself(grid):
    att = design_dynamic_attack(grid, lambda_att=0.2, n_modes=3)
    bound = estimator_attack_bound(att)
    assert bound > 0                                   # unstable without any grid
    m = att.modal
    assert bound == pytest.approx(np.linalg.eigvals(m.A + m.B @ att.K - att.L @ m.C).real.max())
