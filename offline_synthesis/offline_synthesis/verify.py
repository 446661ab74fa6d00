"""Verification of a state-feedback gain, independent of the LMIs that produced it.

Nothing here reads the LMI variables: the closed loop is rebuilt from the
model and ``K`` and its norms are computed by SLICOT (through
python-control): AB13BD for H2, AB13DD for H-infinity.
"""

from __future__ import annotations

import dataclasses
import math

import control
import numpy as np

from .errors import DimensionError
from .linear import LinearModel, as_matrix, c2d_zoh
from .observer import discrete_observer


@dataclasses.dataclass(frozen=True)
class VerificationResult:
    """Every figure of :func:`verify_gain`; ``passed`` is the verdict.

    Attributes
    ----------
    spectral_abscissa : float
        ``max Re eig(A + B K)`` of the design model, 1/s.
    lam : float or None
        Required bound: ``spectral_abscissa <= -lam`` (within ``pole_tol``).
    h2_norm, gamma2_bound : float or None
        Closed-loop H2 norm of ``w -> [y; r u]`` (Hz sqrt(s) per MW) and the
        LMI bound on its square; checked ``h2_norm**2 <= gamma2 (1 + rtol)``.
    hinf_norm, rho_bound : float or None
        Closed-loop H-inf norm of ``w -> z_inf`` (Hz per MW) and its bound.
    hinf_open_loop : float
        ``||G_yw||_inf`` of the design model with ``K = 0`` (inf if unstable).
    mc_levels : tuple of float
        Input-gain perturbation levels: ``B diag(1 + delta)``, ``delta_j``
        uniform in ``[-level, level]``.
    mc_fraction_stable, mc_worst_abscissa : tuple of float
        Per level: share of Hurwitz draws, largest spectral abscissa (1/s).
    mc_draws, mc_seed : int
        Draws per level; seed of the ``numpy.random.Generator``.
    design_eps : float
        Uncertainty the gain was designed for (0 if nominal): at levels
        ``<= design_eps`` every draw must be stable.
    full_loop_abscissa : float or None
        Observer-based loop on the full model (plant full order, observer and
        ``K`` on the reduced model), 1/s.
    discrete_loop_radius : float or None
        Same loop with the plant sampled (ZOH) and the observer run on frames
        of ``frame_period_s``: spectral radius (must be < 1).
    full_hinf_open_loop, full_hinf_closed_loop : float or None
        ``||w -> y||_inf`` of the full model without and with the
        observer-based controller, Hz per MW.
    passed : bool
    failures : tuple of str
        One line per failed check.
    design_frame_period_s : float or None
        Sample period of a sampled-loop design (:class:`lmi.SynthesisOptions`
        ``frame_period_s``): the design-model checks (poles, norms, Monte Carlo)
        are then made on the ZOH-sampled design model (``spectral_abscissa`` is
        ``log(spectral radius) / T``).  None: continuous design.
    delays_s, delay_radii : tuple of float
        Command-to-EV delays checked on the sampled full loop
        (:func:`discrete_loop_matrix`) and its spectral radius at each (< 1 required).
    sampled_hinf_open_loop, sampled_hinf_closed_loop : float or None
        ``||w -> y||_inf`` of the full model sampled at ``frame_period_s`` (w held over
        each frame), without and with the observer-based controller as it runs, Hz per MW.
    """

    controller: str
    robust: bool
    spectral_abscissa: float
    lam: float | None
    pole_ok: bool
    h2_norm: float | None
    gamma2_bound: float | None
    h2_ok: bool
    hinf_norm: float | None
    rho_bound: float | None
    hinf_ok: bool
    hinf_open_loop: float
    gain_norm: float
    mc_levels: tuple
    mc_fraction_stable: tuple
    mc_worst_abscissa: tuple
    mc_draws: int
    mc_seed: int
    design_eps: float
    mc_ok: bool
    full_loop_abscissa: float | None
    discrete_loop_radius: float | None
    frame_period_s: float | None
    full_hinf_open_loop: float | None
    full_hinf_closed_loop: float | None
    full_ok: bool
    passed: bool
    failures: tuple
    design_frame_period_s: float | None = None
    delays_s: tuple = ()
    delay_radii: tuple = ()
    sampled_hinf_open_loop: float | None = None
    sampled_hinf_closed_loop: float | None = None

    def to_dict(self) -> dict:
        """Plain JSON-serializable dict (inf/nan become strings)."""
        def clean(v):
            if isinstance(v, (tuple, list)):
                return [clean(x) for x in v]
            if isinstance(v, (float, np.floating)):
                v = float(v)
                return v if math.isfinite(v) else str(v)
            if isinstance(v, np.bool_):
                return bool(v)
            return v
        return {f.name: clean(getattr(self, f.name)) for f in dataclasses.fields(self)}


