"""The CMS bridge's side of a real OCPP link: bus commands over stations, station reports back.

No ROS import, no network (the WebSocket server is :mod:`cms_ocpp_bridge.csms`).  With
``transport: websocket`` every EVCS cluster is one charging station (an OCPP 2.1 client,
:mod:`evcs_sim`); the stations apply clustering and uncertainty themselves and report the
power they actually apply.  :class:`StationLink` holds what the CMS knows about each station
and turns

* a bus command (MW / Mvar deviations) into one set-point per station
  (:meth:`StationLink.dispatch`): split equally over the bus's *available* stations (connected,
  and not in the hold after a ``Rejected``), after taking off what the unavailable ones still
  apply (their last report, expiring after its validity as the station falls back to its default
  profile); a share beyond the available stations' capacity is counted as a shortfall;
* a round of station reports (:class:`LinkRound`) into what the EVs apply per bus, its measured
  delay and validity (:meth:`StationLink.collect`).

Powers: W / var per station, MW / Mvar per bus.  Times: sim ns for stamps, s for delays.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from evshield_base.contract import NS_PER_S
from evshield_base.faults import expiry_factor

from .core import CmsBridge, CmsError, CmsResult, OcppRequestBuilder

#: Station report status in a :class:`LinkRound`.
REPORTED, REJECTED, MISSING = 0, 1, 2

#: Charging-station identity: bus number and the station's number at that bus (from 1).
STATION_ID_FORMAT = "EVCS-B{bus:02d}-{k}"


def station_ids(ev_buses, per_bus) -> list[str]:
    """Station ids in channel order: ``per_bus`` (int or one per bus) stations at each EV bus."""
    counts = np.broadcast_to(np.atleast_1d(np.asarray(per_bus, dtype=int)), (len(ev_buses),))
    return [STATION_ID_FORMAT.format(bus=int(b), k=k + 1)
            for b, n in zip(ev_buses, counts) for k in range(int(n))]


@dataclasses.dataclass
class LinkRound:
    """The stations' answers to one frame's set-points.

    Attributes
    ----------
    seq, stamp_ns : int            the frame (sim ns)
    status : (n_st,) int array     :data:`REPORTED`, :data:`REJECTED` (reported, set-point
                                   refused) or :data:`MISSING` (no report: not connected,
                                   nothing sent, timed out or superseded)
    p_w, q_var : (n_st,) array     total power each station reports it applies, W / var
                                   (NaN where missing)
    rtt_s : (n_st,) array          request sent -> report received, s (NaN where missing)
    """

    seq: int
    stamp_ns: int
    status: np.ndarray
    p_w: np.ndarray
    q_var: np.ndarray
    rtt_s: np.ndarray

    @classmethod
    def empty(cls, seq: int, stamp_ns: int, n: int) -> "LinkRound":
        nan = np.full(n, np.nan)
        return cls(seq, stamp_ns, np.full(n, MISSING), nan.copy(), nan.copy(), nan.copy())


@dataclasses.dataclass
class LinkCounters:
    rounds: int = 0
    reports: int = 0
    missing_reports: int = 0       # station x frame without a report
    rejected: int = 0              # set-points a station answered Rejected
    redispatched: int = 0          # frames whose bus share went to fewer stations than the bus has
    shortfall_frames: int = 0      # frames where the available stations could not take a bus's share
    max_shortfall_mw: float = 0.0


class StationLink:
    """What the CMS knows about each station; dispatch and collection of one frame.

    Parameters
    ----------
    station_bus : (n_st,) int array      index of each station's bus in the channel order
    limit_w, limit_var : (n_st,) array   each station's capacity (deviation), W / var
    baseline_w : (n_st,) array           each station's operating-point power, W
    validity_s : float                   a reported set-point holds this long after it applied, s
    expiry_ramp_s : float                ... then ramps to the default profile (0) over this, s
    reject_hold_frames : int             frames a station that answered Rejected gets no share
    """

    def __init__(self, station_bus, limit_w, limit_var, baseline_w, *, validity_s: float = 0.5,
                 expiry_ramp_s: float = 0.5, reject_hold_frames: int = 50):
        self.bus = np.asarray(station_bus, dtype=int)
        n = self.bus.size
        self.n_bus = int(self.bus.max()) + 1 if n else 0
        self.limit_w = np.asarray(limit_w, float)
        self.limit_var = np.asarray(limit_var, float)
        self.baseline_w = np.asarray(baseline_w, float)
        self.validity_ns = int(round(validity_s * NS_PER_S))
        self.ramp_ns = int(round(expiry_ramp_s * NS_PER_S))
        self.reject_hold_frames = int(reject_hold_frames)
        self.connected = np.zeros(n, dtype=bool)
        self.counters = LinkCounters()
        self.rejected_by_station = np.zeros(n, dtype=int)
        self._held_p = np.zeros(n)                  # last reported deviation, W
        self._held_q = np.zeros(n)                  # ... var
        self._until = np.zeros(n, dtype=np.int64)   # end of its validity, sim ns
        self._hold_until_seq = np.full(n, -1, dtype=np.int64)
        self._per_bus = np.bincount(self.bus, minlength=self.n_bus)

    @property
    def n_stations(self) -> int:
        return self.bus.size

    def available(self, seq: int) -> np.ndarray:
        """(n_st,) bool: the stations that get a share of frame ``seq``."""
        return self.connected & (self._hold_until_seq < seq)

    def held(self, stamp_ns: int) -> tuple[np.ndarray, np.ndarray]:
        """What each station still applies at ``stamp_ns`` from its last report, W / var."""
        f = expiry_factor(stamp_ns, self._until, self.ramp_ns)
        return self._held_p * f, self._held_q * f

    def dispatch(self, seq: int, stamp_ns: int, dp_mw: np.ndarray, dq_mvar: np.ndarray):
        """Set-points of frame ``seq`` for the bus deviations ``dp_mw``, ``dq_mvar`` (n_bus,).

        Returns
        -------
        send : (n_st,) bool        stations that get a set-point now
        p_w, q_var : (n_st,)       their deviations, W / var (0 where not sent)
        """
        avail = self.available(seq)
        hp, hq = self.held(stamp_ns)
        hp, hq = np.where(avail, 0.0, hp), np.where(avail, 0.0, hq)
        n_av = np.bincount(self.bus, weights=avail.astype(float), minlength=self.n_bus)
        rest_p = np.asarray(dp_mw, float) * 1e6 - np.bincount(self.bus, weights=hp, minlength=self.n_bus)
        rest_q = np.asarray(dq_mvar, float) * 1e6 - np.bincount(self.bus, weights=hq, minlength=self.n_bus)
        with np.errstate(divide="ignore", invalid="ignore"):
            share_p = np.where(n_av > 0, rest_p / n_av, 0.0)[self.bus]
            share_q = np.where(n_av > 0, rest_q / n_av, 0.0)[self.bus]
        p = np.where(avail, np.clip(share_p, -self.limit_w, self.limit_w), 0.0)
        q = np.where(avail, np.clip(share_q, -self.limit_var, self.limit_var), 0.0)
        short = np.abs(rest_p - np.bincount(self.bus, weights=p, minlength=self.n_bus)) * 1e-6
        c = self.counters
        if np.any(n_av < self._per_bus):
            c.redispatched += 1
        if np.any(short > 1e-6):
            c.shortfall_frames += 1
            c.max_shortfall_mw = max(c.max_shortfall_mw, float(short.max()))
        return avail, p, q

    def collect(self, rnd: LinkRound):
        """What the EVs apply per bus after round ``rnd``.

        Returns
        -------
        applied : (2 n_bus,) array   MW / Mvar deviations, ``u`` order (P, Q per bus)
        delay_s : (2 n_bus,) array   per channel: the slowest report of the bus, s (0: none)
        validity_s : (2 n_bus,)      per channel: the validity after the effect time, s; for a
                                     bus with no report, what remains of its stations' (<= 0:
                                     expiring)
        """
        c = self.counters
        c.rounds += 1
        got = rnd.status != MISSING
        c.reports += int(got.sum())
        c.missing_reports += int((~got).sum())
        rej = rnd.status == REJECTED
        if rej.any():
            c.rejected += int(rej.sum())
            self.rejected_by_station += rej
            self._hold_until_seq[rej] = rnd.seq + self.reject_hold_frames
        rtt_ns = np.where(got, np.rint(np.nan_to_num(rnd.rtt_s) * NS_PER_S), 0).astype(np.int64)
        self._held_p = np.where(got, np.nan_to_num(rnd.p_w) - self.baseline_w, self._held_p)
        self._held_q = np.where(got, np.nan_to_num(rnd.q_var), self._held_q)
        self._until = np.where(got, rnd.stamp_ns + rtt_ns + self.validity_ns, self._until)
        hp, hq = self.held(rnd.stamp_ns)
        nb = self.n_bus
        applied = np.empty(2 * nb)
        applied[0::2] = np.bincount(self.bus, weights=hp, minlength=nb) * 1e-6
        applied[1::2] = np.bincount(self.bus, weights=hq, minlength=nb) * 1e-6
        delay = np.zeros(nb)
        np.maximum.at(delay, self.bus, np.where(got, rtt_ns / NS_PER_S, 0.0))
        fresh = np.bincount(self.bus, weights=got.astype(float), minlength=nb) > 0
        remain = np.full(nb, -np.inf)
        np.maximum.at(remain, self.bus, (self._until - rnd.stamp_ns) / NS_PER_S)
        valid = np.where(fresh, self.validity_ns / NS_PER_S, remain)
        return applied, np.repeat(delay, 2), np.repeat(valid, 2)


class LinkSession:
    """One frame's command -> the stations' SetChargingProfile payloads; a round -> a CmsResult.

    Parameters
    ----------
    bridge : CmsBridge      its clusters are the stations (``clusters_per_bus`` = stations per
                            bus); its resource cap and capacities apply; the quantizer and the
                            uncertainty are the stations' (:mod:`evcs_sim`), not applied here
    validity_s, expiry_ramp_s, reject_hold_frames : see :class:`StationLink`
    """

    def __init__(self, bridge: CmsBridge, *, validity_s: float = 0.5, expiry_ramp_s: float = 0.5,
                 reject_hold_frames: int = 50):
        c = bridge.config
        if c.uncertainty or c.delay_s or c.delay_mode != "fixed":
            raise CmsError("with the websocket transport the delay is measured and the "
                           "uncertainty is the stations': set delay_s 0 and uncertainty 0 here")
        self.bridge = bridge
        share = bridge._share
        self.link = StationLink(bridge.cluster_bus, bridge._limit_w, bridge._limit_var,
                                c.baseline_p_mw[bridge.cluster_bus] * share * 1e6,
                                validity_s=validity_s, expiry_ramp_s=expiry_ramp_s,
                                reject_hold_frames=reject_hold_frames)
        self.builder = OcppRequestBuilder(bridge._limit_w, "template", 0)
        n = self.link.n_stations
        self._last_p, self._last_q = np.zeros(n), np.zeros(n)    # last set-point sent, W / var

    def payloads(self, seq: int, stamp_ns: int, u: np.ndarray, connected: np.ndarray
                 ) -> tuple[list, np.ndarray]:
        """Payloads of frame ``seq`` for command ``u`` (2 n_ev,) MW / Mvar, and their send order.

        Parameters
        ----------
        connected : (n_st,) bool

        Returns
        -------
        payloads : list of n_st dict or None    one per station (None: nothing for it now)
        order : (n_st,) int array               station indices, largest set-point change
                                                (|dP| + |dQ| since its last set-point) first:
                                                the set-points that move the grid most go
                                                out, and are answered, first

        Raises
        ------
        CmsError
            Wrong size or non-finite command.
        """
        u = self.bridge.limit(u)
        self.link.connected = np.asarray(connected, dtype=bool)
        send, p_w, q_var = self.link.dispatch(seq, stamp_ns, u[0::2], u[1::2])
        out = self.builder.build(self.link.baseline_w + p_w, q_var)
        self.bridge.counters.requests += int(send.sum())
        change = np.where(send, np.abs(p_w - self._last_p) + np.abs(q_var - self._last_q), -1.0)
        self._last_p = np.where(send, p_w, self._last_p)
        self._last_q = np.where(send, q_var, self._last_q)
        return ([payload if s else None for payload, s in zip(out, send.tolist())],
                np.argsort(-change, kind="stable"))

    def result(self, rnd: LinkRound) -> CmsResult:
        """What the EVs apply after the round (``validity_s`` set per channel)."""
        applied, delay, valid = self.link.collect(rnd)
        return CmsResult(applied=applied, delay_s=delay, payloads=[], validity_s=valid)


__all__ = ["LinkSession", "LinkCounters", "LinkRound", "StationLink", "station_ids", "REPORTED", "REJECTED",
           "MISSING", "STATION_ID_FORMAT"]
