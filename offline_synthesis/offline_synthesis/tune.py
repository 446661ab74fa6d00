"""Effort-aware design: sweep the effort weight, keep the most attenuating gain that passes.

Each candidate of :func:`tune` is designed by :func:`pipeline.design_controller`
(so it passes every verification check, including the sampled loop with up
to 10 ms command delay) and then judged on what the control room needs:

* its peak EV power under the paper's four 800 MW attacks, simulated on the
  sampled full-order linear loop, fits the EV fleet (total |P|);
* its disk margin at skew 0 (simultaneous, eq. 48) covers the paper's Table 3
  range for that controller.

Each row also shows, for information, how much the gain reduces each attack's max and mean
|Δf| on that linear loop (:func:`reductions`): the figures the case studies judge, which on
the IEEE-39 cases the nonlinear runs reproduce to about half a percent.

Among the candidates that pass, the one with the smallest verified closed-loop
``||w -> y||_inf`` of the sampled full loop (relative to the open loop) wins.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Sequence

import numpy as np

from .errors import SynthesisError
from .gainfile import GainFile
from .linear import LinearModel, c2d_zoh

#: Paper Table 3, skew sigma = 0: (F_min, F_max) per controller.
PAPER_SIGMA0 = {"h2": (0.18, 5.56), "hinf": (0.41, 2.17), "mixed": (0.18, 5.45)}
#: Effort weights swept by default (r_rel of :class:`lmi.SynthesisOptions`).
DEFAULT_WEIGHTS = (0.1, 0.05, 0.03, 0.025, 0.02, 0.015, 0.01)


@dataclasses.dataclass(frozen=True)
class LinearAttack:
    """An attack for the linear loop: ``w_k = law(k, t_s, y_hz)`` through ``Bw``.

    Attributes
    ----------
    name : str
    Bw : (n, q) ndarray    input matrix of the attacked loads in the full model, per MW
    law : callable(k, t_s, y_hz (p,)) -> w_mw (q,)
    """

    name: str
    Bw: np.ndarray
    law: Callable[[int, float, np.ndarray], np.ndarray]


def simulate_loop(full: LinearModel, gain: GainFile, attack: LinearAttack,
                  duration_s: float = 30.0):
    """Sampled full-order loop under ``attack``, as the control room runs it (no delay).

    Returns
    -------
    t_s : (k,) ndarray, y_hz : (k, p) ndarray, u : (k, m) ndarray (MW / Mvar)
    """
    dt = float(gain.frame_period_s)
    Phi, G = c2d_zoh(full.A, np.hstack([full.B, attack.Bw]), dt)
    Gam, Gw = G[:, :full.n_inputs], G[:, full.n_inputs:]
    # the observer on frames as the gain file stores it (observer_node runs the same matrices)
    Ad, Bd, Ld, C_obs = gain.Ad_obs, gain.Bd_obs, gain.Ld_obs, gain.C_obs
    M = np.linalg.solve(Ad, Ld)
    n_k = int(round(duration_s / dt))
    x = np.zeros(full.n_states)
    xp = np.zeros(Ad.shape[0])
    ys, us = np.empty((n_k, full.n_outputs)), np.empty((n_k, full.n_inputs))
    for k in range(n_k):
        y = full.C @ x
        xc = xp + M @ (y - C_obs @ xp)
        u = gain.K @ xc
        w = attack.law(k, k * dt, y)
        ys[k], us[k] = y, u
        x = Phi @ x + Gam @ u + Gw @ w
        xp = Ad @ xc + Bd @ u
    return np.arange(n_k) * dt, ys, us


@dataclasses.dataclass(frozen=True)
class TuneRow:
    """One candidate of :func:`tune` (figures are None where the design failed)."""

    r_rel: float
    passed: bool
    reason: str
    kind: str = ""                       # which design (e.g. 'continuous', 'sampled')
    gain: GainFile | None = None
    hinf_ratio: float | None = None      # sampled full loop ||w->y||_inf, closed / open
    h2: float | None = None              # verified H2 norm of the design loop
    peak_ev_mw: float | None = None      # largest total |P_EV| over the attacks, MW
    peak_attack: str = ""
    disk_sigma0: tuple | None = None     # (F_min, F_max), simultaneous, continuous loop
    sampled_disk_sigma0: tuple | None = None  # the same on the loop sampled at the frame period
    delay_margin_ms: float | None = None
    attack_margin: dict | None = None    # direction -> ratio
    synthesis_s: float | None = None
    reductions: dict | None = None       # attack name -> (max, mean) |Δf| reduction, %

    def cells(self) -> list[str]:
        def f(v, fmt):
            return "–" if v is None else format(v, fmt)
        def disk(d):
            return "–" if d is None else f"{float(d[0]):.2f}/{float(d[1]):.2f}"
        dm = ("–" if self.disk_sigma0 is None else
              f"{disk(self.disk_sigma0)} ({disk(self.sampled_disk_sigma0)})")
        am = ("–" if not self.attack_margin else
              " ".join(f"{k} {v:.1f}x" for k, v in self.attack_margin.items()))
        dl = "–" if self.delay_margin_ms is None else (
            "> 100" if math.isinf(self.delay_margin_ms) else f"{self.delay_margin_ms:.0f}")
        red = ("–" if not self.reductions else ", ".join(
            f"{k} {mx:.1f}/{me:.1f}" for k, (mx, me) in self.reductions.items()))
        return [self.kind or "–", f"{self.r_rel:g}", f(self.hinf_ratio and 100 * self.hinf_ratio, ".2f"),
                f(self.h2, ".3e"), f(self.peak_ev_mw, ".0f"), dm, dl, am, red,
                f(self.synthesis_s, ".0f"), "pass" if self.passed else f"fail: {self.reason}"]


TABLE_HEAD = ["design", "r_rel", "closed/open H∞ (%)", "H2", "peak EV MW", "disk σ=0 (sampled)", "delay margin ms",
              "attack-gain margin", "linear-loop reduction max/mean %", "synthesis s", "verdict"]


def format_table(rows: Sequence[TuneRow]) -> str:
    """Markdown table of the trade-off."""
    lines = ["| " + " | ".join(TABLE_HEAD) + " |", "|" + "---|" * len(TABLE_HEAD)]
    lines += ["| " + " | ".join(r.cells()) + " |" for r in rows]
    return "\n".join(lines)


def evaluate(full: LinearModel, gain: GainFile, attacks: Sequence[LinearAttack],
             fleet_mw: float, p_columns: np.ndarray, duration_s: float = 30.0):
    """Peak EV power of ``gain`` over ``attacks``: (peak total |P| MW, attack name, fits).

    ``fits``: the peak total stays within ``fleet_mw`` (single buses may saturate: the
    defender clips each bus at its share, as the nodes do)."""
    peak, which = 0.0, ""
    for atk in attacks:
        _, _, u = simulate_loop(full, gain, atk, duration_s)
        total = float(np.abs(u[:, p_columns]).sum(axis=1).max())
        if total > peak:
            peak, which = total, atk.name
    return peak, which, peak <= fleet_mw


def reductions(full: LinearModel, gain: GainFile, attacks: Sequence[LinearAttack],
               duration_s: float = 30.0) -> dict:
    """Reduction of each attack's max and mean |Δf| by ``gain`` on the sampled full loop, %.

    Against the same loop with ``K = 0`` (no mitigation), over all outputs and the whole
    run (both are zero before an attack starts, so the ratio of the means is that over the
    attack window).  Returns ``{attack name without its '(...)' detail: (max %, mean %)}``.
    """
    off = dataclasses.replace(gain, K=np.zeros_like(gain.K))
    out = {}
    for atk in attacks:
        y_on = np.abs(simulate_loop(full, gain, atk, duration_s)[1])
        y_off = np.abs(simulate_loop(full, off, atk, duration_s)[1])
        out[atk.name.split(" (")[0]] = tuple(
            100.0 * (1.0 - float(a) / float(b)) if b > 0 else math.nan
            for a, b in ((y_on.max(), y_off.max()), (y_on.mean(), y_off.mean())))
    return out


def tune(design, full: LinearModel, controller: str,
         attacks: Sequence[LinearAttack], fleet_mw: float, p_columns,
         weights: Sequence[float] = DEFAULT_WEIGHTS, duration_s: float = 30.0,
         progress: Callable[[str], None] | None = None) -> tuple[TuneRow, list[TuneRow]]:
    """Sweep the effort weight; return (chosen row, every row).

    Parameters
    ----------
    design : callable(r_rel) -> GainFile, or mapping of str to such callables
        Designs and verifies one candidate (raises :class:`SynthesisError` if it fails); a
        mapping sweeps every weight with each design (e.g. continuous and sampled-loop).
    full : LinearModel              full-order grid model
    controller : {'h2', 'hinf', 'mixed'}   for the paper's Table 3 range
    attacks : sequence of LinearAttack     the paper's four attacks
    fleet_mw : float                EV fleet, MW
    p_columns : (b,) int array      the P channels of ``u``
    weights : sequence of float     ``r_rel`` values (> 0)

    Raises
    ------
    ValueError
        Bad weights.
    SynthesisError
        No weight passes (the message gives each one's reason).
    """
    say = progress or (lambda msg: None)
    weights = [float(w) for w in weights]
    if not weights or any(not (w > 0 and math.isfinite(w)) for w in weights):
        raise ValueError(f"tune: effort weights must be positive numbers, got {weights}")
    paper = PAPER_SIGMA0[controller]
    designs = design if isinstance(design, dict) else {"": design}
    rows = []
    for kind, make in designs.items():
        for w in weights:
            rows.append(_candidate(make, kind, w, full, attacks, fleet_mw, p_columns, paper,
                                   duration_s, say))
    ok = [r for r in rows if r.passed]
    if not ok:
        raise SynthesisError("tune: no effort weight passes: " + "; ".join(
            f"{r.kind + ' ' if r.kind else ''}r_rel {r.r_rel:g}: {r.reason}" for r in rows))
    return min(ok, key=lambda r: r.hinf_ratio), rows


def _candidate(make, kind, w, full, attacks, fleet_mw, p_columns, paper, duration_s, say):
    """Design, simulate and judge one candidate; a :class:`TuneRow`."""
    tag = f"{kind + ' ' if kind else ''}r_rel = {w:g}"
    say(f"tune: {tag}")
    try:
        g = make(w)
    except SynthesisError as exc:
        row = TuneRow(w, False, str(exc).split(": ", 1)[-1][:160], kind)
        say(f"tune: {tag}: design failed: {row.reason}")
        return row
    ver, extra = g.verification, g.extra
    ratio = ver["sampled_hinf_closed_loop"] / ver["sampled_hinf_open_loop"]
    peak, which, fits = evaluate(full, g, attacks, fleet_mw, p_columns, duration_s)
    m = g.margins or {}
    k0 = m.get("skews", []).index(0.0) if 0.0 in m.get("skews", []) else None
    disk = None if k0 is None else (float(m["multiloop_gain_min"][k0]),
                                    float(m["multiloop_gain_max"][k0]))
    reasons = []
    if not fits:
        reasons.append(f"peak EV power {peak:.0f} MW exceeds the {fleet_mw:.0f} MW fleet "
                       f"({which})")
    if disk is None or not (disk[0] <= paper[0] and disk[1] >= paper[1]):
        reasons.append(f"disk margin at sigma=0 below the paper's {paper[0]}/{paper[1]}")
    am = {d["direction"]: d["ratio"] for d in extra.get("attack_gain_margin", [])}
    row = TuneRow(w, not reasons, "; ".join(reasons), kind, gain=g, hinf_ratio=ratio,
                  h2=ver.get("h2_norm"), peak_ev_mw=peak, peak_attack=which, disk_sigma0=disk,
                  sampled_disk_sigma0=extra.get("sampled_disk_margin_sigma0"),
                  delay_margin_ms=1e3 * float(extra.get("delay_margin_s", math.nan)),
                  attack_margin={k: float(v) for k, v in am.items()},
                  synthesis_s=extra.get("timings_s", {}).get("synthesis_s"),
                  reductions=reductions(full, g, attacks, duration_s))
    say(f"tune: {tag}: closed/open {100 * ratio:.2f} %, peak EV {peak:.0f} MW, "
        f"{'pass' if not reasons else 'fail: ' + row.reason}")
    return row
