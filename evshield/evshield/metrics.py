"""Run metrics: frequency deviation per generator, attack-impact reduction, EV energy.

Pure functions over arrays (:func:`frequency_metrics`, :func:`ev_usage`,
:func:`reduction`) plus :func:`load_series` / :func:`run_metrics`, which read
the arrays from a recorded bag through the topic contract.  No rclpy import.

Conventions
-----------
* time in seconds of simulation time (the PMU frame stamps);
* ``dev_hz`` is the generator frequency deviation ``f - 60 Hz``;
* EV power in MW, positive = more load (charging), negative = V2G.

The figures follow the paper (section 4): *maximum* deviation is the largest
``|Δf|`` of a generator over the run, *average* deviation is the time mean of
``|Δf|`` over the evaluation window (from the attack start to the end), and
the overall values are the maximum over generators and the mean over
generators.  Reduction is ``100 (1 - mitigated / unmitigated)`` percent.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from pathlib import Path

import numpy as np

from evshield_base import contract
from evshield_base.contract import TRIP_BAND_HZ


class MetricsError(ValueError):
    """The data does not allow the metric (empty, misshapen, missing topic)."""


@dataclasses.dataclass
class FrequencyMetrics:
    """Frequency deviation statistics.

    Attributes
    ----------
    names : tuple of str          generator ids, in PMU order
    max_abs_hz : (g,) ndarray     max_t |Δf_i|, Hz (whole run)
    mean_abs_hz : (g,) ndarray    mean over the window of |Δf_i|, Hz
    overall_max_hz : float        max over generators of ``max_abs_hz``
    overall_mean_hz : float       mean over generators of ``mean_abs_hz``
    window_s : (float, float)     evaluation window for the means, s
    frames : int                  PMU frames used
    invalid_frames : int          frames left out because they hold NaN or inf
    """

    names: tuple[str, ...]
    max_abs_hz: np.ndarray
    mean_abs_hz: np.ndarray
    overall_max_hz: float
    overall_mean_hz: float
    window_s: tuple[float, float]
    frames: int
    invalid_frames: int = 0


@dataclasses.dataclass
class EvUsage:
    """EV effort of the mitigation.

    Attributes
    ----------
    energy_mwh : float      ∫ Σ_i |P_i| dt, MWh (energy moved, charge + discharge)
    net_energy_mwh : float  ∫ Σ_i P_i dt, MWh (+ = net charging)
    peak_mw : float         max_t Σ_i |P_i(t)|, MW
    peak_bus_mw : float     max over t and buses of |P_i(t)|, MW
    """

    energy_mwh: float
    net_energy_mwh: float
    peak_mw: float
    peak_bus_mw: float


@dataclasses.dataclass
class Reduction:
    """Attack-impact reduction against an unmitigated run, percent.

    Attributes
    ----------
    max_pct, mean_pct : float          overall max / mean reduction
    per_gen_max_pct : (g,) ndarray     per generator, of the max deviation
    baseline : FrequencyMetrics        the unmitigated run's figures
    """

    max_pct: float
    mean_pct: float
    per_gen_max_pct: np.ndarray
    baseline: FrequencyMetrics


def frequency_metrics(t_s, dev_hz, names, window_s: tuple[float, float] | None = None
                      ) -> FrequencyMetrics:
    """Max and mean ``|Δf|`` per generator and overall.

    Parameters
    ----------
    t_s : (T,) array_like        frame times, s, increasing
    dev_hz : (T, g) array_like   frequency deviations, Hz
    names : sequence of g str
    window_s : (t0, t1), optional
        Window of the means (inclusive); default the whole run.  The max is
        always over the whole run.

    Examples
    --------
    >>> m = frequency_metrics([0, 1, 2], [[0, 0], [0.1, -0.2], [0.0, 0.1]], ["G1", "G2"])
    >>> float(m.overall_max_hz), [round(float(x), 3) for x in m.mean_abs_hz]
    (0.2, [0.033, 0.1])
    """
    t = np.asarray(t_s, dtype=float).reshape(-1)
    d = np.array(dev_hz, dtype=float, ndmin=2)
    names = tuple(names)
    if d.shape != (t.size, len(names)):
        raise MetricsError(f"dev_hz: expected shape ({t.size}, {len(names)}), found {d.shape}")
    if t.size == 0:
        raise MetricsError("no PMU frames")
    good = np.isfinite(d).all(axis=1)
    if not good.any():
        raise MetricsError("every PMU frame holds NaN or inf")
    invalid = int((~good).sum())
    t, d = t[good], d[good]
    t0, t1 = window_s if window_s is not None else (t[0], t[-1])
    sel = (t >= t0) & (t <= t1)
    if not sel.any():
        raise MetricsError(f"no frames in the window {t0:g}..{t1:g} s")
    a = np.abs(d)
    mx = a.max(axis=0)
    mean = a[sel].mean(axis=0)
    return FrequencyMetrics(names, mx, mean, float(mx.max()), float(mean.mean()),
                            (float(t0), float(t1)), int(t.size), invalid)


def ev_usage(t_s, p_mw, t_end_s: float | None = None) -> EvUsage:
    """EV energy and peak power of piecewise-constant set-points.

    Parameters
    ----------
    t_s : (T,) array_like       times the set-points take effect, s, increasing
    p_mw : (T, n) array_like    active EV power deviation per bus, MW
    t_end_s : float, optional   end of the last piece (default: last time, i.e. it counts 0)
    """
    t = np.asarray(t_s, dtype=float).reshape(-1)
    p = np.array(p_mw, dtype=float, ndmin=2)
    if t.size == 0:
        return EvUsage(0.0, 0.0, 0.0, 0.0)
    if p.shape[0] != t.size:
        raise MetricsError(f"p_mw: expected {t.size} rows, found {p.shape[0]}")
    end = t[-1] if t_end_s is None else max(float(t_end_s), t[-1])
    dt = np.diff(np.append(t, end))
    absum = np.abs(p).sum(axis=1)
    return EvUsage(energy_mwh=float((absum * dt).sum() / 3600.0),
                   net_energy_mwh=float((p.sum(axis=1) * dt).sum() / 3600.0),
                   peak_mw=float(absum.max()), peak_bus_mw=float(np.abs(p).max()))


#: Energy per mile of range (paper section 3.7: 100 miles take 20 h at 1 kW), kWh/mile.
KWH_PER_MILE = 0.2
#: Quebec public charging (paper section 4.8, ref. [58]): station kW -> CAD per hour, billed per second.
QUEBEC_TARIFFS_CAD_PER_H = {24.0: 7.53, 50.0: 12.77}


@dataclasses.dataclass
class EvImpact:
    """What the mitigation costs one participating EV and the utility (paper sections 4.7-4.8).

    Each bus's set-point is shared equally by its ``capacity / rate`` EVs, so an
    EV's power deviation is ``P_bus / N_bus`` (kW, within ``±rate``).

    Attributes
    ----------
    evs : int                        EVs at buses the defender used (N summed over those buses)
    engaged_s : float                time the defender's set-points were non-zero, s
    discharged_kwh : float           per EV: ∫ max(-Δp, 0) dt, V2G energy given
    charged_kwh : float              per EV: ∫ max(Δp, 0) dt, extra energy taken
    energy_lost_kwh : float          per EV: max(0, discharged - charged), net battery loss
    charging_missed_kwh : float      per EV: rate × engaged_s, charging it did not get meanwhile
    range_lost_miles : float         (lost + missed) / :data:`KWH_PER_MILE`
    cost_per_ev_cad : dict           station kW -> price of recharging lost + missed there,
                                     billed per whole second, CAD
    utility_cost_cad : dict          station kW -> cost_per_ev × evs, CAD
    """

    evs: int
    engaged_s: float
    discharged_kwh: float
    charged_kwh: float
    energy_lost_kwh: float
    charging_missed_kwh: float
    range_lost_miles: float
    cost_per_ev_cad: dict
    utility_cost_cad: dict


def ev_impact(t_s, p_mw, capacity_mw, rate_kw: float, t_end_s: float,
              tariffs: dict | None = None, kwh_per_mile: float = KWH_PER_MILE) -> EvImpact:
    """Per-EV energy, range and cost of the mitigation.

    Parameters
    ----------
    t_s : (T,) array_like          times the applied set-points take effect, s, increasing
    p_mw : (T, n) array_like       applied active EV power deviation per bus, MW
    capacity_mw : (n,) array_like  EV capacity per bus, MW (N_bus = capacity / rate EVs)
    rate_kw : float                charging / V2G rate per EV, kW
    t_end_s : float                end of the last piece, s
    tariffs : dict, optional       station kW -> CAD per hour (default Quebec, 24 / 50 kW)
    kwh_per_mile : float           energy per mile of range, kWh

    The per-EV figures are averages over the participating EVs, weighted by
    their number at each bus.
    """
    t = np.asarray(t_s, dtype=float).reshape(-1)
    p = np.array(p_mw, dtype=float, ndmin=2)
    cap = np.asarray(capacity_mw, dtype=float).reshape(-1)
    tariffs = QUEBEC_TARIFFS_CAD_PER_H if tariffs is None else tariffs
    if not rate_kw > 0:
        raise MetricsError(f"rate_kw must be > 0, got {rate_kw}")
    if t.size and p.shape != (t.size, cap.size):
        raise MetricsError(f"p_mw: expected ({t.size}, {cap.size}), found {p.shape}")
    if t.size == 0:
        p = np.zeros((0, cap.size))
    n_ev = np.floor(cap * 1e3 / rate_kw)                     # EVs per bus
    dt = np.diff(np.append(t, max(float(t_end_s), t[-1] if t.size else 0.0)))
    used = (np.abs(p) > 1e-9).any(axis=0) & (n_ev > 0)
    evs = int(n_ev[used].sum())
    engaged_s = float(dt[(np.abs(p) > 1e-9).any(axis=1)].sum()) if t.size else 0.0
    if evs == 0:
        zero = {kw: 0.0 for kw in tariffs}
        return EvImpact(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, zero, dict(zero))
    dp_kw = p[:, used] * 1e3 / n_ev[used]                   # per-EV deviation, kW
    w = n_ev[used] / n_ev[used].sum()
    dis = float((np.maximum(-dp_kw, 0.0) * dt[:, None]).sum(axis=0) @ w) / 3600.0
    chg = float((np.maximum(dp_kw, 0.0) * dt[:, None]).sum(axis=0) @ w) / 3600.0
    lost = max(0.0, dis - chg)
    missed = rate_kw * engaged_s / 3600.0
    total = lost + missed
    cost = {kw: math.ceil(total / kw * 3600.0 - 1e-9) * price / 3600.0 for kw, price in tariffs.items()}
    return EvImpact(evs, engaged_s, dis, chg, lost, missed, total / kwh_per_mile, cost,
                    {kw: c * evs for kw, c in cost.items()})


def band_exit_s(t_s, f_hz, band_hz: tuple[float, float] = TRIP_BAND_HZ) -> float | None:
    """First time (s) a generator frequency is outside ``band_hz``, or None.

    Parameters
    ----------
    t_s : (T,) frame times, s
    f_hz : (T, g) generator frequencies, Hz (frames with a non-finite value are left out, as
           in :func:`frequency_metrics`)
    band_hz : (low, high), Hz

    >>> band_exit_s([0.0, 0.1, 0.2], [[60.0], [61.4], [61.6]])
    0.2
    """
    f = np.asarray(f_hz, dtype=float)
    if f.size == 0:
        return None
    valid = np.isfinite(f).all(axis=1)
    with np.errstate(invalid="ignore"):
        out = valid & ~((f >= band_hz[0]) & (f <= band_hz[1])).all(axis=1)
    return float(np.asarray(t_s, dtype=float)[np.argmax(out)]) if out.any() else None


def _pct(mit: np.ndarray | float, base: np.ndarray | float):
    mit, base = np.asarray(mit, dtype=float), np.asarray(base, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(base > 0, 100.0 * (1.0 - mit / base), 0.0)
    return out


def reduction(mitigated: FrequencyMetrics, baseline: FrequencyMetrics) -> Reduction:
    """Attack-impact reduction of ``mitigated`` against the unmitigated ``baseline``."""
    if mitigated.names != baseline.names:
        raise MetricsError(f"generator names differ: {mitigated.names} vs {baseline.names}")
    return Reduction(float(_pct(mitigated.overall_max_hz, baseline.overall_max_hz)),
                     float(_pct(mitigated.overall_mean_hz, baseline.overall_mean_hz)),
                     _pct(mitigated.max_abs_hz, baseline.max_abs_hz), baseline)


# --------------------------------------------------------------------------- bag side

@dataclasses.dataclass
class RunSeries:
    """Arrays of one recorded run (sim time, s).

    Attributes
    ----------
    t_s : (T,)            PMU frame times
    f_hz : (T, g)         generator frequencies (absolute)
    gen_names : tuple
    ev_t_s : (K,)         applied set-point effect times
    ev_mw : (K, 2 n_ev)   applied EV set-points (P, Q interleaved), MW / Mvar
    ev_names : tuple
    status : dict         last /evshield/run_status counters (strings), with "state"
    """

    t_s: np.ndarray
    f_hz: np.ndarray
    gen_names: tuple[str, ...]
    ev_t_s: np.ndarray
    ev_mw: np.ndarray
    ev_names: tuple[str, ...]
    status: dict

    @property
    def dev_hz(self) -> np.ndarray:
        return self.f_hz - contract.NOMINAL_FREQ_HZ

    @property
    def ev_p_mw(self) -> np.ndarray:
        """Active-power columns (``P<bus>``) of ``ev_mw``."""
        idx = [i for i, n in enumerate(self.ev_names) if n.startswith("P")]
        return self.ev_mw[:, idx] if self.ev_mw.size else np.zeros((0, len(idx)))


def load_series(bag_dir: str | Path) -> RunSeries:
    """Read the PMU frames, applied set-points and last run status of a bag (only those
    topics are decoded: the metrics and figures need no more).

    Frames are de-duplicated by ``seq`` (the last one recorded wins) and sorted by sim
    time; set-points are sorted by effect time (log order among equal times).  Works on
    a killed (unrecovered) bag too, up to its damage.  Each topic is decoded in one
    vectorized pass when its messages share one layout (:func:`_unpack_topic`).
    """
    from .recorder_core import iter_raw

    raw: dict[str, list[tuple[str, bytes]]] = {
        t.name: [] for t in (contract.PMU, contract.EV_APPLIED, contract.RUN_STATUS)}
    for topic, msgtype, _, data in iter_raw(bag_dir, set(raw)):
        raw[topic].append((msgtype, data))
    pmu, gen_names = _unpack_topic(raw[contract.PMU.name], contract.unpack_pmu,
                                   contract.unpack_pmu_batch, ("position", "effort"))
    ev, ev_names = _unpack_topic(raw[contract.EV_APPLIED.name], contract.unpack_plant_input,
                                 contract.unpack_plant_input_batch,
                                 ("position", "velocity", "effort"))
    status: dict = {}
    if raw[contract.RUN_STATUS.name]:                    # only the last one is reported
        msgtype, data = raw[contract.RUN_STATUS.name][-1]
        _, message, level, counters = contract.unpack_status(
            _typestore().deserialize_cdr(data, msgtype))
        status = dict(counters, state=message, level=level)
    last = {s: i for i, s in enumerate(pmu.seq.tolist())}  # seq -> last index, in first-seen order
    stamps = pmu.stamp_ns.tolist()
    keep = sorted(last.values(), key=stamps.__getitem__)
    ev_ns = (ev.effect_ns.min(axis=1) if ev.effect_ns.shape[1]  # earliest channel, ns
             else np.zeros(len(ev.effect_ns), dtype=np.int64))
    order = np.argsort(ev_ns, kind="stable")
    return RunSeries(
        t_s=pmu.stamp_ns[keep].astype(float) / 1e9, f_hz=pmu.f_hz[keep], gen_names=gen_names,
        ev_t_s=ev_ns[order].astype(float) / 1e9, ev_mw=ev.values[order], ev_names=ev_names,
        status=status)


@functools.cache
def _typestore():
    """rosbags' ROS 2 Jazzy type store (one per process: it caches its generated decoders)."""
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def _unpack_topic(msgs: list[tuple[str, bytes]], unpack, unpack_batch, fields: tuple[str, ...]):
    """``(batch, names)`` of a topic's ``(msgtype, cdr)`` messages: ``batch`` is what
    ``unpack_batch`` (``contract.unpack_*_batch``) returns, fields with a leading (K,) axis;
    ``names`` the first non-empty ``name`` list.

    The messages are decoded at once (:func:`_joint_states`, then ``unpack_batch`` of
    their ``fields``); when they do not share one layout or one is malformed, one by one
    (:func:`_unpack_each`), which gives the same arrays or raises what is wrong.
    """
    from rosbags.serde import SerdeError
    try:
        stamp_ns, frame_ids, names, arrays = _joint_states(msgs)
        return unpack_batch(stamp_ns, frame_ids, *(arrays[f] for f in fields)), names
    except (_Irregular, SerdeError, ValueError, OverflowError):
        return _unpack_each(msgs, unpack)


