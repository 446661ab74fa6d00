"""Dynamic load-altering attack design (paper's attacks 3 and 4, refs [11] [12]).

Two attacks close a feedback loop through the loads the attacker controls:

* the **frequency-feedback attack** (the paper's attacks 3 and 4, after
  Amini, Mohsenian-Rad and Pasqualetti [11] and Lakshminarayana [12]):
  ``w = sat(-K_att df)``, a static gain on the measured generator frequency
  deviations.  ``K_att`` is the least-norm gain (iterative eigenvalue
  shifting, :mod:`offline_synthesis.eigshift`) moving the targeted
  electromechanical modes of the undefended grid to
  ``Re(s) = (1 + margin) lambda_att``.  Its loop has no dynamics of its own:
  a defender that restores the damping removes it.
* the **estimator attack** (beyond the paper): ``w = sat(K z_hat)`` with
  ``z_hat`` the attacker's Riccati-observer estimate of modal coordinates;
  ``K`` from a D-stability LMI.  Its own estimator loop is unstable
  (:func:`estimator_attack_bound`), so it oscillates by itself and no
  feedback defender can remove that part.

No rclpy import: the attacker node and the tests call these functions.

Assumptions (documented in the attacker's README):

* the attacker knows a linear model of the grid (here the utility's own
  linearization: the strongest attacker of [12]) and observes the generator
  frequencies (the PMU stream);
* its loads are constant-power and react within one PMU frame;
* each bus's attack load saturates at its share of the budget.
"""

from __future__ import annotations

import dataclasses

import numpy as np

import scipy.optimize

from offline_synthesis.eigshift import shift_eigenvalues
from offline_synthesis.errors import SynthesisError
from offline_synthesis.linear import LinearModel, as_matrix, c2d_zoh
from offline_synthesis.modes import EM_BAND_HZ, electromechanical_modes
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
    """A designed estimator attack (modal observer + LMI gain; beyond the paper).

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
    """Estimator attack: observer-based gain moving the targeted modes into ``Re(s) > lambda_att``.

    The loop ``A_m + B_m K - L C_m`` of the attacker's own estimator is
    unstable (see :func:`estimator_attack_bound`): the estimator oscillates by
    itself, whatever the grid does.  The paper's attacks 3 and 4 are
    :func:`design_frequency_feedback_attack`.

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


def estimator_attack_bound(attack: DynamicAttack) -> float:
    """Abscissa of the estimator attack's own loop, ``max Re eig(A_m + B_m K - L C_m)``, 1/s.

    The attacker's estimator, driven by the measured frequencies, has this
    state matrix; a defender acting on the grid changes only its input, so
    when the value is positive the attack signal grows at least like
    ``exp(bound t)`` (until it saturates) even on a perfectly damped grid.
    """
    m = attack.modal
    return float(np.linalg.eigvals(m.A + m.B @ attack.K - attack.L @ m.C).real.max())


