"""Operating points of the New England grid scaled to NSW-like loads (paper section 5.5).

The paper repeats case study 4 on the New England grid scaled to the lowest,
average and peak load of the New South Wales grid, 5,897, 6,968 and
8,214 MW, with the grid re-linearized and the controller re-synthesized at
each point.  This module makes, for each point, the scaled case file
``case/ieee39_op<MW>.xlsx``, its full-order linear model
``case/ieee39_linear_op<MW>.npz`` (made like ``case/ieee39_linear.npz``:
``GridCase(case, pss=True).init()`` then ``linearize()``, every load bus an
EV bus) and its verified robust mixed H2/H∞ gain file
``gains/mixed_robust_op<MW>.{npz,json}`` (made like ``gains/mixed_robust``:
:func:`~offline_synthesis.pipeline.design_controller` with its defaults,
order 30, 10 ms frames).  Rebuild everything with::

    python -m offline_synthesis.operating_points

Scaling rule
------------
With ``P_base`` = 6,150.13 MW, the total of the 19 ``PQ`` loads of the base
case ``case/ieee39_evshield.xlsx``, and ``k = P_target / P_base``
(0.9588, 1.1330, 1.3356):

* every ``PQ`` load: ``p0`` and ``q0`` times ``k`` (power factors unchanged);
* every static generator (``PV`` and ``Slack``): dispatch ``p0`` times
  ``k``.  The power flow is re-solved when the case is loaded; the slack
  generator (bus 39) also takes up the change of the losses;
* every generator's rating times ``k``: ``Sn``, ``pmax``, ``pmin``,
  ``qmax``, ``qmin`` of ``PV`` and ``Slack`` and ``Sn`` of every synchronous
  machine (``GENROU``).  Each machine then runs at the per-unit loading of
  the base case on its own rating (as if ``k`` times the capacity were
  committed), so no generator, governor or exciter limit is closer than in
  the base case;
* everything else is the base case: network (lines, transformers, shunts),
  voltage set-points, and the per-unit machine, exciter, governor and PSS
  data on each machine's own base (inertia constants, reactances, time
  constants, droops, gains and limits).

The EV and attack loads that :class:`~offline_synthesis.grid.GridCase` adds
are zero at the operating point and are not part of the total.

Why the ratings are scaled too: dispatch scaled alone (``scale_ratings=False``)
solves and initializes at every point, but at 6,968 MW seven generators
exceed their ``pmax`` (ANDES does not enforce it) and G32 its MVA rating, and
at 8,214 MW the load exceeds the case's total capacity (7,493 MW), G31 and G32
start beyond their governor limit ``VMAX`` (which ANDES's ``allow_adjust``
silently raises at initialization, leaving the valve on its limit: no
upward governor response), G31 exceeds ``qmax``, the slack its ``pmax``, and
machines run at up to 121 % of their MVA rating.  :func:`check_operating_point`
lists such violations.

Consequences of the rule: on the 100 MVA system base, inertia
(``M Sn / S_base``) and governor gain (``Sn / (R S_base)``) grow with ``k``,
machine reactances shrink with ``1/k``, while the network is unchanged, so
the network is the more stressed the higher the load (bus-angle spread 19.9,
23.8 and 28.5 degrees against 20.8 in the base case).

Files are written deterministically (fixed timestamps inside the xlsx), so
a rebuild from the same base case gives the same bytes and the same case
hash.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import math
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np

from .case_build import XLSX_TIMESTAMP, load_system, write_reproducible  # noqa: F401 (re-exported)
from .errors import CaseError
from .grid import DEFAULT_CASE, S_BASE_MVA, GridCase

#: NSW-like lowest load, MW (paper section 5.5).
LOW_LOAD_MW = 5897.0
#: NSW-like average load, MW: the average operating point.
AVERAGE_LOAD_MW = 6968.0
#: NSW-like peak load, MW.
PEAK_LOAD_MW = 8214.0
#: The three operating points, MW, lowest to peak.
OPERATING_POINTS_MW = (LOW_LOAD_MW, AVERAGE_LOAD_MW, PEAK_LOAD_MW)
#: Total PQ load of the base case ``ieee39_evshield.xlsx``, MW (MATPOWER case39 at the
#: 19 load buses); :func:`scale_case` reads it from the base file it is given.
BASE_LOAD_MW = 6150.13

#: Where the case files and linear models go (this package's ``case`` folder).
CASE_DIR = Path(__file__).parent / "case"
#: Where the gain files go.
GAIN_DIR = Path(__file__).parent / "gains"

#: Static generator parameters scaled with the dispatch when ratings are scaled.
STATIC_GEN_RATINGS = ("Sn", "pmax", "pmin", "qmax", "qmin")
#: Parameters ANDES changes at every initialization (static generators handed over
#: to the machines); not limit adjustments.
_STATUS_PARAMS = ("u", "ue")

Progress = Callable[[str], None]


def _quiet():
    return contextlib.redirect_stdout(io.StringIO())


def _label(target_mw: float) -> str:
    if not (math.isfinite(target_mw) and target_mw > 0):
        raise CaseError(f"operating point must be a positive load in MW, got {target_mw!r}")
    return f"op{int(round(target_mw))}"


@dataclasses.dataclass(frozen=True)
class OperatingPointFiles:
    """Where one operating point's files live.

    Attributes
    ----------
    case : Path          scaled ANDES case, ``case/ieee39_op<MW>.xlsx``
    linear : Path        full-order LinearModel, ``case/ieee39_linear_op<MW>.npz``
    gain_stem : Path     gain file stem, ``gains/mixed_robust_op<MW>`` (+ .npz, .json)
    """

    case: Path
    linear: Path
    gain_stem: Path


def operating_point_files(target_mw: float, case_dir=None, gain_dir=None) -> OperatingPointFiles:
    """Paths of the case, linear model and gain file of the point ``target_mw`` (MW)."""
    label = _label(float(target_mw))
    cdir = Path(case_dir) if case_dir is not None else CASE_DIR
    gdir = Path(gain_dir) if gain_dir is not None else GAIN_DIR
    return OperatingPointFiles(case=cdir / f"ieee39_{label}.xlsx",
                               linear=cdir / f"ieee39_linear_{label}.npz",
                               gain_stem=gdir / f"mixed_robust_{label}")


# ----------------------------------------------------------------- case files
def case_total_load(case_path=None) -> tuple[float, float]:
    """Total ``PQ`` load of a case file, (MW, Mvar), as written in the file."""
    ss = load_system(Path(case_path) if case_path is not None else Path(str(DEFAULT_CASE)))
    return (float(np.sum(ss.PQ.p0.v)) * S_BASE_MVA, float(np.sum(ss.PQ.q0.v)) * S_BASE_MVA)


def _scale(param, k: float) -> None:
    param.v[:] = [float(v) * k for v in param.v]


def scale_case(target_mw: float, out_path, base_case=None, *, scale_ratings: bool = True) -> Path:
    """Write the base case scaled to a total load of ``target_mw`` (MW) to ``out_path`` (xlsx).

    Parameters
    ----------
    target_mw : float
        Total ``PQ`` load of the scaled case, MW (> 0).
    out_path : path
        Output ``.xlsx`` file (written atomically; folders are created).
    base_case : path, optional
        Case to scale; default the project's ``ieee39_evshield.xlsx``.
    scale_ratings : bool, optional
        Scale the generator ratings with the dispatch (default; see the
        module docstring).  ``False`` scales loads and dispatch only.

    Returns
    -------
    Path
        ``out_path``.

    Raises
    ------
    CaseError
        Non-positive target, missing base case, or a base case without load.

    Notes
    -----
    ``k = target_mw / P_base``; loads ``p0, q0`` and static-generator
    ``p0`` are multiplied by ``k``, and with ``scale_ratings`` also
    :data:`STATIC_GEN_RATINGS` and the machines' ``Sn``.  Everything else is
    copied.  The xlsx's internal timestamps are fixed, so equal inputs give
    equal bytes (and equal :func:`~offline_synthesis.grid.case_digest`).

    Examples
    --------
    >>> scale_case(AVERAGE_LOAD_MW, "/tmp/ieee39_op6968.xlsx")  # doctest: +SKIP
    PosixPath('/tmp/ieee39_op6968.xlsx')
    """
    target = float(target_mw)
    _label(target)
    base = Path(base_case) if base_case is not None else Path(str(DEFAULT_CASE))
    if not base.is_file():
        raise CaseError(f"base case not found: {base}")
    ss = load_system(base)
    base_mw = float(np.sum(ss.PQ.p0.v)) * S_BASE_MVA
    if not base_mw > 0:
        raise CaseError(f"base case {base.name} has no load to scale ({base_mw} MW)")
    k = target / base_mw
    _scale(ss.PQ.p0, k)
    _scale(ss.PQ.q0, k)
    for name in ("PV", "Slack"):
        model = getattr(ss, name)
        _scale(model.p0, k)
        if scale_ratings:
            for pname in STATIC_GEN_RATINGS:
                _scale(getattr(model, pname), k)
    if scale_ratings:
        for model in ss.groups["SynGen"].models.values():
            if model.n:
                _scale(model.Sn, k)

    return write_reproducible(ss, out_path)


# ---------------------------------------------------------------- checks
@dataclasses.dataclass(frozen=True)
class OperatingPointCheck:
    """Power flow and initialization of one case.

    Attributes
    ----------
    case_path : Path
    converged : bool             power flow converged
    pflow_iterations : int
    initialized : bool           time-domain initialization succeeded
    load_mw, load_mvar : float   total ``PQ`` load (EV and attack loads excluded)
    generation_mw : float        total static-generator output of the power flow
    losses_mw : float            ``generation_mw - load_mw``
    gen_p_mw : dict              generator (``'G<bus>'``) -> active power, MW
    gen_loading : dict           generator -> apparent power / MVA rating
    angle_spread_deg : float     largest minus smallest bus angle
    v_min_pu, v_max_pu : float   bus voltage range
    residual_f, residual_g : float
        Largest differential / algebraic equation mismatch after the
        time-domain initialization (pu; NaN if it failed): how close to an
        equilibrium the simulation starts.
    violations : tuple of str    limits exceeded, and limits ANDES adjusted to initialize
    """

    case_path: Path
    converged: bool
    pflow_iterations: int
    initialized: bool
    load_mw: float
    load_mvar: float
    generation_mw: float
    losses_mw: float
    gen_p_mw: dict
    gen_loading: dict
    angle_spread_deg: float
    v_min_pu: float
    v_max_pu: float
    residual_f: float
    residual_g: float
    violations: tuple

    @property
    def passed(self) -> bool:
        """Converged, initialized, and no violation."""
        return self.converged and self.initialized and not self.violations


def _num_params(ss) -> dict:
    """(model, param) -> copy of the values, for every numeric parameter in use."""
    snap = {}
    for name, model in ss.models.items():
        if not model.n:
            continue
        for pname, param in model.num_params.items():
            if pname in _STATUS_PARAMS:
                continue
            try:
                snap[(name, pname)] = np.array(param.v, dtype=float)
            except (TypeError, ValueError):
                continue
    return snap


def check_operating_point(grid: GridCase) -> OperatingPointCheck:
    """Solve the power flow of ``grid``, initialize it and check the generators' limits.

    Parameters
    ----------
    grid : GridCase
        Not yet initialized; it is initialized here (:meth:`GridCase.init`)
        and can be linearized or advanced afterwards.

    Returns
    -------
    OperatingPointCheck
        Its ``violations`` name every generator whose power-flow ``P`` or
        ``Q`` is outside ``[pmin, pmax]`` / ``[qmin, qmax]`` or whose
        apparent power exceeds its ``Sn``, and every parameter that ANDES
        changed during initialization (``allow_adjust`` raises a governor's
        ``VMAX`` or an exciter's ``VRMAX`` that the initial state exceeds).
    """
    ss = grid.system
    before = _num_params(ss)
    with _quiet():
        ss.PFlow.run()
    converged = bool(ss.PFlow.converged)
    violations = []
    gen_p, loading = {}, {}
    gen_total = 0.0
    for name in ("PV", "Slack"):
        model = getattr(ss, name)
        for i, bus in enumerate(model.bus.v):
            g = f"G{int(bus)}"
            p, q = model.p.v[i] * S_BASE_MVA, model.q.v[i] * S_BASE_MVA
            gen_total += p
            gen_p[g] = float(p)
            sn = float(model.Sn.v[i])
            loading[g] = float(math.hypot(p, q) / sn)
            for what, val, lo, hi, unit in (
                    ("P", p, model.pmin.v[i], model.pmax.v[i], "MW"),
                    ("Q", q, model.qmin.v[i], model.qmax.v[i], "Mvar")):
                lo, hi = lo * S_BASE_MVA, hi * S_BASE_MVA
                if val > hi + 1e-6:
                    violations.append(f"{g}: {what} {val:.1f} {unit} above its maximum {hi:.1f}")
                elif val < lo - 1e-6:
                    violations.append(f"{g}: {what} {val:.1f} {unit} below its minimum {lo:.1f}")
            if loading[g] > 1 + 1e-9:
                violations.append(f"{g}: {math.hypot(p, q):.0f} MVA, "
                                  f"{100 * loading[g]:.1f} % of its {sn:.0f} MVA rating")
    is_load = [not str(i).startswith(("EV_", "ATK_")) for i in ss.PQ.idx.v]
    load_mw = float(np.sum(np.asarray(ss.PQ.p0.v)[is_load])) * S_BASE_MVA
    load_mvar = float(np.sum(np.asarray(ss.PQ.q0.v)[is_load])) * S_BASE_MVA
    angles = np.asarray(ss.Bus.a.v, dtype=float)
    volts = np.asarray(ss.Bus.v.v, dtype=float)
    niter = int(ss.PFlow.niter)

    initialized = False
    residual_f = residual_g = float("nan")
    if converged:
        try:
            grid.init()
            initialized = True
            residual_f = float(np.abs(ss.dae.f).max())
            residual_g = float(np.abs(ss.dae.g).max())
        except CaseError as exc:
            violations.append(str(exc))
        after = _num_params(ss)
        for key, v0 in before.items():
            v1 = after.get(key)
            if v1 is None or v1.shape != v0.shape:
                continue
            changed = np.where(~np.isclose(v0, v1, rtol=1e-9, atol=0, equal_nan=True))[0]
            model = getattr(ss, key[0])
            for j in changed:
                violations.append(f"ANDES adjusted {key[0]}.{key[1]} of {model.idx.v[j]} from "
                                  f"{v0[j]:.6g} to {v1[j]:.6g} to initialize (system base)")
    else:
        violations.append("power flow did not converge")
    return OperatingPointCheck(
        case_path=grid.case_path, converged=converged, pflow_iterations=niter,
        initialized=initialized, load_mw=load_mw, load_mvar=load_mvar,
        generation_mw=float(gen_total), losses_mw=float(gen_total - load_mw), gen_p_mw=gen_p,
        gen_loading=loading, angle_spread_deg=float(np.degrees(np.ptp(angles))),
        v_min_pu=float(volts.min()), v_max_pu=float(volts.max()), residual_f=residual_f,
        residual_g=residual_g, violations=tuple(violations))


def flat_run_drift_hz(grid: GridCase, duration_s: float = 2.0) -> float:
    """Largest generator-frequency change, Hz, over ``duration_s`` s without disturbance.

    ``grid`` must be initialized; it is advanced by ``duration_s``.
    """
    f0 = grid.freq_hz().copy()
    grid.advance(grid.t_s + float(duration_s))
    return float(np.abs(grid.freq_hz() - f0).max())


# ---------------------------------------------------------------- building
@dataclasses.dataclass(frozen=True)
class OperatingPointResult:
    """What :func:`build_operating_point` made and measured.

    Attributes
    ----------
    target_mw : float
    files : OperatingPointFiles
    check : OperatingPointCheck
    case_hash : str                 ``case_digest(case, pss=True, ev_buses=LOAD_BUSES)``
    n_states : int                  full-order model states
    spectral_abscissa : float       largest real part of the eigenvalues of A, 1/s
    inter_area : Mode or None       lowest inter-area mode (``modes.inter_area_mode``)
    flat_drift_hz : float or None   :func:`flat_run_drift_hz` result
    gain : GainFile or None         the saved gain (None when not synthesized)
    wall_s : dict                   stage -> wall-clock seconds
    """

    target_mw: float
    files: OperatingPointFiles
    check: OperatingPointCheck
    case_hash: str
    n_states: int
    spectral_abscissa: float
    inter_area: object
    flat_drift_hz: float | None
    gain: object
    wall_s: dict


def build_operating_point(target_mw: float, *, synthesize: bool = True, flat_run_s: float = 2.0,
                          case_dir=None, gain_dir=None, base_case=None,
                          progress: Progress | None = None) -> OperatingPointResult:
    """Scale, check, linearize and (optionally) synthesize one operating point.

    Writes the case file, the linear model and, with ``synthesize``, the
    verified robust mixed gain file (paths: :func:`operating_point_files`).

    Raises
    ------
    CaseError
        The power flow or initialization failed, a limit is violated, the
        model is not Hurwitz, or the no-disturbance run drifts (> 1e-4 Hz).
    SynthesisError
        The synthesis or its verification failed.
    """
    from .gainfile import save_gain_file
    from .modes import electromechanical_modes, inter_area_mode
    from .pipeline import design_controller

    say = progress or (lambda msg: None)
    target = float(target_mw)
    files = operating_point_files(target, case_dir, gain_dir)
    label = _label(target)
    wall = {}

    t = time.perf_counter()
    scale_case(target, files.case, base_case)
    wall["scale_s"] = time.perf_counter() - t
    say(f"{label}: case written to {files.case}")

    t = time.perf_counter()
    grid = GridCase(files.case, pss=True)
    check = check_operating_point(grid)
    wall["power_flow_init_s"] = time.perf_counter() - t
    say(f"{label}: power flow {'converged' if check.converged else 'FAILED'} in "
        f"{check.pflow_iterations} iterations; load {check.load_mw:.1f} MW, generation "
        f"{check.generation_mw:.1f} MW, losses {check.losses_mw:.1f} MW, largest machine "
        f"loading {100 * max(check.gen_loading.values()):.1f} %; initial mismatch "
        f"{check.residual_f:.1e} (f) / {check.residual_g:.1e} (g) pu")
    if not check.passed:
        raise CaseError(f"{label}: " + "; ".join(check.violations))

    t = time.perf_counter()
    model = grid.linearize()
    wall["linearize_s"] = time.perf_counter() - t
    abscissa = float(np.linalg.eigvals(model.A).real.max())
    if not abscissa < 0:
        raise CaseError(f"{label}: linear model is not Hurwitz (spectral abscissa {abscissa:.4g})")
    files.linear.parent.mkdir(parents=True, exist_ok=True)
    model.save(files.linear)
    ia = inter_area_mode(electromechanical_modes(model, grid.gen_names))
    say(f"{label}: {model.n_states} states, spectral abscissa {abscissa:.4f} 1/s"
        + (f", inter-area mode {ia.freq_hz:.3f} Hz damping {ia.damping_ratio:.3f}" if ia else "")
        + f"; written to {files.linear}")

    drift = None
    if flat_run_s > 0:
        t = time.perf_counter()
        drift = flat_run_drift_hz(grid, flat_run_s)
        wall["flat_run_s"] = time.perf_counter() - t
        say(f"{label}: {flat_run_s:g} s without disturbance: largest frequency change "
            f"{drift:.2e} Hz")
        if drift > 1e-4:
            raise CaseError(f"{label}: the undisturbed simulation drifts by {drift:.3g} Hz")

    gain = None
    if synthesize:
        t = time.perf_counter()
        say(f"{label}: mixed robust synthesis of the order-30 controller")
        gain = design_controller(model, "mixed", True, order=30, frame_period_s=0.01,
                                 case_hash=grid.case_hash,
                                 progress=lambda msg: say(f"{label}: {msg}"))
        gain = dataclasses.replace(gain, extra={
            **gain.extra, "operating_point_mw": target, "case_file": files.case.name,
            "linear_model_file": files.linear.name})
        save_gain_file(files.gain_stem, gain)
        wall["design_s"] = time.perf_counter() - t
        say(f"{label}: verified gain written to {files.gain_stem}.npz / .json")
    return OperatingPointResult(
        target_mw=target, files=files, check=check, case_hash=grid.case_hash,
        n_states=model.n_states, spectral_abscissa=abscissa, inter_area=ia,
        flat_drift_hz=drift, gain=gain, wall_s=wall)


def build_all(points=OPERATING_POINTS_MW, *, synthesize: bool = True, flat_run_s: float = 2.0,
              progress: Progress | None = None, **kwargs) -> list[OperatingPointResult]:
    """:func:`build_operating_point` for each point, in turn."""
    return [build_operating_point(mw, synthesize=synthesize, flat_run_s=flat_run_s,
                                  progress=progress, **kwargs) for mw in points]


def format_results(results: list[OperatingPointResult]) -> str:
    """Markdown table of the measured figures."""
    lines = ["| load (MW) | k | generation (MW) | losses (MW) | max loading | angle spread (°) "
             "| states | abscissa (1/s) | inter-area f (Hz) / ζ | flat drift (Hz) "
             "| synthesis (s) | H2 / H∞ (verified) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        c = r.check
        ia = r.inter_area
        ia = f"{ia.freq_hz:.3f} / {ia.damping_ratio:.3f}" if ia is not None else "-"
        if r.gain is not None:
            v = r.gain.verification
            syn = f"{r.gain.extra['timings_s']['synthesis_s']:.1f}"
            norms = f"{v['h2_norm']:.4g} / {v['hinf_norm']:.4g}"
        else:
            syn = norms = "-"
        drift = "-" if r.flat_drift_hz is None else f"{r.flat_drift_hz:.1e}"
        lines.append(f"| {c.load_mw:.1f} | {r.target_mw / BASE_LOAD_MW:.4f} "
                     f"| {c.generation_mw:.1f} | {c.losses_mw:.1f} "
                     f"| {100 * max(c.gen_loading.values()):.1f} % | {c.angle_spread_deg:.1f} "
                     f"| {r.n_states} | {r.spectral_abscissa:.4f} | {ia} | {drift} | {syn} "
                     f"| {norms} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    """``python -m offline_synthesis.operating_points``: (re)build the operating points."""
    parser = argparse.ArgumentParser(
        prog="python -m offline_synthesis.operating_points",
        description="Scale the 39-bus case to NSW-like loads (paper section 5.5), linearize it "
                    "and synthesize a verified robust mixed H2/Hinf gain at each point.")
    parser.add_argument("--points", type=float, nargs="+", default=list(OPERATING_POINTS_MW),
                        metavar="MW", help="total loads, MW (default: %(default)s)")
    parser.add_argument("--no-synthesis", action="store_true",
                        help="case files and linear models only")
    parser.add_argument("--flat-run-s", type=float, default=2.0,
                        help="length of the no-disturbance check run, s (0: skip)")
    args = parser.parse_args(argv)

    def say(msg):
        print(f"[operating_points] {msg}", file=sys.stderr, flush=True)

    results = build_all(args.points, synthesize=not args.no_synthesis,
                        flat_run_s=args.flat_run_s, progress=say)
    print(format_results(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
