"""Attacker core: load-altering attack strategies answering PMU frames.

No ROS import.  Times are integer nanoseconds of simulation time; loads in MW
(positive = more load).

A strategy answers frame ``k`` (time ``t_k``) with the attack load for the
interval ``[t_k, t_k+1)``: per channel a value and the delay after ``t_k`` at
which it takes effect (before that the previous value holds).  Strategies
get the frame's frequencies, so feedback attacks (paper section 2.2, attacks
3 and 4: :class:`FrequencyFeedbackStrategy`) fit the same interface: subclass :class:`AttackStrategy` and add it
to :data:`STRATEGIES`.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import Sequence

import numpy as np

from evshield_base.contract import ATTACK_BUSES, FRAME_PERIOD_S, NOMINAL_FREQ_HZ, NS_PER_S, s_to_ns

from .recon import chirp_mw, estimate_response, square_wave_mw

# The feedback attacks' designs (attacker_node.dynamic: scipy.optimize, offline_synthesis) are
# imported where those attacks are built: a static attacker starts 1 s sooner without them.


class AttackError(ValueError):
    """Bad attack configuration."""


@dataclasses.dataclass
class AttackAnswer:
    """Attack load for one frame: ``p_mw`` (n,) MW, ``delay_s`` (n,) s after the frame stamp."""

    p_mw: np.ndarray
    delay_s: np.ndarray


class AttackStrategy(abc.ABC):
    """Base class; one instance per run.

    Parameters
    ----------
    buses : sequence of int
        Attacked buses (channel order).
    """

    def __init__(self, buses: Sequence[int]):
        self.buses = tuple(int(b) for b in buses)
        if not self.buses:
            raise AttackError("no attack buses")
        self.n = len(self.buses)

    @abc.abstractmethod
    def answer(self, seq: int, stamp_ns: int, period_ns: int, f_hz: np.ndarray | None) -> AttackAnswer:
        """Attack load for frame ``seq`` at ``stamp_ns``; ``f_hz`` the frame's frequencies (may be None)."""


class NoAttack(AttackStrategy):
    """Zero load (the lock-step still gets an answer every frame)."""

    def answer(self, seq, stamp_ns, period_ns, f_hz):
        return AttackAnswer(np.zeros(self.n), np.zeros(self.n))


class StaticAttack(AttackStrategy):
    """A step of ``total_mw`` split over the buses at ``start_s`` (paper attack 1: 800 MW at 5 s).

    Parameters
    ----------
    buses : sequence of int
    total_mw : float            step size, MW (positive = more load)
    start_s : float             step time, s (need not be on a frame)
    weights : sequence, optional
        Split over the buses (normalized); default equal.
    stop_s : float, optional
        End of the step, s (``inf``: never).
    """

    def __init__(self, buses, total_mw: float, start_s: float, weights=None, stop_s: float = float("inf")):
        super().__init__(buses)
        if not np.isfinite(total_mw):
            raise AttackError(f"total_mw must be finite, got {total_mw}")
        if not (start_s >= 0 and np.isfinite(start_s)):
            raise AttackError(f"start_s must be >= 0, got {start_s}")
        if not stop_s > start_s:
            raise AttackError(f"stop_s ({stop_s}) must be after start_s ({start_s})")
        w = np.ones(self.n) if weights is None or len(weights) == 0 else np.asarray(weights, dtype=float)
        if w.shape != (self.n,) or not np.all(np.isfinite(w)) or w.min() < 0 or w.sum() <= 0:
            raise AttackError(f"weights must be {self.n} non-negative numbers with a positive sum")
        self.step_mw = total_mw * w / w.sum()
        self.start_ns = s_to_ns(start_s)
        self.stop_ns = s_to_ns(stop_s) if np.isfinite(stop_s) else None
        self._zero = np.zeros(self.n)

    def _level(self, t_ns: int) -> np.ndarray:
        on = t_ns >= self.start_ns and (self.stop_ns is None or t_ns < self.stop_ns)
        return self.step_mw if on else self._zero

    def answer(self, seq, stamp_ns, period_ns, f_hz):
        t1 = stamp_ns + period_ns
        # the next change inside [t_k, t_k+1), if any
        for edge in (self.start_ns, self.stop_ns):
            if edge is not None and stamp_ns < edge < t1:
                return AttackAnswer(self._level(edge).copy(), np.full(self.n, (edge - stamp_ns) / NS_PER_S))
        return AttackAnswer(self._level(stamp_ns).copy(), np.zeros(self.n))