def _unpack_each(msgs: list[tuple[str, bytes]], unpack):
    """:func:`_unpack_topic` one message at a time: rosbags' ``deserialize_cdr``, ``unpack``,
    and the per-message fields stacked (``msgs`` is not empty)."""
    ts = _typestore()
    rows = [unpack(ts.deserialize_cdr(data, msgtype)) for msgtype, data in msgs]
    names = next((r.names for r in rows if r.names), ())
    cols = {f.name: [getattr(r, f.name) for r in rows] for f in dataclasses.fields(rows[0])}
    return type(rows[0])(**{k: np.vstack(c) if isinstance(c[0], np.ndarray) else np.array(c)
                            for k, c in cols.items() if k != "names"}), names


class _Irregular(Exception):
    """Messages :func:`_joint_states` does not decode at once."""


def _joint_states(msgs: list[tuple[str, bytes]]):
    """Decode ``K`` CDR ``sensor_msgs/msg/JointState`` messages at once, as rosbags'
    ``deserialize_cdr`` decodes each.

    Little-endian CDR after the 4-byte encapsulation header: stamp (int32 sec, uint32
    nanosec), ``frame_id``, ``name`` (strings: uint32 length with the NUL, then the bytes;
    4-aligned), then ``position``, ``velocity``, ``effort`` (uint32 count, 4-aligned; float64
    values, 8-aligned from the end of the header when there are any).  The offsets after
    ``frame_id`` differ between messages; each field is read at its per-message offset with
    one bytes slice per message.  Raises :class:`_Irregular` unless every message is such a
    JointState with the first one's ``name`` bytes and the first one's number of values in
    each array.

    Returns
    -------
    stamp_ns : (K,) int64 ndarray   header stamps, ns
    frame_ids : list of K str
    names : tuple of str            the common ``name`` list
    arrays : dict                   "position", "velocity", "effort": (K, n) float64 ndarrays
    """
    if not msgs:
        return np.zeros(0, np.int64), [], (), dict.fromkeys(("position", "velocity", "effort"),
                                                            np.zeros((0, 0)))
    if any(t != contract.JOINT_STATE for t, _ in msgs):
        raise _Irregular("not JointState")
    datas = [bytes(d) for _, d in msgs]
    size = np.array([len(d) for d in datas], dtype=np.int64)

    def take(off, n: int) -> np.ndarray:
        """(K, n) uint8: ``n`` bytes of each message from its offset ``off`` ((K,) or int)."""
        off = np.broadcast_to(off, size.shape)
        if np.any(off + n > size):
            raise _Irregular("message too short")
        return np.frombuffer(b"".join([d[o:o + n] for d, o in zip(datas, off.tolist())]),
                             np.uint8).reshape(len(datas), n)

    def u32(off) -> np.ndarray:
        return take(off, 4).view("<u4")[:, 0].astype(np.int64)

    head = take(0, 16)      # encapsulation (0, 1 = little-endian CDR), options, sec, nanosec, len
    if np.any(head[:, :2] != (0, 1)):
        raise _Irregular("not little-endian CDR")
    names = tuple(_typestore().deserialize_cdr(datas[0], contract.JOINT_STATE).name)  # checks one in full
    words = head.view("<i4")
    stamp_ns = (words[:, 1].astype(np.int64) * contract.NS_PER_S
                + words[:, 2].view("<u4").astype(np.int64))
    n_id = words[:, 3].view("<u4").astype(np.int64)     # frame_id length with its NUL
    if n_id.min() < 1 or take(15 + n_id, 1).any():
        raise _Irregular("frame_id without its NUL")
    frame_ids = [d[16:15 + n].decode() for d, n in zip(datas, n_id.tolist())]
    off = (16 + n_id + 3) & -4                           # the name list (count, strings)
    n_names = 4
    for name in names:
        n_names = ((n_names + 3) & -4) + 4 + len(name.encode()) + 1
    block = take(off, n_names)
    if np.any(block != block[0]):
        raise _Irregular("names differ")
    off = off + n_names
    arrays = {}
    for field in ("position", "velocity", "effort"):
        off = (off + 3) & -4
        count = u32(off)
        n = int(count[0])
        if np.any(count != n):
            raise _Irregular(f"{field} sizes differ")
        off = ((off + 7) & -8) + 4 if n else off + 4     # 8-aligned after the header
        arrays[field] = take(off, 8 * n).view("<f8")
        off = off + 8 * n
    if np.any(off + 3 < size):
        raise _Irregular("trailing bytes")               # rosbags refuses them too
    return stamp_ns, frame_ids, names, arrays


