"""H2 / H-infinity / mixed state-feedback synthesis by LMIs (paper sections 3.4-3.6).

The plant is ``x' = A x + B u + Bd w`` with ``u = K x``.  The LMIs are those
of the paper, equations (11)-(19) (nominal), (35)-(39) (robust) and
(40)-(47) (mixed), with the changes listed in :func:`synthesize`'s Notes;
variables are named as in the paper: ``X``, ``W`` (``K = W X^-1``), ``Z``,
``gamma2``, ``rho``, ``alpha``.

Measured (2-core machine, 30-state design models with 38 inputs, 4 attacks,
10 outputs): after the normalization below, SCS at 1e-6 solves the robust
mixed problem in 3-8 s (synthetic stand-in / IEEE-39) and agrees with
Clarabel to 4-5 digits on gamma2 and rho; Clarabel needs 25-110 s (its cost
per iteration grows with the cube of the largest PSD block's svec size, 2346
here).  SCS stalls on some nominal problems of the real model, hence the
'AUTO' fallback.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from typing import Mapping

import cvxpy as cp
import numpy as np
import scipy.linalg

from .errors import DimensionError, SynthesisError
from .linear import LinearModel, as_matrix

CONTROLLERS = ("h2", "hinf", "mixed")

#: Solver settings used unless overridden in ``SynthesisOptions.solver_options``.  SCS's budget
#: is in iterations, not wall time, so whether a design falls back to Clarabel does not depend on
#: the machine's speed: the robust mixed designs converge in 2,475 / 1,900 / 1,000 iterations at
#: order 30 (New England / NPCC at r_rel 0.5 / WECC; 5-6 ms each here) and 5,150 / 1,375 / 1,275
#: at order 60 (50-60 ms each); with the former 15 s limit a slow hour sent NPCC's order-30
#: design to Clarabel (125 s).  (NPCC's order-60 solve ends 1.8e-6 outside LMI (46)'s residual
#: tolerance, and its Clarabel solve outgrows 6 GB.)
DEFAULT_SOLVER_OPTIONS = {
    "SCS": {"eps_abs": 1e-6, "eps_rel": 1e-6, "max_iters": 10000},
    "CLARABEL": {},
    "AUTO": {},
}
#: SCS settings of a sampled-loop design (its PSD blocks are twice the size: 2n instead of n).
SCS_SAMPLED_OPTIONS = {"time_limit_secs": 90.0}
#: Settings of the single retry after an inaccurate SCS solve.
SCS_RETRY_OPTIONS = {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iters": 20000}


@dataclasses.dataclass(frozen=True)
class SynthesisOptions:
    """Tuning of :func:`synthesize`; every field has a default.

    Attributes
    ----------
    lam : float or None
        Pole-placement bound Lambda, 1/s (eq. 19/41): closed-loop
        ``Re(eig(A + B K)) <= -lam``.  ``None`` drops the constraint.  Default 0.1.
    eps : float
        Per-channel input-gain uncertainty of the robust designs: the EVs
        deliver ``(1 + delta_j) u_j`` with ``|delta_j| <= eps``.  Default 0.2.
    M : float
        Lower bound of (42), ``X >= M I``, in the units of ``X`` (state^2 s
        per MW^2).  0 (default) keeps only ``X >= strict I``.  ``M > 0``
        floors ``gamma2`` at ``M ||C||_F^2``: it is a tuning knob.
    r_weight : float or None
        Control-effort weight ``r`` of the performance output
        ``z = [y; r u]``, Hz per MW (Mvar).  ``None`` (default):
        ``r_rel * ||G_yw||_inf`` of the design model.
    r_rel : float
        See ``r_weight``.  Default 0.1: one MW of EV response costs as much
        as a tenth of the worst-case open-loop frequency response to one MW
        of attack.
    a1, a2 : float
        Weights of (40), applied to ``gamma2`` and ``rho`` each divided by
        its open-loop value, so ``a1 = a2`` weighs equal relative improvement.
    hinf_effort : bool or None
        Include ``r u`` in the H-infinity channel.  ``None`` (default): yes
        for 'hinf' (without it the problem is cheap control and unbounded),
        no for 'mixed' (the paper's (46) has ``y`` only; the H2 channel
        already prices the effort).
    hinf_reg : float
        'hinf' only.  The H-inf optimum is not unique and solvers return an
        arbitrary point of the optimal face (measured on a 30-state model:
        ||K|| from 3e3 to 3e5 for the same rho).  With ``hinf_reg > 0``
        (default 1e-3) the objective is ``rho / rho_ol + hinf_reg * gamma2 /
        gamma2_ol`` (H2 of ``[y; r u]``), which picks a moderate gain; measured
        cost: rho 0.5 % above its infimum, ||K|| 76.  (A two-step backoff --
        minimize rho, then the H2 norm at ``rho <= 1.02 rho_opt`` -- gave a
        similar gain but took 20 s with SCS.)  0 gives the pure (16).
    normalize_inputs : bool
        Scale the columns of ``B`` to unit norm, ``u_n = S u``,
        ``K = S^-1 W_n X^-1`` (default True); exact change of variables.
    compact : bool
        Default True: the Schur blocks with a scalar multiplier,
        ``(E2 W)^T alpha^-1 (E2 W)`` and (for 'hinf') ``(r W)^T rho^-1
        (r W)``, are bounded once by an n x n variable instead of being
        repeated as m extra rows of each LMI.  Exact; False builds the
        paper's block matrices literally (kept to cross-check).
    strict : float
        Margin of the strict inequalities, ``<= -strict I`` on the
        normalized problem.  Default 1e-7.
    solver : {'AUTO', 'SCS', 'CLARABEL'}
        Default 'AUTO': SCS at 1e-6 (at most 10,000 iterations), and if that solve is not
        accepted (status or residual check), Clarabel.  Measured on the
        IEEE-39 model reduced to 30 states: robust designs converge in SCS
        (mixed robust 8 s), the nominal mixed and H-inf problems stall near
        1e-3 residuals in SCS and are finished by Clarabel (25-75 s).
    solver_options : mapping
        Extra keyword arguments for ``cvxpy.Problem.solve`` (first attempt),
        merged over :data:`DEFAULT_SOLVER_OPTIONS`.
    residual_tol : float
        Largest accepted ``lambda_max(F) / ||F||_2`` of each LMI ``F <= 0``
        recomputed in numpy from the solver's variables.  Default 1e-6.
    retry : bool
        With ``solver='SCS'``: after a solve that fails the residual check or
        returns 'optimal_inaccurate', solve once more (cold) with
        :data:`SCS_RETRY_OPTIONS` before raising.  With 'AUTO' this is the
        Clarabel fallback.  Default True.
    frame_period_s : float or None
        ``None`` (default): continuous-time design, ``u(t) = K x(t)``.  A
        period ``T > 0``, seconds: design for the loop that runs, the plant
        sampled with a zero-order hold at the PMU frame period and
        ``u_k = K x_k`` held over each frame (discrete-time LMIs, see
        :func:`synthesize` Notes).  ``lam`` then bounds the spectral radius
        of ``Phi + Gamma K`` by ``exp(-lam T)``.
    """

    lam: float | None = 0.1
    eps: float = 0.2
    M: float = 0.0
    r_weight: float | None = None
    r_rel: float = 0.1
    a1: float = 1.0
    a2: float = 1.0
    hinf_effort: bool | None = None
    hinf_reg: float = 1e-3
    normalize_inputs: bool = True
    compact: bool = True
    strict: float = 1e-7
    solver: str = "AUTO"
    solver_options: Mapping = dataclasses.field(default_factory=dict)
    residual_tol: float = 1e-6
    retry: bool = True
    frame_period_s: float | None = None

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
            raise ValueError(f"a1, a2: expected non-negative, not both zero, "
                             f"got {self.a1}, {self.a2}")
        if not self.hinf_reg >= 0:
            raise ValueError(f"hinf_reg: expected >= 0, got {self.hinf_reg}")
        if str(self.solver).upper() not in DEFAULT_SOLVER_OPTIONS:
            raise ValueError(f"solver: expected one of {sorted(DEFAULT_SOLVER_OPTIONS)}, "
                             f"got {self.solver!r}")
        if not (self.strict >= 0 and self.residual_tol > 0):
            raise ValueError("strict must be >= 0 and residual_tol > 0")
        if self.frame_period_s is not None and not (0 < self.frame_period_s < 10):
            raise ValueError(f"frame_period_s: expected None or a period in (0, 10) s, "
                             f"got {self.frame_period_s}")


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
        Hz^2 s per MW^2 (None if there was no H2 part).
    rho : float or None
        LMI bound on the H-inf norm from ``w`` to ``z_inf`` (``[y; r u]`` if
        ``hinf_effort`` else ``y``), Hz per MW (None if no H-inf part).
    alpha : float or None
        S-procedure multiplier of (35) (robust only), in the units of X.
    lam, eps, M, r_weight : float
        Design parameters used (``r_weight`` resolved from ``r_rel``;
        ``eps`` is 0 for nominal designs).
    hinf_effort : bool
        Whether ``z_inf`` includes ``r u``.
    objective : float
        Optimal value of the (normalized) objective of the last solve.
    gamma2_open_loop, rho_open_loop : float
        Squared H2 and H-inf norm of ``w -> y`` with ``K = 0`` (inf if
        ``A`` is not Hurwitz).
    solver, status : str
        Solver that produced the accepted solution, and its status ('optimal').
    solve_time_s : float
        Solver wall time summed over solves (cvxpy ``solver_stats``), seconds.
    setup_time_s : float
        Everything else (normalization, cvxpy compilation, checks), seconds.
    n_solves : int
        Solver calls made (1, or 2 after a retry / fallback).
    residuals : dict of str to float
        For each LMI, keyed by the paper's equation number, ``lambda_max(F) /
        ||F||_2`` of ``F <= 0`` recomputed in numpy (negative = holds).
    frame_period_s : float or None
        Sample period of a discrete-time design (None: continuous).  The
        bounds are then those of the sampled loop: ``rho`` on its H-inf norm
        (Hz per MW), ``gamma2`` on its squared H2 norm over ``T`` (the
        continuous-time units, so both designs compare).  Its objective (40)
        weighs ``gamma2 / gamma2_ol`` and ``(rho / rho_ol)^2`` (the sampled
        H-inf LMI is affine in ``rho^2``).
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
    n_solves: int
    residuals: dict
    frame_period_s: float | None = None


@dataclasses.dataclass
class _Scaled:
    """The plant in normalized units (see ``synthesize`` Notes)."""

    A: np.ndarray
    Bn: np.ndarray
    Bdn: np.ndarray
    Cn: np.ndarray
    Dn: np.ndarray
    Ddn: np.ndarray
    Drn: np.ndarray  # (m,) effort weights on u_n
    s: np.ndarray  # (m,) column norms of B
    beta_c: float
    beta_d: float
    dt: float | None = None  # sample period of a discrete-time design (A, Bn, Bdn sampled)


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


def hinf_norm(A, B, C, D) -> float:
    """H-infinity norm of a stable ``ss(A, B, C, D)`` (SLICOT AB13DD via python-control)."""
    import control
    return float(control.linfnorm(control.ss(A, B, C, D), tol=1e-9)[0])


def h2_norm_squared(A, B, C) -> float:
    """Squared H2 norm of a stable, strictly proper ``ss(A, B, C, 0)``: ``trace(C P C^T)``."""
    P = scipy.linalg.solve_continuous_lyapunov(A, -B @ B.T)
    return float(np.trace(C @ P @ C.T))


def sampled_plant(A, B, Bd, dt_s: float):
    """Zero-order hold of ``x' = A x + B u + Bd w`` at ``dt_s``: ``(Phi, Gamma, Gamma_d)``."""
    from .linear import c2d_zoh
    Phi, G = c2d_zoh(A, np.hstack([B, Bd]), dt_s)
    return Phi, G[:, :B.shape[1]], G[:, B.shape[1]:]


