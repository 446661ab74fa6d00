"""``evshield synthesize``: design, verify and save an EV feedback gain file (or tune one)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .cmd_model import linearized, progress

CONTROLLERS = ("h2", "hinf", "mixed")
#: The paper's attack 3 / 4 eigenvalue targets (attacker_node's defaults for its strategies).
ATTACK_LAMBDA = {3: 0.3, 4: 0.5}


def _number(name: str, text, positive: bool) -> float:
    """``text`` as a finite number, > 0 (``positive``) or >= 0; ValueError (one line) if not."""
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{name} must be a number, got {text!r}") from None
    if not (math.isfinite(v) and (v > 0 if positive else v >= 0)):
        raise ValueError(f"{name} must be {'positive' if positive else '>= 0'}, got {v:g}")
    return v


def add_parser(sub) -> None:
    p = sub.add_parser("synthesize", help="synthesize a verified H2 / Hinf / mixed EV feedback gain")
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--controller", choices=CONTROLLERS)
    which.add_argument("--all-robust", action="store_true",
                       help="the three robust gains, as committed under "
                            "offline_synthesis/offline_synthesis/gains/ (give that folder as --out); "
                            "with --tune each one is tuned")
    p.add_argument("--robust", action="store_true",
                   help="robust to EV-feedback uncertainty dB = H F E2 (equations 36, 38, 45-46)")
    p.add_argument("--order", type=int, default=30, help="reduced model order (Hankel truncation)")
    p.add_argument("--frame-period-s", type=float, default=0.01, help="PMU frame period, s")
    p.add_argument("--r-rel", type=float, default=None,
                   help="effort weight r = R_REL * ||G_yw||_inf (Hz per MW; default: the case "
                        "file's r_rel, 0.1 for New England, 0.5 for NPCC)")
    p.add_argument("--lam", type=float, default=0.1,
                   help="pole bound: closed-loop Re(s) <= -LAM, 1/s (eq. 19; default 0.1)")
    p.add_argument("--eps", type=float, default=0.2,
                   help="per-channel EV-feedback uncertainty of robust designs (default 0.2)")
    p.add_argument("--pmu-noise-hz", type=float, default=1e-3,
                   help="PMU frequency noise (rms) of the observer weight R = noise^2 I, Hz "
                        "(default 0.001; smaller = faster observer)")
    p.add_argument("--q-d", default="3000", metavar="Q_D",
                   help="observer weight of the load-disturbance state (Q = diag(I, Q_D); "
                        "default 3000; larger = faster estimate); with --tune a comma-separated "
                        "list is swept with every weight")
    p.add_argument("--no-disturbance-observer", action="store_true",
                   help="plain observer: no load-disturbance state, the EVs do not cancel the "
                        "estimated imbalance (u = K x_hat on the reduced state only)")
    p.add_argument("--design", choices=("continuous", "sampled", "both"), default="continuous",
                   help="continuous-time LMIs (default), or the sampled loop: discrete-time LMIs "
                        "at the frame period (delta form, Clarabel, 4-5 min per design; h2 and "
                        "mixed only, with --all-robust hinf stays continuous); both: with --tune, "
                        "every weight with each design")
    p.add_argument("--tune", action="store_true",
                   help="sweep the effort weight (--weights), keep the most attenuating gain "
                        "that passes; print the trade-off table")
    p.add_argument("--weights", default=None, metavar="LIST",
                   help="comma-separated r_rel values for --tune (default 0.1,0.05,0.03,0.025,0.02,"
                        "0.015,0.01)")
    p.add_argument("--case", default=None,
                   help="the grid: a case name (new_england, npcc, wecc), a case file (.yaml), "
                        "or an ANDES case file of the New England grid (default: new_england)")
    p.add_argument("--out", required=True, metavar="PATH",
                   help="gain file stem (writes PATH.npz and PATH.json); with --all-robust: a folder")
    p.set_defaults(func=main)


def paper_attacks(full, frame_period_s: float, case=None):
    """The paper's four attacks on the grid ``case`` (a :class:`CaseSpec`, default New
    England: 800 MW) as :class:`offline_synthesis.tune.LinearAttack` laws on the full linear
    model (attacks 3 and 4: the attacker_node frequency-feedback designs), and the attack-3
    gain on ``full.Bd`` (MW/Hz) for the attack-gain margin.  An attack whose design fails on
    this grid (SynthesisError) is left out, with a progress line."""
    from attacker_node.core import attacker_model
    from attacker_node.dynamic import design_frequency_feedback_attack
    from offline_synthesis.errors import SynthesisError
    from offline_synthesis.modes import EM_BAND_HZ
    from offline_synthesis.tune import LinearAttack

    from offline_synthesis.case_spec import resolve_case

    case = resolve_case(case)
    start_k = int(round(5.0 / frame_period_s))
    kick_k = int(round(0.1 / frame_period_s))
    buses = list(case.attack_buses)
    share = np.full(len(buses), case.attack_mw / len(buses))
    loads4 = np.array([case.loads_mw[b] for b in case.attack4_buses])
    # the switching attack's frequency: the undefended grid's resonance in the EM band (what
    # the attacker's chirp reconnaissance finds)
    f_grid = np.linspace(max(EM_BAND_HZ[0], 0.2), EM_BAND_HZ[1], 721)
    mag = [np.linalg.norm(full.C @ np.linalg.solve(2j * np.pi * f * np.eye(full.n_states) - full.A,
                                                   full.Bd).sum(axis=1)) for f in f_grid]
    f_sw = float(f_grid[int(np.argmax(mag))])

    def static(k, t, y):
        return share if k >= start_k else 0 * share

    def switching(k, t, y):
        on = k >= start_k and math.sin(2 * math.pi * f_sw * (t - 5.0)) >= 0
        return share if on else 0 * share

    def feedback(att, limit):
        def law(k, t, y):
            if k < start_k:
                return 0 * limit
            if k < start_k + kick_k:
                return 0.1 * limit
            return np.clip(-att.K @ y, -limit, limit)
        return law

    out = [LinearAttack("attack 1 (static)", full.Bd, static),
           LinearAttack(f"attack 2 (switching {f_sw:.3f} Hz)", full.Bd, switching)]
    directions = {}
    for n, bus_set, limit in ((3, buses, share),
                              (4, list(case.attack4_buses), case.attack4_mw * loads4 / loads4.sum())):
        own = attacker_model(full, bus_set)
        try:
            att = design_frequency_feedback_attack(own, lambda_att=ATTACK_LAMBDA[n],
                                                   frame_period_s=frame_period_s)
        except SynthesisError as exc:
            # e.g. the static-exciter case: the attacker's design destabilizes another mode
            progress(f"attack {n}: no frequency-feedback attack for this grid ({exc}); "
                     f"left out of the tuning and the attack-gain margins")
            continue
        out.append(LinearAttack(f"attack {n} (frequency feedback)", own.Bd, feedback(att, limit)))
        if list(bus_set) == list(buses):
            directions[f"attack {n}"] = att.K
    return out, directions


def main(args) -> int:
    from offline_synthesis.gainfile import save_gain_file
    from offline_synthesis.lmi import SynthesisOptions
    from offline_synthesis.pipeline import design_controller
    from offline_synthesis.tune import DEFAULT_WEIGHTS, format_table, tune

    if args.order < 1:
        raise ValueError(f"--order must be positive, got {args.order}")
    if not (0 < args.frame_period_s < 1):
        raise ValueError(f"--frame-period-s must be in (0, 1) s, got {args.frame_period_s}")
    if args.r_rel is not None:
        _number("--r-rel", args.r_rel, positive=True)
    _number("--pmu-noise-hz", args.pmu_noise_hz, positive=True)
    _number("--lam", args.lam, positive=False)
    q_ds = [_number("--q-d", q, positive=True) for q in str(args.q_d).split(",") if q.strip()]
    if not q_ds:
        raise ValueError("--q-d: no value given")
    if len(q_ds) > 1 and not args.tune:
        raise ValueError("--q-d: a list needs --tune")
    if not 0 <= _number("--eps", args.eps, positive=False) < 1:
        raise ValueError(f"--eps must be below 1, got {args.eps}")
    weights = DEFAULT_WEIGHTS
    if args.weights is not None:
        if not args.tune:
            raise ValueError("--weights needs --tune")
        weights = [_number("--weights", w, positive=True) for w in args.weights.split(",")
                   if w.strip()]
        if not weights:
            raise ValueError("--weights: no values given")
    jobs = ([(c, True, Path(args.out) / f"{c}_robust") for c in CONTROLLERS]
            if args.all_robust else [(args.controller, args.robust, Path(args.out))])
    if args.design != "continuous" and args.controller == "hinf":
        raise ValueError("--design sampled/both: 'h2' and 'mixed' only (the H-inf effort channel "
                         "has no sampled-loop LMI here); design hinf in continuous time")
    if args.design == "both" and not args.tune:
        raise ValueError("--design both needs --tune")
    progress("loading the ANDES case and linearizing")
    grid, model = linearized(args.case)
    attacks, directions = paper_attacks(model, args.frame_period_s, grid.spec)

    for controller, robust, stem in jobs:
        label = f"{controller}{' robust' if robust else ''}"

        kinds = (["continuous"] if controller == "hinf" or args.design == "continuous" else
                 ["sampled"] if args.design == "sampled" else ["continuous", "sampled"])

        def make(kind, q_d, controller=controller, robust=robust, label=label):
            def design(r_rel):
                opts = SynthesisOptions(r_rel=r_rel, lam=args.lam, eps=args.eps,
                                        frame_period_s=args.frame_period_s
                                        if kind == "sampled" else None)
                progress(f"{label}: {kind} synthesis of the order-{args.order} controller, "
                         f"r_rel {r_rel:g}")
                return design_controller(model, controller, robust, order=args.order,
                                         frame_period_s=args.frame_period_s,
                                         case_hash=grid.case_hash, options=opts,
                                         attack_directions=directions,
                                         pmu_noise_hz=args.pmu_noise_hz,
                                         disturbance_observer=not args.no_disturbance_observer,
                                         q_d=q_d,
                                         progress=lambda msg: progress(f"{label}: {msg}"))
            return design

        if args.tune:
            designs = {(k if len(q_ds) == 1 else f"{k}, q_d {q:g}"): make(k, q)
                       for k in kinds for q in q_ds}
            best, rows = tune(designs, model, controller, attacks,
                              grid.spec.fleet_mw, np.arange(0, model.n_inputs, 2), weights,
                              progress=lambda msg, label=label: progress(f"{label}: {msg}"))
            print(f"## {label}: effort-weight trade-off\n")
            print(format_table(rows))
            print(f"\nchosen: {best.kind} design, r_rel = {best.r_rel:g}\n", flush=True)
            gain = best.gain
        else:
            gain = make(kinds[0], q_ds[0])(grid.spec.r_rel if args.r_rel is None else args.r_rel)
        stem.parent.mkdir(parents=True, exist_ok=True)
        save_gain_file(stem, gain)
        progress(f"{label}: verified gain written to {stem}.npz / {stem}.json")
    return 0
