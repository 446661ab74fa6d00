"""Grid simulation core: a plant stepped frame by frame, inputs applied at their effect times.

No ROS import.  Times are integer nanoseconds of simulation time (``*_ns``)
unless a name says seconds (``*_s``).

The core owns

* a :class:`Plant` (the ANDES nonlinear case through
  ``offline_synthesis.grid.GridCase``, or the full-order :class:`LinearPlant`
  discretized exactly by zero-order hold),
* two :class:`InputSchedule` objects (EV set-points, attack load): values
  with per-channel effect times, held until replaced,
* the frame counter, lock-step bookkeeping (which inputs answered the current
  frame) and counters.

One frame: :meth:`GridSimCore.frame` gives PMU frame ``seq`` at ``t_ns``;
the inputs answering it are offered with :meth:`GridSimCore.offer_ev` /
:meth:`GridSimCore.offer_attack`; :meth:`GridSimCore.step` integrates
``[t_k, t_k+1]``, split at every effect time inside the interval.

Effect times are rounded *up* to a multiple of ``effect_quantum_s`` (default
1 ms) when offered, so an interval is split at most
``frame_period / quantum`` times and the linear plant needs only that many
precomputed ZOH matrices.  An input never takes effect earlier than its
effect time; with a quantum of 1 ms it takes effect at most 1 ms late.
"""

from __future__ import annotations

import dataclasses
import re
from typing import Protocol, Sequence

import numpy as np

from evshield_base.contract import (ATTACK_BUSES, EV_BUSES, NEVER_NS, NOMINAL_FREQ_HZ, NS_PER_S,
                                    TRIP_BAND_HZ,
                                    STAT_PMU_ERROR, STAT_SYNC_ERROR, PlantInput, s_to_ns)
from evshield_base.faults import OUT_OF_RANGE_HZ, Fault, expiry_factor


class GridSimError(ValueError):
    """Bad configuration or input of the grid simulation."""


# --------------------------------------------------------------------------
# plants


class Plant(Protocol):
    """What the core needs from a plant (GridCase satisfies it through :class:`AndesPlant`)."""

    gen_names: tuple[str, ...]
    n_ev: int
    n_attack: int

    def set_inputs(self, ev: np.ndarray, attack: np.ndarray) -> None:
        """``ev`` (2 n_ev,) MW/Mvar interleaved P, Q; ``attack`` (n_attack,) MW."""

    def advance(self, t_end_ns: int) -> None:
        """Integrate to ``t_end_ns`` holding the inputs."""

    def finish_step(self) -> None:
        """Work of the last ``advance`` that its frame does not need (done after publishing
        it; the next call of any other method does it otherwise)."""

    def freq_hz(self) -> np.ndarray:
        """(n_gen,) absolute generator frequencies, Hz."""


def _gen_name(output_name: str) -> str:
    m = re.fullmatch(r"df_(.+)_Hz", output_name)
    return m.group(1) if m else output_name


