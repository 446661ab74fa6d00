"""Hankel singular values and balanced truncation of a :class:`LinearModel`.

The paper (section 4.1, Table 1) reduces the grid model to 30 states by
Hankel (balanced) model reduction before the LMI synthesis; the reduced
model is used for design only, never for simulation.

Balancing is done on the joint input ``[u, w]`` so that the reduced model
keeps both the EV-input and the attack-input behaviour.  Because ``u`` is in
MW/Mvar and ``w`` in MW, both blocks share a unit and no input scaling is
applied.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.linalg
import slycot

from .errors import DimensionError, SynthesisError
from .linear import LinearModel, c2d_zoh


@dataclasses.dataclass(frozen=True)
class BalancedTruncation:
    """Result of :func:`balanced_truncation`.

    Attributes
    ----------
    reduced : LinearModel
        Reduced model, states ``z1 .. zr`` (balanced coordinates), the same
        channel names and units as the full model.
    T : (r, n) ndarray
        Projection, ``z = T x``.
    Ti : (n, r) ndarray
        Lift, ``x ~ Ti z``; ``T @ Ti = I_r``.
    hsv : (n,) ndarray
        Hankel singular values of the full model, descending.
    order : int
        Reduced order ``r``.
    error_bound : float
        Twice the sum of the discarded HSVs: an upper bound on the H-infinity
        norm of ``G_full - G_reduced`` from ``[u, w]`` to ``y`` (Hz per MW).
    """

    reduced: LinearModel
    T: np.ndarray
    Ti: np.ndarray
    hsv: np.ndarray
    order: int
    error_bound: float


@dataclasses.dataclass(frozen=True)
class StepError:
    """Result of :func:`step_response_error`.

    Attributes
    ----------
    relative_rms : (q,) ndarray
        For a unit step on each attack channel, RMS over time and outputs of
        ``y_full - y_reduced`` divided by the RMS of ``y_full`` (dimensionless).
    worst : float
        ``max(relative_rms)``.
    t_final_s : float
        Simulated horizon, seconds.
    dt_s : float
        Sample period of the exact (ZOH) simulation, seconds.
    """

    relative_rms: np.ndarray
    worst: float
    t_final_s: float
    dt_s: float


def _check_stable(A: np.ndarray, what: str) -> None:
    abscissa = np.max(np.linalg.eigvals(A).real) if A.size else -np.inf
    if not abscissa < 0:
        raise SynthesisError(f"{what}: A is not Hurwitz (spectral abscissa {abscissa:.3g} 1/s); "
                             "balanced truncation needs a stable model")


def _gramian_factor(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Cholesky factor ``R`` (n x n) with ``A P + P A^T + B B^T = 0``, ``P = R R^T``.

    Uses Hammarling's method (SLICOT SB03OD), which returns the factor without
    forming ``P``; this keeps the small Hankel singular values accurate.
    """
    n, m = B.shape
    if m > n:  # B B^T = R^T R with R from a QR of B^T: same Gramian, n columns
        B = scipy.linalg.qr(B.T, mode="r")[0][:n].T
        m = n
    Bp = np.zeros((n, n))
    Bp[:, :m] = B
    U, scale, _ = slycot.sb03od(n, m, A.copy(), np.zeros((n, n)), Bp, "C", trans="T")
    return np.triu(U) / scale


def hankel_singular_values(model: LinearModel) -> np.ndarray:
    """Hankel singular values of ``model`` from ``[u, w]`` to ``y``.

    Parameters
    ----------
    model : LinearModel
        Stable continuous-time model with ``n`` states.

    Returns
    -------
    hsv : (n,) ndarray
        Hankel singular values, descending, in Hz per MW.

    Raises
    ------
    SynthesisError
        If ``model.A`` is not Hurwitz.

    Notes
    -----
    ``hsv = sqrt(eig(P Q))`` with ``A P + P A^T + [B Bd][B Bd]^T = 0`` and
    ``A^T Q + Q A + C^T C = 0``, computed as the singular values of
    ``Lo^T Lc`` (square-root method).
    """
    _check_stable(model.A, "hankel_singular_values")
    Lc, Lo = _factors(model)
    return scipy.linalg.svd(Lo.T @ Lc, compute_uv=False)


def _factors(model: LinearModel) -> tuple[np.ndarray, np.ndarray]:
    Bj = np.hstack([model.B, model.Bd])
    Lc = _gramian_factor(model.A, Bj)
    Lo = _gramian_factor(model.A.T, model.C.T)
    return Lc, Lo


def energy_share(hsv, orders, squared: bool = False) -> np.ndarray:
    """Share of the Hankel singular values kept by truncation to each order.

    Parameters
    ----------
    hsv : (n,) array_like
        Hankel singular values (any order; sorted here, descending).
    orders : int or sequence of int
        Reduced orders ``r`` (``0 <= r <= n``).
    squared : bool, optional
        If False (default) return ``sum(hsv[:r]) / sum(hsv)``; if True return
        ``sum(hsv[:r]**2) / sum(hsv**2)``.

    Returns
    -------
    share : (len(orders),) ndarray
        Fractions in [0, 1] (multiply by 100 for the paper's Table 1 percent).

    Notes
    -----
    Table 1 of the paper calls this the "percentage of preserved system
    energy" without saying which sum; MATLAB's ``hsvd`` plot shows the plain
    HSVs, and the paper's 83.93 % at order 10 (slow convergence) is what the
    plain sum gives for a model with a long HSV tail, while the squared sum
    converges much faster.  Both are returned by the pipeline's report.
    """
    s = np.sort(np.asarray(hsv, dtype=float).ravel())[::-1]
    if s.size == 0 or np.any(s < 0):
        raise ValueError("hsv: expected a non-empty array of non-negative values")
    orders = np.atleast_1d(np.asarray(orders, dtype=int))
    if np.any(orders < 0) or np.any(orders > s.size):
        raise ValueError(f"orders: each must be in [0, {s.size}], got {orders.tolist()}")
    w = s**2 if squared else s
    c = np.concatenate([[0.0], np.cumsum(w)])
    return c[orders] / c[-1]


