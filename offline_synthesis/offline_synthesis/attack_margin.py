"""Attack-gain margin: how much frequency feedback through the attacked loads a loop tolerates.

A dynamic load-altering attack (paper refs. [11] [12]) feeds the measured
generator frequencies back into the victim loads, ``w = -G df`` (MW per Hz).
The margin of a loop is the size ``||G||_F`` of the smallest such gain that
makes it unstable; the defender's attack-gain margin is that of the defended
grid divided by that of the undefended grid.  Both are computed on the loop
as it runs, sampled at the PMU frame period (the attacker answers frame ``k``
with ``w_k = -G df_k``, held over the frame), along given attack directions
and in the worst case found: for each loop the smallest destabilizing gain
over the given directions and its own least-norm destabilizing gain
(:func:`eigshift.least_norm_destabilizing_gain`, found on the continuous-time
loop and refined on the sampled one).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Mapping

import numpy as np

from .eigshift import least_norm_destabilizing_gain
from .errors import SynthesisError
from .linear import LinearModel, as_matrix, c2d_zoh
from .verify import discrete_loop_matrix, observer_loop_matrix, sampled_io

#: Largest gain searched, MW per Hz (beyond it a loop is reported as tolerating any gain).
G_MAX_MW_PER_HZ = 1e7


@dataclasses.dataclass(frozen=True)
class AttackGainMargin:
    """Destabilizing attack gains along one direction.

    Attributes
    ----------
    direction : str
        Name of the direction ('worst' for the least-norm destabilizing gains).
    defended_mw_per_hz, undefended_mw_per_hz : float
        ``||G||_F`` at which the sampled defended / undefended loop loses stability, MW/Hz
        (``inf``: stable up to :data:`G_MAX_MW_PER_HZ`).
    ratio : float
        ``defended / undefended``: the attack-gain margin (x).
    """

    direction: str
    defended_mw_per_hz: float
    undefended_mw_per_hz: float
    ratio: float

    def to_dict(self) -> dict:
        def f(v):
            return v if math.isfinite(v) else str(v)
        return {"direction": self.direction, "defended_mw_per_hz": f(self.defended_mw_per_hz),
                "undefended_mw_per_hz": f(self.undefended_mw_per_hz), "ratio": f(self.ratio)}


def spectral_radius(M) -> float:
    """``max |eig(M)|``."""
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def destabilizing_scale(F, Bw, Cy, D, c_max: float = G_MAX_MW_PER_HZ, rtol: float = 1e-3) -> float:
    """Smallest ``c > 0`` with ``spectral_radius(F - c Bw D Cy) >= 1``, by doubling and bisection.

    Parameters
    ----------
    F : (N, N) array_like       sampled loop (Schur)
    Bw : (N, q) array_like      attack input, per MW
    Cy : (p, N) array_like      frequency output, Hz
    D : (q, p) array_like       direction, MW per Hz (``||D||_F = 1`` makes ``c`` a norm)
    c_max : float               search limit
    rtol : float                relative accuracy of the bisection

    Returns
    -------
    float
        The scale (``inf`` if stable up to ``c_max``; 0 if ``F`` is not Schur).
    """
    F = np.asarray(F, dtype=float)
    E = np.asarray(Bw, dtype=float) @ np.asarray(D, dtype=float) @ np.asarray(Cy, dtype=float)
    if spectral_radius(F) >= 1:
        return 0.0
    lo, hi = 0.0, 1.0
    while spectral_radius(F - hi * E) < 1:
        lo, hi = hi, 2 * hi
        if hi > c_max:
            return math.inf
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        if spectral_radius(F - mid * E) < 1:
            lo = mid
        else:
            hi = mid
    return hi


def attack_gain_margins(full: LinearModel, reduced: LinearModel, K, L, frame_period_s: float,
                        directions: Mapping[str, np.ndarray] | None = None,
                        worst: bool = True) -> tuple[AttackGainMargin, ...]:
    """Attack-gain margins of the observer-based loop, on the attack channels of ``full``.

    Parameters
    ----------
    full : LinearModel
        Full-order grid model; its ``Bd`` columns are the attacked loads (MW), ``C`` the
        generator frequencies (Hz).
    reduced : LinearModel
        The controller's reduced model (coordinates of ``K`` and ``L``).
    K : (m, r) array_like       EV gain, MW per reduced state
    L : (r, p) array_like       continuous observer gain
    frame_period_s : float      PMU frame period, s
    directions : mapping of str to (q, p) arrays, optional
        Attack gains (MW/Hz, e.g. a designed ``K_att``); only their direction matters.
    worst : bool
        Also the least-norm destabilizing direction of each loop (default True).

    Returns
    -------
    tuple of AttackGainMargin
        One per direction, then 'worst': the smallest gain found for each loop over the
        given directions and its least-norm search (a search in which no mode reaches the
        boundary contributes nothing; ``inf`` if nothing destabilizes).

    Raises
    ------
    SynthesisError
        If the defended sampled loop is unstable without attack.
    """
    q, p = full.Bd.shape[1], full.n_outputs
    K = as_matrix("K", K, (full.n_inputs, reduced.n_states))
    F_def = discrete_loop_matrix(full, reduced, K, L, frame_period_s)
    if spectral_radius(F_def) >= 1:
        raise SynthesisError("attack-gain margin: the defended sampled loop is unstable")
    Bw_def, Cy_def = sampled_io(full, F_def.shape[0], frame_period_s)
    F_und, Bw_und = c2d_zoh(full.A, full.Bd, frame_period_s)
    out = []
    for name, D in (directions or {}).items():
        D = as_matrix(f"direction {name}", D, (q, p))
        D = D / np.linalg.norm(D)
        g_def = destabilizing_scale(F_def, Bw_def, Cy_def, D)
        g_und = destabilizing_scale(F_und, Bw_und, full.C, D)
        out.append(AttackGainMargin(str(name), g_def, g_und, g_def / g_und))
    if worst:
        n_r = reduced.n_states
        A_def = observer_loop_matrix(full, reduced, K, L)
        Bc = np.vstack([full.Bd, np.zeros((n_r, q))])
        Cc = np.hstack([full.C, np.zeros((p, n_r))])
        g = []
        for A_c, B_c, C_c, (F, Bw, Cy) in ((A_def, Bc, Cc, (F_def, Bw_def, Cy_def)),
                                          (full.A, full.Bd, full.C, (F_und, Bw_und, full.C))):
            try:
                d = least_norm_destabilizing_gain(A_c, B_c, C_c)
            except SynthesisError:
                # no mode reached the boundary within the search: that loop's smallest gain
                # found is over the given directions only (inf without any)
                g.append(math.inf)
                continue
            g.append(destabilizing_scale(F, Bw, Cy, d.G / d.norm))
        # the smallest destabilizing gain found for each loop, over every direction tried
        g_def = min([g[0]] + [m.defended_mw_per_hz for m in out])
        g_und = min([g[1]] + [m.undefended_mw_per_hz for m in out])
        out.append(AttackGainMargin("worst", g_def, g_und, g_def / g_und))
    return tuple(out)