def spectral_abscissa(A) -> float:
    """``max Re eig(A)``, 1/s."""
    return float(np.max(np.linalg.eigvals(np.asarray(A, dtype=float)).real))


def closed_loop_h2(A, B, Bd, Cz, Dz, K) -> float:
    """H2 norm of ``w -> Cz x + Dz u`` with ``u = K x`` (SLICOT AB13BD); inf if unstable."""
    Acl = A + B @ K
    if spectral_abscissa(Acl) >= 0:
        return math.inf
    return float(control.norm(control.ss(Acl, Bd, Cz + Dz @ K, 0), p=2))


def closed_loop_hinf(A, B, Bd, Cz, Dz, Dzw, K) -> float:
    """H-inf norm of ``w -> Cz x + Dz u + Dzw w`` with ``u = K x`` (AB13DD); inf if unstable."""
    Acl = A + B @ K
    if spectral_abscissa(Acl) >= 0:
        return math.inf
    return float(control.linfnorm(control.ss(Acl, Bd, Cz + Dz @ K, Dzw), tol=1e-9)[0])


def perturbed_abscissae(A, B, K, level: float, n_draws: int, rng: np.random.Generator,
                        abscissa=spectral_abscissa):
    """``abscissa(A + B diag(1 + delta) K)`` for ``n_draws`` uniform draws (default: spectral
    abscissa, 1/s)."""
    m = B.shape[1]
    out = np.empty(n_draws)
    for i in range(n_draws):
        delta = rng.uniform(-level, level, size=m)
        out[i] = abscissa(A + (B * (1 + delta)) @ K)
    return out


def _sampled_h2(Phi, Gam, Gd, Cz, Dz, K, dt_s: float) -> float:
    """H2 norm of the sampled loop over ``sqrt(T)`` (continuous-time units, see
    :func:`lmi.h2_norm_squared_sampled`); inf if unstable."""
    Acl = Phi + Gam @ K
    if np.max(np.abs(np.linalg.eigvals(Acl))) >= 1:
        return math.inf
    return float(control.norm(control.ss(Acl, Gd, Cz + Dz @ K, 0, dt_s), p=2)) / math.sqrt(dt_s)


def _sampled_hinf(Acl, Gd, Cz, Dzw, dt_s: float) -> float:
    """H-inf norm of ``ss(Acl, Gd, Cz, Dzw, dt_s)`` (AB13DD); inf if not Schur."""
    if np.max(np.abs(np.linalg.eigvals(Acl))) >= 1:
        return math.inf
    return float(control.linfnorm(control.ss(Acl, Gd, Cz, Dzw, dt_s), tol=1e-7)[0])


def observer_loop_matrix(full: LinearModel, reduced: LinearModel, K, L) -> np.ndarray:
    """State matrix of plant (full) + observer and ``u = K x_hat`` (reduced), (n+r, n+r).

    ``x' = A x + B K x_hat``,
    ``x_hat' = Ar x_hat + Br K x_hat + L (C x - Cr x_hat)``.
    """
    A, B, C = full.A, full.B, full.C
    Ar, Br, Cr = reduced.A, reduced.B, reduced.C
    return np.block([[A, B @ K], [L @ C, Ar + Br @ K - L @ Cr]])