def _split(n: int, total_mw: float, weights) -> np.ndarray:
    """``total_mw`` split over ``n`` buses by ``weights`` (default equal), MW."""
    w = np.ones(n) if weights is None or len(weights) == 0 else np.asarray(weights, dtype=float)
    if w.shape != (n,) or not np.all(np.isfinite(w)) or w.min() < 0 or w.sum() <= 0:
        raise AttackError(f"weights must be {n} non-negative numbers with a positive sum")
    if not (np.isfinite(total_mw) and total_mw > 0):
        raise AttackError(f"total_mw must be positive, got {total_mw}")
    return total_mw * w / w.sum()


class SwitchingAttack(AttackStrategy):
    """Paper attack 2: the loads switched on and off at a grid resonance.

    Reconnaissance (unless ``freq_hz`` is given): from ``recon_start_s`` for
    ``recon_s`` the loads inject a small linear chirp (``chirp_mw`` total,
    ``chirp_f0_hz`` to ``chirp_f1_hz``); the attacker records the frames' Δf
    and, at the end, picks the largest resonance of the estimated frequency
    response (:func:`attacker_node.recon.estimate_response`).  From
    ``start_s`` the loads switch between 0 and their share of ``total_mw``
    (square wave, 50 % duty) at that frequency.

    Attributes
    ----------
    freq_hz : float or None     the switching frequency (None until identified)
    response : FrequencyResponse or None   the reconnaissance estimate
    """

    def __init__(self, buses, total_mw: float = 800.0, start_s: float = 5.0, freq_hz: float = 0.0,
                 weights=None, recon_start_s: float = 0.0, recon_s: float = 60.0,
                 chirp_mw: float = 40.0, chirp_f0_hz: float = 0.1, chirp_f1_hz: float = 3.0,
                 stop_s: float = float("inf")):
        super().__init__(buses)
        self.on_mw = _split(self.n, total_mw, weights)
        self.share = self.on_mw / self.on_mw.sum()
        self.freq_hz = float(freq_hz) if freq_hz and freq_hz > 0 else None
        self.start_ns, self.stop_ns = s_to_ns(start_s), (s_to_ns(stop_s) if np.isfinite(stop_s) else None)
        self.recon = None
        if self.freq_hz is None:
            if not (recon_s > 0 and 0 < chirp_f0_hz < chirp_f1_hz and chirp_mw > 0):
                raise AttackError("reconnaissance needs recon_s > 0, chirp_mw > 0 and 0 < f0 < f1")
            if recon_start_s + recon_s > start_s:
                raise AttackError(f"the reconnaissance ({recon_start_s} s + {recon_s} s) must end "
                                  f"before the attack starts ({start_s} s)")
            self.recon = dict(t0_ns=s_to_ns(recon_start_s), t1_ns=s_to_ns(recon_start_s + recon_s),
                              duration_s=recon_s, amp=chirp_mw, f0=chirp_f0_hz, f1=chirp_f1_hz,
                              u=[], y=[])
        self.response = None

    def _chirp(self, t_ns: int) -> float:
        r = self.recon
        return float(chirp_mw((t_ns - r["t0_ns"]) / NS_PER_S, r["amp"], r["f0"], r["f1"], r["duration_s"]))

    def answer(self, seq, stamp_ns, period_ns, f_hz):
        r = self.recon
        if r is not None and self.freq_hz is None:
            if r["t0_ns"] <= stamp_ns < r["t1_ns"]:
                u = self._chirp(stamp_ns)
                r["u"].append(u)
                r["y"].append(np.asarray(f_hz, dtype=float) - NOMINAL_FREQ_HZ)
                return AttackAnswer(self.share * u, np.zeros(self.n))
            if stamp_ns >= r["t1_ns"]:
                y = np.array(r["y"])
                # the load applied over frame k answers frame k: y[k+1] is its first response
                self.response = estimate_response(np.array(r["u"][:-1]), y[1:], period_ns / NS_PER_S)
                self.freq_hz = self.response.peak_hz
        on = (self.freq_hz is not None and stamp_ns >= self.start_ns
              and (self.stop_ns is None or stamp_ns < self.stop_ns))
        if not on:
            return AttackAnswer(np.zeros(self.n), np.zeros(self.n))
        t_s = (stamp_ns - self.start_ns) / NS_PER_S
        return AttackAnswer(self.on_mw * float(square_wave_mw(t_s, 1.0, self.freq_hz)), np.zeros(self.n))


