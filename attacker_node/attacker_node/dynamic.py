"""Dynamic load-altering attack design (paper's attacks 3 and 4, after its ref. [12]).

The attacker closes a feedback loop through the loads it controls,

    w = sat(K_att z_hat),

where ``z_hat`` is its estimate of the real modal coordinates of the grid
modes it targets.  ``K_att`` comes from an LMI (D-stability region, the
mirror image of the defender's pole-placement constraint (19)) on the
attacker's own model, so that the targeted modes move into the unstable
region ``Re(s) > lambda_att > 0``.  No rclpy import: the attacker node and
the tests call these functions.

Assumptions (documented in the attacker's README):

* the attacker knows a linear model of the grid (here the utility's own
  linearization: the strongest attacker of [12]) and observes the generator
  frequencies (the PMU stream), from which it runs a Riccati observer on
  the targeted modes only;
* its loads are constant-power and react within one PMU frame;
* each bus's attack load saturates at its share of the budget.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from offline_synthesis.errors import SynthesisError
from offline_synthesis.linear import LinearModel, as_matrix
from offline_synthesis.modes import EM_BAND_HZ
from offline_synthesis.observer import lqr_observer


#: Relative margin of the LMI's region boundary over ``lambda_att``.
DESIGN_MARGIN = 0.05


@dataclasses.dataclass(frozen=True)
class ModalModel:
    """Real modal coordinates of selected oscillatory modes.

    Attributes
    ----------
    A : (r, r) ndarray      block-diagonal [[s, -w], [w, s]] per mode, 1/s
    B : (r, q) ndarray      per attack MW
    C : (p, r) ndarray      Hz per modal unit
    T : (r, n) ndarray      projection, z = T x
    eigenvalues : (r/2,) complex ndarray   the targeted open-loop modes
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    T: np.ndarray
    eigenvalues: np.ndarray


@dataclasses.dataclass(frozen=True)
class DynamicAttack:
    """A designed dynamic attack.

    Attributes
    ----------
    K : (q, r) ndarray      attack MW per modal unit, w = K z_hat
    L : (r, p) ndarray      attacker's observer gain, per Hz per s
    modal : ModalModel      the attacker's model
    lambda_att : float      target region Re(s) > lambda_att, 1/s
    closed_loop_eigenvalues : (r,) complex ndarray
        Eigenvalues of ``modal.A + modal.B K`` (the design model).
    """

    K: np.ndarray
    L: np.ndarray
    modal: ModalModel
    lambda_att: float
    closed_loop_eigenvalues: np.ndarray

    def interconnection(self, model: LinearModel) -> np.ndarray:
        """State matrix of grid + attacker observer + attack feedback (no saturation).

        Returns the ``(n + r, n + r)`` matrix of ``[x; z_hat]``.
        """
        m = self.modal
        BK = model.Bd @ self.K
        return np.block([[model.A, BK],
                         [self.L @ model.C, m.A + m.B @ self.K - self.L @ m.C]])


def modal_model(model: LinearModel, n_modes: int = 3, band_hz=EM_BAND_HZ) -> ModalModel:
    """The ``n_modes`` oscillatory modes in ``band_hz`` the attacker's loads excite most.

    Modes are ranked by their peak gain from the loads ``Bd`` to the outputs,
    ``|C v| |w Bd| / |Re(s)|`` (residue over damping): the attacker targets
    what it can move and what it sees.

    Parameters
    ----------
    model : LinearModel
        Grid model; its ``Bd`` columns are the attacker's loads.
    n_modes : int
        Number of complex-conjugate pairs kept (r = 2 n_modes states).
    band_hz : (float, float)
        Frequency band searched, Hz.

    Notes
    -----
    With right/left eigenvectors ``v``, ``w`` (``w v = 1``) of a pair
    ``s +- j w0``, ``x ~ 2 Re(v q)``, ``q = w x``; the real coordinates
    ``z = (Re q, Im q)`` obey ``z' = [[s, -w0], [w0, s]] z + [Re; Im](w Bd) u``.
    """
    if n_modes < 1:
        raise ValueError(f"n_modes must be >= 1, got {n_modes}")
    lam, V = np.linalg.eig(model.A)
    W = np.linalg.inv(V)
    f = lam.imag / (2 * np.pi)
    cand = np.where((f >= band_hz[0]) & (f <= band_hz[1]))[0]
    if cand.size < n_modes:
        raise ValueError(f"only {cand.size} oscillatory modes in {band_hz} Hz, {n_modes} asked")
    # peak modal gain from the attacker's loads to the frequencies: |C v| |w Bd| / |Re(s)|
    peak = np.array([np.linalg.norm(model.C @ V[:, i]) * np.linalg.norm(W[i] @ model.Bd)
                     / abs(lam[i].real) for i in cand])
    chosen = cand[np.argsort(-peak)[:n_modes]]
    blocks, Bs, Ts, Cs = [], [], [], []
    for i in chosen:
        s, w0 = lam[i].real, lam[i].imag
        blocks.append(np.array([[s, -w0], [w0, s]]))
        wb = W[i] @ model.Bd
        Bs.append(np.vstack([wb.real, wb.imag]))
        Ts.append(np.vstack([W[i].real, W[i].imag]))
        Cs.append(model.C @ np.column_stack([2 * V[:, i].real, -2 * V[:, i].imag]))
    r = 2 * n_modes
    A = np.zeros((r, r))
    for k, blk in enumerate(blocks):
        A[2 * k:2 * k + 2, 2 * k:2 * k + 2] = blk
    return ModalModel(A=A, B=np.vstack(Bs), C=np.hstack(Cs), T=np.vstack(Ts),
                      eigenvalues=lam[chosen])


