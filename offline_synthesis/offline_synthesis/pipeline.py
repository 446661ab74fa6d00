"""Full-order model -> verified gain file: reduce, observe, synthesize, verify, margins."""

from __future__ import annotations

import time
from typing import Callable

import numpy as np

from .attack_margin import attack_gain_margins
from .errors import SynthesisError
from .gainfile import GainFile
from .linear import LinearModel
from .lmi import SynthesisOptions, synthesize
from .margins import disk_margins
from .observer import discrete_observer, disturbance_model, lqr_observer
from .reduction import balanced_truncation, energy_share, step_response_error
from .verify import delay_margin, verify_gain

#: Default PMU frequency-measurement noise (rms), Hz, for the observer weight R.
PMU_NOISE_HZ = 1e-3
#: Default observer weight of the load-disturbance state (``Q = diag(I, Q_D)``).
Q_D = 3000.0


def ev_balance(model: LinearModel):
    """Disturbance direction and EV cancellation gain of the disturbance observer.

    Returns
    -------
    E : (r, 1) ndarray
        ``B_P 1 / nb``: a load imbalance ``d`` (MW, positive = net injection) spread evenly
        over the ``nb`` EV buses (``B_P``: the ``P_*`` input columns of ``model.B``).
    K_d : (m, 1) ndarray
        ``-1 / nb`` on every ``P_*`` input, 0 on the Q inputs: the EVs cancel ``d_hat``.

    Raises
    ------
    ValueError
        If ``model`` has no input named ``P_*``.
    """
    cols = [j for j, name in enumerate(model.input_names) if str(name).startswith("P_")]
    if not cols:
        raise ValueError("disturbance observer: the model has no P_* (EV active power) input")
    nb = len(cols)
    E = model.B[:, cols].sum(axis=1, keepdims=True) / nb
    K_d = np.zeros((model.n_inputs, 1))
    K_d[cols, 0] = -1.0 / nb
    return E, K_d