class LinearPlant:
    """Full-order LTI plant ``x' = A x + B u + Bd w``, ``f = 60 + C x + D u + Dd w``.

    Stepped exactly (zero-order hold on the inputs) over sub-intervals that
    are whole multiples of ``quantum_ns``; the ZOH matrices for 1..N quanta
    are computed once.

    Parameters
    ----------
    model : offline_synthesis.linear.LinearModel
        Inputs ordered P1, Q1, ..., outputs = generator frequency deviations, Hz.
    quantum_ns : int
        Sub-step, ns; every ``advance`` must land on a multiple of it.
    frame_period_ns : int
        Longest sub-interval precomputed (longer ones are chained).
    """

    def __init__(self, model, quantum_ns: int, frame_period_ns: int):
        from offline_synthesis.linear import c2d_zoh

        if quantum_ns <= 0 or frame_period_ns % quantum_ns:
            raise GridSimError(f"effect quantum {quantum_ns} ns must divide the frame period "
                               f"{frame_period_ns} ns")
        if model.n_inputs % 2:
            raise GridSimError(f"linear model has {model.n_inputs} inputs: expected P, Q pairs")
        self.model = model
        self.gen_names = tuple(_gen_name(n) for n in model.output_names)
        self.n_ev = model.n_inputs // 2
        self.n_attack = model.Bd.shape[1]
        self.quantum_ns = int(quantum_ns)
        self._x = np.zeros(model.n_states)
        self._v = np.zeros(model.n_inputs + self.n_attack)       # [u; w]
        self._BB = np.hstack([model.B, model.Bd])
        self._DD = np.hstack([model.D, model.Dd])
        self._C = model.C
        n_max = frame_period_ns // quantum_ns
        #: ZOH pairs (Phi, Gamma) for j = 1..n_max quanta; index j - 1.
        self._zoh = [c2d_zoh(model.A, self._BB, j * quantum_ns / NS_PER_S) for j in range(1, n_max + 1)]
        self.t_ns = 0

    def set_inputs(self, ev: np.ndarray, attack: np.ndarray) -> None:
        self._v[:self.n_ev * 2] = ev
        self._v[self.n_ev * 2:] = attack

    def advance(self, t_end_ns: int) -> None:
        dt = t_end_ns - self.t_ns
        if dt < 0 or dt % self.quantum_ns:
            raise GridSimError(f"linear plant: step {dt} ns is not a non-negative multiple "
                               f"of the quantum {self.quantum_ns} ns")
        n = dt // self.quantum_ns
        n_max = len(self._zoh)
        while n > 0:
            j = min(n, n_max)
            Phi, Gam = self._zoh[j - 1]
            self._x = Phi @ self._x + Gam @ self._v
            n -= j
        self.t_ns = t_end_ns

    def finish_step(self) -> None:
        pass

    def freq_hz(self) -> np.ndarray:
        return NOMINAL_FREQ_HZ + self._C @ self._x + self._DD @ self._v


class AndesPlant:
    """The nonlinear ANDES case (``offline_synthesis.grid.GridCase``) behind :class:`Plant`."""

    def __init__(self, case_path: str | None, pss: bool, ev_buses: Sequence[int],
                 attack_buses: Sequence[int]):
        try:
            from offline_synthesis.grid import GridCase
        except ImportError as exc:
            raise GridSimError(f"plant 'andes' is unavailable: {exc}") from None
        self.case = GridCase(case_path or None, pss=pss, ev_buses=list(ev_buses),
                             attack_buses=tuple(attack_buses))
        self.case.init()
        self.gen_names = tuple(self.case.gen_names)
        self.n_ev = len(ev_buses)
        self.n_attack = len(attack_buses)

    def set_inputs(self, ev: np.ndarray, attack: np.ndarray) -> None:
        self.case.set_ev(ev[0::2], ev[1::2])
        self.case.set_attack(attack)

    def advance(self, t_end_ns: int) -> None:
        self.case.advance(t_end_ns / NS_PER_S, defer_finish=True)

    def finish_step(self) -> None:
        self.case.finish_step()

    def freq_hz(self) -> np.ndarray:
        return np.asarray(self.case.freq_hz(), dtype=float)

    def apply_event(self, event: "GridEvent") -> None:
        try:
            getattr(self.case, event.kind)(*event.args)
        except ValueError as exc:
            raise GridSimError(f"event {event.kind} {event.args}: {exc}") from None


# --------------------------------------------------------------------------
# inputs with effect times


