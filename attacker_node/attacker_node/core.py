"""Attacker core: load-altering attack strategies answering PMU frames.

No ROS import.  Times are integer nanoseconds of simulation time; loads in MW
(positive = more load).

A strategy answers frame ``k`` (time ``t_k``) with the attack load for the
interval ``[t_k, t_k+1)``: per channel a value and the delay after ``t_k`` at
which it takes effect (before that the previous value holds).  Strategies
get the frame's frequencies, so feedback (dynamic) attacks (paper section 2.2,
attack 3) fit the same interface: subclass :class:`AttackStrategy` and add it
to :data:`STRATEGIES`.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import Sequence

import numpy as np

from evshield.contract import ATTACK_BUSES, NS_PER_S, s_to_ns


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


STRATEGIES = {"none": NoAttack, "static": StaticAttack}
"""Strategy name (parameter ``strategy``) -> class; switching and dynamic attacks go here."""


def make_strategy(name: str, buses: Sequence[int] = ATTACK_BUSES, **kwargs) -> AttackStrategy:
    """Build strategy ``name`` with its keyword parameters."""
    try:
        cls = STRATEGIES[name]
    except KeyError:
        raise AttackError(f"strategy must be one of {sorted(STRATEGIES)}, got {name!r}") from None
    if cls is NoAttack:
        return cls(buses)
    return cls(buses, **kwargs)