def balanced_truncation(model: LinearModel, order: int = 30) -> BalancedTruncation:
    """Balanced truncation (square-root method) of ``model`` to ``order`` states.

    Parameters
    ----------
    model : LinearModel
        Stable full-order model, ``n`` states.
    order : int, optional
        Reduced order ``r``, ``1 <= r <= n`` (default 30, as in the paper).

    Returns
    -------
    BalancedTruncation
        Reduced model with states ``z1..zr``, projection ``T`` (r x n) and
        lift ``Ti`` (n x r).

    Raises
    ------
    ValueError
        If ``order`` is out of range.
    SynthesisError
        If ``A`` is not Hurwitz or the HSV at the cut is zero (the order
        exceeds the minimal order).

    Notes
    -----
    With ``P = Lc Lc^T``, ``Q = Lo Lo^T`` and ``Lo^T Lc = U S V^T``:
    ``T = S_r^{-1/2} U_r^T Lo^T``, ``Ti = Lc V_r S_r^{-1/2}``,
    ``Ar = T A Ti``, ``Br = T B``, ``Bdr = T Bd``, ``Cr = C Ti``; the reduced
    Gramians are both ``diag(S_r)``.  ``D`` and ``Dd`` are kept (truncation,
    not singular-perturbation, so the DC gain is not matched exactly).
    """
    n = model.n_states
    if not (isinstance(order, (int, np.integer)) and 1 <= order <= n):
        raise ValueError(f"order: expected an integer in [1, {n}], got {order!r}")
    _check_stable(model.A, "balanced_truncation")
    Lc, Lo = _factors(model)
    U, s, Vt = scipy.linalg.svd(Lo.T @ Lc)
    if not s[order - 1] > s[0] * 1e-13:
        raise SynthesisError(f"balanced_truncation: HSV {order} is {s[order - 1]:.3g}, "
                             f"relative {s[order - 1] / s[0]:.3g}; order {order} exceeds the "
                             "numerically minimal order")
    sr = s[:order] ** -0.5
    T = sr[:, None] * (U[:, :order].T @ Lo.T)
    Ti = (Lc @ Vt[:order].T) * sr[None, :]
    reduced = LinearModel(
        A=T @ model.A @ Ti, B=T @ model.B, Bd=T @ model.Bd, C=model.C @ Ti,
        D=model.D, Dd=model.Dd,
        state_names=tuple(f"z{i + 1}" for i in range(order)),
        input_names=model.input_names, disturbance_names=model.disturbance_names,
        output_names=model.output_names)
    return BalancedTruncation(reduced=reduced, T=T, Ti=Ti, hsv=s, order=order,
                              error_bound=float(2.0 * s[order:].sum()))


def _step_outputs(model: LinearModel, n_steps: int, dt_s: float) -> np.ndarray:
    """Outputs (n_steps+1, p, q) to a unit step on each attack channel."""
    Ad, Bdd = c2d_zoh(model.A, model.Bd, dt_s)
    x = np.zeros((model.n_states, model.Bd.shape[1]))
    y = np.empty((n_steps + 1, model.n_outputs, model.Bd.shape[1]))
    for k in range(n_steps + 1):
        y[k] = model.C @ x + model.Dd
        x = Ad @ x + Bdd
    return y


def step_response_error(full: LinearModel, reduced: LinearModel, t_final_s: float = 20.0,
                        dt_s: float = 0.01) -> StepError:
    """Relative RMS error of the outputs to a unit step on each attack channel.

    Parameters
    ----------
    full, reduced : LinearModel
        Models with the same inputs and outputs (any state dimensions).
    t_final_s : float, optional
        Horizon, seconds (default 20).
    dt_s : float, optional
        Sample period of the exact zero-order-hold simulation, seconds
        (default 0.01; a step is piecewise constant so this is exact at the
        samples).

    Returns
    -------
    StepError
    """
    if (full.n_outputs, full.Bd.shape[1]) != (reduced.n_outputs, reduced.Bd.shape[1]):
        raise DimensionError(
            f"reduced: expected {full.n_outputs} outputs and {full.Bd.shape[1]} attack inputs, "
            f"found {reduced.n_outputs} and {reduced.Bd.shape[1]}")
    if not (t_final_s > 0 and dt_s > 0 and t_final_s >= dt_s):
        raise ValueError(f"t_final_s and dt_s must be positive with t_final_s >= dt_s, "
                         f"got {t_final_s}, {dt_s}")
    n_steps = int(round(t_final_s / dt_s))
    yf = _step_outputs(full, n_steps, dt_s)
    yr = _step_outputs(reduced, n_steps, dt_s)
    num = np.sqrt(np.mean((yf - yr) ** 2, axis=(0, 1)))
    den = np.sqrt(np.mean(yf**2, axis=(0, 1)))
    rel = num / np.where(den > 0, den, np.inf)
    return StepError(relative_rms=rel, worst=float(rel.max()), t_final_s=float(t_final_s),
                     dt_s=float(dt_s))