def attacker_model(model, buses):
    """The attacker's model: ``model`` with ``Bd`` = the EV-bus P columns of ``B`` at ``buses``."""
    from offline_synthesis.linear import LinearModel

    cols = []
    for b in buses:
        name = f"P_EV{b}_MW"
        if name not in model.input_names:
            raise AttackError(f"the attacker's model has no load at bus {b}")
        cols.append(model.input_names.index(name))
    return LinearModel(A=model.A, B=model.B, Bd=model.B[:, cols], C=model.C, D=model.D,
                       Dd=np.zeros((model.n_outputs, len(buses))), state_names=model.state_names,
                       input_names=model.input_names,
                       disturbance_names=tuple(f"P_ATK{b}_MW" for b in buses),
                       output_names=model.output_names)


class _FeedbackAttack(AttackStrategy):
    """Common timing of the feedback attacks: zero before ``start_s``, a kick, ``stop_s``."""

    def _timing(self, total_mw, weights, start_s, stop_s, kick_s, kick_fraction):
        self.limit_mw = _split(self.n, total_mw, weights)
        if not (start_s >= 0 and np.isfinite(start_s)):
            raise AttackError(f"start_s must be >= 0, got {start_s}")
        if not stop_s > start_s:
            raise AttackError(f"stop_s ({stop_s}) must be after start_s ({start_s})")
        self.start_ns, self.stop_ns = s_to_ns(start_s), (s_to_ns(stop_s) if np.isfinite(stop_s) else None)
        if not kick_s >= 0:
            raise AttackError(f"kick_s must be >= 0, got {kick_s}")
        self.kick_ns = s_to_ns(kick_s)
        if not 0 <= kick_fraction <= 1:
            raise AttackError(f"kick_fraction must be in [0, 1], got {kick_fraction}")
        self.kick_mw = kick_fraction * self.limit_mw
        self.w = np.zeros(self.n)

    def _gate(self, stamp_ns, w):
        if stamp_ns < self.start_ns or (self.stop_ns is not None and stamp_ns >= self.stop_ns):
            w = np.zeros(self.n)
        elif stamp_ns < self.start_ns + self.kick_ns:
            w = self.kick_mw.copy()
        self.w = w
        return AttackAnswer(w.copy(), np.zeros(self.n))