def hinf_norm_sampled(Phi, Gd, C, D, dt_s: float) -> float:
    """H-infinity norm of a Schur ``ss(Phi, Gd, C, D, dt)`` (AB13DD), Hz per MW."""
    import control
    return float(control.linfnorm(control.ss(Phi, Gd, C, D, dt_s), tol=1e-9)[0])


def h2_norm_squared_sampled(Phi, Gd, C, dt_s: float) -> float:
    """The squared H2 norm of ``ss(Phi, Gd, C, 0, T)`` over ``T``: the continuous-time units.

    ``trace(C P C^T) / T`` with ``P = Phi P Phi^T + Gd Gd^T``; as ``T -> 0`` it tends to the
    squared H2 norm of the continuous plant (``Gd ~ T Bd``).
    """
    P = scipy.linalg.solve_discrete_lyapunov(Phi, Gd @ Gd.T)
    return float(np.trace(C @ P @ C.T)) / dt_s


def _lmax_rel(F: np.ndarray) -> float:
    F = (F + F.T) / 2
    ev = np.linalg.eigvalsh(F)
    return float(ev[-1] / max(np.abs(ev).max(), 1e-300))


def _build(sc: _Scaled, use_h2: bool, use_hinf: bool, robust: bool, hinf_effort: bool,
           objective: str, opts: SynthesisOptions, eq: dict,
           ol: tuple[float, float] = (1.0, 1.0)):
    """Assemble the cvxpy problem; return (problem, variables, labelled LMI expressions)."""
    A, Bn, Bdn, Cn, Dn, Ddn, Drn = sc.A, sc.Bn, sc.Bdn, sc.Cn, sc.Dn, sc.Ddn, sc.Drn
    n, m, q, p = A.shape[0], Bn.shape[1], Bdn.shape[1], Cn.shape[0]
    strict = float(opts.strict)

    # variables, named as in the paper
    X = cp.Variable((n, n), symmetric=True)
    W = cp.Variable((m, n))
    gamma2 = cp.Variable(nonneg=True) if use_h2 else None
    rho = cp.Variable(nonneg=True) if use_hinf else None
    alpha = cp.Variable(nonneg=True) if robust else None
    H = Bn  # (25): Delta B = H F E2 with H = B S^-1, F = diag(delta / eps)
    E2 = opts.eps  # (25): E2 = eps S on u, i.e. E2 W_n = eps W_n

    constraints = []
    labels = []  # (equation, expression F that must satisfy F <= 0)

    def lmi(expr, label):  # expr <= -strict I  (strict inequality)
        k = expr.shape[0]
        constraints.append((expr + expr.T) / 2 << -strict * np.eye(k))
        labels.append((label, expr))

    def psd(expr, label):  # expr >= 0
        constraints.append((expr + expr.T) / 2 >> 0)
        labels.append((label, -expr))

    shared = {}

    def robust_N():
        # (35): N >= alpha^-1 (E2 W)^T (E2 W)  <=>  [[N, (E2 W)^T], [E2 W, alpha I]] >= 0,
        # built once and shared by (45) and (46) (exact; saves m rows in each)
        if "N" not in shared:
            shared["N"] = N = cp.Variable((n, n), symmetric=True)
            E2W = E2 * W
            psd(cp.bmat([[N, E2W.T], [E2W, alpha * np.eye(m)]]), "(35)")
        return shared["N"]

    AX_BW = A @ X + Bn @ W
    xi = AX_BW + AX_BW.T  # (47), also Lambda_2 of (39)
    In = np.eye(n)
    dt = sc.dt
    if dt is not None:
        return _build_discrete(sc, use_h2, use_hinf, robust, hinf_effort, objective, opts, eq,
                               ol, (X, W, gamma2, rho, alpha), AX_BW, lmi, psd, robust_N,
                               constraints, labels)

    # (17) / (42): X > 0 and X >= M I
    M_n = opts.M / sc.beta_d**2
    lmi(M_n * In - X, eq["X"])  # X >= (M + strict) I

    # (19) / (41): Re(eig(A + B K)) <= -lam
    if opts.lam is not None:
        lmi(xi + 2 * opts.lam * X, eq["pole"])

    if use_h2:
        effort = np.diag(Drn) @ W
        if np.any(Dn):
            G2 = cp.vstack([Cn @ X + Dn @ W, effort])
            Z = cp.Variable((p + m, p + m), symmetric=True)
            constraints.append(cp.trace(Z) <= gamma2)  # (12) / (43)
            psd(cp.bmat([[Z, G2], [G2.T, X]]), eq["h2"])  # (13) / (44)
        else:
            # (12) / (43) with D = 0: trace(Cz X Cz^T) = trace(C X C^T) + trace(r W X^-1 W^T r)
            # exactly, so Z only carries the effort part (m x m instead of (p+m) x (p+m))
            Z = cp.Variable((m, m), symmetric=True)
            constraints.append(cp.trace(Cn @ X @ Cn.T) + cp.trace(Z) <= gamma2)
            psd(cp.bmat([[Z, effort], [effort.T, X]]), eq["h2"])  # (13) / (44)
        BdBdT = Bdn @ Bdn.T
        if robust and opts.compact:
            lmi(xi + BdBdT + alpha * (H @ H.T) + robust_N(), eq["h2rob"])  # (36) / (45)
        elif robust:
            E2W = E2 * W
            lmi(cp.bmat([[xi + BdBdT + alpha * (H @ H.T), E2W.T],
                         [E2W, -alpha * np.eye(m)]]), eq["h2rob"])  # (36) / (45)
        else:
            lmi(xi + BdBdT, eq["h2lyap"])  # (14)

    if use_hinf:
        Gi = Cn @ X + Dn @ W
        Ddi = Ddn
        top = xi + alpha * (H @ H.T) if robust else xi
        effort = np.diag(Drn) @ W
        if opts.compact:
            if hinf_effort:
                # (r W)^T rho^-1 (r W) <= N_e, the effort rows of (18) moved out (exact)
                N_e = cp.Variable((n, n), symmetric=True)
                psd(cp.bmat([[N_e, effort.T], [effort, rho * np.eye(m)]]), eq["hinf"] + "-effort")
                top = top + N_e
            if robust:
                top = top + robust_N()
        elif hinf_effort:
            Gi = cp.vstack([Gi, effort])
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
        lmi(cp.bmat(rows), eq["hinf"])  # (18) / (38) / (46)

    return _finish(objective, opts, ol, (X, W, gamma2, rho, alpha), constraints, labels)


