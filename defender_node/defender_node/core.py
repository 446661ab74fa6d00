"""Defender core: u = K x_hat with engagement threshold, saturation and safe fallbacks.

No ROS import.  Times are counted in frames (one frame = ``frame_period_s``);
durations given in seconds are converted once.

Inputs, joined by frame ``seq``:

* PMU frame k: the measured frequency deviations, used for the engagement
  threshold (the raw measurement, independent of the observer) and for the
  bad-input checks of :func:`evshield_base.contract.check_pmu`;
* state estimate k from the observer.

Output: exactly one command per PMU frame, never NaN.

Engagement (paper section 4.9, threshold 0.03 Hz)
-------------------------------------------------
* idle -> engaged when any generator's ``|freq_dev_hz| > threshold_hz``;
* engaged -> releasing when, for ``hold_time_s`` without interruption, every
  ``|freq_dev_hz| < release_hz`` (default ``threshold_hz / 2``) AND every
  channel of ``K x_hat`` is below ``release_command_mw`` (so a persistent
  attack that the EVs are holding off does not disengage the defender and
  make it chatter);
* releasing: the command ramps linearly to zero over ``ramp_time_s``;
  crossing the threshold again re-engages at once.
* idle: the command is zero.

Bad or missing input ("hold, then ramp to zero")
------------------------------------------------
A frame whose PMU data or estimate is unusable (STAT invalid, NaN/inf, out of
physical range, estimate of the wrong size, older than ``max_age_frames``)
produces no new command: the last command is *held* (flag HOLD); after
``hold_frames`` consecutive such frames it *ramps to zero* over
``ramp_time_s`` (HOLD|RAMP).  When estimates stop arriving for more than
``stale_frames`` frames (observer died), each PMU frame is answered at once
with that same hold-then-ramp command, so the lock-step goes on.  A gain
file that does not match the channels (``K`` shape) or the expected case
makes the defender *disarmed*: every frame is answered with zeros (HOLD).

Saturation: each channel is clipped to ``[-capacity, +capacity]`` of its bus
(P: ``capacity_p_mw``, Q: ``capacity_q_mvar``), flag SATURATED.
"""

from __future__ import annotations

import dataclasses
import enum

import numpy as np

from evshield_base.contract import (CMD_ENGAGED, CMD_HOLD, CMD_RAMP, CMD_SATURATED, F_MAX_HZ, F_MIN_HZ,
                               NOMINAL_FREQ_HZ, FrameReject, check_pmu, without_unsynced)


class DefenderError(ValueError):
    """Bad configuration of the defender."""


class Mode(enum.Enum):
    IDLE = "idle"
    ENGAGED = "engaged"
    RELEASING = "releasing"