@dataclasses.dataclass
class RunMetrics:
    """Everything ``evshield run`` reports for one run.

    Attributes
    ----------
    frequency : FrequencyMetrics
    ev : EvUsage
    missed_deadlines : int or None   from the plant's last run status (None if absent)
    sim_end_s : float                last PMU frame time, s
    status : dict                    last run status counters
    reduction : Reduction or None    against the no-mitigation run, if one was made
    tail_max_abs_dev_hz : float or None
        max |Δf| over the last :data:`TAIL_S` of the run, Hz (does an attack die out?)
    left_band_s : float or None      first time the frequency left :data:`TRIP_BAND_HZ`, s
    """

    frequency: FrequencyMetrics
    ev: EvUsage
    missed_deadlines: int | None
    sim_end_s: float
    status: dict
    reduction: Reduction | None = None
    tail_max_abs_dev_hz: float | None = None
    left_band_s: float | None = None

    def to_dict(self) -> dict:
        f = self.frequency
        out = {
            "generators": [
                {"name": n, "max_abs_dev_hz": float(mx), "mean_abs_dev_hz": float(me)}
                for n, mx, me in zip(f.names, f.max_abs_hz, f.mean_abs_hz)],
            "overall": {"max_abs_dev_hz": f.overall_max_hz, "mean_abs_dev_hz": f.overall_mean_hz},
            "window_s": list(f.window_s), "frames": f.frames,
            "invalid_frames": f.invalid_frames, "sim_end_s": self.sim_end_s,
            "missed_deadlines": self.missed_deadlines,
            "ev": dataclasses.asdict(self.ev),
            "run_status": self.status,
            "tail": {"window_s": TAIL_S, "max_abs_dev_hz": self.tail_max_abs_dev_hz},
            "trip_band": {"band_hz": list(TRIP_BAND_HZ), "left_s": self.left_band_s},
        }
        if self.reduction is not None:
            r = self.reduction
            out["no_mitigation"] = {
                "overall": {"max_abs_dev_hz": r.baseline.overall_max_hz,
                            "mean_abs_dev_hz": r.baseline.overall_mean_hz},
                "generators": [{"name": n, "max_abs_dev_hz": float(mx),
                                "mean_abs_dev_hz": float(me)}
                               for n, mx, me in zip(r.baseline.names, r.baseline.max_abs_hz,
                                                    r.baseline.mean_abs_hz)]}
            out["reduction_pct"] = {"max": r.max_pct, "mean": r.mean_pct,
                                    "per_generator_max": [float(x) for x in r.per_gen_max_pct]}
        return out

    def write_json(self, path: str | Path, extra: dict | None = None) -> None:
        data = self.to_dict()
        data.update(extra or {})
        Path(path).write_text(json.dumps(data, indent=2, default=str) + "\n", encoding="utf-8")