def attack_step(attack: DynamicAttack, z_hat, y_hz, w_prev_mw, dt_s: float, limit_mw):
    """One frame of the estimator attack: observer update and saturated feedback.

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


# --------------------------------------------------------------------------- frequency feedback

#: Target-mode selections of :func:`design_frequency_feedback_attack`.
MODE_SELECTIONS = ("inter-area", "all")


@dataclasses.dataclass(frozen=True)
class FrequencyFeedbackAttack:
    """A designed frequency-feedback attack, ``w = sat(-K df)`` (paper attacks 3 and 4).

    Attributes
    ----------
    K : (q, p) ndarray
        Attack MW per Hz, ``w = -K df`` (columns of unused outputs are zero).
    sensors : (s,) intp ndarray
        Indices of the outputs the attacker measures.
    lambda_att : float
        Target region ``Re(s) > lambda_att``, 1/s.
    closed_loop_eigenvalues : (n,) complex ndarray
        Eigenvalues of ``A - Bd K C`` (the undefended grid under attack), 1/s.
    targeted : (k,) complex ndarray
        The targeted modes in that closed loop (``Im > 0``), 1/s.
    open_loop_modes : (k,) complex ndarray
        The same modes on the undefended, unattacked grid, 1/s.
    frame_period_s : float
        Frame period of the sampled-loop check, s.
    sampled_eigenvalues : (n,) complex ndarray
        Eigenvalues of ``Phi - Gam_d K C`` (ZOH over one frame).
    """

    K: np.ndarray
    sensors: np.ndarray
    lambda_att: float
    closed_loop_eigenvalues: np.ndarray
    targeted: np.ndarray
    open_loop_modes: np.ndarray
    frame_period_s: float
    sampled_eigenvalues: np.ndarray

    def closed_loop(self, A, Bw, Cy) -> np.ndarray:
        """State matrix of a loop closed by the attack, ``A - Bw K Cy``.

        Parameters
        ----------
        A : (n, n) array_like     e.g. grid + defender, 1/s
        Bw : (n, q) array_like    the attack loads' input matrix, per MW
        Cy : (p, n) array_like    the generator frequencies, Hz per state unit
        """
        q, p = self.K.shape
        A = as_matrix("A", A, (None, None))
        n = A.shape[0]
        A = as_matrix("A", A, (n, n))
        Bw = as_matrix("Bw", Bw, (n, q))
        Cy = as_matrix("Cy", Cy, (p, n))
        return A - Bw @ self.K @ Cy

    def load_mw(self, df_hz, limit_mw) -> np.ndarray:
        """Saturated attack load ``clip(-K df, -limit, limit)``, MW, for ``df_hz`` (p,) Hz."""
        df = as_matrix("df_hz", df_hz, (1, self.K.shape[1]))[0]
        lim = np.asarray(limit_mw, dtype=float)
        return np.clip(-self.K @ df, -lim, lim)


def _sensor_indices(model: LinearModel, sensors) -> np.ndarray:
    if sensors is None or (not isinstance(sensors, str) and len(sensors) == 1 and sensors[0] == "all"):
        return np.arange(model.n_outputs)
    if isinstance(sensors, str):
        sensors = [sensors]
    idx = []
    for s in sensors:
        if isinstance(s, str):
            names = [s, f"df_{s}_Hz"]
            hit = [model.output_names.index(x) for x in names if x in model.output_names]
            if not hit:
                raise ValueError(f"sensor {s!r} is not an output of the model "
                                 f"({', '.join(model.output_names)})")
            idx.append(hit[0])
        else:
            i = int(s)
            if not 0 <= i < model.n_outputs:
                raise ValueError(f"sensor index {i} out of range 0..{model.n_outputs - 1}")
            idx.append(i)
    if not idx or len(set(idx)) != len(idx):
        raise ValueError(f"sensors must be distinct and not empty, got {sensors!r}")
    return np.array(idx, dtype=np.intp)


def _pair_mask(ev: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Mask of ``ev`` that is True except at ``idx`` and at their conjugates."""
    keep = np.ones(ev.size, dtype=bool)
    keep[idx] = False
    for i in idx:
        if ev[i].imag != 0:
            d = np.where(keep, np.abs(ev - np.conj(ev[i])), np.inf)
            keep[int(np.argmin(d))] = False
    return keep


def _track(prev: np.ndarray, ev: np.ndarray) -> np.ndarray:
    cand = np.flatnonzero(ev.imag >= 0)
    rows, cols = scipy.optimize.linear_sum_assignment(np.abs(prev[:, None] - ev[cand][None, :]))
    out = np.empty(prev.size, dtype=np.intp)
    out[rows] = cand[cols]
    return out


