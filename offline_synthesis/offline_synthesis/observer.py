"""Riccati (LQR-dual) state observer, continuous and on PMU frames.

Paper section 3.2, equations (3)-(5).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.linalg

from .errors import SynthesisError
from .linear import as_matrix, c2d_zoh


def lqr_observer(A, C, Q=None, R=None) -> np.ndarray:
    """Observer gain ``L`` from the algebraic Riccati equation (paper eq. 4-5).

    Parameters
    ----------
    A : (n, n) array_like
        State matrix, 1/s.
    C : (p, n) array_like
        Output matrix, Hz per state unit.
    Q : (n, n) array_like, optional
        State weight (process-noise intensity), symmetric positive
        semi-definite.  Default ``I_n``.
    R : (p, p) array_like, optional
        Output weight (measurement-noise intensity, Hz^2 s), symmetric positive
        definite.  Default ``I_p``.

    Returns
    -------
    L : (n, p) ndarray
        Gain of ``x_hat' = A x_hat + B u + L (y - C x_hat)``, per Hz per s,
        with ``A - L C`` Hurwitz.

    Raises
    ------
    SynthesisError
        If the Riccati equation has no stabilizing solution ((A, C) not
        detectable) or ``A - L C`` is not Hurwitz.

    Notes
    -----
    The paper (eq. 4) solves ``0 = S A_o + A_o^T S - S B_o R^-1 B_o^T S + Q``
    with ``A_o = A_cl^T``, ``B_o = C_cl^T`` and takes ``L = -R^-1 B_o^T S``
    (a p x n "control" gain of the dual system).  Two conventions differ here:

    * Design model.  With ``u = K x_hat`` and the known ``u`` fed to the
      observer, the estimation error ``e = x - x_hat`` obeys
      ``e' = (A - L C) e`` whatever ``K`` is (separation principle); the
      paper's ``A_cl - L C_cl`` would only apply if ``u`` were not fed in.
      So ``L`` is designed on ``(A, C)``: ``A_o = A^T``, ``B_o = C^T``.
    * Sign and shape.  The paper's gain is ``-R^-1 C S`` (p x n), used as
      ``A_o + B_o L_paper``.  This function returns its negative transpose,
      ``L = S C^T R^-1`` (n x p), for the injection ``+ L (y - C x_hat)``.

    ``Q = I``, ``R = I`` weigh the (balanced, hence comparably scaled)
    states and the Hz outputs equally; raise ``Q`` (or lower ``R``) for a
    faster observer.

    Examples
    --------
    >>> L = lqr_observer([[-1.0, 1.0], [0.0, -2.0]], [[1.0, 0.0]])
    >>> L.shape
    (2, 1)
    """
    A = as_matrix("A", A, (None, None))
    n = A.shape[0]
    as_matrix("A", A, (n, n))
    C = as_matrix("C", C, (None, n))
    p = C.shape[0]
    Q = np.eye(n) if Q is None else as_matrix("Q", Q, (n, n))
    R = np.eye(p) if R is None else as_matrix("R", R, (p, p))
    if not np.allclose(Q, Q.T) or np.min(np.linalg.eigvalsh((Q + Q.T) / 2)) < -1e-12 * max(
            1.0, np.abs(Q).max()):
        raise ValueError("Q: expected a symmetric positive semi-definite matrix")
    if not np.allclose(R, R.T) or np.min(np.linalg.eigvalsh((R + R.T) / 2)) <= 0:
        raise ValueError("R: expected a symmetric positive definite matrix")
    try:
        S = scipy.linalg.solve_continuous_are(A.T, C.T, Q, R)  # eq. (4), A_o = A^T, B_o = C^T
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise SynthesisError(f"lqr_observer: Riccati equation (4) has no stabilizing "
                             f"solution: {exc}") from exc
    L = S @ C.T @ np.linalg.inv(R)  # eq. (5), as -L_paper^T
    abscissa = float(np.max(np.linalg.eigvals(A - L @ C).real))
    if not abscissa < 0:
        raise SynthesisError(f"lqr_observer: A - L C is not Hurwitz (spectral abscissa "
                             f"{abscissa:.3g} 1/s)")
    return L


@dataclasses.dataclass(frozen=True)
class DiscreteObserver:
    """Observer run once per PMU frame.

    ``x_hat[k+1] = Ad x_hat[k] + Bd u[k] + Ld (y[k] - C x_hat[k])``

    Attributes
    ----------
    Ad : (n, n) ndarray      ``expm(A dt)``
    Bd : (n, m) ndarray      zero-order-hold input matrix, per MW
    Ld : (n, p) ndarray      injection gain, per Hz
    C : (p, n) ndarray       output matrix, Hz per state unit
    dt_s : float             frame period, seconds
    """

    Ad: np.ndarray
    Bd: np.ndarray
    Ld: np.ndarray
    C: np.ndarray
    dt_s: float

    @property
    def error_matrix(self) -> np.ndarray:
        """``Ad - Ld C``: the estimation-error transition matrix, (n, n)."""
        return self.Ad - self.Ld @ self.C

    def step(self, x_hat, u, y) -> np.ndarray:
        """One frame: return ``x_hat[k+1]`` from ``x_hat[k]`` (n,), ``u[k]`` (m,), ``y[k]`` (p,)."""
        return self.Ad @ x_hat + self.Bd @ u + self.Ld @ (y - self.C @ x_hat)


def discrete_observer(A, B, C, L, dt_s: float = 0.01) -> DiscreteObserver:
    """Sample the continuous observer for PMU frames of period ``dt_s``.

    Parameters
    ----------
    A : (n, n) array_like
        State matrix, 1/s.
    B : (n, m) array_like
        Input matrix (EV set-points, per MW / Mvar).
    C : (p, n) array_like
        Output matrix, Hz per state unit.
    L : (n, p) array_like
        Continuous observer gain from :func:`lqr_observer`.
    dt_s : float, optional
        Frame period, seconds (default 0.01: 100 frames/s PMU stream).

    Returns
    -------
    DiscreteObserver

    Raises
    ------
    SynthesisError
        If ``Ad - Ld C`` is not Schur (spectral radius >= 1).

    Notes
    -----
    ``Ad = expm(A dt)`` and ``Bd`` are the exact ZOH of the plant, so the
    estimation error of a ZOH-driven plant obeys ``e[k+1] = (Ad - Ld C) e[k]``
    exactly.  ``Ld = int_0^dt expm((A - L C) s) ds L`` is the ZOH of the
    continuous injection, which makes ``Ad - Ld C = expm((A - L C) dt) +
    O(dt^2)``: its eigenvalues approach ``exp(eig(A - L C) dt)`` as the frame
    period shrinks relative to the observer time constants.
    """
    A = as_matrix("A", A, (None, None))
    n = A.shape[0]
    as_matrix("A", A, (n, n))
    B = as_matrix("B", B, (n, None))
    C = as_matrix("C", C, (None, n))
    L = as_matrix("L", L, (n, C.shape[0]))
    if not dt_s > 0:
        raise ValueError(f"dt_s must be positive, got {dt_s}")
    Ad, Bd = c2d_zoh(A, B, dt_s)
    _, Ld = c2d_zoh(A - L @ C, L, dt_s)
    obs = DiscreteObserver(Ad=Ad, Bd=Bd, Ld=Ld, C=C, dt_s=float(dt_s))
    radius = float(np.max(np.abs(np.linalg.eigvals(obs.error_matrix))))
    if not radius < 1:
        raise SynthesisError(f"discrete_observer: Ad - Ld C is not Schur (spectral radius "
                             f"{radius:.6f}) at frame period {dt_s} s; use a slower observer "
                             "or a shorter frame")
    return obs


def augment_disturbance(A, B, C, E):
    """Observer model with constant disturbances ``d`` entering along ``E``.

    Parameters
    ----------
    A : (n, n) array_like
        State matrix, 1/s.
    B : (n, m) array_like
        Input matrix (EV set-points, per MW / Mvar).
    C : (p, n) array_like
        Output matrix, Hz per state unit.
    E : (n, k) array_like
        Direction of each disturbance in ``x' = A x + B u + E d``, per MW of ``d``.

    Returns
    -------
    A_o : (n + k, n + k) ndarray
        ``[[A, E], [0, 0]]``: ``d`` is constant (``d' = 0``).
    B_o : (n + k, m) ndarray
        ``[B; 0]``.
    C_o : (p, n + k) ndarray
        ``[C, 0]``: ``d`` is not measured.

    Raises
    ------
    DimensionError
        If a matrix has the wrong shape.

    Notes
    -----
    An observer on ``(A_o, C_o)`` estimates ``d`` from the frequency response it causes,
    so a sustained load imbalance no longer biases ``x_hat`` (the plain observer, a model
    without ``d``, explains it by a wrong ``x_hat``).  ``(A_o, C_o)`` is detectable when
    ``(A, C)`` is and ``[[A, E], [C, 0]]`` has full column rank (no transmission zero of
    ``(A, E, C)`` at s = 0).

    Examples
    --------
    >>> A_o, B_o, C_o = augment_disturbance([[-1.0]], [[1.0]], [[1.0]], [[1.0]])
    >>> A_o.tolist(), B_o.tolist(), C_o.tolist()
    ([[-1.0, 1.0], [0.0, 0.0]], [[1.0], [0.0]], [[1.0, 0.0]])
    """
    A = as_matrix("A", A, (None, None))
    n = A.shape[0]
    as_matrix("A", A, (n, n))
    B = as_matrix("B", B, (n, None))
    C = as_matrix("C", C, (None, n))
    E = as_matrix("E", E, (n, None))
    k, m, p = E.shape[1], B.shape[1], C.shape[0]
    A_o = np.block([[A, E], [np.zeros((k, n + k))]])
    B_o = np.vstack([B, np.zeros((k, m))])
    C_o = np.hstack([C, np.zeros((p, k))])
    return A_o, B_o, C_o


def disturbance_model(model, E):
    """:func:`augment_disturbance` of a :class:`linear.LinearModel`, as a LinearModel.

    The attack input gets ``k`` zero rows, the new states are named ``d0 ...``; channel
    names are kept.  ``E`` : (n, k) array_like, per MW of ``d``.
    """
    from .linear import LinearModel
    A_o, B_o, C_o = augment_disturbance(model.A, model.B, model.C, E)
    k = A_o.shape[0] - model.n_states
    return LinearModel(A=A_o, B=B_o, Bd=np.vstack([model.Bd, np.zeros((k, model.Bd.shape[1]))]),
                       C=C_o, D=model.D, Dd=model.Dd,
                       state_names=tuple(model.state_names) + tuple(f"d{i}" for i in range(k)),
                       input_names=model.input_names, disturbance_names=model.disturbance_names,
                       output_names=model.output_names)