#: Length of the end window of ``RunMetrics.tail_max_abs_dev_hz``, s.
TAIL_S = 10.0


def run_metrics(series: RunSeries, window_start_s: float = 0.0,
                baseline: RunSeries | None = None) -> RunMetrics:
    """:class:`RunMetrics` of a run (and its reduction against ``baseline``)."""
    if series.t_s.size == 0:
        raise MetricsError("the bag holds no PMU frames")
    end = float(series.t_s[-1])
    window = (min(window_start_s, end), end)
    fm = frequency_metrics(series.t_s, series.dev_hz, series.gen_names, window)
    ev = ev_usage(series.ev_t_s, series.ev_p_mw, end)
    missed = series.status.get("missed_deadlines")
    red = None
    if baseline is not None:
        if baseline.t_s.size == 0:
            raise MetricsError("the no-mitigation bag holds no PMU frames")
        bend = float(baseline.t_s[-1])
        bm = frequency_metrics(baseline.t_s, baseline.dev_hz, baseline.gen_names,
                               (min(window_start_s, bend), bend))
        red = reduction(fm, bm)
    tail = series.t_s >= end - TAIL_S
    dev = np.asarray(series.dev_hz, dtype=float)[tail]
    tail_max = float(np.nanmax(np.abs(dev))) if dev.size and np.isfinite(dev).any() else None
    return RunMetrics(fm, ev, int(missed) if missed not in (None, "") else None, end,
                      series.status, red, tail_max, band_exit_s(series.t_s, series.f_hz))