def design_controller(full_model: LinearModel, controller: str = "mixed", robust: bool = True,
                      order: int = 30, frame_period_s: float = 0.01, case_hash: str = "",
                      options: SynthesisOptions | None = None, observer_Q=None, observer_R=None,
                      margins: bool | None = None, n_draws: int = 200, seed: int = 0,
                      attack_directions=None, pmu_noise_hz: float = PMU_NOISE_HZ,
                      disturbance_observer: bool = True, q_d: float = Q_D,
                      progress: Callable[[str], None] | None = None) -> GainFile:
    """Design, verify and package one controller.

    Parameters
    ----------
    full_model : LinearModel
        Full-order, Hurwitz grid model (units of :mod:`linear`).
    controller : {'h2', 'hinf', 'mixed'}
    robust : bool
        Robust against per-channel input-gain uncertainty ``options.eps``.
    order : int, optional
        Reduced order (default 30).
    frame_period_s : float, optional
        PMU frame period for the discrete observer, seconds (default 0.01).
    case_hash : str, optional
        Identifier of the grid case, stored in the sidecar.
    options : SynthesisOptions, optional
    observer_Q, observer_R : array_like, optional
        Observer weights.  Defaults: ``Q = I`` (balanced reduced states) and
        ``R = (1e-3 Hz)^2 I`` (1 mHz rms PMU frequency noise).  The identity
        default of :func:`observer.lqr_observer` (``R = 1 Hz^2``) gives an
        observer so slow that on the IEEE-39 model the observer-based loop
        attenuated the worst attack response by 0.5 % instead of 12x.
    margins : bool, optional
        Compute disk margins (default: for robust designs only).
    n_draws, seed : int, optional
        Monte-Carlo draws per level and seed for the verification.
    pmu_noise_hz : float, optional
        PMU frequency noise (rms) of the default observer weight ``R = pmu_noise_hz^2 I``,
        Hz (default :data:`PMU_NOISE_HZ`); smaller = faster observer.
    attack_directions : mapping of str to (q, p) arrays, optional
        Frequency-feedback attack gains (MW/Hz) on ``full_model.Bd`` along which the
        attack-gain margin is computed, besides the worst direction found
        (:func:`attack_margin.attack_gain_margins`); stored in ``extra``.
    disturbance_observer : bool, optional
        Default True: the observer also estimates a constant load imbalance ``d`` (MW) on
        the EV buses (:func:`ev_balance`, :func:`observer.augment_disturbance`) and the EVs
        cancel it: the gain file's ``K = [K_lmi, K_d]`` on ``x_hat = [z_hat; d_hat]``.
        The LMI gain ``K_lmi`` is the same either way.  False: plain observer, ``K = K_lmi``.
    q_d : float, optional
        Observer weight of ``d`` (``Q = diag(observer_Q, q_d)``, default :data:`Q_D`);
        larger = faster estimate.
    progress : callable(str), optional
        Receives one line per stage.

    Returns
    -------
    GainFile
        Not yet written; see :func:`gainfile.save_gain_file`.

    Raises
    ------
    SynthesisError
        If any step fails or any verification check fails (the message lists
        the failures).
    """
    say = progress or (lambda msg: None)
    opts = options or SynthesisOptions()
    timings = {}

    t = time.perf_counter()
    say(f"reduce: balanced truncation {full_model.n_states} -> {order} states")
    red = balanced_truncation(full_model, order)
    share = float(energy_share(red.hsv, order)[0])
    share2 = float(energy_share(red.hsv, order, squared=True)[0])
    step = step_response_error(full_model, red.reduced)
    timings["reduction_s"] = time.perf_counter() - t
    say(f"reduce: kept {100 * share:.2f} % of the HSV sum ({100 * share2:.3f} % of squares), "
        f"step error {100 * step.worst:.1f} % (worst attack channel)")

    t = time.perf_counter()
    model = red.reduced
    Q_obs = np.eye(order) if observer_Q is None else observer_Q
    if not (pmu_noise_hz > 0 and np.isfinite(pmu_noise_hz)):
        raise ValueError(f"pmu_noise_hz must be positive, got {pmu_noise_hz}")
    R_obs = pmu_noise_hz**2 * np.eye(model.n_outputs) if observer_R is None else observer_R
    if disturbance_observer:
        if not (q_d > 0 and np.isfinite(q_d)):
            raise ValueError(f"q_d must be positive, got {q_d}")
        E, K_d = ev_balance(model)
        omodel = disturbance_model(model, E)
        Q_o = np.block([[np.asarray(Q_obs, dtype=float), np.zeros((order, 1))],
                        [np.zeros((1, order)), np.array([[float(q_d)]])]])
    else:
        omodel, Q_o = model, Q_obs
    L = lqr_observer(omodel.A, omodel.C, Q_o, R_obs)
    obs = discrete_observer(omodel.A, omodel.B, omodel.C, L, frame_period_s)
    obs_abscissa = float(np.max(np.linalg.eigvals(omodel.A - L @ omodel.C).real))
    timings["observer_s"] = time.perf_counter() - t
    dist = f"load-disturbance state (q_d {q_d:g}), " if disturbance_observer else ""
    say(f"observer: {dist}A - L C abscissa {obs_abscissa:.3f} 1/s, frame {frame_period_s * 1e3:g} ms")

    say(f"synthesize: {controller}{' robust' if robust else ''} ({opts.solver})")
    res = synthesize(model, controller, robust, opts)
    timings["synthesis_s"] = res.solve_time_s + res.setup_time_s
    say(f"synthesize: {res.status} in {res.solve_time_s:.1f} s, gamma2={res.gamma2}, "
        f"rho={res.rho}, ||K||={np.linalg.norm(res.K, 2):.3g}")
    K_run = np.hstack([res.K, K_d]) if disturbance_observer else res.K

    t = time.perf_counter()
    say("verify: design model, Monte Carlo, full-order observer loop")
    ver = verify_gain(model, res.K, res, full_model=full_model, L=L,
                      frame_period_s=frame_period_s, n_draws=n_draws, seed=seed,
                      observer_model=omodel, K_loop=K_run)
    timings["verification_s"] = time.perf_counter() - t
    if not ver.passed:
        raise SynthesisError(f"{controller}{' robust' if robust else ''}: verification failed: "
                             + "; ".join(ver.failures))
    say(f"verify: passed (abscissa {ver.spectral_abscissa:.3f}, full loop "
        f"{ver.full_loop_abscissa:.3f} 1/s, sampled radius {ver.discrete_loop_radius:.5f})")

    t = time.perf_counter()
    say("margins: delay margin and attack-gain margins of the sampled loop")
    dmargin = delay_margin(full_model, omodel, K_run, L, frame_period_s)
    agm = attack_gain_margins(full_model, omodel, K_run, L, frame_period_s, attack_directions)
    timings["attack_margin_s"] = time.perf_counter() - t
    say("margins: delay " + (f"{1e3 * dmargin:.0f} ms" if np.isfinite(dmargin) else "> 100 ms")
        + "; attack gain " + ", ".join(f"{m.direction} {m.ratio:.1f}x ({m.defended_mw_per_hz:.0f}"
                                       f" vs {m.undefended_mw_per_hz:.0f} MW/Hz)" for m in agm))

    table = sampled_disk = None
    if margins if margins is not None else robust:
        t = time.perf_counter()
        say("margins: disk margins at the plant input")
        # on the continuous-time design loop, as the paper's Table 3 (MATLAB diskmargin) ...
        table = disk_margins(model.A, model.B, res.K, input_names=model.input_names)
        # ... and on the loop sampled at the frame period (what runs), skew 0
        from .lmi import sampled_plant
        Phi, Gam, _ = sampled_plant(model.A, model.B, model.Bd, frame_period_s)
        sampled_disk = disk_margins(Phi, Gam, res.K, skews=(0.0,), loop_at_a_time=False,
                                    dt_s=frame_period_s).multiloop_gain[0]
        timings["margins_s"] = time.perf_counter() - t
        say("margins:\n" + table.format())

    return GainFile(
        K=K_run, L=L, Ar=model.A, Br=model.B, Bdr=model.Bd, Cr=model.C, T=red.T, Ti=red.Ti,
        Ad_obs=obs.Ad, Bd_obs=obs.Bd, Ld_obs=obs.Ld, frame_period_s=float(frame_period_s),
        controller=res.controller, robust=res.robust, order=int(order), eps=res.eps,
        lam=res.lam, M=res.M, r_weight=res.r_weight, case_hash=str(case_hash),
        model_digest=full_model.digest(), solver=res.solver, status=res.status,
        gamma2=res.gamma2, rho=res.rho, alpha=res.alpha, verification=ver.to_dict(),
        margins=None if table is None else table.to_dict(),
        input_names=model.input_names, output_names=model.output_names,
        disturbance_names=model.disturbance_names,
        n_disturbance=1 if disturbance_observer else 0, C_obs=omodel.C,
        extra={"timings_s": timings, "hsv_share": share, "hsv_share_squared": share2,
               "step_error_relative_rms": step.relative_rms.tolist(),
               "reduction_error_bound": red.error_bound, "residuals": res.residuals,
               "gamma2_open_loop": res.gamma2_open_loop, "rho_open_loop": res.rho_open_loop,
               "hinf_effort": res.hinf_effort, "n_solves": res.n_solves,
               "r_rel": None if opts.r_weight is not None else float(opts.r_rel),
               "design": "continuous" if res.frame_period_s is None else
               f"sampled at {res.frame_period_s:g} s",
               "delay_margin_s": float(dmargin) if np.isfinite(dmargin) else str(dmargin),
               "attack_gain_margin": [m.to_dict() for m in agm],
               "sampled_disk_margin_sigma0": None if sampled_disk is None else
               [float(v) if np.isfinite(v) else str(v) for v in sampled_disk],
               "observer": {
                   "method": (f"lqr_observer Q=I R=({1e3 * pmu_noise_hz:g} mHz)^2 I"
                              if observer_Q is None and observer_R is None
                              else "lqr_observer custom Q/R"),
                   "disturbance": ("constant load imbalance d (MW) along E = B_P 1/nb, "
                                   "cancelled by the EVs (K_d = -1/nb on every P input)"
                                   if disturbance_observer else None),
                   "q_d": float(q_d) if disturbance_observer else None,
                   "E": E if disturbance_observer else None},
               "observer_abscissa": obs_abscissa})
