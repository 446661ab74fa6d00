"""Least-norm static output-feedback eigenvalue shifting.

Given ``x' = A x + Bw w``, ``z = Cy x`` and the static feedback ``w = -G z``,
move selected eigenvalues of the closed loop ``A - Bw G Cy`` to prescribed
real parts with a small gain, by Newton iterations on first-order eigenvalue
sensitivities.  Used for the frequency-feedback load-altering attack
(``attacker_node.dynamic``) and for attack-gain margins: the least-norm gain
that puts one grid mode on the imaginary axis measures how close an attacker
is to destabilizing the grid.  Pure numpy/scipy.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np
import scipy.linalg
import scipy.optimize

from .linear import as_matrix

#: Accept a step while the actual eigenvalue move is within this fraction of the predicted one.
_TRUST = 0.3
#: Rejected steps tried before giving up.
_MAX_REJECTS = 12

__all__ = ["ShiftResult", "DestabilizingGain", "shift_eigenvalues",
           "least_norm_destabilizing_gain"]


@dataclasses.dataclass(frozen=True)
class ShiftResult:
    """Result of :func:`shift_eigenvalues`.

    Attributes
    ----------
    G : (q, p) ndarray
        Feedback gain; the closed loop is ``A - Bw @ G @ Cy``.  Units: those
        of ``w`` per unit of ``z``.
    eigenvalues : (n,) complex ndarray
        Eigenvalues of the closed loop, 1/s.
    iterations : int
        Newton iterations done.
    converged : bool
        Whether every targeted eigenvalue reached its real part within ``tol``.
    targets : (k,) intp ndarray
        Indices into ``eigenvalues`` of the targeted eigenvalues (upper half plane).
    """

    G: np.ndarray
    eigenvalues: np.ndarray
    iterations: int
    converged: bool
    targets: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, dtype=np.intp))


@dataclasses.dataclass(frozen=True)
class DestabilizingGain:
    """Result of :func:`least_norm_destabilizing_gain`.

    Attributes
    ----------
    G : (q, p) ndarray
        The smallest-norm gain found that puts one mode at ``Re(s) = boundary``.
    norm : float
        ``||G||_F``.
    mode : complex
        The open-loop eigenvalue (of ``A - Bw G0 Cy``) that was moved, 1/s.
    eigenvalue : complex
        Where it went, 1/s.
    result : ShiftResult
        The shift that produced ``G``.
    candidates : tuple of (complex, float or None)
        Every candidate mode with the norm of its gain (None: did not converge).
    """

    G: np.ndarray
    norm: float
    mode: complex
    eigenvalue: complex
    result: ShiftResult
    candidates: tuple


def _check(A, Bw, Cy, G0):
    A = as_matrix("A", A, (None, None))
    n = A.shape[0]
    A = as_matrix("A", A, (n, n))
    Bw = as_matrix("Bw", Bw, (n, None))
    Cy = as_matrix("Cy", Cy, (None, n))
    q, p = Bw.shape[1], Cy.shape[0]
    G = np.zeros((q, p)) if G0 is None else as_matrix("G0", G0, (q, p)).copy()
    return A, Bw, Cy, G


def _eig(M):
    """Eigenvalues and right/left eigenvectors: ``M v = lam v``, ``w^H M = lam w^H``."""
    lam, wl, vr = scipy.linalg.eig(M, left=True, right=True)
    return lam, vr, wl


def _match(prev: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """Indices into ``lam`` (upper half plane) nearest to ``prev``, one each."""
    cand = np.flatnonzero(lam.imag >= 0)
    cost = np.abs(prev[:, None] - lam[cand][None, :])
    rows, cols = scipy.optimize.linear_sum_assignment(cost)
    out = np.empty(prev.size, dtype=np.intp)
    out[rows] = cand[cols]
    return out


def shift_eigenvalues(A, Bw, Cy, select: Callable[[np.ndarray], np.ndarray], target_real, *,
                      G0=None, keep_imag: bool = True, max_iter: int = 60, tol: float = 1e-6,
                      step_limit: float | None = None) -> ShiftResult:
    """Least-norm static output feedback moving selected eigenvalues to given real parts.

    Parameters
    ----------
    A : (n, n) array_like
        State matrix, 1/s.
    Bw : (n, q) array_like
        Input matrix of the feedback channel.
    Cy : (p, n) array_like
        Measurement matrix of the feedback channel.
    select : callable
        ``select(eigenvalues) -> index array`` on the eigenvalues of
        ``A - Bw G0 Cy``; picks the targeted eigenvalues (for a complex pair,
        the member with ``Im > 0``; members with ``Im < 0`` are refused).
        After each step the targets are tracked by nearest match to the
        previous ones.
    target_real : float or (k,) array_like
        Desired real parts of the ``k`` selected eigenvalues, 1/s.
    G0 : (q, p) array_like, optional
        Starting gain (default zero).
    keep_imag : bool
        Also hold the imaginary parts at their starting values (one more
        linear equation per target); otherwise they are free.
    max_iter : int
        Maximum number of Newton steps.
    tol : float
        Convergence: ``max |Re(lambda_i) - target_i| < tol``, 1/s.
    step_limit : float, optional
        Largest ``||dG||_F`` of one step (a trust region for large moves).

    Returns
    -------
    ShiftResult
        ``converged`` is False when ``max_iter`` steps did not reach ``tol``
        (the caller decides what that means); the best gain found is returned.

    Raises
    ------
    DimensionError
        If the matrices' shapes disagree (a ``ValueError``).
    ValueError
        If ``select`` picks nothing, an index twice, or a lower-half-plane
        eigenvalue, or ``target_real`` does not match.

    Notes
    -----
    With right and left eigenvectors ``A_cl v_i = lambda_i v_i``,
    ``w_i^H A_cl = lambda_i w_i^H``, a gain change ``dG`` moves a simple
    eigenvalue by

        d lambda_i = -(w_i^H Bw dG Cy v_i) / (w_i^H v_i),

    which is linear in the real ``dG``: ``d lambda_i = <S_i, dG>`` with
    ``S_i = -conj(Bw^T w_i) (Cy v_i)^T / (w_i^H v_i)``.  Each step stacks
    ``Re <S_i, dG> = t_i - Re lambda_i`` (and ``Im <S_i, dG> = Im lambda_i^0 -
    Im lambda_i`` if ``keep_imag``) and takes the minimum-Frobenius-norm
    solution (``lstsq``).  A step is halved while the eigenvalues it produces
    differ from the first-order prediction by more than 30 % of the
    predicted move (a trust region, which also keeps the tracking of the
    targets unambiguous).  Real ``G`` keeps conjugate pairs together, so one
    equation set per pair suffices.

    Examples
    --------
    >>> import numpy as np
    >>> A = np.array([[-0.5, -3.0], [3.0, -0.5]])
    >>> r = shift_eigenvalues(A, np.eye(2), np.eye(2), lambda lam: np.flatnonzero(lam.imag > 0), 0.2)
    >>> bool(r.converged), round(float(r.eigenvalues.real.max()), 6)
    (True, 0.2)
    """
    A, Bw, Cy, G = _check(A, Bw, Cy, G0)
    if max_iter < 0 or not tol > 0:
        raise ValueError(f"max_iter must be >= 0 and tol > 0, got {max_iter}, {tol}")
    if step_limit is not None and not step_limit > 0:
        raise ValueError(f"step_limit must be positive, got {step_limit}")
    lam, V, W = _eig(A - Bw @ G @ Cy)
    idx = np.asarray(select(lam), dtype=np.intp).ravel()
    if idx.size == 0:
        raise ValueError("select picked no eigenvalue")
    if np.unique(idx).size != idx.size or np.any(lam[idx].imag < 0):
        raise ValueError("select must pick distinct eigenvalues with Im >= 0 (one per pair)")
    target = np.broadcast_to(np.asarray(target_real, dtype=float), idx.shape)
    if not np.all(np.isfinite(target)):
        raise ValueError("target_real must be finite")
    imag0 = lam[idx].imag.copy()
    q, p = G.shape

    def error(lam, idx):
        e = lam[idx].real - target
        if keep_imag:
            return np.concatenate([e, lam[idx].imag - imag0])
        return e

    def score(e):
        return np.abs(e).max()

    it = 0
    e = error(lam, idx)
    converged = np.abs(lam[idx].real - target).max() < tol
    mu = 0.0                          # Levenberg-Marquardt damping, relative to ||M||^2
    while not converged and it < max_iter:
        it += 1
        S = np.array([(-np.outer(Bw.T @ W[:, i].conj(), Cy @ V[:, i])
                       / (W[:, i].conj() @ V[:, i])).ravel() for i in idx])
        M = np.vstack([S.real, S.imag]) if keep_imag else S.real
        MMt = M @ M.T
        scale = np.trace(MMt) / MMt.shape[0]
        for _ in range(_MAX_REJECTS):
            if mu == 0.0:
                dG = np.linalg.lstsq(M, -e, rcond=None)[0]
            else:
                dG = -M.T @ np.linalg.solve(MMt + mu * scale * np.eye(MMt.shape[0]), e)
            if step_limit is not None:
                nrm = np.linalg.norm(dG)
                if nrm > step_limit:
                    dG *= step_limit / nrm
            G_try = G + dG.reshape(q, p)
            lam_t, V_t, W_t = _eig(A - Bw @ G_try @ Cy)
            idx_t = _match(lam[idx], lam_t)
            predicted = S @ dG
            actual = lam_t[idx_t] - lam[idx]
            # trust region: accept while the first-order model predicts the move
            if np.abs(actual - predicted).max() <= _TRUST * np.abs(predicted).max() + 0.1 * tol:
                mu = mu / 4 if mu > 1e-8 else 0.0
                break
            mu = max(4 * mu, 1e-4)
        else:
            break                     # the first-order model fails even for tiny steps
        G, lam, V, W, idx = G_try, lam_t, V_t, W_t, idx_t
        e = error(lam, idx)
        converged = np.abs(lam[idx].real - target).max() < tol
    return ShiftResult(G=G, eigenvalues=lam, iterations=it, converged=bool(converged),
                       targets=idx)


def least_norm_destabilizing_gain(A, Bw, Cy, candidates: int = 6, boundary: float = 0.0, *,
                                  G0=None, max_iter: int = 60, tol: float = 1e-6,
                                  step_limit: float | None = None) -> DestabilizingGain:
    """The smallest gain found that moves one oscillatory mode to ``Re(s) = boundary``.

    For each of the ``candidates`` oscillatory modes of ``A - Bw G0 Cy``
    with the largest real parts (``Im > 0``), separately, the least-norm
    gain putting that one mode at ``Re(s) = boundary`` is found with
    :func:`shift_eigenvalues` (``keep_imag=False``); the smallest in
    Frobenius norm is returned (the worst direction found).

    Parameters
    ----------
    A : (n, n) array_like
        State matrix, 1/s.
    Bw : (n, q) array_like
        Input matrix of the feedback channel (e.g. attack loads, per MW).
    Cy : (p, n) array_like
        Measurements (e.g. generator frequencies, Hz per state unit).
    candidates : int
        Number of rightmost oscillatory modes tried (>= 1).
    boundary : float
        Real part the mode is moved to, 1/s (0: the stability boundary).
    G0 : (q, p) array_like, optional
        Gain already in the loop (default zero); the returned ``G`` includes it.
    max_iter, tol, step_limit
        As in :func:`shift_eigenvalues`.

    Returns
    -------
    DestabilizingGain

    Raises
    ------
    DimensionError
        Shapes disagree.
    ValueError
        No oscillatory mode, or ``candidates < 1``.
    offline_synthesis.errors.SynthesisError
        No candidate converged.

    Notes
    -----
    The least-norm gain per mode is a local minimum of ``||G||_F`` over
    gains putting that mode on the boundary (Newton from ``G0`` with
    minimum-norm steps), so the result is an upper bound of the true
    smallest destabilizing gain.  Since ``||G||_2 <= ||G||_F``, scaling the
    gain by a factor below ``1`` keeps the loop on the stable side only if
    the eigenvalue moves monotonically along the path; callers check.
    """
    from .errors import SynthesisError

    A, Bw, Cy, G = _check(A, Bw, Cy, G0)
    if candidates < 1:
        raise ValueError(f"candidates must be >= 1, got {candidates}")
    lam = np.linalg.eigvals(A - Bw @ G @ Cy)
    osc = np.flatnonzero(lam.imag > 0)
    if osc.size == 0:
        raise ValueError("the loop has no oscillatory mode")
    order = osc[np.argsort(-lam[osc].real)][:candidates]
    best, tried = None, []
    for i in order:
        mode = lam[i]
        res = shift_eigenvalues(A, Bw, Cy, lambda ev, m=mode: [int(np.argmin(
            np.where(ev.imag >= 0, np.abs(ev - m), np.inf)))], boundary, G0=G,
            keep_imag=False, max_iter=max_iter, tol=tol, step_limit=step_limit)
        nrm = float(np.linalg.norm(res.G)) if res.converged else None
        tried.append((complex(mode), nrm))
        if res.converged and (best is None or nrm < best[0]):
            best = (nrm, mode, res)
    if best is None:
        raise SynthesisError(f"no candidate mode reached Re(s) = {boundary} in {max_iter} steps")
    nrm, mode, res = best
    return DestabilizingGain(G=res.G, norm=nrm, mode=complex(mode),
                             eigenvalue=complex(res.eigenvalues[res.targets[0]]), result=res,
                             candidates=tuple(tried))