def design_dynamic_attack(model: LinearModel, lambda_att: float = 0.2, n_modes: int = 3,
                          eps: float = 1e-6) -> DynamicAttack:
    """Attack gain moving the targeted modes into ``Re(s) > lambda_att``.

    Parameters
    ----------
    model : LinearModel
        Attacker's model of the grid (``Bd``: its loads, MW; ``C``: Hz).
    lambda_att : float
        Target region boundary, 1/s (> 0: unstable).
    n_modes : int
        Number of electromechanical modes targeted (see :func:`modal_model`).
    eps : float
        Margin of the strict LMI.

    Returns
    -------
    DynamicAttack

    Notes
    -----
    D-stability (mirror of the defender's (19)): all eigenvalues of
    ``A_m + B_m K`` lie in ``Re(s) > lambda_att`` iff there is ``X > 0`` with

        A_m X + X A_m^T + B_m W + W^T B_m^T - 2 lambda_att X > 0,  K = W X^-1.

    The LMI is posed for ``(1 + DESIGN_MARGIN) lambda_att`` so that the full
    interconnection (grid + attacker's observer), not only the design model,
    lies inside the region.  Among those, ``||W||`` is minimized with ``X >= I`` (Schur complement
    ``[[t I, W], [W^T, t I]] >= 0``), which keeps the gain, and so the attack
    load for a given oscillation, small.
    """
    import cvxpy as cp

    if not lambda_att > 0:
        raise ValueError(f"lambda_att must be positive (an unstable target), got {lambda_att}")
    m = modal_model(model, n_modes)
    r, q = m.B.shape
    X = cp.Variable((r, r), symmetric=True)
    W = cp.Variable((q, r))
    t = cp.Variable()
    lam = (1.0 + DESIGN_MARGIN) * lambda_att
    region = m.A @ X + X @ m.A.T + m.B @ W + W.T @ m.B.T - 2 * lam * X
    cons = [X >> np.eye(r), 0.5 * (region + region.T) >> eps * np.eye(r),
            cp.bmat([[t * np.eye(q), W], [W.T, t * np.eye(r)]]) >> 0]
    prob = cp.Problem(cp.Minimize(t), cons)
    prob.solve(solver=cp.CLARABEL)
    if prob.status != cp.OPTIMAL:
        raise SynthesisError(f"dynamic attack LMI: solver status {prob.status}")
    K = W.value @ np.linalg.inv(X.value)
    eig_cl = np.linalg.eigvals(m.A + m.B @ K)
    if eig_cl.real.min() <= lambda_att * (1 - 1e-3):
        raise SynthesisError(f"dynamic attack LMI: closed-loop eigenvalue at "
                             f"{eig_cl.real.min():.4f} 1/s, outside Re(s) > {lambda_att}")
    L = lqr_observer(m.A, m.C)
    return DynamicAttack(K=K, L=L, modal=m, lambda_att=float(lambda_att),
                         closed_loop_eigenvalues=eig_cl)


def attack_step(attack: DynamicAttack, z_hat, y_hz, w_prev_mw, dt_s: float, limit_mw):
    """One frame of the attacker's observer and saturated feedback.

    Parameters
    ----------
    attack : DynamicAttack
    z_hat : (r,) array   current modal estimate
    y_hz : (p,) array    measured generator frequency deviations, Hz
    w_prev_mw : (q,) array   attack load applied over the last frame, MW
    dt_s : float         frame period, s (forward-Euler observer update)
    limit_mw : (q,) array    per-bus saturation, MW (>= 0)

    Returns
    -------
    z_next : (r,) ndarray, w_mw : (q,) ndarray
        Updated estimate and the new attack load, ``clip(K z_next, -limit, limit)``.
    """
    m = attack.modal
    z = as_matrix("z_hat", z_hat, (1, m.A.shape[0]))[0]
    y = as_matrix("y_hz", y_hz, (1, m.C.shape[0]))[0]
    w = as_matrix("w_prev_mw", w_prev_mw, (1, m.B.shape[1]))[0]
    dz = m.A @ z + m.B @ w + attack.L @ (y - m.C @ z)
    z_next = z + dt_s * dz
    lim = np.asarray(limit_mw, dtype=float)
    return z_next, np.clip(attack.K @ z_next, -lim, lim)
