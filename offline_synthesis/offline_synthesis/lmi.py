"""H2 / H-infinity / mixed state-feedback synthesis by LMIs (paper sections 3.4-3.6).

The plant is ``x' = A x + B u + Bd w`` with ``u = K x``.  The LMIs are those
of the paper, equations (11)-(19) (nominal), (36)-(39) (robust) and
(40)-(47) (mixed), with the changes listed in :func:`synthesize`'s Notes;
variables are named as in the paper: ``X``, ``W`` (``K = W X^-1``), ``Z``,
``gamma2``, ``rho``, ``alpha``.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Mapping

import cvxpy as cp
import numpy as np
import scipy.linalg

from .errors import DimensionError, SynthesisError
from .linear import LinearModel, as_matrix

CONTROLLERS = ("h2", "hinf", "mixed")

#: Solver settings used unless overridden in ``SynthesisOptions.solver_options``.
DEFAULT_SOLVER_OPTIONS = {
    "CLARABEL": {},
    "SCS": {"eps_abs": 1e-7, "eps_rel": 1e-7, "max_iters": 200000},
}


@dataclasses.dataclass(frozen=True)
class SynthesisOptions:
    """Tuning of :func:`synthesize`; every field has a default.

    Attributes
    ----------
    lam : float or None
        Pole-placement bound Lambda, 1/s (eq. 19/41): closed-loop
        ``Re(eig(A + B K)) <= -lam``.  ``None`` drops the constraint.  Default 0.1.
    eps : float
        Per-channel input-gain uncertainty for the robust designs: the EVs
        deliver ``(1 + delta_j) u_j`` with ``|delta_j| <= eps``.  Default 0.2.
    M : float
        Lower bound of (42), ``X >= M I``, in the units of ``X`` (state^2 per
        MW^2 s).  0 (default) keeps only ``X >= strict I``.  Note that
        ``M > 0`` floors ``gamma2`` at ``M ||C||_F^2``: it is a tuning knob.
    r_weight : float or None
        Control-effort weight ``r`` of the performance output
        ``z = [y; r u]``, Hz per MW (Mvar).  ``None`` (default) uses
        ``r_rel * ||G_yw||_inf`` of the design model.
    r_rel : float
        See ``r_weight``.  Default 0.1: one MW of EV response costs as much as
        a tenth of the worst-case open-loop frequency response to one MW of
        attack.
    a1, a2 : float
        Weights of (40), applied to ``gamma2`` and ``rho`` each divided by its
        open-loop value, so that ``a1 = a2`` weighs equal relative improvement.
    hinf_effort : bool or None
        Include ``r u`` in the H-infinity channel.  ``None`` (default): yes
        for ``'hinf'`` (needed: without it the problem is cheap control and
        unbounded), no for ``'mixed'`` (the paper's (46) uses ``y`` only and
        the H2 channel already prices the effort; it also keeps (46) 38 rows
        smaller).
    normalize_inputs : bool
        Scale the columns of ``B`` to unit norm, ``u_n = S u``,
        ``K = S^-1 W_n X^-1`` (default True).  Exact change of variables;
        it only changes conditioning and, for the robust designs, which
        diagonal scaling the scalar ``alpha`` multiplies (see Notes).
    strict : float
        Margin of the strict inequalities, written ``<= -strict I`` on the
        normalized problem.  Default 1e-7.
    solver : {'CLARABEL', 'SCS'}
        Conic solver.  Default 'CLARABEL' (interior point; accurate).
    solver_options : mapping
        Extra keyword arguments for ``cvxpy.Problem.solve``; merged over
        :data:`DEFAULT_SOLVER_OPTIONS`.
    compact : bool
        Exploit structure (default True): split the H2 effort block per input
        row and move every Schur block with a scalar multiplier (``alpha``,
        ``rho``) out of the big LMIs into one n x n bound.  Exact
        reformulations; False builds the paper's block matrices literally
        (kept to measure and cross-check).
    residual_tol : float
        Largest accepted ``lambda_max(F) / ||F||`` of each LMI ``F <= 0``
        recomputed in numpy from the solver's variables.  Default 1e-6.
    """

    lam: float | None = 0.1
    eps: float = 0.2
    M: float = 0.0
    r_weight: float | None = None
    r_rel: float = 0.1
    a1: float = 1.0
    a2: float = 1.0
    hinf_effort: bool | None = None
    normalize_inputs: bool = True
    strict: float = 1e-7
    solver: str = "CLARABEL"
    solver_options: Mapping = dataclasses.field(default_factory=dict)
    residual_tol: float = 1e-6
    compact: bool = True

    def __post_init__(self):
        if self.lam is not None and not self.lam >= 0:
            raise ValueError(f"lam: expected >= 0 or None, got {self.lam}")
        if not 0 <= self.eps < 1:
            raise ValueError(f"eps: expected 0 <= eps < 1, got {self.eps}")
        if not self.M >= 0:
            raise ValueError(f"M: expected >= 0, got {self.M}")
        if self.r_weight is not None and not self.r_weight >= 0:
            raise ValueError(f"r_weight: expected >= 0 or None, got {self.r_weight}")
        if not self.r_rel >= 0:
            raise ValueError(f"r_rel: expected >= 0, got {self.r_rel}")
        if not (self.a1 >= 0 and self.a2 >= 0 and self.a1 + self.a2 > 0):
            raise ValueError(f"a1, a2: expected non-negative, not both zero, got {self.a1}, {self.a2}")
        if self.solver.upper() not in DEFAULT_SOLVER_OPTIONS:
            raise ValueError(f"solver: expected one of {sorted(DEFAULT_SOLVER_OPTIONS)}, "
                             f"got {self.solver!r}")
        if not (self.strict >= 0 and self.residual_tol > 0):
            raise ValueError("strict must be >= 0 and residual_tol > 0")


@dataclasses.dataclass(frozen=True)
class SynthesisResult:
    """Result of :func:`synthesize`.

    Attributes
    ----------
    K : (m, n) ndarray
        State-feedback gain, ``u = K x``, MW (Mvar) per state unit.
    controller : str
        'h2', 'hinf' or 'mixed'.
    robust : bool
        Whether the input-gain uncertainty was in the LMIs.
    gamma2 : float or None
        LMI bound on the squared H2 norm from ``w`` to ``z2 = [y; r u]``,
        Hz^2 s per MW^2 (None if no H2 part).
    rho : float or None
        LMI bound on the H-infinity norm from ``w`` to ``z_inf`` (``[y; r u]``
        if ``hinf_effort`` else ``y``), Hz per MW (None if no H-inf part).
    alpha : float or None
        S-procedure multiplier of (35)-(46) (robust only), in the units of X.
    lam, eps, M, r_weight : float
        Design parameters used (``r_weight`` resolved from ``r_rel``).
    hinf_effort : bool
        Whether ``z_inf`` includes ``r u``.
    objective : float
        Optimal value of the (normalized) objective.
    gamma2_open_loop, rho_open_loop : float
        The same norms (squared H2, H-inf of ``w -> y``) with ``K = 0``.
    solver, status : str
        cvxpy solver name and status ('optimal').
    solve_time_s : float
        Solver wall time (cvxpy ``solver_stats.solve_time``), seconds.
    setup_time_s : float
        Everything else (normalization, cvxpy compilation, checks), seconds.
    residuals : dict of str to float
        For each LMI, keyed by the paper's equation number, ``lambda_max(F) /
        ||F||_2`` of ``F <= 0`` recomputed in numpy (negative = holds).
    """

    K: np.ndarray
    controller: str
    robust: bool
    gamma2: float | None
    rho: float | None
    alpha: float | None
    lam: float | None
    eps: float
    M: float
    r_weight: float
    hinf_effort: bool
    objective: float
    gamma2_open_loop: float
    rho_open_loop: float
    solver: str
    status: str
    solve_time_s: float
    setup_time_s: float
    residuals: dict


def _plant(model_or_ABBdC):
    if isinstance(model_or_ABBdC, LinearModel):
        m = model_or_ABBdC
        return m.A, m.B, m.Bd, m.C, m.D, m.Dd
    try:
        parts = tuple(model_or_ABBdC)
    except TypeError:
        raise TypeError("model_or_ABBdC: expected a LinearModel or a tuple (A, B, Bd, C)") from None
    if len(parts) not in (4, 6):
        raise DimensionError(f"model_or_ABBdC: expected 4 or 6 matrices (A, B, Bd, C[, D, Dd]), "
                             f"found {len(parts)}")
    A = as_matrix("A", parts[0], (None, None))
    n = A.shape[0]
    A = as_matrix("A", A, (n, n))
    B = as_matrix("B", parts[1], (n, None))
    Bd = as_matrix("Bd", parts[2], (n, None))
    C = as_matrix("C", parts[3], (None, n))
    p, m, q = C.shape[0], B.shape[1], Bd.shape[1]
    D = np.zeros((p, m)) if len(parts) == 4 else as_matrix("D", parts[4], (p, m))
    Dd = np.zeros((p, q)) if len(parts) == 4 else as_matrix("Dd", parts[5], (p, q))
    return A, B, Bd, C, D, Dd


def _hinf_norm(A, B, C, D) -> float:
    import control
    return float(control.linfnorm(control.ss(A, B, C, D), tol=1e-8)[0])


def _h2_squared(A, B, C) -> float:
    P = scipy.linalg.solve_continuous_lyapunov(A, -B @ B.T)
    return float(np.trace(C @ P @ C.T))


def _sym(M):
    return (M + M.T) / 2


def _lmax_rel(F: np.ndarray) -> float:
    F = (F + F.T) / 2
    ev = np.linalg.eigvalsh(F)
    return float(ev[-1] / max(np.abs(ev).max(), 1e-300))


def synthesize(model_or_ABBdC, controller: str = "mixed", robust: bool = False,
               options: SynthesisOptions | None = None) -> SynthesisResult:
    """State-feedback gain ``K`` (``u = K x``) by the paper's LMIs.

    Parameters
    ----------
    model_or_ABBdC : LinearModel or tuple
        Design model (normally the reduced one), or ``(A, B, Bd, C)`` /
        ``(A, B, Bd, C, D, Dd)``: ``A`` (n, n) 1/s, ``B`` (n, m) per MW,
        ``Bd`` (n, q) per MW, ``C`` (p, n) Hz per state unit.  ``A`` need
        not be Hurwitz.
    controller : {'h2', 'hinf', 'mixed'}
        Objective (11), (16) or (40).
    robust : bool
        Replace (14)/(18) by (36)/(38) (mixed: (45)-(46)), robust against
        ``B diag(1 + delta)``, ``|delta_j| <= options.eps``.
    options : SynthesisOptions, optional

    Returns
    -------
    SynthesisResult

    Raises
    ------
    ValueError
        Unknown controller or bad options; H2 with ``Dd != 0``.
    SynthesisError
        Solver status not 'optimal' (infeasible, unbounded, inaccurate,
        solver failure), an LMI residual above ``options.residual_tol``, or a
        gain that is not finite.

    Notes
    -----
    Conventions and departures from the paper, all deliberate:

    * Performance output ``z = [C x + D u; r u]``.  With ``D = 0`` (this grid)
      the paper's H2 and H-inf problems are cheap-control problems whose
      infimum is approached only as ``||K|| -> inf`` (solvers then return huge
      or destabilizing gains and call them optimal); the effort row makes the
      optimum finite without an artificial bound on ``W`` or ``X``.
    * H2 (12)-(14)/(43)-(44) with ``D = 0`` is split exactly as
      ``trace(C X C^T) + trace(Z) <= gamma2``, ``[Z, r W; r W^T, X] >= 0``,
      so ``Z`` is m x m instead of (p+m) x (p+m).
    * Robustness: ``B diag(delta) = H F E2`` with ``H = B S^-1`` (unit-norm
      columns), ``F = diag(delta / eps)`` (``F F^T <= I``, eq. 27) and
      ``E2 = eps S`` acting on ``u`` -- i.e. ``E2 W_n = eps W_n`` in the
      normalized variables.  The scalar ``alpha`` of (35) then multiplies
      ``H H^T``; normalizing the columns is the choice of diagonal scaling
      that weighs all channels alike.  The bound covers every
      ``F F^T <= I`` (not only diagonal F), so it is conservative.
    * Pole placement (19)/(41) is imposed on the nominal closed loop, as in
      the paper; robust stability for all ``delta`` follows from (36)/(45)
      (a Lyapunov inequality for every ``Delta B``).
    * Strict inequalities are ``<= -strict I``; the problem is solved in
      normalized units (``B`` columns, ``Bd / ||Bd||``, ``C / ||C||``) and
      the bounds are scaled back.
    * (40) weighs ``gamma2 / gamma2_ol`` and ``rho / rho_ol``.
    """
    opts = options or SynthesisOptions()
    controller = str(controller).lower()
    if controller not in CONTROLLERS:
        raise ValueError(f"controller: expected one of {CONTROLLERS}, got {controller!r}")
    t0 = time.perf_counter()
    A, B, Bd, C, D, Dd = _plant(model_or_ABBdC)
    n, m, q, p = A.shape[0], B.shape[1], Bd.shape[1], C.shape[0]
    use_h2 = controller in ("h2", "mixed")
    use_hinf = controller in ("hinf", "mixed")
    hinf_effort = (controller == "hinf") if opts.hinf_effort is None else bool(opts.hinf_effort)
    if use_h2 and np.any(Dd != 0):
        raise ValueError("H2 design needs Dd = 0 (the H2 norm is infinite otherwise)")
    eps_s = float(opts.strict)

    # --- normalization (exact change of variables) ---
    s = np.linalg.norm(B, axis=0) if opts.normalize_inputs else np.ones(m)
    s = np.where(s > 0, s, 1.0)
    beta_d = float(np.linalg.norm(Bd, 2)) or 1.0
    beta_c = float(np.linalg.norm(C, 2)) or 1.0
    Bn = B / s
    Bdn = Bd / beta_d
    Cn = C / beta_c
    Dn = D / s / beta_c
    Ddn = Dd / (beta_c * beta_d)
    stable_ol = np.max(np.linalg.eigvals(A).real) < 0
    rho_ol = _hinf_norm(A, Bd, C, Dd) if stable_ol else np.inf
    gamma2_ol = _h2_squared(A, Bd, C) if (stable_ol and not np.any(Dd)) else np.inf
    if opts.r_weight is None:
        if not np.isfinite(rho_ol):
            raise ValueError("r_weight=None needs a stable design model (r_rel * ||G_yw||_inf); "
                             "give r_weight explicitly")
        r = opts.r_rel * rho_ol
    else:
        r = float(opts.r_weight)
    Drn = (r / beta_c) / s  # effort row in normalized units: r u / beta_c = (r / beta_c) S^-1 u_n
    if use_h2 and r == 0 and not np.any(D):
        pass  # cheap control: allowed but warned by the conditioning note in the docstring

    # --- variables, named as in the paper ---
    X = cp.Variable((n, n), symmetric=True)
    W = cp.Variable((m, n))
    gamma2 = cp.Variable(nonneg=True) if use_h2 else None
    rho = cp.Variable(nonneg=True) if use_hinf else None
    alpha = cp.Variable(nonneg=True) if robust else None
    H = Bn  # (25): Delta B = H F E2, H = B S^-1
    E2 = opts.eps  # E2 W_n = eps W_n (E2 = eps I on normalized inputs)

    _N = []

    def robust_N():
        """N >= alpha^-1 (E2 W)^T (E2 W) by [[N, (E2 W)^T], [E2 W, alpha I]] >= 0, shared by
        (45) and (46); this is the Schur step of (35) done once instead of in each LMI."""
        if not _N:
            N = cp.Variable((n, n), symmetric=True)
            E2W = E2 * W
            blk = cp.bmat([[N, E2W.T], [E2W, alpha * np.eye(m)]])
            constraints.append(blk >> 0)
            labels.append(("(35)", -blk))
            _N.append(N)
        return _N[0]

    AX_BW = A @ X + Bn @ W
    xi = AX_BW + AX_BW.T  # (47) / (37) / (39)
    In = np.eye(n)
    constraints = []
    labels = []

    def lmi(expr, label):  # expr <= -strict I
        k = expr.shape[0]
        constraints.append(_sym_expr(expr) << -eps_s * np.eye(k))
        labels.append((label, expr))

    # (17) / (42): X > 0, X >= M I
    M_n = opts.M / beta_d**2
    constraints.append(X >> max(M_n, eps_s) * In)
    labels.append(("(42)" if controller == "mixed" else "(17)", -X + max(M_n, eps_s) * In))

    # (19) / (41): pole placement Re(eig) <= -lam
    if opts.lam is not None:
        lmi(xi + 2 * opts.lam * X, "(41)" if controller == "mixed" else "(19)")

    if use_h2:
        if np.any(D):
            Gz = cp.vstack([Cn @ X + Dn @ W, np.diag(Drn) @ W])
            Z = cp.Variable((p + m, p + m), symmetric=True)
            constraints.append(cp.trace(Z) <= gamma2)  # (12) / (43)
            h2_block = cp.bmat([[-Z, Gz], [Gz.T, -X]])
            lmi(h2_block, "(44)" if controller == "mixed" else "(13)")  # (13) / (44)
        elif not opts.compact:
            Z = cp.Variable((m, m), symmetric=True)
            constraints.append(cp.trace(Cn @ X @ Cn.T) + cp.trace(Z) <= gamma2)  # (12) / (43)
            RW = np.diag(Drn) @ W
            h2_block = cp.bmat([[-Z, RW], [RW.T, -X]])
            constraints.append(h2_block << 0)  # (13) / (44)
            labels.append(("(44)" if controller == "mixed" else "(13)", h2_block))
        else:
            # (12) / (43) with D = 0: trace(Cz X Cz^T) = trace(C X C^T) + sum_i r_i^2 w_i X^-1 w_i^T
            # (w_i row i of W), so Z = diag(z_i) loses nothing and (13) / (44) splits into m
            # Schur blocks [[z_i, r_i w_i], [r_i w_i^T, X]] >= 0 of size n+1 (exact).
            Z = cp.Variable(m, nonneg=True)
            constraints.append(cp.trace(Cn @ X @ Cn.T) + cp.sum(Z) <= gamma2)
            for i in range(m):
                if Drn[i] == 0:
                    continue
                row = Drn[i] * W[i:i + 1, :]
                blk = cp.bmat([[cp.reshape(Z[i], (1, 1), order="C"), row], [row.T, X]])
                constraints.append(blk >> 0)
                labels.append((f"(44)[{i}]" if controller == "mixed" else f"(13)[{i}]", -blk))
        BdBdT = Bdn @ Bdn.T
        if robust and not opts.compact:
            E2W = E2 * W
            blk = cp.bmat([[xi + BdBdT + alpha * (H @ H.T), E2W.T],
                           [E2W, -alpha * np.eye(m)]])
            lmi(blk, "(45)" if controller == "mixed" else "(36)")  # (36) / (45)
        elif robust:
            # (36) / (45) with the Schur block (E2 W)^T alpha^-1 (E2 W) replaced by N (exact)
            lmi(xi + BdBdT + alpha * (H @ H.T) + robust_N(), "(45)" if controller == "mixed" else "(36)")
        else:
            lmi(xi + BdBdT, "(14)")  # (14)

    if use_hinf:
        effort_rows = np.diag(Drn) @ W if hinf_effort else None
        Gi = Cn @ X + Dn @ W
        Ddi = Ddn
        top = xi + alpha * (H @ H.T) if robust else xi
        if opts.compact:
            # Schur blocks with a scalar multiplier are moved into n x n bounds (exact):
            # (r W)^T rho^-1 (r W) <= N_e and (E2 W)^T alpha^-1 (E2 W) <= N
            if hinf_effort:
                N_e = cp.Variable((n, n), symmetric=True)
                blk = cp.bmat([[N_e, effort_rows.T], [effort_rows, rho * np.eye(m)]])
                constraints.append(blk >> 0)
                labels.append(("(18)-effort", -blk))
                top = top + N_e
            if robust:
                top = top + robust_N()
        elif hinf_effort:
            Gi = cp.vstack([Gi, effort_rows])
            Ddi = np.vstack([Ddi, np.zeros((m, q))])
        pz = Gi.shape[0]
        rows = [[top, Bdn, Gi.T],
                [Bdn.T, -rho * np.eye(q), Ddi.T],
                [Gi, Ddi, -rho * np.eye(pz)]]
        if robust and not opts.compact:
            E2W = E2 * W
            rows[0].append(E2W.T)
            rows[1].append(np.zeros((q, m)))
            rows[2].append(np.zeros((pz, m)))
            rows.append([E2W, np.zeros((m, q)), np.zeros((m, pz)), -alpha * np.eye(m)])
        label = "(46)" if controller == "mixed" else ("(38)" if robust else "(18)")
        lmi(cp.bmat(rows), label)  # (18) / (38) / (46)

    # objective: (11), (16) or (40)
    if controller == "h2":
        objective = gamma2  # (11)
    elif controller == "hinf":
        objective = rho  # (16)
    else:
        g2n_ol = gamma2_ol / (beta_c * beta_d) ** 2
        rn_ol = rho_ol / (beta_c * beta_d)
        if not (np.isfinite(g2n_ol) and np.isfinite(rn_ol)):
            g2n_ol = rn_ol = 1.0  # unstable design model: plain normalized weights
        objective = opts.a1 / g2n_ol * gamma2 + opts.a2 / rn_ol * rho  # (40)

    problem = cp.Problem(cp.Minimize(objective), constraints)
    solver = opts.solver.upper()
    kwargs = dict(DEFAULT_SOLVER_OPTIONS[solver])
    kwargs.update(opts.solver_options)
    try:
        problem.solve(solver=solver, **kwargs)
    except cp.error.SolverError as exc:
        raise SynthesisError(f"synthesize({controller}, robust={robust}): solver {solver} "
                             f"failed: {exc}") from exc
    stats = problem.solver_stats
    solve_time = float(stats.solve_time) if stats and stats.solve_time is not None else np.nan
    if problem.status != cp.OPTIMAL:
        raise SynthesisError(f"synthesize({controller}, robust={robust}): solver {solver} "
                             f"returned status {problem.status!r}, no gain")

    # --- verify the certificate in numpy ---
    Xv = _sym(X.value)
    Wv = W.value
    residuals = {}
    for label, expr in labels:
        residuals[label] = _lmax_rel(np.asarray(expr.value))
    bad = {k: v for k, v in residuals.items() if not v <= opts.residual_tol}
    if bad:
        worst = max(bad, key=bad.get)
        raise SynthesisError(
            f"synthesize({controller}, robust={robust}): solver {solver} said optimal but LMI "
            f"{worst} is violated (lambda_max/||F|| = {bad[worst]:.2e} > {opts.residual_tol:g}); "
            "solution inaccurate")
    try:
        Kn = np.linalg.solve(Xv, Wv.T).T  # K_n = W X^-1 (X symmetric)
    except np.linalg.LinAlgError as exc:
        raise SynthesisError(f"synthesize: X is singular: {exc}") from exc
    K = Kn / s[:, None]  # u = S^-1 u_n
    if not np.all(np.isfinite(K)):
        raise SynthesisError("synthesize: gain is not finite")

    scale2 = (beta_c * beta_d) ** 2
    return SynthesisResult(
        K=K, controller=controller, robust=bool(robust),
        gamma2=float(gamma2.value) * scale2 if use_h2 else None,
        rho=float(rho.value) * beta_c * beta_d if use_hinf else None,
        alpha=float(alpha.value) * beta_d**2 if robust else None,
        lam=opts.lam, eps=float(opts.eps) if robust else 0.0, M=float(opts.M),
        r_weight=float(r), hinf_effort=hinf_effort if use_hinf else False,
        objective=float(problem.value),
        gamma2_open_loop=float(gamma2_ol), rho_open_loop=float(rho_ol),
        solver=solver, status=str(problem.status), solve_time_s=solve_time,
        setup_time_s=time.perf_counter() - t0 - (solve_time if np.isfinite(solve_time) else 0),
        residuals=residuals)


def _sym_expr(expr):
    return (expr + expr.T) / 2