class FrequencyFeedbackStrategy(_FeedbackAttack):
    """Paper attacks 3 and 4: the measured frequencies fed back into the loads (refs [11] [12]).

    At construction the attacker designs ``K_att`` on its model of the
    undefended grid (:func:`attacker_node.dynamic.design_frequency_feedback_attack`:
    the targeted swing modes moved to ``Re(s) > lambda_att``).  Every frame,
    from ``start_s``, it applies ``clip(-K_att (f - 60)[sensors], -limit, limit)``
    with ``limit`` each bus's share of ``total_mw``.  A grid at rest gives the
    loop nothing to amplify, so the attack opens with a kick: ``kick_fraction``
    of its budget for ``kick_s``; the oscillation then grows until the loads
    saturate.  A frame with non-finite frequencies holds the last load.

    Parameters
    ----------
    model : LinearModel
        The attacker's model; its loads are taken as the EV-bus ``P``
        columns of ``B`` at the attacked buses (the same balance equations).
    sensors : sequence of str or int, optional
        Generators measured (output names such as ``'df_G30_Hz'`` or ``'G30'``,
        or indices); None or ``['all']``: all.
    modes : 'inter-area', 'all' or int
        Targeted swing modes (see the design function).
    """

    def __init__(self, buses, model, total_mw: float = 800.0, start_s: float = 5.0, weights=None,
                 lambda_att: float = 0.3, sensors=None, modes="inter-area", kick_s: float = 0.1,
                 kick_fraction: float = 0.1, stop_s: float = float("inf"),
                 frame_period_s: float = 0.01):
        super().__init__(buses)
        from .design_cache import cached_design
        from .dynamic import design_frequency_feedback_attack

        own = attacker_model(model, self.buses)
        self._timing(total_mw, weights, start_s, stop_s, kick_s, kick_fraction)
        try:
            self.design = cached_design(design_frequency_feedback_attack, own,
                                        lambda_att=lambda_att, sensors=sensors, modes=modes,
                                        frame_period_s=frame_period_s)
        except (ValueError, RuntimeError) as exc:
            raise AttackError(f"frequency-feedback attack design failed: {exc}") from None
        self.K = self.design.K

    def answer(self, seq, stamp_ns, period_ns, f_hz):
        if f_hz is not None and np.all(np.isfinite(f_hz)):
            w = self.design.load_mw(np.asarray(f_hz, dtype=float) - NOMINAL_FREQ_HZ, self.limit_mw)
        else:
            w = self.w
        return self._gate(stamp_ns, w)


class DynamicAttackStrategy(_FeedbackAttack):
    """Estimator attack (beyond the paper): saturated feedback of a modal estimate.

    At construction the attacker designs its gain on its model of the grid
    (:func:`attacker_node.dynamic.design_dynamic_attack`: the ``n_modes``
    electromechanical modes its loads excite most moved to ``Re(s) > lambda_att``).
    Every frame it updates its modal estimate from the frame's Δf and, from
    ``start_s``, applies ``clip(K z_hat, -limit, limit)`` with ``limit`` each
    bus's share of ``total_mw``; it opens with the same kick as
    :class:`FrequencyFeedbackStrategy`.  Its estimator loop is unstable by
    itself (:func:`attacker_node.dynamic.estimator_attack_bound`), so no
    feedback defender removes it.

    Parameters
    ----------
    model : LinearModel
        The attacker's model; its loads are taken as the EV-bus ``P``
        columns of ``B`` at the attacked buses (the same balance equations).
    """

    def __init__(self, buses, model, total_mw: float = 800.0, start_s: float = 5.0, weights=None,
                 lambda_att: float = 0.2, n_modes: int = 3, kick_s: float = 0.1,
                 kick_fraction: float = 0.1, stop_s: float = float("inf")):
        super().__init__(buses)
        from .design_cache import cached_design
        from .dynamic import attack_step, design_dynamic_attack

        own = attacker_model(model, self.buses)
        self._timing(total_mw, weights, start_s, stop_s, kick_s, kick_fraction)
        self._attack_step = attack_step
        try:
            self.design = cached_design(design_dynamic_attack, own, lambda_att=lambda_att,
                                        n_modes=n_modes)
        except (ValueError, RuntimeError) as exc:
            raise AttackError(f"estimator attack design failed: {exc}") from None
        self.z = np.zeros(self.design.modal.A.shape[0])

    def answer(self, seq, stamp_ns, period_ns, f_hz):
        dt_s = period_ns / NS_PER_S
        if f_hz is not None and np.all(np.isfinite(f_hz)):
            self.z, w = self._attack_step(self.design, self.z, np.asarray(f_hz) - NOMINAL_FREQ_HZ,
                                    self.w, dt_s, self.limit_mw)
        else:
            w = self.w
        return self._gate(stamp_ns, w)