def design_frequency_feedback_attack(model: LinearModel, lambda_att: float = 0.3, sensors=None,
                                     band_hz=EM_BAND_HZ, margin: float = 0.05,
                                     modes="inter-area", frame_period_s: float = 0.01,
                                     stages: int = 5, max_iter: int = 40) -> FrequencyFeedbackAttack:
    """Least-norm frequency-feedback gain moving the swing modes into ``Re(s) > lambda_att``.

    Parameters
    ----------
    model : LinearModel
        The attacker's model of the undefended grid: ``Bd`` its loads (MW),
        ``C`` the generator frequency deviations (Hz).
    lambda_att : float
        Target region boundary, 1/s (> 0: unstable).
    sensors : sequence of int or str, optional
        Outputs measured (indices or output names, e.g. ``'df_G30_Hz'`` or
        ``'G30'``); None or ``['all']``: every generator.
    band_hz : (float, float)
        Band of the electromechanical modes, Hz.
    margin : float
        The modes are placed at ``Re(s) = (1 + margin) lambda_att``.
    modes : {'inter-area', 'all'} or int
        Targeted electromechanical modes (swing modes, i.e. speed/angle
        participation >= 0.5, in ``band_hz``): the inter-area ones, all of
        them, or the ``n`` cheapest to destabilize (first-order estimate
        distance / ||sensitivity||).
    frame_period_s : float
        Frame period of the sampled-loop check, s.
    stages : int
        Continuation: the targets are reached in ``stages`` equal steps.
    max_iter : int
        Newton steps per stage (:func:`offline_synthesis.eigshift.shift_eigenvalues`).

    Returns
    -------
    FrequencyFeedbackAttack

    Raises
    ------
    ValueError
        Bad arguments (``lambda_att <= 0``, unknown sensor, ...).
    SynthesisError
        No targeted mode in the band, the shift did not converge, or the
        verification failed: a targeted mode not in ``Re(s) > lambda_att``,
        another mode not stable, or the same in the sampled loop (ZOH at
        ``frame_period_s``, ``w_k = -K df_k``): ``|z| > exp(lambda_att T)``
        for the targets, ``|z| < 1`` for the rest.  The message names the mode.

    Notes
    -----
    The loop is ``x' = (A - Bd K C) x``; ``K = G`` of
    :func:`~offline_synthesis.eigshift.shift_eigenvalues` with ``Bw = Bd``,
    ``Cy = C[sensors]``, imaginary parts kept (the modes keep their
    frequencies and swing groups).  The sampled loop (load held over the
    frame) lags the continuous one by about half a frame, which costs a few
    hundredths of 1/s of growth at 1 Hz: the continuous targets are raised
    by the sampled loop's shortfall (up to three rounds) before verifying.  With 4 loads at buses 3, 4, 24, 29 of the
    39-bus grid the three inter-area modes (0.68, 0.99, 1.12 Hz) are moved
    with ``||K||_F`` of a few thousand MW/Hz; the local modes of generators
    2, 3, 7, 8 are weakly controllable from those buses and the shift of
    all nine swing modes stalls (the closed loop becomes nearly defective).
    """
    if not (np.isfinite(lambda_att) and lambda_att > 0):
        raise ValueError(f"lambda_att must be positive (an unstable target), got {lambda_att}")
    if not margin >= 0:
        raise ValueError(f"margin must be >= 0, got {margin}")
    if not frame_period_s > 0:
        raise ValueError(f"frame_period_s must be positive, got {frame_period_s}")
    sens = _sensor_indices(model, sensors)
    Cy = model.C[sens]
    em = electromechanical_modes(model, band_hz=band_hz)
    if isinstance(modes, str):
        if modes not in MODE_SELECTIONS:
            raise ValueError(f"modes must be one of {MODE_SELECTIONS} or an int, got {modes!r}")
        chosen = [m for m in em if modes == "all" or m.kind == "inter-area"]
    else:
        n = int(modes)
        if n < 1:
            raise ValueError(f"modes must be >= 1, got {modes}")
        lam, V = np.linalg.eig(model.A)
        W = np.linalg.inv(V)

        def cost(md):
            i = int(np.argmin(np.abs(lam - md.eigenvalue)))
            S = np.outer(W[i] @ model.Bd, Cy @ V[:, i])
            return (lambda_att - md.eigenvalue.real) / max(np.linalg.norm(S), 1e-300)
        chosen = sorted(em, key=cost)[:n]
    if not chosen:
        raise SynthesisError(f"frequency-feedback attack: no {modes} electromechanical mode in "
                             f"{band_hz[0]}-{band_hz[1]} Hz to target")
    open_modes = np.array([m.eigenvalue for m in chosen])
    goal = (1.0 + margin) * lambda_att
    G = np.zeros((model.Bd.shape[1], sens.size))
    cur = open_modes.copy()
    for k in range(1, stages + 1):
        tgt = open_modes.real + k / stages * (goal - open_modes.real)
        res = shift_eigenvalues(model.A, model.Bd, Cy, lambda ev, c=cur: _track(c, ev), tgt,
                                G0=G, keep_imag=True, max_iter=max_iter, tol=1e-6)
        G, cur = res.G, res.eigenvalues[res.targets]
        if not res.converged:
            worst = int(np.argmax(np.abs(cur.real - tgt)))
            raise SynthesisError(
                f"frequency-feedback attack: mode {open_modes[worst].imag / (2 * np.pi):.3f} Hz "
                f"({open_modes[worst]:.3f}) stalled at Re(s) = {cur[worst].real:.3f} 1/s, target "
                f"{goal:.3f} (||K||_F {np.linalg.norm(G):.0f} MW/Hz)")
    Phi, Gam = c2d_zoh(model.A, model.Bd, frame_period_s)
    # the held (sampled) loop lags the continuous one by about half a frame: correct the
    # continuous targets by the sampled growth rates' shortfall (a few rounds)
    for _ in range(3):
        z = np.linalg.eigvals(Phi - Gam @ G @ Cy)
        s_of_z = np.log(z.astype(complex)) / frame_period_s
        short = goal - s_of_z[_track(cur, s_of_z)].real
        if short.max() <= 0.25 * margin * lambda_att:
            break
        tgt = tgt + np.maximum(short, 0.0)
        res = shift_eigenvalues(model.A, model.Bd, Cy, lambda ev, c=cur: _track(c, ev), tgt,
                                G0=G, keep_imag=True, max_iter=max_iter, tol=1e-6)
        if not res.converged:
            break                     # the verification below says what is missing
        G, cur = res.G, res.eigenvalues[res.targets]
    K = np.zeros((model.Bd.shape[1], model.n_outputs))
    K[:, sens] = G
    ev = np.linalg.eigvals(model.A - model.Bd @ K @ model.C)
    idx = _track(cur, ev)
    _verify_region(ev[idx], ev[_pair_mask(ev, idx)], open_modes, lambda_att, "continuous",
                   lambda e: e.real, 0.0, lambda_att)
    z = np.linalg.eigvals(Phi - Gam @ K @ model.C)
    s_of_z = np.log(z.astype(complex)) / frame_period_s
    idx_z = _track(cur, s_of_z)
    _verify_region(z[idx_z], z[_pair_mask(s_of_z, idx_z)], open_modes, lambda_att,
                   f"sampled ({frame_period_s} s)", np.abs, 1.0, np.exp(lambda_att * frame_period_s))
    return FrequencyFeedbackAttack(K=K, sensors=sens, lambda_att=float(lambda_att),
                                   closed_loop_eigenvalues=ev, targeted=ev[idx],
                                   open_loop_modes=open_modes, frame_period_s=float(frame_period_s),
                                   sampled_eigenvalues=z)


def _verify_region(targets, others, open_modes, lambda_att, what, measure, stable_bound, bound):
    """Raise SynthesisError unless measure(targets) > bound and measure(others) < stable_bound."""
    for e, m0 in zip(targets, open_modes):
        if not measure(e) > bound:
            where = (f"Re(s) = {e.real:.4f}" if stable_bound == 0.0 else
                     f"|z| = {abs(e):.6f} (growth {np.log(abs(e)) * lambda_att / np.log(bound):.4f} 1/s)")
            raise SynthesisError(
                f"frequency-feedback attack ({what} loop): mode {m0.imag / (2 * np.pi):.3f} Hz "
                f"({m0:.3f}) reached {where}, not the region Re(s) > {lambda_att} 1/s")
    if others.size and not measure(others).max() < stable_bound:
        e = others[int(np.argmax(measure(others)))]
        raise SynthesisError(f"frequency-feedback attack ({what} loop): untargeted mode {e:.4f} "
                             f"is not stable")