def _delayed_zoh(A, B, dt_s: float, delay_s: float):
    """ZOH input matrices of a frame whose input changes ``delay_s`` after its start.

    Returns ``(d, Gam_old, Gam_new)``: over ``[t_k, t_k+1)`` the plant sees ``u[k-d-1]``
    until ``t_k + tau`` and ``u[k-d]`` after, with ``delay_s = d dt_s + tau``, ``0 <= tau <
    dt_s``; ``x[k+1] = Phi x[k] + Gam_old u[k-d-1] + Gam_new u[k-d]``.
    """
    d = int(np.floor(delay_s / dt_s + 1e-9))
    tau = delay_s - d * dt_s
    tau = 0.0 if tau < 1e-12 else tau
    _, G_new = c2d_zoh(A, B, dt_s - tau)
    if tau == 0.0:
        return d, np.zeros_like(G_new), G_new
    Phi_rest, _ = c2d_zoh(A, B, dt_s - tau)
    _, G_tau = c2d_zoh(A, B, tau)
    return d, Phi_rest @ G_tau, G_new


def discrete_loop_matrix(full: LinearModel, reduced: LinearModel, K, L, dt_s: float,
                         delay_s: float = 0.0):
    """State matrix of the loop as it runs, one PMU frame per step.

    The plant (full model) is sampled exactly (ZOH); the observer runs on frames in its
    current-estimate form, as ``observer_node`` does (``x_hat[k|k] = x_p + M (y_k - Cr x_p)``,
    ``M = Ad^-1 Ld``, ``x_p[k+1] = Ad x_hat[k|k] + Bd u_k``), the defender commands
    ``u_k = K x_hat[k|k]``, and the EVs apply it ``delay_s`` after the frame (the observer
    is not told).  State ``[x (n); x_p (r); u[k-1] ... u[k-d-1] (m each)]`` with ``d`` whole
    frames of delay (none when ``delay_s = 0``).

    Parameters
    ----------
    full, reduced : LinearModel
    K : (m, r) array_like           gain on the reduced state, MW per state unit
    L : (r, p) array_like           continuous observer gain
    dt_s : float                    frame period, s
    delay_s : float, optional       command-to-EV delay, s (>= 0)

    Returns
    -------
    (N, N) ndarray, N = n + r + m * (d + 1) if delay_s > 0 else n + r
    """
    if not delay_s >= 0:
        raise ValueError(f"delay_s must be >= 0, got {delay_s}")
    K = np.asarray(K, dtype=float)
    Phi, _ = c2d_zoh(full.A, full.B, dt_s)
    obs = discrete_observer(reduced.A, reduced.B, reduced.C, L, dt_s)
    n, r, m = full.n_states, reduced.n_states, full.n_inputs
    M = np.linalg.solve(obs.Ad, obs.Ld)
    Ir = np.eye(r)
    # x_hat[k|k] = Hx x + Hp x_p
    Hx, Hp = M @ full.C, Ir - M @ reduced.C
    obs_row = [obs.Ad @ Hx + obs.Bd @ K @ Hx, obs.Ad @ Hp + obs.Bd @ K @ Hp]
    if delay_s == 0:
        _, Gam = c2d_zoh(full.A, full.B, dt_s)
        return np.block([[Phi + Gam @ K @ Hx, Gam @ K @ Hp], obs_row])
    d, G_old, G_new = _delayed_zoh(full.A, full.B, dt_s, delay_s)
    nu = m * (d + 1)  # u[k-1] ... u[k-d-1]
    N = n + r + nu
    F = np.zeros((N, N))
    F[:n, :n] = Phi
    u_now = np.hstack([K @ Hx, K @ Hp])  # u_k as a function of (x, x_p)
    # the plant: G_old u[k-d-1] + G_new u[k-d]
    old = n + r + m * d  # u[k-d-1] in the register
    F[:n, old:old + m] += G_old
    if d == 0:
        F[:n, :n + r] += G_new @ u_now
    else:
        new = n + r + m * (d - 1)  # u[k-d]
        F[:n, new:new + m] += G_new
    F[n:n + r, :n + r] = np.hstack(obs_row)
    # register: u[k] -> slot 0, slot j -> slot j+1
    F[n + r:n + r + m, :n + r] = u_now
    for j in range(d):
        a = n + r + m * j
        F[a + m:a + 2 * m, a:a + m] = np.eye(m)
    return F