class InputSchedule:
    """Per-channel values that take effect at given times and hold until replaced or expired.

    A value may carry a validity (``until_ns``): after it the value ramps to
    zero over ``ramp_ns`` (:func:`evshield_base.faults.expiry_factor`), as a
    charger drops a set-point its CMS stopped refreshing.  A value whose
    validity ends before it takes effect does not refresh the channel (the
    CMS re-sending a set-point it has no new command for): the channel keeps
    its value and its validity.

    Parameters
    ----------
    n : int
        Number of channels.
    quantum_ns : int
        Effect times are rounded up to a multiple of this.
    ramp_ns : int
        Ramp to zero after the validity, ns.
    """

    def __init__(self, n: int, quantum_ns: int, ramp_ns: int = 0):
        self.n = n
        self.quantum_ns = int(quantum_ns)
        self.ramp_ns = int(ramp_ns)
        #: Values in force now, (n,).
        self.current = np.zeros(n)
        #: End of each channel's validity, (n,) int64 ns (NEVER_NS: none).
        self.until = np.full(n, NEVER_NS, dtype=np.int64)
        # pending updates: list of (effect_ns (n,) int64, values (n,), until_ns (n,) int64)
        self._pending: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def offer(self, effect_ns: np.ndarray, values: np.ndarray, until_ns: np.ndarray | None = None) -> None:
        """Queue ``values`` taking effect per channel at ``effect_ns`` (rounded up), valid until
        ``until_ns`` (None: no validity)."""
        q = self.quantum_ns
        eff = np.minimum(np.asarray(effect_ns, dtype=np.int64), NEVER_NS - q)   # no int64 wrap
        eff = -(-eff // q) * q
        until = (np.full(self.n, NEVER_NS, dtype=np.int64) if until_ns is None
                 else np.asarray(until_ns, dtype=np.int64))
        self._pending.append((eff, np.asarray(values, dtype=float), until))

    def effective(self, t_ns: int) -> np.ndarray:
        """Values applied at ``t_ns``: :attr:`current` times each channel's expiry factor."""
        if self.until.min() == NEVER_NS:
            return self.current
        return self.current * expiry_factor(t_ns, self.until, self.ramp_ns)

    def expired(self, t_ns: int) -> int:
        """How many channels are past their validity at ``t_ns``."""
        return int(np.count_nonzero(self.until < t_ns))

    def breakpoints(self, t0_ns: int, t1_ns: int) -> list[int]:
        """Sorted distinct effect times strictly inside ``(t0_ns, t1_ns)``."""
        if not self._pending:
            return []
        pts: set[int] = set()
        for eff, _, _ in self._pending:
            inside = eff[(eff > t0_ns) & (eff < t1_ns)]
            if inside.size:
                pts.update(inside.tolist())
        return sorted(pts)

    def apply_until(self, t_ns: int) -> int:
        """Put in force every queued value with effect time <= ``t_ns``; return how many channels."""
        if not self._pending:
            return 0
        changed = 0
        keep = []
        for eff, val, until in self._pending:    # oldest first: a later update wins
            due = eff <= t_ns
            if due.any():
                fresh = due & (until > eff)          # refreshes the channel
                self.current[fresh] = val[fresh]
                self.until[fresh] = until[fresh]
                changed += int(due.sum())
                if due.all():
                    continue
                eff = np.where(due, NEVER_NS, eff)
            keep.append((eff, val, until))
        # drop entries whose channels have all been applied
        self._pending = [(e, v, u) for e, v, u in keep if (e != NEVER_NS).any()]
        return changed

    def clear(self) -> None:
        self._pending.clear()


# --------------------------------------------------------------------------
# topology events


@dataclasses.dataclass(frozen=True)
class GridEvent:
    """A topology event: ``kind`` 'trip_line' (args: two buses) or 'trip_generator' (a bus)."""

    t_ns: int
    kind: str
    args: tuple[int, ...]


_EVENT_ARITY = {"trip_line": 2, "trip_generator": 1}


def parse_event(text: str) -> GridEvent:
    """``"trip_line 4 5 at 10.0"`` or ``"trip_generator 39 at 10.0"`` -> :class:`GridEvent`.

    The event takes effect at the first frame at or after its time (seconds).
    """
    words = str(text).split()
    try:
        kind, rest = words[0], words[1:]
        at = rest.index("at")
        args = tuple(int(w) for w in rest[:at])
        t_s = float(rest[at + 1])
        if _EVENT_ARITY[kind] != len(args) or len(rest) != at + 2 or not t_s >= 0:
            raise ValueError
    except (IndexError, ValueError, KeyError):
        raise GridSimError(f"event {text!r}: expected 'trip_line BUS BUS at T' or "
                           f"'trip_generator BUS at T' (T >= 0 s)") from None
    return GridEvent(s_to_ns(t_s), kind, args)


# --------------------------------------------------------------------------
# the core


#: How inputs that take effect inside a frame are integrated (:attr:`GridSimConfig.input_timing`).
INPUT_TIMINGS = ("exact", "average")


@dataclasses.dataclass(frozen=True)
class GridSimConfig:
    """Validated configuration.

    Attributes
    ----------
    frame_period_s : float      PMU frame period, s
    end_time_s : float          last frame time, s
    effect_quantum_s : float    effect-time rounding (sub-step), s; divides the frame period
    input_timing : str          'exact': the integration is split at every effect time inside a
                                frame (one plant step per distinct time); 'average': one plant
                                step per frame with each input at its time average over the
                                frame (same input energy; see :meth:`GridSim.step`)
    ev_buses, attack_buses : tuple of int
    inject_nan_seq : int        frame whose frequencies are replaced by NaN (-1: never); test hook
    inject_nan_invalid : bool   also mark that frame invalid in STAT (else STAT says "good")
    events : tuple of GridEvent  topology events (andes plant), see :func:`parse_event`
    expiry_ramp_s : float       an EV set-point past its validity ramps to zero over this, s
    absent_after : int          lock-step: a source (EV set-points, attack) that missed this many
                                delivered frames in a row is not waited for until it answers again
    sources : tuple of str      the sources that answer each frame ('ev', 'attack'); a source
                                not among them (no CMS bridge in an open-loop run) is never
                                missing or absent
    pmu_faults : tuple of Fault  sync_loss / out_of_range / stale faults (evshield_base.faults)
    trip_band_hz : () or (low, high)  the run ends at the first frame whose true generator
                                frequency (before PMU faults) is outside it, Hz; () = never
    """

    frame_period_s: float = 0.01
    end_time_s: float = 30.0
    effect_quantum_s: float = 0.001
    input_timing: str = "average"
    ev_buses: tuple[int, ...] = EV_BUSES
    attack_buses: tuple[int, ...] = ATTACK_BUSES
    inject_nan_seq: int = -1
    inject_nan_invalid: bool = False
    events: tuple = ()
    expiry_ramp_s: float = 0.5
    absent_after: int = 3
    sources: tuple[str, ...] = ("ev", "attack")
    pmu_faults: tuple = ()
    trip_band_hz: tuple = TRIP_BAND_HZ

    def __post_init__(self):
        object.__setattr__(self, "events", tuple(sorted(
            (parse_event(e) if isinstance(e, str) else e for e in self.events),
            key=lambda e: e.t_ns)))
        if not (self.frame_period_s > 0 and np.isfinite(self.frame_period_s)):
            raise GridSimError(f"frame_period_s must be > 0, got {self.frame_period_s}")
        if not (self.end_time_s > 0 and np.isfinite(self.end_time_s)):
            raise GridSimError(f"end_time_s must be > 0, got {self.end_time_s}")
        if self.input_timing not in INPUT_TIMINGS:
            raise GridSimError(f"input_timing must be one of {', '.join(INPUT_TIMINGS)}, "
                               f"got {self.input_timing!r}")
        if not self.effect_quantum_s > 0:
            raise GridSimError(f"effect_quantum_s must be > 0, got {self.effect_quantum_s}")
        period, quantum = s_to_ns(self.frame_period_s), s_to_ns(self.effect_quantum_s)
        if quantum == 0 or period % quantum:
            raise GridSimError(f"effect_quantum_s {self.effect_quantum_s} must divide "
                               f"frame_period_s {self.frame_period_s}")
        for name in ("ev_buses", "attack_buses"):
            buses = tuple(int(b) for b in getattr(self, name))
            if len(set(buses)) != len(buses) or any(b <= 0 for b in buses):
                raise GridSimError(f"{name} must be distinct positive bus numbers, got {list(buses)}")
            object.__setattr__(self, name, buses)
        if not self.ev_buses:
            raise GridSimError("ev_buses is empty")
        if not (self.expiry_ramp_s >= 0 and np.isfinite(self.expiry_ramp_s)):
            raise GridSimError(f"expiry_ramp_s must be >= 0, got {self.expiry_ramp_s}")
        if self.absent_after < 1:
            raise GridSimError(f"absent_after must be >= 1, got {self.absent_after}")
        if not set(self.sources) <= {"ev", "attack"}:
            raise GridSimError(f"sources must be among 'ev', 'attack', got {list(self.sources)}")
        band = tuple(float(x) for x in self.trip_band_hz)
        if band and not (len(band) == 2 and band[0] < NOMINAL_FREQ_HZ < band[1]):
            raise GridSimError(f"trip_band_hz must be [] or [low, high] around "
                               f"{NOMINAL_FREQ_HZ:g} Hz, got {list(band)}")
        object.__setattr__(self, "trip_band_hz", band)

    @property
    def frame_period_ns(self) -> int:
        return s_to_ns(self.frame_period_s)

    @property
    def quantum_ns(self) -> int:
        return s_to_ns(self.effect_quantum_s)

    @property
    def n_frames(self) -> int:
        """Frames 0..n_frames-1 are published (the last at end_time_s, rounded down)."""
        return int(s_to_ns(self.end_time_s) // self.frame_period_ns) + 1


@dataclasses.dataclass
class GridCounters:
    frames: int = 0                 # PMU frames produced
    pmu_published: int = 0          # PMU messages published (copies and resends included)
    steps: int = 0                  # plant sub-steps (segments)
    ev_answers: int = 0             # applied set-point messages accepted
    attack_answers: int = 0
    late_inputs: int = 0            # inputs answering an earlier frame (after its deadline)
    old_inputs: int = 0             # inputs not newer than one already taken (never used)
    rejected_inputs: int = 0        # wrong size / NaN / future frame
    forged_refused: int = 0         # inputs with a wrong authenticity tag (counted by the node)
    withheld_frames: int = 0        # frames not delivered on time (fault injection): no wait
    absent_ev_frames: int = 0       # frames that went on without waiting for an absent CMS
    absent_attack_frames: int = 0   # ... for an absent attacker
    expired_ev_frames: int = 0      # frames with at least one EV set-point past its validity
    sync_loss_frames: int = 0       # frames with injected PMU faults
    out_of_range_frames: int = 0
    stale_frames: int = 0
    missed_deadlines: int = 0       # frames that went on without all answers
    resent_frames: int = 0          # frames sent again after deadline_s without all answers
    nan_injected: int = 0
    events: int = 0                 # topology events applied
    left_band_frame: int = -1       # first frame outside trip_band_hz (-1: none); the run ends
    recorder_waits: int = 0         # lock-step polls that waited for a lagging recorder


class GridSimCore:
    """Frame-by-frame plant stepping with lock-step bookkeeping.

    Parameters
    ----------
    plant : Plant
    config : GridSimConfig
    """

    def __init__(self, plant: Plant, config: GridSimConfig):
        if plant.n_ev != len(config.ev_buses):
            raise GridSimError(f"plant has {plant.n_ev} EV buses, config lists {len(config.ev_buses)}")
        if plant.n_attack != len(config.attack_buses):
            raise GridSimError(f"plant has {plant.n_attack} attack buses, config lists "
                               f"{len(config.attack_buses)}")
        self.plant = plant
        self.config = config
        self.gen_names = tuple(plant.gen_names)
        self.period_ns = config.frame_period_ns
        self.ev = InputSchedule(2 * plant.n_ev, config.quantum_ns, s_to_ns(config.expiry_ramp_s))
        self.attack = InputSchedule(plant.n_attack, config.quantum_ns)
        self.counters = GridCounters()
        #: Sequence number of the current frame (the one awaiting answers).
        self.seq = 0
        self._ev_answered = False
        self._attack_answered = False
        self._withheld = False
        self._newest_in = {"ev": -1, "attack": -1}      # newest seq taken per source
        self._missing = {"ev": 0, "attack": 0}          # delivered frames in a row without it
        self._stat_good = np.zeros(len(self.gen_names), dtype=np.int64)
        self._pmu_faults = list(config.pmu_faults)
        self._sync_gens = {f.index: self._gen_indices(f) for f in self._pmu_faults
                           if f.kind == "sync_loss"}
        lag = max([int(round(f["offset_ms"] * 1e-3 * NS_PER_S / self.period_ns))
                   for f in self._pmu_faults if f.kind == "sync_loss"] + [0])
        self._past: list[tuple[int, np.ndarray]] = []     # (seq, values) of the last frames
        self._lag = lag
        self._frozen: dict[int, tuple[int, np.ndarray]] = {}   # stale fault -> (stamp, values)
        self._events = list(config.events)
        if self._events and not hasattr(plant, "apply_event"):
            raise GridSimError(f"{type(plant).__name__} has no topology events (use plant 'andes')")
        self.plant.set_inputs(self.ev.current, self.attack.current)

    def _gen_indices(self, fault: Fault) -> np.ndarray:
        idx = []
        for g in fault["generators"]:
            if isinstance(g, int):
                ok = 0 <= g < len(self.gen_names)
                i = g
            else:
                i = next((k for k, n in enumerate(self.gen_names) if n == g or _gen_name(n) == g), -1)
                ok = i >= 0
            if not ok:
                raise GridSimError(f"fault {fault.index} (sync_loss): no generator {g!r} "
                                   f"(generators: {', '.join(self.gen_names)})")
            idx.append(i)
        return np.array(sorted(set(idx)), dtype=int)

    @property
    def t_ns(self) -> int:
        """Time of the current frame, sim ns."""
        return self.seq * self.period_ns

    @property
    def done(self) -> bool:
        """True once the last frame (at end_time_s), or the first outside the trip band, has
        been produced."""
        return self.seq >= self.config.n_frames - 1 or self.counters.left_band_frame >= 0

    def frame(self) -> tuple[int, int, np.ndarray, np.ndarray]:
        """``(seq, t_ns, f_hz (g,), stat (g,))`` of the current frame; counts it, and marks it
        the run's last if its true frequency is outside ``trip_band_hz``."""
        f = self.plant.freq_hz().astype(float, copy=True)
        band = self.config.trip_band_hz
        if band and self.counters.left_band_frame < 0 and not np.all((f >= band[0])
                                                                     & (f <= band[1])):
            self.counters.left_band_frame = self.seq
        stat = self._stat_good
        t_ns = self.t_ns
        if self._pmu_faults:
            t_ns, f, stat = self._pmu_fault(f, stat)
        if self.seq == self.config.inject_nan_seq:
            f[:] = np.nan
            self.counters.nan_injected += 1
            if self.config.inject_nan_invalid:
                stat = np.full_like(stat, STAT_PMU_ERROR)
        self.counters.frames += 1
        return self.seq, t_ns, f, stat

    def _pmu_fault(self, f: np.ndarray, stat: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
        """Apply the active PMU faults to the current frame's values (once per frame seq)."""
        c, t_s, t_ns = self.counters, self.t_ns / NS_PER_S, self.t_ns
        if self._lag:
            if not self._past or self._past[-1][0] != self.seq:
                self._past.append((self.seq, f.copy()))
                del self._past[:-self._lag - 1]
        for fault in self._pmu_faults:
            if not fault.active(t_s):
                continue
            if fault.kind == "sync_loss":
                g = self._sync_gens[fault.index]
                lag = int(round(fault["offset_ms"] * 1e-3 * NS_PER_S / self.period_ns))
                old = self._past[max(0, len(self._past) - 1 - lag)][1]
                f[g] = old[g]
                stat = stat.copy()
                stat[g] |= STAT_SYNC_ERROR
                c.sync_loss_frames += 1
            elif fault.kind == "out_of_range":
                f[:] = OUT_OF_RANGE_HZ
                c.out_of_range_frames += 1
            elif fault.kind == "stale":
                t_ns, frozen = self._frozen.setdefault(fault.index, (t_ns, f.copy()))
                f = frozen.copy()
                c.stale_frames += 1
        return t_ns, f, stat

    # ------------------------------------------------------------- inputs
    def _offer(self, sched: InputSchedule, inp: PlantInput, source: str) -> bool:
        c = self.counters
        if inp.values.shape != (sched.n,) or inp.effect_ns.shape != (sched.n,):
            c.rejected_inputs += 1
            return False
        if not np.isfinite(inp.values).all():
            c.rejected_inputs += 1
            return False
        if inp.seq > self.seq:
            c.rejected_inputs += 1      # answers a frame not yet published
            return False
        if inp.seq <= self._newest_in[source]:
            c.old_inputs += 1           # a repeat, or older than one already taken: never used
            return False
        self._newest_in[source] = inp.seq
        self._missing[source] = 0
        late = inp.seq < self.seq
        if late:
            c.late_inputs += 1
        # nothing takes effect in the past: a late input takes effect now
        eff = np.maximum(inp.effect_ns, self.t_ns)
        until = None if inp.until_ns is None else inp.until_ns + (eff - inp.effect_ns)
        sched.offer(eff, inp.values, until)
        return not late

    def offer_ev(self, inp: PlantInput) -> bool:
        """Queue applied EV set-points; True if they answer the current frame."""
        ok = self._offer(self.ev, inp, "ev")
        if ok:
            self.counters.ev_answers += 1
            self._ev_answered = True
        return ok

    def offer_attack(self, inp: PlantInput) -> bool:
        """Queue attack load; True if it answers the current frame."""
        ok = self._offer(self.attack, inp, "attack")
        if ok:
            self.counters.attack_answers += 1
            self._attack_answered = True
        return ok

    @property
    def withheld(self) -> bool:
        """Was the current frame withheld (:meth:`withhold`)?"""
        return self._withheld

    def withhold(self) -> None:
        """The current frame was not delivered on time (fault injection): nobody can answer it,
        so the plant goes on without waiting."""
        self._withheld = True
        self.counters.withheld_frames += 1

    def absent(self, source: str) -> bool:
        """Has ``source`` ('ev' or 'attack') missed ``absent_after`` delivered frames in a row?"""
        return self._missing[source] >= self.config.absent_after

    def answered(self, need_ev: bool | None = None, need_attack: bool | None = None) -> bool:
        """Have the required answers to the current frame arrived (by default those of the
        config's ``sources``)?  An absent source (its node died) and a withheld frame are not
        waited for."""
        if self._withheld:
            return True
        need_ev = "ev" in self.config.sources if need_ev is None else need_ev
        need_attack = "attack" in self.config.sources if need_attack is None else need_attack
        ev = self._ev_answered or not need_ev or self.absent("ev")
        attack = self._attack_answered or not need_attack or self.absent("attack")
        return ev and attack

    # --------------------------------------------------------------- step
    def finish_step(self) -> None:
        """The plant's work left from the last :meth:`step` that its frame does not need:
        call it after publishing the frame, while the frame travels (else the next step
        does it first)."""
        self.plant.finish_step()

    def step(self, complete: bool = True) -> None:
        """Integrate the current frame interval and move to the next frame.

        Parameters
        ----------
        complete : bool
            False when the frame goes on without all its answers (counted as
            a missed deadline).
        """
        if self.done:
            raise GridSimError("the run is already at end_time_s")
        c = self.counters
        if not self._withheld:
            for source, got in (("ev", self._ev_answered), ("attack", self._attack_answered)):
                if not got and source in self.config.sources:
                    if self.absent(source):
                        setattr(c, f"absent_{source}_frames", getattr(c, f"absent_{source}_frames") + 1)
                    self._missing[source] += 1
            if not complete:
                c.missed_deadlines += 1
        t0 = self.t_ns
        t1 = t0 + self.period_ns
        while self._events and self._events[0].t_ns <= t0:
            self.plant.apply_event(self._events.pop(0))
            self.counters.events += 1
        pts = sorted(set(self.ev.breakpoints(t0, t1)) | set(self.attack.breakpoints(t0, t1)))
        averaged = bool(pts) and self.config.input_timing == "average"
        t = t0
        if averaged:
            # one plant step: each channel at its time average over the frame, i.e. the same
            # input energy (MW s) as the exact piecewise-constant input.  The state error
            # after the frame is at most |A B| |du| T^2 / 8 per switching channel (T the frame
            # period) and does not accumulate: test_input_timing bounds it against 'exact'.
            ev_mws, att_mws = np.zeros(self.ev.n), np.zeros(self.attack.n)
            for tb in pts + [t1]:
                self.ev.apply_until(t)
                self.attack.apply_until(t)
                ev_mws += self.ev.effective(t) * (tb - t)
                att_mws += self.attack.current * (tb - t)
                t = tb
            self.plant.set_inputs(ev_mws / self.period_ns, att_mws / self.period_ns)
            self.plant.advance(t1)
            c.steps += 1
        else:
            expiring = self.ev.expired(t0 + self.period_ns)
            for tb in pts + [t1]:
                ch = self.ev.apply_until(t) + self.attack.apply_until(t)
                if ch or expiring:
                    self.plant.set_inputs(self.ev.effective(t), self.attack.current)
                self.plant.advance(tb)
                c.steps += 1
                t = tb
        if self.ev.expired(t0):
            c.expired_ev_frames += 1
        self.seq += 1
        self._ev_answered = False
        self._attack_answered = False
        self._withheld = False
        # inputs due exactly at the new frame time are in force for it
        if (self.ev.apply_until(t1) + self.attack.apply_until(t1) or averaged
                or self.ev.expired(t1 + self.period_ns)):
            self.plant.set_inputs(self.ev.effective(t1), self.attack.current)