def _finish(objective, opts, ol, variables, constraints, labels):
    X, W, gamma2, rho, alpha = variables
    if objective == "h2":
        obj = gamma2  # (11)
    elif objective == "hinf":
        obj = rho  # (16)
    else:
        obj = opts.a1 / ol[0] * gamma2 + opts.a2 / ol[1] * rho  # (40)
    problem = cp.Problem(cp.Minimize(obj), constraints)
    return problem, dict(X=X, W=W, gamma2=gamma2, rho=rho, alpha=alpha), labels


def _build_discrete(sc: _Scaled, use_h2, use_hinf, robust, hinf_effort, objective, opts, eq, ol,
                    variables, AX_BW, lmi, psd, robust_N, constraints, labels):
    """The sampled-loop counterparts of (13)-(19) and (36)-(46), in delta form.

    ``sc.A``, ``sc.Bn``, ``sc.Bdn`` are ``Phi``, ``Gamma S^-1``, ``Gamma_d / beta_d`` of the
    zero-order hold at ``T = sc.dt``.  With ``A_T = (Phi - I) / T``, ``B_T = Gamma_n / T``,
    ``Bd_T = Gamma_d / T`` and ``Y = A_T X + B_T W`` (so ``(Phi + Gamma K) X = X + T Y``) each
    discrete-time inequality is divided by ``T``: it is then the continuous-time LMI of the
    paper plus ``O(T)`` terms (Schur blocks in ``-X / T``), which keeps the problem as well
    conditioned as the continuous one (the plain ``Phi X Phi^T - X`` forms differ by 1e-3 of
    their terms at 10 ms frames and stall SCS).
    """
    X, W, gamma2, rho, alpha = variables
    A, Bn, Bdn, Cn, Drn = sc.A, sc.Bn, sc.Bdn, sc.Cn, sc.Drn
    n, m, q, p = A.shape[0], Bn.shape[1], Bdn.shape[1], Cn.shape[0]
    T = sc.dt
    In = np.eye(n)
    A_T, B_T, Bd_T = (A - In) / T, Bn / T, Bdn / T
    Y = A_T @ X + B_T @ W
    H = B_T  # (25) on the sampled input matrix: Delta B_T = H F E2
    N = robust_N() if robust else None  # (35): N >= alpha^-1 (E2 W)^T (E2 W)
    unc = alpha * (H @ H.T) if robust else 0

    # (17) / (42): X >= M I
    lmi(opts.M / sc.beta_d**2 * In - X, eq["X"])

    # (19) / (41) sampled: spectral radius of Phi + Gamma K <= r = exp(-lam T):
    #   (X + T Y) X^-1 (.)^T < r^2 X  <=>  [[Y + Y^T + (1 - r^2) / T X, Y], [Y^T, -X / T]] < 0
    if opts.lam is not None:
        c = (1.0 - np.exp(-2.0 * opts.lam * T)) / T
        lmi(cp.bmat([[Y + Y.T + c * X, Y], [Y.T, -X / T]]), eq["pole"])

    if use_h2:
        # (12)-(13) / (43)-(44) unchanged: X bounds the Gramian of Gamma_d / sqrt(T)
        effort = np.diag(Drn) @ W
        Z = cp.Variable((m, m), symmetric=True)
        constraints.append(cp.trace(Cn @ X @ Cn.T) + cp.trace(Z) <= gamma2)
        psd(cp.bmat([[Z, effort], [effort.T, X]]), eq["h2"])
        # (14) / (36) / (45): (X + T Y) X^-1 (.)^T - X + Gamma_d Gamma_d^T / T < 0, over T:
        #   [[Y + Y^T + Bd_T Bd_T^T, Y], [Y^T, -X / T]] < 0; robust: + alpha H H^T in (1,1)
        #   and J N J^T with J = [I; I] (Delta enters Y in both blocks)
        rows = [[Y + Y.T + Bd_T @ Bd_T.T + unc, Y], [Y.T, -X / T]]
        if robust:
            rows = [[rows[0][0] + N, rows[0][1] + N], [rows[1][0] + N, rows[1][1] + N]]
        lmi(cp.bmat(rows), eq["h2rob"] if robust else eq["h2lyap"])

    if use_hinf:
        # (18) / (38) / (46): dual discrete bounded-real lemma with rho2 = rho^2,
        #   [[Phi_c X Phi_c^T - X + Gd Gd^T, Phi_c X C^T], [., C X C^T - rho2 I]] < 0,
        # with X -> T X (a valid choice of the Lyapunov variable) and divided by T:
        #   [[Y + Y^T + Bd_T Bd_T^T, (X + T Y) C^T, Y], [., T C X C^T - rho2 I, 0],
        #    [Y^T, 0, -X / T]] < 0;  robust: + alpha H H^T and J N J^T, J = [I; T C; I]
        # the variable 'rho' is rho2 / rho2_open_loop (O(1): rho2 itself is ~1e-6 here)
        TC = T * Cn
        rho2 = rho * ol[1]
        rows = [[Y + Y.T + Bd_T @ Bd_T.T + unc, (X + T * Y) @ Cn.T, Y],
                [Cn @ (X + T * Y).T, TC @ X @ Cn.T - rho2 * np.eye(p), np.zeros((p, n))],
                [Y.T, np.zeros((n, p)), -X / T]]
        if robust:
            J = [In, TC, In]
            rows = [[rows[a][b] + J[a] @ N @ J[b].T for b in range(3)] for a in range(3)]
        lmi(cp.bmat(rows), eq["hinf"])
    return _finish(objective, opts, (ol[0], 1.0), variables, constraints, labels)


