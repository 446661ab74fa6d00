"""Fault injection and the safe-state helpers every node shares (no ROS import).

A run's faults are one list (scenario key ``faults.inject``), given to every
node as the JSON string parameter ``faults`` with the seed ``faults_seed``.
Each fault is applied by the node that owns the data:

=============  =========================  ============================================
kind           applied by                 keys (besides ``kind``)
=============  =========================  ============================================
loss           publisher of ``topic``     ``percent`` of frames lost, ``from_s``, ``to_s``
burst          publisher of ``topic``     ``frames`` lost in a row from ``at_s``
duplicate      publisher of ``topic``     ``percent`` of frames sent twice
reorder        publisher of ``topic``     ``percent`` of frames sent after the next one
late           publisher of ``topic``     ``percent`` of frames ``mean_ms`` +- ``std_ms`` late
sync_loss      grid_sim (PMU)             ``generators`` (names or indices), ``offset_ms``,
                                          ``from_s``, ``to_s``: STAT sync bit set and the
                                          values ``offset_ms`` old
out_of_range   grid_sim (PMU)             ``from_s``, ``to_s``: every value 70 Hz
stale          grid_sim (PMU)             ``from_s``, ``to_s``: the stamp and values stay
                                          those of the frame at ``from_s`` (frozen PMU)
stall          launcher                   ``at_s``, ``duration_s``: SIGSTOP the plant
                                          (realtime mode)
kill           launcher                   ``node``, ``at_s``, ``restart_after_s`` (wall s;
                                          null: no restart)
signal         launcher                   ``node`` (recorder), ``signal`` SIGINT | SIGTERM
                                          | SIGKILL, ``at_s``
forge          launcher                   ``topic`` ev_command | attack, ``at_s``: a
                                          second publisher sends forged set-points
=============  =========================  ============================================

``topic`` of the frame faults is ``pmu`` (grid_sim) or ``ev_command``
(defender).  Times are sim seconds.  Random choices use
``numpy.random.default_rng([seed, fault index])``, so a run is repeatable.

Safe-state helpers:

* :class:`SeqGate` -- a consumer takes each frame ``seq`` at most once and
  never an older one; gaps, duplicates and late frames are counted.
* :func:`expiry_factor` -- an EV set-point carries a validity; after it, the
  set-point ramps linearly to zero (the CMS bridge and the plant use this one
  law, so they agree on what the EVs apply).
"""

from __future__ import annotations

import copy
import dataclasses
import json
from typing import Any, Sequence

import numpy as np

FRAME_KINDS = ("loss", "burst", "duplicate", "reorder", "late")
PMU_KINDS = ("sync_loss", "out_of_range", "stale")
LAUNCHER_KINDS = ("stall", "kill", "signal", "forge")
KINDS = FRAME_KINDS + PMU_KINDS + LAUNCHER_KINDS
FRAME_TOPICS = ("pmu", "ev_command")
FORGE_TOPICS = ("ev_command", "attack")
NODES = ("grid_sim", "observer", "defender", "cms_ocpp_bridge", "attacker", "recorder")
SIGNALS = ("SIGINT", "SIGTERM", "SIGKILL")
OUT_OF_RANGE_HZ = 70.0
"""The value an ``out_of_range`` fault writes into every generator (Hz)."""

_KEYS: dict[str, dict[str, Any]] = {
    # kind: {key: default (REQUIRED = must be given)}
    "loss": {"topic": "pmu", "percent": None, "from_s": 0.0, "to_s": None},
    "burst": {"topic": "pmu", "frames": 10, "at_s": None},
    "duplicate": {"topic": "pmu", "percent": None, "from_s": 0.0, "to_s": None},
    "reorder": {"topic": "pmu", "percent": None, "from_s": 0.0, "to_s": None},
    "late": {"topic": "pmu", "percent": 100.0, "mean_ms": None, "std_ms": 0.0, "from_s": 0.0,
             "to_s": None},
    "sync_loss": {"generators": None, "offset_ms": 0.0, "from_s": None, "to_s": None},
    "out_of_range": {"from_s": None, "to_s": None},
    "stale": {"from_s": None, "to_s": None},
    "stall": {"at_s": None, "duration_s": None},
    "kill": {"node": None, "at_s": None, "restart_after_s": None},
    "signal": {"node": "recorder", "signal": None, "at_s": None},
    "forge": {"topic": None, "at_s": None},
}
_OPTIONAL_NONE = {"to_s", "restart_after_s"}


class FaultSpecError(ValueError):
    """A fault entry is not valid (the message names the entry and the key)."""