def format_table(m: RunMetrics) -> str:
    """The result table printed by ``evshield run``."""
    f = m.frequency
    base = m.reduction.baseline if m.reduction else None
    head = f"{'generator':<12}{'max |Δf| Hz':>14}{'mean |Δf| Hz':>15}"
    if base:
        head += f"{'no-mit max':>13}{'no-mit mean':>13}{'reduction':>11}"
    lines = [head, "-" * len(head)]
    for i, n in enumerate(f.names):
        row = f"{n:<12}{f.max_abs_hz[i]:>14.5f}{f.mean_abs_hz[i]:>15.5f}"
        if base:
            row += (f"{base.max_abs_hz[i]:>13.5f}{base.mean_abs_hz[i]:>13.5f}"
                    f"{m.reduction.per_gen_max_pct[i]:>10.1f}%")
        lines.append(row)
    lines.append("-" * len(head))
    row = f"{'overall':<12}{f.overall_max_hz:>14.5f}{f.overall_mean_hz:>15.5f}"
    if base:
        row += (f"{base.overall_max_hz:>13.5f}{base.overall_mean_hz:>13.5f}"
                f"{m.reduction.max_pct:>10.1f}%")
    lines.append(row)
    lines.append("")
    lines.append(f"mean over {f.window_s[0]:g}..{f.window_s[1]:g} s, {f.frames} PMU frames"
                 + (f" ({f.invalid_frames} NaN/inf frames left out)" if f.invalid_frames else ""))
    if m.reduction:
        lines.append(f"attack-impact reduction vs no mitigation: max {m.reduction.max_pct:.1f}%, "
                     f"mean {m.reduction.mean_pct:.1f}%")
    md = "unknown" if m.missed_deadlines is None else str(m.missed_deadlines)
    lines.append(f"missed deadlines: {md}")
    lines.append(f"EV energy: {m.ev.energy_mwh:.4f} MWh moved (net {m.ev.net_energy_mwh:+.4f} MWh); "
                 f"peak EV power {m.ev.peak_mw:.1f} MW (largest bus {m.ev.peak_bus_mw:.1f} MW)")
    return "\n".join(lines)