def _solve(problem, labels, opts: SynthesisOptions, what: str):
    """Solve, check status and residuals, fall back / retry once.

    Returns (residuals, solver used, solve time summed, number of solves)."""
    solver = str(opts.solver).upper()
    sampled = opts.frame_period_s is not None
    # AUTO: SCS, then Clarabel; for a sampled-loop design Clarabel alone (measured on the
    # 30-state IEEE-39 model: SCS stalls at 1e-4 residuals within 90 s; Clarabel 4-5 min)
    first = ("CLARABEL" if sampled else "SCS") if solver == "AUTO" else solver
    base = dict(DEFAULT_SOLVER_OPTIONS[first])
    if first == "SCS" and sampled:
        base.update(SCS_SAMPLED_OPTIONS)
    attempts = [(first, dict(base, **opts.solver_options))]
    if opts.retry and solver == "SCS":
        attempts.append(("SCS", dict(attempts[0][1], **SCS_RETRY_OPTIONS)))
    elif opts.retry and solver == "AUTO" and not sampled:
        attempts.append(("CLARABEL", dict(DEFAULT_SOLVER_OPTIONS["CLARABEL"])))
    total = 0.0
    failures = []
    for k, (name, kwargs) in enumerate(attempts):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # inaccurate: handled below
                problem.solve(solver=name, **kwargs)
        except cp.error.SolverError as exc:
            failures.append(f"solver {name} failed: {exc}")
            continue
        stats = problem.solver_stats
        total += float(stats.solve_time) if stats and stats.solve_time is not None else 0.0
        status = problem.status
        if status in (cp.INFEASIBLE, cp.UNBOUNDED):
            raise SynthesisError(f"{what}: solver {name} returned status {status!r}: the LMIs "
                                 "have no solution for these options (try a smaller lam or eps)")
        # 'optimal_inaccurate' is accepted from the last attempt (or any attempt of a
        # sampled-loop design) when every LMI holds in numpy: the point is then feasible, so
        # its gamma2 / rho are valid bounds (verify_gain checks them), only perhaps not minimal
        last = k == len(attempts) - 1 or opts.frame_period_s is not None
        if status != cp.OPTIMAL and not (status == cp.OPTIMAL_INACCURATE and last):
            failures.append(f"solver {name} returned status {status!r}")
            continue
        residuals = {label: _lmax_rel(np.asarray(expr.value)) for label, expr in labels}
        bad = {key: v for key, v in residuals.items() if not v <= opts.residual_tol}
        if not bad:
            return residuals, name, total, k + 1
        worst = max(bad, key=bad.get)
        failures.append(f"solver {name} said optimal but LMI {worst} is violated "
                        f"(lambda_max/||F|| = {bad[worst]:.2e} > {opts.residual_tol:g})")
    raise SynthesisError(f"{what}: {'; '.join(failures)}; no gain returned")


