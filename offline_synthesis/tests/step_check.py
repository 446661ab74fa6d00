"""The linearization check of every case: a load step on the nonlinear plant against the same
step on the linear model (shared by ``test_grid.py`` and ``test_static_exciter_case.py``)."""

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
