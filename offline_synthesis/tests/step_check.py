"""The linearization checks of every case: a load step on the nonlinear plant against the same
step on the linear model (shared by ``test_grid.py`` and ``test_static_exciter_case.py``), and
a committed linear model against a fresh linearization (:func:`assert_same_system`)."""

from __future__ import annotations

import numpy as np

from offline_synthesis.linear import LinearModel, c2d_zoh


def simulate_linear(model: LinearModel, w_mw: np.ndarray, n_steps: int, dt_s: float) -> np.ndarray:
    """Frequency deviations (n_steps, p) Hz of the linear model for a constant attack input
    ``w_mw`` (q,) MW from zero state, zero-order hold over ``dt_s``."""
    Ad, Bw = c2d_zoh(model.A, model.Bd, dt_s)
    x = np.zeros(model.n_states)
    y = np.empty((n_steps, model.n_outputs))
    for k in range(n_steps):
        x = Ad @ x + Bw @ w_mw
        y[k] = model.C @ x
    return y


def step_against_linear(grid, model: LinearModel, w_mw: np.ndarray, seconds: float = 10.0,
                        dt_s: float = 0.01) -> tuple[np.ndarray, float]:
    """Apply the attack step ``w_mw`` (q,) MW to ``grid`` (a :class:`GridCase`, initialized
    here) for ``seconds``; returns the nonlinear deviations (n, g) Hz and their relative RMS
    error against :func:`simulate_linear`."""
    grid.init()
    f0 = grid.freq_hz().copy()
    grid.set_attack(w_mw)
    n = int(round(seconds / dt_s))
    y_nl = np.empty((n, model.n_outputs))
    for k in range(n):
        grid.advance((k + 1) * dt_s)
        y_nl[k] = grid.freq_hz() - f0
    y_lin = simulate_linear(model, w_mw, n, dt_s)
    return y_nl, float(np.sqrt(np.mean((y_nl - y_lin) ** 2)) / np.sqrt(np.mean(y_nl ** 2)))


def assert_same_system(committed: LinearModel, fresh: LinearModel, rtol: float = 1e-5) -> None:
    """``committed`` and ``fresh`` are the same system: the same channels, the same states but
    for the rotor angle the reference-mode removal dropped (the angles tie; older files picked
    one by rounding), and equal responses ``C (jw - A)^-1 [B Bd] + [D Dd]`` at a few
    frequencies (basis-free; element-wise equality fails on rounding across CPUs)."""
    assert committed.input_names == fresh.input_names
    assert committed.disturbance_names == fresh.disturbance_names
    assert committed.output_names == fresh.output_names
    assert committed.n_states == fresh.n_states
    differ = set(committed.state_names) ^ set(fresh.state_names)
    assert all(n.startswith("delta ") for n in differ) and len(differ) <= 2, sorted(differ)
    for f_hz in (0.0, 0.2, 0.7, 1.5):
        def response(m):
            s = 2j * np.pi * f_hz * np.eye(m.n_states) - m.A
            return m.C @ np.linalg.solve(s, np.hstack([m.B, m.Bd])) + np.hstack([m.D, m.Dd])
        np.testing.assert_allclose(response(committed), response(fresh), rtol=rtol, atol=1e-9,
                                   err_msg=f"{f_hz} Hz")