def synthesize(model_or_ABBdC, controller: str = "mixed", robust: bool = False,
               options: SynthesisOptions | None = None) -> SynthesisResult:
    """State-feedback gain ``K`` (``u = K x``) from the paper's LMIs.

    Parameters
    ----------
    model_or_ABBdC : LinearModel or tuple
        Design model (normally the reduced one), or ``(A, B, Bd, C)`` /
        ``(A, B, Bd, C, D, Dd)``: ``A`` (n, n) 1/s, ``B`` (n, m) per MW,
        ``Bd`` (n, q) per MW, ``C`` (p, n) Hz per state unit.
    controller : {'h2', 'hinf', 'mixed'}
        Objective (11), (16) or (40).
    robust : bool
        Use (36) / (38) / (45)-(46): guaranteed for ``B diag(1 + delta)``,
        ``|delta_j| <= options.eps``.
    options : SynthesisOptions, optional

    Returns
    -------
    SynthesisResult

    Raises
    ------
    ValueError
        Unknown controller or bad options; H2 part with ``Dd != 0``.
    SynthesisError
        Status not 'optimal' (infeasible, unbounded, inaccurate, solver
        error), an LMI residual above ``options.residual_tol`` (after the
        retry), or a non-finite gain.  A gain is never returned silently.

    Notes
    -----
    Deliberate departures from the paper:

    * Performance output ``z = [C x + D u; r u]`` (H2 always; H-inf for
      'hinf').  With ``D = 0`` (this grid) the paper's problems are
      cheap-control problems whose infimum needs ``||K|| -> inf``; the effort
      row makes the optimum finite without bounds on ``W`` or ``X``.
    * Robustness: ``B diag(delta) = H F E2`` with ``H = B S^-1`` (unit-norm
      columns, ``S = diag(||b_j||)``), ``F = diag(delta_j / eps)``
      (``F F^T <= I``, eq. 27) and ``E2 = eps S``, i.e. ``E2 W_n = eps W_n``
      for the normalized ``W_n``.  (35) then bounds ``Delta B W + (.)^T`` by
      ``alpha H H^T + alpha^-1 eps^2 W_n^T W_n``; it holds for every
      ``||F|| <= 1`` (not only diagonal ``F``), so it is conservative.
      Normalizing the columns is the choice of diagonal scaling that weighs
      every channel alike.
    * Pole placement (19)/(41) is on the nominal loop, as in the paper;
      robust stability follows from (36)/(45) (a common Lyapunov inequality).
    * Strict inequalities are ``<= -strict I``.  The problem is solved with
      ``B S^-1``, ``Bd / ||Bd||_2``, ``C / ||C||_2`` and the bounds scaled back.
    * (40) minimizes ``a1 gamma2 / gamma2_ol + a2 rho / rho_ol``.
    """
    opts = options or SynthesisOptions()
    controller = str(controller).lower()
    if controller not in CONTROLLERS:
        raise ValueError(f"controller: expected one of {CONTROLLERS}, got {controller!r}")
    robust = bool(robust)
    t0 = time.perf_counter()
    A, B, Bd, C, D, Dd = _plant(model_or_ABBdC)
    m = B.shape[1]
    use_h2 = controller in ("h2", "mixed")
    use_hinf = controller in ("hinf", "mixed")
    hinf_effort = (controller == "hinf") if opts.hinf_effort is None else bool(opts.hinf_effort)
    if controller == "hinf" and opts.hinf_reg > 0:
        use_h2 = True  # regularizing H2 term, see SynthesisOptions.hinf_reg
    if use_h2 and np.any(Dd != 0):
        raise ValueError("H2 design needs Dd = 0 (the H2 norm is infinite otherwise)")

    stable_ol = bool(np.max(np.linalg.eigvals(A).real) < 0)
    rho_ol = hinf_norm(A, Bd, C, Dd) if stable_ol else np.inf
    gamma2_ol = h2_norm_squared(A, Bd, C) if (stable_ol and not np.any(Dd)) else np.inf
    if opts.r_weight is None:
        if not stable_ol:
            raise ValueError("r_weight=None needs a Hurwitz design model (r = r_rel ||G_yw||_inf); "
                             "give r_weight explicitly")
        r = opts.r_rel * rho_ol
    else:
        r = float(opts.r_weight)

    dt = opts.frame_period_s
    if dt is not None and use_hinf and (hinf_effort or np.any(D) or np.any(Dd)):
        raise ValueError("sampled-loop (frame_period_s) H-inf design supports the H-inf channel "
                         "w -> y with D = Dd = 0 only ('mixed' or 'h2'); design 'hinf' in "
                         "continuous time")
    if dt is not None:
        # the loop that runs: ZOH plant at the frame period, bounds in its norms
        A, B, Bd = sampled_plant(A, B, Bd, dt)
        stable_ol = bool(np.max(np.abs(np.linalg.eigvals(A))) < 1)
        rho_ol = hinf_norm_sampled(A, Bd, C, Dd, dt) if stable_ol else np.inf
        gamma2_ol = (h2_norm_squared_sampled(A, Bd, C, dt)
                     if (stable_ol and not np.any(Dd)) else np.inf)

    # normalization (exact change of variables); sampled: of the delta-form Gamma / T, Gamma_d / T
    per = 1.0 if dt is None else dt
    s = np.linalg.norm(B / per, axis=0) if opts.normalize_inputs else np.ones(m)
    s = np.where(s > 0, s, 1.0)
    beta_d = float(np.linalg.norm(Bd / per, 2)) or 1.0
    beta_c = float(np.linalg.norm(C, 2)) or 1.0
    sc = _Scaled(A=A, Bn=B / s, Bdn=Bd / beta_d, Cn=C / beta_c, Dn=D / s / beta_c,
                 Ddn=Dd / (beta_c * beta_d), Drn=(r / beta_c) / s, s=s,
                 beta_c=beta_c, beta_d=beta_d, dt=dt)
    scale = beta_c * beta_d
    ol = (gamma2_ol / scale**2, rho_ol / scale) if stable_ol else (1.0, 1.0)
    if dt is not None:
        ol = (ol[0], ol[1]**2)  # the sampled H-inf LMI bounds rho^2, normalized by this

    mixed = controller == "mixed"
    eq = {"X": "(42)" if mixed else "(17)", "pole": "(41)" if mixed else "(19)",
          "h2": "(44)" if mixed else "(13)", "h2rob": "(45)" if mixed else "(36)",
          "h2lyap": "(14)", "hinf": "(46)" if mixed else ("(38)" if robust else "(18)")}
    what = f"synthesize({controller}, robust={robust})"

    objective = controller
    if controller == "hinf" and use_h2:
        objective = "mixed"
        opts = dataclasses.replace(opts, a1=opts.hinf_reg, a2=1.0)
    problem, v, labels = _build(sc, use_h2, use_hinf, robust, hinf_effort, objective, opts, eq,
                                ol=ol)
    residuals, used, solve_time, n_solves = _solve(problem, labels, opts, what)

    Xv = (v["X"].value + v["X"].value.T) / 2
    try:
        Kn = np.linalg.solve(Xv, v["W"].value.T).T  # K_n = W X^-1
    except np.linalg.LinAlgError as exc:
        raise SynthesisError(f"{what}: X is singular: {exc}") from exc
    K = Kn / s[:, None]  # K = S^-1 W_n X^-1
    if not np.all(np.isfinite(K)):
        raise SynthesisError(f"{what}: gain is not finite")
    has_h2 = v["gamma2"] is not None
    return SynthesisResult(
        K=K, controller=controller, robust=robust,
        gamma2=float(v["gamma2"].value) * scale**2 if has_h2 else None,
        rho=(float(v["rho"].value) if dt is None else float(np.sqrt(v["rho"].value * ol[1])))
        * scale if use_hinf else None,
        alpha=float(v["alpha"].value) * beta_d**2 if robust else None,
        lam=opts.lam, eps=float(opts.eps) if robust else 0.0, M=float(opts.M),
        r_weight=float(r), hinf_effort=hinf_effort if use_hinf else False,
        objective=float(problem.value),
        gamma2_open_loop=float(gamma2_ol), rho_open_loop=float(rho_ol),
        solver=used, status=str(problem.status),
        solve_time_s=solve_time, setup_time_s=time.perf_counter() - t0 - solve_time,
        n_solves=n_solves, residuals=residuals,
        frame_period_s=None if dt is None else float(dt))