@dataclasses.dataclass(frozen=True)
class DefenderConfig:
    """Validated defender settings.

    Attributes
    ----------
    capacity_p_mw : (n_ev,) array     available EV active power per bus, MW
    capacity_q_mvar : (n_ev,) array   available EV reactive power per bus, Mvar
    frame_period_s : float            s
    threshold_hz : float              engage above this |freq_dev_hz|, Hz
    release_hz : float                release below this, Hz (< threshold_hz)
    release_command_mw : float        ... and with every |K x_hat| channel below this, MW/Mvar
    hold_time_s : float               release conditions must hold this long, s
    ramp_time_s : float               ramp to zero over this, s
    hold_frames : int                 bad/missing input: hold this many frames, then ramp
    stale_frames : int                no estimate for more than this many frames: answer from PMU alone
    max_age_frames : int              reject an estimate older than the newest frame by more than this
    f_min_hz, f_max_hz : float        physical range of a frequency, Hz
    always_engaged : bool             engaged from the first frame, never released (the paper's
                                      sections 4.3-4.8: no threshold); default False
    """

    capacity_p_mw: np.ndarray
    capacity_q_mvar: np.ndarray
    frame_period_s: float = 0.01
    threshold_hz: float = 0.03
    release_hz: float = 0.015
    release_command_mw: float = 5.0
    hold_time_s: float = 2.0
    ramp_time_s: float = 1.0
    hold_frames: int = 10
    stale_frames: int = 3
    max_age_frames: int = 3
    f_min_hz: float = F_MIN_HZ
    f_max_hz: float = F_MAX_HZ
    always_engaged: bool = False

    def __post_init__(self):
        p = np.asarray(self.capacity_p_mw, dtype=float).reshape(-1)
        q = np.asarray(self.capacity_q_mvar, dtype=float).reshape(-1)
        if p.shape != q.shape or p.size == 0:
            raise DefenderError(f"capacity_p_mw ({p.size}) and capacity_q_mvar ({q.size}) "
                                "must have one value per EV bus")
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q)) and p.min() >= 0 and q.min() >= 0):
            raise DefenderError("EV capacities must be finite and >= 0")
        object.__setattr__(self, "capacity_p_mw", p)
        object.__setattr__(self, "capacity_q_mvar", q)
        for name in ("frame_period_s", "threshold_hz", "ramp_time_s"):
            v = getattr(self, name)
            if not (v > 0 and np.isfinite(v)):
                raise DefenderError(f"{name} must be > 0, got {v}")
        if not 0 <= self.release_hz < self.threshold_hz:
            raise DefenderError(f"release_hz must be in [0, threshold_hz), got {self.release_hz}")
        if not (self.release_command_mw >= 0 and self.hold_time_s >= 0):
            raise DefenderError("release_command_mw and hold_time_s must be >= 0")
        for name in ("hold_frames", "stale_frames", "max_age_frames"):
            if getattr(self, name) < 0:
                raise DefenderError(f"{name} must be >= 0")
        if not self.f_min_hz < NOMINAL_FREQ_HZ < self.f_max_hz:
            raise DefenderError(f"[f_min_hz, f_max_hz] must contain {NOMINAL_FREQ_HZ} Hz")

    @property
    def n_channels(self) -> int:
        return 2 * self.capacity_p_mw.size

    @property
    def capacity(self) -> np.ndarray:
        """(2 n_ev,) channel limits in ``u`` order (P1, Q1, ...)."""
        c = np.empty(self.n_channels)
        c[0::2] = self.capacity_p_mw
        c[1::2] = self.capacity_q_mvar
        return c


@dataclasses.dataclass
class DefenderCounters:
    commands: int = 0            # commands produced (one per frame)
    engagements: int = 0
    releases: int = 0
    bad_frames: int = 0          # PMU frames failing check_pmu, or stale (stamp not newer)
    old_frames: int = 0          # PMU frames not newer than the newest seen (ignored)
    bad_estimates: int = 0       # NaN/inf or wrong-size estimates
    old_estimates: int = 0       # for an answered frame or older than max_age_frames (ignored)
    stale_answers: int = 0       # frames answered without an estimate (observer silent)
    held_commands: int = 0       # commands flagged HOLD
    saturated_commands: int = 0  # commands with at least one clipped channel
    disarmed_commands: int = 0   # zeros because the gain file does not match


@dataclasses.dataclass
class Command:
    """One command: ``u`` (2 n_ev,) MW/Mvar and ``flags`` (2 n_ev,) CMD_* words, for frame ``seq``."""

    seq: int
    stamp_ns: int
    u: np.ndarray
    flags: np.ndarray