def sampled_io(full: LinearModel, n_total: int, dt_s: float):
    """Attack input and frequency output of a :func:`discrete_loop_matrix` state.

    Returns ``(Gd, Cy)``: ``(N, q)`` ZOH attack matrix (w held over the frame, MW) and
    ``(p, N)`` output (Hz).
    """
    _, Gd = c2d_zoh(full.A, full.Bd, dt_s)
    n = full.n_states
    Bw = np.zeros((n_total, full.Bd.shape[1]))
    Bw[:n] = Gd
    Cy = np.zeros((full.n_outputs, n_total))
    Cy[:, :n] = full.C
    return Bw, Cy


def delay_margin(full: LinearModel, reduced: LinearModel, K, L, dt_s: float,
                 max_delay_s: float = 0.1, step_s: float = 0.001) -> float:
    """Largest command-to-EV delay up to which the sampled loop stays stable, s.

    Scans ``0, step_s, 2 step_s, ...`` (``step_s`` to 20 ms, then 5 ms steps) up to
    ``max_delay_s``; returns the last stable delay (``inf`` if all are stable, ``nan`` if
    the loop is unstable without delay).
    """
    grid = np.concatenate([np.arange(0.0, 0.02 + 1e-12, step_s),
                           np.arange(0.025, max_delay_s + 1e-12, 0.005)])
    last = math.nan
    for tau in grid:
        F = discrete_loop_matrix(full, reduced, K, L, dt_s, float(tau))
        if not np.max(np.abs(np.linalg.eigvals(F))) < 1:
            return last
        last = float(tau)
    return math.inf


