"""``input_timing: average`` (one plant step per frame, inputs time-averaged over it) against
``exact`` (the integration split at every effect time), on the committed 39-bus linear model."""

from pathlib import Path

import numpy as np
import pytest

from evshield_base import contract as ct
from grid_sim_node.core import GridSimConfig, GridSimCore, GridSimError, LinearPlant
from offline_synthesis.linear import LinearModel, c2d_zoh

MODEL = Path(__file__).resolve().parents[2] / "offline_synthesis" / "offline_synthesis" / "case" / "ieee39_linear.npz"
MS = 1_000_000


@pytest.fixture(scope="module")
def model():
    if not MODEL.exists():
        pytest.skip(f"waits for the committed linear model {MODEL}")
    return LinearModel.load(MODEL)


def run(model, timing: str, seed: int = 3, n_frames: int = 1500):
    """Attack step of 800 MW at 1 s plus EV set-points that change every frame, each channel
    taking effect 0-10 ms after its frame (Gaussian, as the CMS draws them); returns
    (frequency deviations (n_frames, g), plant steps)."""
    cfg = GridSimConfig(end_time_s=n_frames * 0.01, input_timing=timing)
    core = GridSimCore(LinearPlant(model, cfg.quantum_ns, cfg.frame_period_ns), cfg)
    rng = np.random.default_rng(seed)
    m, q = model.n_inputs, model.Bd.shape[1]
    out = np.empty((n_frames, model.n_outputs))
    for k in range(n_frames):
        _, _, f, _ = core.frame()
        out[k] = f - ct.NOMINAL_FREQ_HZ
        u = 3e3 * out[k].mean() * (np.arange(m) % 2 == 0) / (m / 2)    # a 3 GW/Hz droop (+ = load)
        delay = np.clip(rng.normal(5, 2.5, m), 0, 10) * MS
        core.offer_ev(ct.PlantInput(core.seq, core.t_ns, (core.t_ns + delay).astype(np.int64), u))
        w = np.full(q, 200.0 if k >= 100 else 0.0)
        core.offer_attack(ct.PlantInput(core.seq, core.t_ns, np.full(q, core.t_ns, np.int64), w))
        core.step()
    return out, core.counters.steps


def test_average_takes_one_step_per_frame_and_stays_within_its_bound(model):
    exact, steps_exact = run(model, "exact")
    avg, steps_avg = run(model, "average")
    assert steps_avg == len(avg) < steps_exact          # the point: no break per effect time
    diff = np.abs(exact - avg).max()
    peak = np.abs(exact).max()
    assert peak > 0.01                                  # the attack and the droop did act
    assert diff <= 1e-3 * peak, f"average differs by {diff:.3g} Hz of a {peak:.3g} Hz peak"


def test_one_frame_error_is_below_the_documented_bound(model):
    """From rest, one channel switching at tau inside the frame: the state after the frame
    differs by at most |A B du| T^2 / 8 (plus higher-order terms) from the exact one."""
    T = 0.01
    j, du = 4, 100.0                                    # P of the third EV bus, 100 MW
    b = model.B[:, j] * du
    bound = np.linalg.norm(model.A @ b) * T**2 / 8
    for tau_ms in (1, 3, 5, 7, 9):
        tau = tau_ms / 1000
        P1, G1 = c2d_zoh(model.A, b[:, None], T - tau)
        P0, _ = c2d_zoh(model.A, b[:, None], tau)
        exact = G1[:, 0]                                # 0 until tau, du after
        _, Ga = c2d_zoh(model.A, b[:, None], T)
        avg = Ga[:, 0] * (T - tau) / T                  # the time average over the frame
        err = np.linalg.norm(exact - avg)
        assert err <= 1.05 * bound, (tau_ms, err, bound)


def test_unknown_input_timing_is_refused():
    with pytest.raises(GridSimError, match="input_timing must be one of exact, average"):
        GridSimConfig(input_timing="fast")


def test_inputs_due_at_the_frame_time_are_in_force_after_an_averaged_frame(model):
    """After an averaged frame the plant holds the values in force at its end, not the average."""
    cfg = GridSimConfig(end_time_s=0.05, input_timing="average")
    core = GridSimCore(LinearPlant(model, cfg.quantum_ns, cfg.frame_period_ns), cfg)
    m, q = model.n_inputs, model.Bd.shape[1]
    u = np.full(m, 10.0)
    core.offer_ev(ct.PlantInput(0, 0, np.full(m, 4 * MS, np.int64), u))
    core.offer_attack(ct.PlantInput(0, 0, np.zeros(q, np.int64), np.zeros(q)))
    core.step()
    np.testing.assert_array_equal(core.plant._v[:m], u)
