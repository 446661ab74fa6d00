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


def perturbed_abscissae(A, B, K, level: float, n_draws: int, rng: np.random.Generator):
    """Spectral abscissae of ``A + B diag(1 + delta) K`` for ``n_draws`` uniform draws."""
    m = B.shape[1]
    out = np.empty(n_draws)
    for i in range(n_draws):
        delta = rng.uniform(-level, level, size=m)
        out[i] = spectral_abscissa(A + (B * (1 + delta)) @ K)
    return out


def observer_loop_matrix(full: LinearModel, reduced: LinearModel, K, L) -> np.ndarray:
    """State matrix of plant (full) + observer and ``u = K x_hat`` (reduced), (n+r, n+r).

    ``x' = A x + B K x_hat``,
    ``x_hat' = Ar x_hat + Br K x_hat + L (C x - Cr x_hat)``.
    """
    A, B, C = full.A, full.B, full.C
    Ar, Br, Cr = reduced.A, reduced.B, reduced.C
    return np.block([[A, B @ K], [L @ C, Ar + Br @ K - L @ Cr]])


def discrete_loop_matrix(full: LinearModel, reduced: LinearModel, K, L, dt_s: float):
    """Sampled-data version: ZOH plant, observer on frames, no computation delay."""
    Phi, Gam = c2d_zoh(full.A, full.B, dt_s)
    obs = discrete_observer(reduced.A, reduced.B, reduced.C, L, dt_s)
    return np.block([[Phi, Gam @ K],
                     [obs.Ld @ full.C, obs.Ad + obs.Bd @ K - obs.Ld @ reduced.C]])


def verify_gain(model: LinearModel, K, bounds, *, full_model: LinearModel | None = None,
                L=None, frame_period_s: float | None = None, n_draws: int = 200,
                levels=(0.05, 0.2), seed: int = 0, rtol: float = 1e-3, pole_tol: float = 1e-4,
                full_norms: bool = True) -> VerificationResult:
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
        Observer gain on ``model`` (see :func:`observer.lqr_observer`).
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
    failures = []
    A, B, Bd, C, D, Dd = model.A, model.B, model.Bd, model.C, model.D, model.Dd
    p, q = C.shape[0], Bd.shape[1]
    r = float(bounds.r_weight)
    lam = bounds.lam

    absc = spectral_abscissa(A + B @ K)
    pole_ok = absc < 0 and (lam is None or absc <= -lam + pole_tol)
    if not pole_ok:
        want = "< 0" if lam is None else f"<= -{lam:g}"
        failures.append(f"spectral abscissa {absc:.5g} 1/s, required {want}")

    Cz2 = np.vstack([C, np.zeros((m, n))])
    Dz2 = np.vstack([D, r * np.eye(m)])
    h2 = None
    h2_ok = True
    if bounds.gamma2 is not None:
        h2 = closed_loop_h2(A, B, Bd, Cz2, Dz2, K)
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
        hinf = closed_loop_hinf(A, B, Bd, Czi, Dzi, Dwi, K)
        hinf_ok = hinf <= bounds.rho * (1 + rtol)
        if not hinf_ok:
            failures.append(f"H-inf norm {hinf:.6g} exceeds the LMI bound rho {bounds.rho:.6g}")
    ol = math.inf
    if spectral_abscissa(A) < 0:
        ol = float(control.linfnorm(control.ss(A, Bd, C, Dd), tol=1e-9)[0])

    rng = np.random.default_rng(seed)
    fractions, worst = [], []
    design_eps = float(bounds.eps) if bounds.robust else 0.0
    mc_ok = True
    for level in levels:
        a = perturbed_abscissae(A, B, K, level, n_draws, rng)
        frac = float(np.mean(a < 0))
        fractions.append(frac)
        worst.append(float(a.max()))
        if bounds.robust and level <= design_eps + 1e-12 and frac < 1:
            mc_ok = False
            failures.append(f"robust gain unstable in {100 * (1 - frac):.1f} % of draws at "
                            f"+-{100 * level:g} % input gain (designed for +-{100 * design_eps:g} %)")

    full_abscissa = radius = f_open = f_closed = None
    full_ok = True
    if full_model is not None or L is not None:
        if full_model is None or L is None:
            raise ValueError("full-model check needs both full_model and L")
        if (full_model.n_inputs, full_model.n_outputs) != (m, p):
            raise DimensionError(f"full_model: expected {m} inputs and {p} outputs, found "
                                 f"{full_model.n_inputs} and {full_model.n_outputs}")
        L = as_matrix("L", L, (n, p))
        Abig = observer_loop_matrix(full_model, model, K, L)
        full_abscissa = spectral_abscissa(Abig)
        if not full_abscissa < 0:
            full_ok = False
            failures.append(f"observer-based loop on the full model is unstable (spectral "
                            f"abscissa {full_abscissa:.5g} 1/s)")
        if frame_period_s is not None:
            radius = float(np.max(np.abs(np.linalg.eigvals(
                discrete_loop_matrix(full_model, model, K, L, frame_period_s)))))
            if not radius < 1:
                full_ok = False
                failures.append(f"sampled loop at {frame_period_s} s frames is unstable "
                                f"(spectral radius {radius:.6f})")
        if full_norms:
            if spectral_abscissa(full_model.A) < 0:
                f_open = float(control.linfnorm(control.ss(
                    full_model.A, full_model.Bd, full_model.C, full_model.Dd), tol=1e-7)[0])
            if full_abscissa < 0:
                Bw = np.vstack([full_model.Bd, np.zeros((n, q))])
                Cy = np.hstack([full_model.C, np.zeros((p, n))])
                f_closed = float(control.linfnorm(control.ss(Abig, Bw, Cy, full_model.Dd),
                                                  tol=1e-7)[0])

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
        passed=bool(passed), failures=tuple(failures))