@dataclasses.dataclass(frozen=True)
class Fault:
    """One validated fault: ``kind`` and its keys (see the module table)."""

    index: int
    kind: str
    keys: dict

    def __getitem__(self, key: str):
        return self.keys[key]

    @property
    def start_s(self) -> float:
        """When the fault begins, sim s."""
        return float(self.keys.get("at_s", self.keys.get("from_s")) or 0.0)

    def active(self, t_s: float) -> bool:
        """Is a windowed fault (``from_s`` .. ``to_s``) active at ``t_s``?"""
        lo = self.keys.get("from_s", 0.0) or 0.0
        hi = self.keys.get("to_s")
        return t_s >= lo and (hi is None or t_s < hi)

    def describe(self) -> str:
        return f"{self.kind} " + ", ".join(f"{k} {v}" for k, v in self.keys.items() if v is not None)


def _number(where: str, v: Any, lo: float | None = None, hi: float | None = None) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
        raise FaultSpecError(f"{where}: expected a number, got {v!r}")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise FaultSpecError(f"{where}: {v} is outside [{lo}, {hi}]")
    return float(v)


def parse_faults(entries: Any, duration_s: float | None = None, where: str = "faults.inject"
                 ) -> tuple[Fault, ...]:
    """Validate a list of fault mappings (scenario YAML or decoded JSON).

    Raises
    ------
    FaultSpecError
        With one line naming the entry and key at fault.
    """
    if entries is None:
        return ()
    if not isinstance(entries, (list, tuple)):
        raise FaultSpecError(f"{where}: expected a list of faults, got {type(entries).__name__}")
    out = []
    for i, e in enumerate(entries):
        at = f"{where}[{i}]"
        if not isinstance(e, dict) or "kind" not in e:
            raise FaultSpecError(f"{at}: expected a mapping with a 'kind' ({', '.join(KINDS)})")
        kind = e["kind"]
        if kind not in _KEYS:
            raise FaultSpecError(f"{at}: unknown kind {kind!r} (one of {', '.join(KINDS)})")
        spec = _KEYS[kind]
        extra = set(e) - set(spec) - {"kind"}
        if extra:
            raise FaultSpecError(f"{at} ({kind}): unknown key(s) {', '.join(sorted(extra))} "
                                 f"(allowed: {', '.join(spec)})")
        keys = {}
        for k, default in spec.items():
            v = e.get(k, default)
            w = f"{at}.{k}"
            if v is None:
                if k in _OPTIONAL_NONE:
                    keys[k] = None
                    continue
                raise FaultSpecError(f"{w}: required for a {kind} fault")
            if k == "topic":
                allowed = FORGE_TOPICS if kind == "forge" else FRAME_TOPICS
                if v not in allowed:
                    raise FaultSpecError(f"{w}: {v!r} is not one of {', '.join(allowed)}")
            elif k == "node":
                allowed = ("recorder",) if kind == "signal" else NODES[:5]
                if v not in allowed:
                    raise FaultSpecError(f"{w}: {v!r} is not one of {', '.join(allowed)}")
            elif k == "signal":
                if v not in SIGNALS:
                    raise FaultSpecError(f"{w}: {v!r} is not one of {', '.join(SIGNALS)}")
            elif k == "generators":
                if not isinstance(v, (list, tuple)) or not v or not all(
                        isinstance(g, (str, int)) and not isinstance(g, bool) for g in v):
                    raise FaultSpecError(f"{w}: expected a non-empty list of generator names or "
                                         f"indices, got {v!r}")
                v = list(v)
            elif k == "percent":
                v = _number(w, v, 0.0, 100.0)
            elif k == "frames":
                v = int(_number(w, v, 1, 1e6))
            else:
                v = _number(w, v, 0.0)
            keys[k] = v
        if keys.get("to_s") is not None and keys["to_s"] <= keys.get("from_s", 0.0):
            raise FaultSpecError(f"{at}.to_s: must be after from_s")
        if duration_s is not None:
            start = keys.get("at_s", keys.get("from_s"))
            if start is not None and start >= duration_s:
                raise FaultSpecError(f"{at}: starts at {start:g} s, not before duration_s "
                                     f"({duration_s:g} s)")
        out.append(Fault(i, kind, keys))
    return tuple(out)


def faults_json(faults: Sequence[Fault]) -> str:
    """The ``faults`` node parameter: the validated list as JSON."""
    return json.dumps([{"kind": f.kind, **f.keys} for f in faults])


def faults_from_param(text: str) -> tuple[Fault, ...]:
    """Decode the ``faults`` node parameter ('' = none)."""
    if not text:
        return ()
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise FaultSpecError(f"parameter faults is not JSON: {exc}") from None
    return parse_faults(data, where="faults")


# --------------------------------------------------------------------------- frame faults

