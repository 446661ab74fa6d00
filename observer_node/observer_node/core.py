"""State observer core: the discrete observer run on PMU frames.

No ROS import.  Times are integer nanoseconds of simulation time.

The gain file gives the reduced model ``(Ar, Br, Cr)`` and the continuous
observer gain ``L``; :func:`offline_synthesis.observer.discrete_observer`
samples them for the frame period into the predictor form

    x_hat[k+1|k] = Ad x_hat[k|k-1] + Bd u[k] + Ld (y[k] - C x_hat[k|k-1]).

Because ``Ad = expm(A dt)`` is invertible this recursion is run here in its
equivalent *current-estimate* form, so the estimate published for frame ``k``
already uses ``y[k]`` (no extra frame of latency):

    x_hat[k|k]   = x_hat[k|k-1] + M (y[k] - C x_hat[k|k-1]),   M = Ad^-1 Ld
    x_hat[k+1|k] = Ad x_hat[k|k] + Bd u[k]

(substituting the first line into the second gives back the predictor form,
so the error dynamics ``Ad - Ld C`` are unchanged).  ``y`` is the vector of
generator frequency deviations (Hz) and ``u[k]`` the defender's command for
frame ``k`` (MW / Mvar), which arrives after estimate ``k`` is published; the
time update is therefore done lazily when frame ``k+1`` comes in.

A frame that is unusable (:func:`evshield_base.contract.check_pmu`: STAT invalid,
sync error, NaN/inf, out of range, wrong size) gives no measurement update:
the estimate is only propagated through it, nothing is published, and the
rejection is counted.  Frames that skip sequence numbers are propagated
through the same way.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from evshield_base.contract import (F_MAX_HZ, F_MIN_HZ, NOMINAL_FREQ_HZ, FrameReject, check_pmu,
                                    without_unsynced)


MAX_GAP_FRAMES = 1000
"""A gap of more frames than this restarts the estimate from zero instead of predicting over it."""


class ObserverError(ValueError):
    """Bad gain file, dimensions or configuration of the observer."""


@dataclasses.dataclass(frozen=True)
class ObserverMatrices:
    """Discrete observer matrices for one frame period.

    Attributes
    ----------
    Ad : (r, r) ndarray     state transition over one frame
    Bd : (r, m) ndarray     ZOH input matrix, per MW / Mvar
    Ld : (r, p) ndarray     predictor injection gain, per Hz
    C : (p, r) ndarray      Hz per state unit
    M : (r, p) ndarray      current-estimate gain ``Ad^-1 Ld``, per Hz
    """

    Ad: np.ndarray
    Bd: np.ndarray
    Ld: np.ndarray
    C: np.ndarray
    M: np.ndarray

    @classmethod
    def from_discrete(cls, Ad, Bd, Ld, C) -> "ObserverMatrices":
        Ad, Bd, Ld, C = (np.array(M, dtype=float, ndmin=2) for M in (Ad, Bd, Ld, C))
        r = Ad.shape[0]
        if Ad.shape != (r, r) or Bd.shape[0] != r or Ld.shape[0] != r or C.shape[1] != r \
                or Ld.shape[1] != C.shape[0]:
            raise ObserverError(f"observer matrices do not fit: Ad {Ad.shape}, Bd {Bd.shape}, "
                                f"Ld {Ld.shape}, C {C.shape}")
        try:
            M = np.linalg.solve(Ad, Ld)
        except np.linalg.LinAlgError:
            raise ObserverError("Ad is singular: cannot form the current-estimate gain") from None
        return cls(Ad=Ad, Bd=Bd, Ld=Ld, C=C, M=M)

    @classmethod
    def from_continuous(cls, A, B, C, L, dt_s: float) -> "ObserverMatrices":
        """Sample ``(A, B, C, L)`` with ``offline_synthesis.observer.discrete_observer``."""
        from offline_synthesis.observer import discrete_observer

        obs = discrete_observer(A, B, C, L, dt_s)
        return cls.from_discrete(obs.Ad, obs.Bd, obs.Ld, obs.C)

    @property
    def n_states(self) -> int:
        return self.Ad.shape[0]

    @property
    def n_inputs(self) -> int:
        return self.Bd.shape[1]

    @property
    def n_outputs(self) -> int:
        return self.C.shape[0]


@dataclasses.dataclass
class ObserverCounters:
    frames: int = 0              # PMU frames received
    updates: int = 0             # measurement updates (= estimates published)
    rejected: int = 0            # unusable frames
    rejected_stat: int = 0
    rejected_nonfinite: int = 0
    rejected_range: int = 0
    rejected_size: int = 0
    rejected_stale: int = 0      # stamp not newer than the last usable frame's
    stale_frames: int = 0        # frames older than the last processed one (ignored)
    skipped_frames: int = 0      # sequence gaps propagated open-loop
    missing_inputs: int = 0      # time updates without the command for that frame (held last)
    bad_inputs: int = 0          # commands with wrong size / NaN (ignored)
    resets: int = 0              # estimate overflowed and was reset to zero
    unsynced_values: int = 0     # generator values left out (STAT sync-error bit)


class StateObserver:
    """Runs the observer frame by frame.

    Parameters
    ----------
    matrices : ObserverMatrices
    f_min_hz, f_max_hz : float
        Physical frequency range; frames outside it are rejected.
    input_history : int
        How many past commands are kept (by frame seq).
    """

    def __init__(self, matrices: ObserverMatrices, f_min_hz: float = F_MIN_HZ,
                 f_max_hz: float = F_MAX_HZ, input_history: int = 16):
        if not f_min_hz < NOMINAL_FREQ_HZ < f_max_hz:
            raise ObserverError(f"frequency range [{f_min_hz}, {f_max_hz}] Hz must contain 60 Hz")
        self.m = matrices
        self.f_min_hz = f_min_hz
        self.f_max_hz = f_max_hz
        self.counters = ObserverCounters()
        self._x_filt = np.zeros(matrices.n_states)   # x_hat[k|k] of the last processed frame
        self._last_seq: int | None = None            # that frame's seq
        self._last_stamp_ns = -1                     # stamp of the last usable frame
        self._inputs: dict[int, np.ndarray] = {}     # seq -> u (m,)
        self._history = int(input_history)
        self.last_reject: FrameReject | None = None

    @property
    def x_hat(self) -> np.ndarray:
        """Latest filtered estimate (copy)."""
        return self._x_filt.copy()

    def on_command(self, seq: int, u: np.ndarray) -> bool:
        """Record the defender command answering frame ``seq`` (the input over [t_seq, t_seq+1])."""
        u = np.asarray(u, dtype=float)
        if u.shape != (self.m.n_inputs,) or not np.isfinite(u).all():
            self.counters.bad_inputs += 1
            return False
        self._inputs[seq] = u
        if len(self._inputs) > self._history:
            for old in sorted(self._inputs)[:-self._history]:
                del self._inputs[old]
        return True

    def has_input(self, seq: int) -> bool:
        """Is the command for frame ``seq`` known?"""
        return seq in self._inputs

    def needs_input(self, seq: int) -> int | None:
        """The frame whose command the update for frame ``seq`` needs, if still missing."""
        if self._last_seq is None or seq <= self._last_seq:
            return None
        prev = seq - 1
        if prev != self._last_seq:
            return None             # frame prev never came: nobody answered it
        return None if prev in self._inputs else prev

    def _u_for(self, seq: int) -> np.ndarray:
        u = self._inputs.get(seq)
        if u is None:
            self.counters.missing_inputs += 1
            older = [s for s in self._inputs if s < seq]
            return self._inputs[max(older)] if older else np.zeros(self.m.n_inputs)
        return u

    def on_frame(self, seq: int, f_hz: np.ndarray, stat: np.ndarray,
                 stamp_ns: int | None = None) -> np.ndarray | None:
        """Process PMU frame ``seq``; return ``x_hat[seq|seq]`` (r,) or None if rejected.

        Parameters
        ----------
        seq : int
            Frame sequence number.
        f_hz : (p,) array
            Absolute generator frequencies, Hz.
        stat : (p,) array
            STAT words.
        stamp_ns : int, optional
            Frame stamp, sim ns; a frame whose stamp is not newer than the last usable one's is
            stale (a frozen PMU) and rejected.
        """
        c = self.counters
        c.frames += 1
        if self._last_seq is not None and seq <= self._last_seq:
            c.stale_frames += 1
            return None
        # time update from the last processed frame up to this one
        x = self._x_filt
        if self._last_seq is not None and seq - self._last_seq > MAX_GAP_FRAMES:
            # so long without frames that the prediction means nothing (and would take long):
            # start again from zero
            c.skipped_frames += seq - self._last_seq - 1
            c.resets += 1
            x = np.zeros(self.m.n_states)
        elif self._last_seq is not None:
            if seq - self._last_seq > 1:
                c.skipped_frames += seq - self._last_seq - 1
            Ad, Bd = self.m.Ad, self.m.Bd
            for j in range(self._last_seq, seq):
                x = Ad @ x + Bd @ self._u_for(j)
        self._last_seq = seq
        f_hz = np.asarray(f_hz, dtype=float)
        reason = check_pmu(f_hz, stat, self.m.n_outputs, self.f_min_hz, self.f_max_hz)
        if reason is None and stamp_ns is not None:
            if stamp_ns <= self._last_stamp_ns:
                reason = FrameReject.STALE
            else:
                self._last_stamp_ns = stamp_ns
        self.last_reject = reason
        if reason is not None:
            c.rejected += 1
            if reason in (FrameReject.STAT_INVALID, FrameReject.SYNC_ERROR):
                c.rejected_stat += 1
            elif reason is FrameReject.NOT_FINITE:
                c.rejected_nonfinite += 1
            elif reason is FrameReject.OUT_OF_RANGE:
                c.rejected_range += 1
            elif reason is FrameReject.STALE:
                c.rejected_stale += 1
            else:
                c.rejected_size += 1
            self._x_filt = x            # prediction only: no update from a bad frame
            return None
        innovation = (f_hz - NOMINAL_FREQ_HZ) - self.m.C @ x
        innovation, unsynced = without_unsynced(innovation, stat)   # left out of the correction
        c.unsynced_values += unsynced
        x = x + self.m.M @ innovation
        if not np.isfinite(x).all():     # overflow of a diverging estimate: restart, never publish NaN
            c.resets += 1
            self._x_filt = np.zeros(self.m.n_states)
            return None
        self._x_filt = x
        c.updates += 1
        return x