STRATEGIES = {"none": NoAttack, "static": StaticAttack, "switching": SwitchingAttack,
              "dynamic": FrequencyFeedbackStrategy, "dynamic_estimator": DynamicAttackStrategy}
"""Strategy name (parameter ``strategy``) -> class."""


def make_strategy(name: str, buses: Sequence[int] = ATTACK_BUSES, **kwargs) -> AttackStrategy:
    """Build strategy ``name`` with its keyword parameters."""
    try:
        cls = STRATEGIES[name]
    except KeyError:
        raise AttackError(f"strategy must be one of {sorted(STRATEGIES)}, got {name!r}") from None
    if cls is NoAttack:
        return cls(buses)
    return cls(buses, **kwargs)


#: The attacker node's parameters and their defaults (names and units of params.yaml).
PARAMS = {
    "strategy": "static",
    "attack_buses": list(ATTACK_BUSES),
    "total_mw": 800.0,
    "start_s": 5.0,
    "stop_s": -1.0,
    "weights": [],
    "frame_period_s": FRAME_PERIOD_S,
    "freq_hz": 0.0,
    "recon_start_s": 0.0,
    "recon_s": 60.0,
    "chirp_mw": 40.0,
    "chirp_f0_hz": 0.1,
    "chirp_f1_hz": 3.0,
    "linear_model_path": "",
    "lambda_att": 0.3,
    "sensors": ["all"],
    "target_modes": "inter-area",
    "n_modes": 3,
    "kick_s": 0.1,
    "kick_fraction": 0.1,
}


def load_attacker_model(path: str):
    """The attacker's LinearModel: ``path``, or the project's linearization when empty."""
    from importlib import resources

    from offline_synthesis.linear import LinearModel

    src = path or resources.files("offline_synthesis") / "case" / "ieee39_linear.npz"
    try:
        return LinearModel.load(src)
    except (OSError, KeyError, ValueError) as exc:
        raise AttackError(f"linear_model_path {src}: {exc}") from None


def strategy_from_params(p: dict) -> AttackStrategy:
    """The strategy of the attacker node's parameters ``p`` (names and units of params.yaml;
    every key the strategy uses must be present).  Also used by ``evshield run`` to refuse a
    scenario whose attack cannot be designed before any node starts."""
    name = p["strategy"]
    common = dict(total_mw=p["total_mw"], start_s=p["start_s"], weights=p["weights"],
                  stop_s=p["stop_s"] if p["stop_s"] >= 0 else float("inf"))
    if name == "none":
        kwargs = {}
    elif name == "switching":
        kwargs = dict(common, freq_hz=p["freq_hz"], recon_start_s=p["recon_start_s"],
                      recon_s=p["recon_s"], chirp_mw=p["chirp_mw"], chirp_f0_hz=p["chirp_f0_hz"],
                      chirp_f1_hz=p["chirp_f1_hz"])
    elif name == "dynamic":
        modes = str(p["target_modes"])
        kwargs = dict(common, model=load_attacker_model(p["linear_model_path"]),
                      lambda_att=p["lambda_att"],
                      sensors=None if list(p["sensors"]) == ["all"] else list(p["sensors"]),
                      modes=int(modes) if modes.isdigit() else modes, kick_s=p["kick_s"],
                      kick_fraction=p["kick_fraction"], frame_period_s=p["frame_period_s"])
    elif name == "dynamic_estimator":
        kwargs = dict(common, model=load_attacker_model(p["linear_model_path"]),
                      lambda_att=p["lambda_att"], n_modes=p["n_modes"], kick_s=p["kick_s"],
                      kick_fraction=p["kick_fraction"])
    else:
        kwargs = common
    return make_strategy(name, p["attack_buses"], **kwargs)