def verify_gain(model: LinearModel, K, bounds, *, full_model: LinearModel | None = None,
                L=None, frame_period_s: float | None = None, n_draws: int = 200,
                levels=(0.05, 0.2), seed: int = 0, rtol: float = 1e-3, pole_tol: float = 1e-4,
                full_norms: bool = True, delays_s=(0.005, 0.01),
                observer_model: LinearModel | None = None, K_loop=None) -> VerificationResult:
    """Check a gain against the bounds its synthesis claimed.

    Parameters
    ----------
    model : LinearModel
        Design model (the reduced model for the pipeline), ``n`` states.
    K : (m, n) array_like
        Gain, ``u = K x``, MW per state unit.
    bounds : SynthesisResult
        Or any object with ``controller``, ``robust``, ``gamma2``, ``rho``,
        ``lam``, ``r_weight``, ``hinf_effort`` and ``eps``: the claims and the
        performance channels (``z2 = [y; r u]``; ``z_inf = [y; r u]`` if
        ``hinf_effort`` else ``y``).
    full_model : LinearModel, optional
        Full-order model; with ``L`` the observer-based loop is checked on it.
        ``model`` must then be the reduced model in the coordinates of ``K``.
    L : (n, p) array_like, optional
        Observer gain on ``model`` (see :func:`observer.lqr_observer`), or on
        ``observer_model`` if given.
    frame_period_s : float, optional
        Also check the sampled-data loop at this frame period, seconds.
    n_draws : int, optional
        Monte-Carlo draws per level (>= 200 by default).
    levels : sequence of float, optional
        Perturbation levels (default 5 % and 20 %).
    seed : int, optional
        Seed of the ``numpy.random.Generator``.
    rtol : float, optional
        Relative slack on the norm bounds (solver accuracy), default 1e-3.
    pole_tol : float, optional
        Absolute slack on ``spectral_abscissa <= -lam``, 1/s, default 1e-4.
    full_norms : bool, optional
        Compute the full-model H-inf norms (a few seconds at n = 250).
    delays_s : sequence of float, optional
        With ``frame_period_s``: command-to-EV delays at which the sampled full loop must
        also be stable, s (default 5 and 10 ms).
    observer_model : LinearModel, optional
        The model the observer runs on, if not ``model`` (e.g. ``model`` with disturbance
        states, :func:`observer.augment_disturbance`); ``n_o`` states, same channels.
    K_loop : (m, n_o) array_like, optional
        With ``observer_model``: the gain on its state that runs (``u = K_loop x_hat``).
        The design-model checks (poles, norms, Monte Carlo) are made on ``(model, K)``,
        the observer-based loop checks on ``(observer_model, K_loop)``.

    Returns
    -------
    VerificationResult
    """
    m, n = model.n_inputs, model.n_states
    K = as_matrix("K", K, (m, n))
    if not (isinstance(n_draws, (int, np.integer)) and n_draws >= 1):
        raise ValueError(f"n_draws: expected a positive integer, got {n_draws!r}")
    levels = tuple(float(v) for v in levels)
    if any(not 0 <= v < 1 for v in levels):
        raise ValueError(f"levels: expected values in [0, 1), got {levels}")
    if (observer_model is None) != (K_loop is None):
        raise ValueError("observer_model and K_loop go together")
    if observer_model is None:
        observer_model, K_loop = model, K
    else:
        if (observer_model.n_inputs, observer_model.n_outputs) != (m, model.n_outputs):
            raise DimensionError(f"observer_model: expected {m} inputs and {model.n_outputs} "
                                 f"outputs, found {observer_model.n_inputs} and "
                                 f"{observer_model.n_outputs}")
        K_loop = as_matrix("K_loop", K_loop, (m, observer_model.n_states))
    failures = []
    A, B, Bd, C, D, Dd = model.A, model.B, model.Bd, model.C, model.D, model.Dd
    p, q = C.shape[0], Bd.shape[1]
    r = float(bounds.r_weight)
    lam = bounds.lam
    T = getattr(bounds, "frame_period_s", None)  # sampled-loop design: checks on the ZOH model
    if T is not None:
        from .lmi import sampled_plant
        A_c, B_c = A, B
        A, B, Bd = sampled_plant(A, B, Bd, T)

    def abscissa(M):  # continuous: max Re eig; sampled: log(spectral radius) / T, 1/s
        if T is None:
            return spectral_abscissa(M)
        return float(np.log(max(np.max(np.abs(np.linalg.eigvals(M))), 1e-300)) / T)

    absc = abscissa(A + B @ K)
    pole_ok = absc < 0 and (lam is None or absc <= -lam + pole_tol)
    if not pole_ok:
        want = "< 0" if lam is None else f"<= -{lam:g}"
        failures.append(f"spectral abscissa {absc:.5g} 1/s, required {want}")

    Cz2 = np.vstack([C, np.zeros((m, n))])
    Dz2 = np.vstack([D, r * np.eye(m)])
    h2 = None
    h2_ok = True
    if bounds.gamma2 is not None:
        h2 = (closed_loop_h2(A, B, Bd, Cz2, Dz2, K) if T is None
              else _sampled_h2(A, B, Bd, Cz2, Dz2, K, T))
        h2_ok = h2**2 <= bounds.gamma2 * (1 + rtol)
        if not h2_ok:
            failures.append(f"H2 norm^2 {h2**2:.6g} exceeds the LMI bound gamma2 {bounds.gamma2:.6g}")
    hinf = None
    hinf_ok = True
    if bounds.rho is not None:
        if bounds.hinf_effort:
            Czi, Dzi, Dwi = Cz2, Dz2, np.vstack([Dd, np.zeros((m, q))])
        else:
            Czi, Dzi, Dwi = C, D, Dd
        hinf = (closed_loop_hinf(A, B, Bd, Czi, Dzi, Dwi, K) if T is None
                else _sampled_hinf(A + B @ K, Bd, Czi + Dzi @ K, Dwi, T))
        hinf_ok = hinf <= bounds.rho * (1 + rtol)
        if not hinf_ok:
            failures.append(f"H-inf norm {hinf:.6g} exceeds the LMI bound rho {bounds.rho:.6g}")
    ol = math.inf
    if abscissa(A) < 0:
        ol = (float(control.linfnorm(control.ss(A, Bd, C, Dd), tol=1e-9)[0]) if T is None
              else _sampled_hinf(A, Bd, C, Dd, T))

    rng = np.random.default_rng(seed)
    fractions, worst = [], []
    design_eps = float(bounds.eps) if bounds.robust else 0.0
    mc_ok = True
    for level in levels:
        a = perturbed_abscissae(A, B, K, level, n_draws, rng, abscissa)
        frac = float(np.mean(a < 0))
        fractions.append(frac)
        worst.append(float(a.max()))
        if bounds.robust and level <= design_eps + 1e-12 and frac < 1:
            mc_ok = False
            failures.append(f"robust gain unstable in {100 * (1 - frac):.1f} % of draws at "
                            f"+-{100 * level:g} % input gain (designed for +-{100 * design_eps:g} %)")

    full_abscissa = radius = f_open = f_closed = s_open = s_closed = None
    delays, delay_radii = [], []
    full_ok = True
    if full_model is not None or L is not None:
        if full_model is None or L is None:
            raise ValueError("full-model check needs both full_model and L")
        if (full_model.n_inputs, full_model.n_outputs) != (m, p):
            raise DimensionError(f"full_model: expected {m} inputs and {p} outputs, found "
                                 f"{full_model.n_inputs} and {full_model.n_outputs}")
        n_o = observer_model.n_states
        L = as_matrix("L", L, (n_o, p))
        Abig = observer_loop_matrix(full_model, observer_model, K_loop, L)
        full_abscissa = spectral_abscissa(Abig)
        if not full_abscissa < 0 and T is None:  # a sampled-loop design is judged sampled
            full_ok = False
            failures.append(f"observer-based loop on the full model is unstable (spectral "
                            f"abscissa {full_abscissa:.5g} 1/s)")
        if frame_period_s is not None:
            F = discrete_loop_matrix(full_model, observer_model, K_loop, L, frame_period_s)
            radius = float(np.max(np.abs(np.linalg.eigvals(F))))
            if not radius < 1:
                full_ok = False
                failures.append(f"sampled loop at {frame_period_s} s frames is unstable "
                                f"(spectral radius {radius:.6f})")
            for tau in delays_s:
                rad = float(np.max(np.abs(np.linalg.eigvals(
                    discrete_loop_matrix(full_model, observer_model, K_loop, L, frame_period_s,
                                         tau)))))
                delays.append(float(tau))
                delay_radii.append(rad)
                if not rad < 1:
                    full_ok = False
                    failures.append(f"sampled loop with {1e3 * tau:g} ms command delay is "
                                    f"unstable (spectral radius {rad:.6f})")
        if full_norms:
            if spectral_abscissa(full_model.A) < 0:
                f_open = float(control.linfnorm(control.ss(
                    full_model.A, full_model.Bd, full_model.C, full_model.Dd), tol=1e-7)[0])
            if full_abscissa < 0:
                Bw = np.vstack([full_model.Bd, np.zeros((n_o, q))])
                Cy = np.hstack([full_model.C, np.zeros((p, n_o))])
                f_closed = float(control.linfnorm(control.ss(Abig, Bw, Cy, full_model.Dd),
                                                  tol=1e-7)[0])
            if frame_period_s is not None:
                Phi_f, Gd_f = c2d_zoh(full_model.A, full_model.Bd, frame_period_s)
                s_open = _sampled_hinf(Phi_f, Gd_f, full_model.C, full_model.Dd, frame_period_s)
                Bw, Cy = sampled_io(full_model, F.shape[0], frame_period_s)
                s_closed = _sampled_hinf(F, Bw, Cy, full_model.Dd, frame_period_s)

    passed = pole_ok and h2_ok and hinf_ok and mc_ok and full_ok
    return VerificationResult(
        controller=str(bounds.controller), robust=bool(bounds.robust),
        spectral_abscissa=absc, lam=lam, pole_ok=bool(pole_ok),
        h2_norm=h2, gamma2_bound=bounds.gamma2, h2_ok=bool(h2_ok),
        hinf_norm=hinf, rho_bound=bounds.rho, hinf_ok=bool(hinf_ok), hinf_open_loop=ol,
        gain_norm=float(np.linalg.norm(K, 2)),
        mc_levels=levels, mc_fraction_stable=tuple(fractions), mc_worst_abscissa=tuple(worst),
        mc_draws=int(n_draws), mc_seed=int(seed), design_eps=design_eps, mc_ok=bool(mc_ok),
        full_loop_abscissa=full_abscissa, discrete_loop_radius=radius,
        frame_period_s=None if frame_period_s is None else float(frame_period_s),
        full_hinf_open_loop=f_open, full_hinf_closed_loop=f_closed, full_ok=bool(full_ok),
        passed=bool(passed), failures=tuple(failures),
        design_frame_period_s=None if T is None else float(T), delays_s=tuple(delays),
        delay_radii=tuple(delay_radii), sampled_hinf_open_loop=s_open,
        sampled_hinf_closed_loop=s_closed)