class Defender:
    """The defender state machine.

    Parameters
    ----------
    K : (2 n_ev, r) array
        Feedback gain, u = K x_hat.
    config : DefenderConfig
    disarm_reason : str, optional
        Non-empty: the gain file was found not to match; answer zeros.
    """

    def __init__(self, K: np.ndarray, config: DefenderConfig, disarm_reason: str = ""):
        K = np.array(K, dtype=float, ndmin=2)
        self.config = config
        self.disarm_reason = disarm_reason
        if not disarm_reason and K.shape[0] != config.n_channels:
            self.disarm_reason = (f"K has {K.shape[0]} rows, the EV channels are {config.n_channels}")
        if not disarm_reason and not np.all(np.isfinite(K)):
            self.disarm_reason = "K contains NaN or inf"
        self.K = K
        self.n_states = K.shape[1]
        self.counters = DefenderCounters()
        self.mode = Mode.IDLE
        if config.always_engaged:
            self.mode = Mode.ENGAGED
            self.counters.engagements = 1
        self._cap = config.capacity
        n = config.n_channels
        self._u = np.zeros(n)                 # last output
        self._zero = np.zeros(n)
        self._ramp_from = np.zeros(n)         # value at the start of a ramp
        self._ramp_left = 0                   # frames left in the ramp
        self._ramp_frames = max(1, int(round(config.ramp_time_s / config.frame_period_s)))
        self._hold_time_frames = int(round(config.hold_time_s / config.frame_period_s))
        self._calm_frames = 0                 # consecutive frames meeting the release conditions
        self._bad_run = 0                     # consecutive frames without usable input
        self._newest_seq = -1                 # newest PMU seq seen
        self._last_est_seq = -1               # newest usable estimate seq
        self._answered = -1                   # newest seq answered
        self._last_stamp_ns = -1              # stamp of the newest usable PMU frame
        self._pmu_seen = 0                    # PMU frames taken so far
        self._est_at = 0                      # ... when the newest usable estimate came
        self._pmu: dict[int, tuple[int, np.ndarray | None]] = {}  # seq -> (stamp_ns, dev or None=bad)
        self._est: dict[int, np.ndarray | None] = {}               # seq -> x_hat (None = unusable)

    @property
    def newest_seq(self) -> int:
        """The newest PMU frame seen (-1 before the first)."""
        return self._newest_seq

    # -------------------------------------------------------------- inputs
    def on_pmu(self, seq: int, stamp_ns: int, f_hz: np.ndarray, stat: np.ndarray,
               n_gen: int | None = None) -> Command | None:
        """Take PMU frame ``seq``; return the command for it if it can be decided now."""
        if seq <= self._newest_seq:
            self.counters.old_frames += 1     # a repeat, or older than one seen: never used
            return None
        self._newest_seq = seq
        self._pmu_seen += 1
        self._drop_old()
        f_hz = np.asarray(f_hz, dtype=float)
        bad = check_pmu(f_hz, stat, n_gen, self.config.f_min_hz, self.config.f_max_hz)
        if bad is None:
            if stamp_ns <= self._last_stamp_ns:
                bad = FrameReject.STALE            # a frozen PMU: its values are old
            else:
                self._last_stamp_ns = stamp_ns
        if bad is not None:
            self.counters.bad_frames += 1
            self._est.pop(seq, None)
            return self._fallback(seq, stamp_ns)
        dev, _ = without_unsynced(f_hz - NOMINAL_FREQ_HZ, stat)         # unsynced left out
        if self.disarm_reason:
            return self._disarmed(seq, stamp_ns)
        if seq in self._est:
            x = self._est.pop(seq)
            if x is None:                       # its estimate was unusable
                return self._fallback(seq, stamp_ns)
            return self._control(seq, stamp_ns, dev, x)
        if self._pmu_seen - self._est_at > self.config.stale_frames:
            # observer silent: answer now; the engagement mode is frozen meanwhile
            self.counters.stale_answers += 1
            return self._fallback(seq, stamp_ns)
        self._pmu[seq] = (stamp_ns, dev)
        return None

    def on_estimate(self, seq: int, stamp_ns: int, x_hat: np.ndarray) -> Command | None:
        """Take the estimate for frame ``seq``; return the command if the frame's PMU data is in."""
        x = np.asarray(x_hat, dtype=float)
        if seq <= self._answered or self._newest_seq - seq > self.config.max_age_frames:
            self.counters.old_estimates += 1
            if x.shape == (self.n_states,) and np.isfinite(x).all():
                # too late to use, but the observer is alive: wait for its estimates again
                # (else a defender that fell back once would answer alone for good)
                self._est_at = self._pmu_seen
            return None
        pending = self._pmu.pop(seq, None)
        if x.shape != (self.n_states,) or not np.isfinite(x).all():
            self.counters.bad_estimates += 1
            if pending is not None:
                return self._fallback(seq, pending[0])
            self._est[seq] = None               # the PMU frame, when it comes, gets a fallback
            return None
        self._last_est_seq = max(self._last_est_seq, seq)
        self._est_at = self._pmu_seen
        if pending is None:
            self._est[seq] = x
            return None
        if self.disarm_reason:
            return self._disarmed(seq, pending[0])
        return self._control(seq, pending[0], pending[1], x)

    def _drop_old(self) -> None:
        lim = self._newest_seq - self.config.max_age_frames
        for d in (self._pmu, self._est):
            for s in [s for s in d if s < lim]:
                del d[s]

    # ------------------------------------------------------------- outputs
    def _update_mode(self, dev: np.ndarray, raw: np.ndarray | None) -> None:
        c = self.config
        if c.always_engaged:
            return
        peak = float(np.max(np.abs(dev)))
        if peak > c.threshold_hz:
            if self.mode is not Mode.ENGAGED:
                self.counters.engagements += 1
            self.mode = Mode.ENGAGED
            self._calm_frames = 0
            return
        if self.mode is Mode.ENGAGED:
            calm = peak < c.release_hz and (raw is None or float(np.max(np.abs(raw))) < c.release_command_mw)
            self._calm_frames = self._calm_frames + 1 if calm else 0
            if self._calm_frames >= self._hold_time_frames:
                self.mode = Mode.RELEASING
                self.counters.releases += 1
                self._start_ramp()

    def _start_ramp(self) -> None:
        self._ramp_from = self._u.copy()
        self._ramp_left = self._ramp_frames

    def _ramp_step(self) -> np.ndarray:
        if self._ramp_left > 0:
            self._ramp_left -= 1
        return self._ramp_from * (self._ramp_left / self._ramp_frames)

    def _emit(self, seq: int, stamp_ns: int, u: np.ndarray, flags: np.ndarray | int) -> Command:
        self._answered = seq
        self._u = u
        self.counters.commands += 1
        fl = np.full(u.shape, int(flags), dtype=np.int64) if np.isscalar(flags) else flags
        if self.mode is Mode.ENGAGED:
            fl |= CMD_ENGAGED
        if fl[0] & CMD_HOLD:
            self.counters.held_commands += 1
        return Command(seq=seq, stamp_ns=stamp_ns, u=u, flags=fl)

    def _control(self, seq: int, stamp_ns: int, dev: np.ndarray, x: np.ndarray) -> Command:
        raw = self.K @ x
        if not np.isfinite(raw).all():          # a huge estimate overflowed: unusable
            self.counters.bad_estimates += 1
            return self._fallback(seq, stamp_ns)
        self._bad_run = 0
        self._update_mode(dev, raw)
        if self.mode is Mode.ENGAGED:
            u = np.clip(raw, -self._cap, self._cap)
            sat = u != raw
            flags = np.where(sat, CMD_SATURATED, 0).astype(np.int64)
            if sat.any():
                self.counters.saturated_commands += 1
            return self._emit(seq, stamp_ns, u, flags)
        if self.mode is Mode.RELEASING:
            u = self._ramp_step()
            if self._ramp_left == 0:
                self.mode = Mode.IDLE
            return self._emit(seq, stamp_ns, u, CMD_RAMP)
        # idle; a ramp started by bad input finishes first
        if self._ramp_left > 0:
            return self._emit(seq, stamp_ns, self._ramp_step(), CMD_RAMP)
        return self._emit(seq, stamp_ns, self._zero.copy(), 0)

    def _fallback(self, seq: int, stamp_ns: int) -> Command:
        """No usable input for this frame: hold, then ramp to zero."""
        self._bad_run += 1
        if self._bad_run <= self.config.hold_frames:
            return self._emit(seq, stamp_ns, self._u.copy(), CMD_HOLD)
        if self._bad_run == self.config.hold_frames + 1:
            self._start_ramp()
        return self._emit(seq, stamp_ns, self._ramp_step(), CMD_HOLD | CMD_RAMP)

    def _disarmed(self, seq: int, stamp_ns: int) -> Command:
        self.counters.disarmed_commands += 1
        self.mode = Mode.IDLE
        return self._emit(seq, stamp_ns, self._zero.copy(), CMD_HOLD)