class FrameFaults:
    """What happens to each outgoing frame of one topic (loss, duplication, reordering, lateness).

    Parameters
    ----------
    faults : sequence of Fault      the run's faults (only frame faults on ``topic`` are used)
    topic : str                     'pmu' or 'ev_command'
    frame_period_s : float
    seed : int

    Usage: ``out = ff.send(seq, msg)`` returns the messages to publish now, in
    order (a frame delayed to after frame ``seq + d`` comes out of the call for
    ``seq + d``, after that frame).  Decisions depend on ``seq`` only, so a
    frame sent again (lock-step resend) meets the same fate.
    """

    def __init__(self, faults: Sequence[Fault], topic: str, frame_period_s: float, seed: int):
        self.faults = [f for f in faults if f.kind in FRAME_KINDS and f["topic"] == topic]
        self.period_s = float(frame_period_s)
        self.seed = int(seed)
        self._held: list[tuple[int, Any]] = []   # (release seq, message copy)
        self.counters = {"lost": 0, "duplicated": 0, "reordered": 0, "late": 0}

    def __bool__(self) -> bool:
        return bool(self.faults)

    def _u(self, f: Fault, seq: int, salt: int = 0) -> float:
        return float(np.random.default_rng([self.seed, f.index, seq, salt]).random())

    def delays(self, seq: int) -> list[int]:
        """Frames each copy of frame ``seq`` is held back: [] lost, [0] normal, [0, 0] twice."""
        t = seq * self.period_s
        copies = [0]
        for f in self.faults:
            if f.kind == "burst":
                n0 = int(round(f["at_s"] / self.period_s))
                if n0 <= seq < n0 + f["frames"]:
                    return []
                continue
            if not f.active(t) or self._u(f, seq) * 100.0 >= f["percent"]:
                continue
            if f.kind == "loss":
                return []
            if f.kind == "duplicate":
                copies = copies + [copies[-1]]
            elif f.kind == "reorder":
                copies = [d + 1 for d in copies]
            elif f.kind == "late":
                z = np.random.default_rng([self.seed, f.index, seq, 1]).standard_normal()
                late_s = max(0.0, (f["mean_ms"] + f["std_ms"] * z) / 1e3)
                copies = [d + max(1, int(np.ceil(late_s / self.period_s - 1e-9))) for d in copies]
        return copies

    def send(self, seq: int, msg) -> tuple[list, bool]:
        """``(messages to publish now, frame seq delivered on time)``."""
        ds = self.delays(seq)
        if not ds:
            self.counters["lost"] += 1
        if len(ds) > 1:
            self.counters["duplicated"] += len(ds) - 1
        now = [msg for d in ds if d == 0]
        for d in ds:
            if d > 0:
                self._held.append((seq + d, copy.deepcopy(msg)))
                self.counters["reordered" if d == 1 else "late"] += 1
        due = [m for s, m in self._held if s <= seq]
        self._held = [(s, m) for s, m in self._held if s > seq]
        return now + due, bool(now)


# --------------------------------------------------------------------------- consumers

@dataclasses.dataclass
class SeqGate:
    """A consumer's frame order: each ``seq`` is taken once, never one older than the newest.

    Counters: ``gaps`` (frames never seen between two taken ones), ``duplicates``
    (a taken seq again), ``late`` (older than the newest taken).
    """

    newest: int = -1
    gaps: int = 0
    duplicates: int = 0
    late: int = 0

    def take(self, seq: int) -> bool:
        """True if frame ``seq`` is new and in order (then it becomes the newest)."""
        if seq == self.newest:
            self.duplicates += 1
            return False
        if seq < self.newest:
            self.late += 1
            return False
        if self.newest >= 0 and seq > self.newest + 1:
            self.gaps += seq - self.newest - 1
        self.newest = seq
        return True

    def counters(self, prefix: str = "") -> dict[str, int]:
        return {f"{prefix}gaps": self.gaps, f"{prefix}duplicates": self.duplicates,
                f"{prefix}late": self.late}


def expiry_factor(t_ns: int | np.ndarray, until_ns: np.ndarray, ramp_ns: int) -> np.ndarray:
    """Share of an EV set-point still applied at ``t_ns``: 1 until ``until_ns``, then a linear
    ramp to 0 over ``ramp_ns`` (0 = drop at once).  Shapes broadcast; returns floats in [0, 1]."""
    over = np.asarray(t_ns, dtype=np.float64) - np.asarray(until_ns, dtype=np.float64)
    if ramp_ns <= 0:
        return (over <= 0).astype(float)
    return np.clip(1.0 - over / float(ramp_ns), 0.0, 1.0)


__all__ = ["Fault", "FaultSpecError", "FrameFaults", "SeqGate", "expiry_factor", "parse_faults",
           "faults_json", "faults_from_param", "KINDS", "FRAME_KINDS", "PMU_KINDS",
           "LAUNCHER_KINDS", "OUT_OF_RANGE_HZ"]
