"""CMS / OCPP bridge core: defender command -> OCPP 2.1 requests -> what the EVs apply.

No ROS import.  Powers in MW / Mvar on the ROS side, W / var in OCPP;
delays in seconds.

Per command (one per PMU frame):

1. optional *resource cap*: if the total ``|delta_p|`` exceeds
   ``resource_cap_mw`` every channel is scaled down by the same factor
   (paper section 5.2, a defender with fewer EVs than it thinks);
2. each bus command is split equally over that bus's EVCS clusters and the
   cluster set-points pass the *quantizer hook* (:class:`Quantizer`: identity,
   or :class:`ClusterQuantizer`, whole clusters of N EVs x the per-EV rate,
   paper section 5.4);
3. one OCPP 2.1 ``SetChargingProfile`` request per cluster is built
   (:class:`OcppRequestBuilder`: ``ChargingProfile`` purpose TxDefaultProfile,
   kind Dynamic, one period with ``operationMode`` CentralSetpoint, signed
   ``setpoint`` in W (negative = V2G discharge), ``setpointReactive`` in var,
   ``limit`` / ``dischargeLimit`` = the cluster's capacity) and handed to a
   sink (:class:`OcppSink`; no network here);
4. what the EVs *actually apply* = the quantized cluster sum times a
   per-channel multiplicative uncertainty ``1 + e``, ``e`` uniform in
   ``[-uncertainty, +uncertainty]`` (seeded; redrawn every frame, or once);
5. a communication delay per channel: fixed ``delay_s``, or Gaussian
   (``delay_mean_s``, ``delay_std_s``) truncated to ``[0, delay_max_s]`` by
   redrawing (seeded, paper section 5.3), drawn per bus (P and Q of a bus
   travel in the same requests) or per channel.

The sign convention is the contract's: positive = more load = more charging.
The set-point sent is ``baseline + delta`` with a zero baseline by default,
i.e. the deviation from the operating point the plant models.

Validity and missing commands (:class:`SetpointKeeper`)
-------------------------------------------------------
Every applied set-point is valid for ``validity_s`` after it takes effect
(an OCPP charging profile's validity); the EVs ramp a set-point nobody
refreshes to zero over ``expiry_ramp_s`` (:func:`evshield_base.faults.expiry_factor`,
the same law the plant applies).  The bridge also sees the PMU frames: when
the defender's commands have been missing for more than ``stale_frames``
frames (the defender died), or a frame comes again in lock-step without its
command (the command was lost), the bridge answers the frame itself with the
held set-points *without refreshing them*, so they expire; a restarted
defender's commands are taken again from its next frame.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from typing import Protocol, Sequence

import numpy as np

from evshield_base.contract import EV_BUSES, NS_PER_S
from evshield_base.faults import SeqGate, expiry_factor


class CmsError(ValueError):
    """Bad configuration or command of the CMS bridge."""


OCPP_VERSION = "2.1"
ACTION = "SetChargingProfile"


# --------------------------------------------------------------------------
# hooks


class Quantizer(Protocol):
    """Maps cluster set-points to what the clusters can realize (hook for paper section 5.4)."""

    def quantize(self, p_w: np.ndarray, q_var: np.ndarray, limit_w: np.ndarray,
                 limit_var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``p_w``, ``q_var``: (n_clusters,) deviations from the operating point, W / var, within
        ``[-limit, +limit]``; return the realizable values, still within the limits."""


class IdentityQuantizer:
    """No quantization (continuous EV load)."""

    def quantize(self, p_w, q_var, limit_w=None, limit_var=None):
        return p_w, q_var


class ClusterQuantizer:
    """Whole clusters only (paper sections 3.7, 5.4).

    The utility addresses home and public EVCSs in clusters of ``evs_per_cluster``
    EVs and cannot tell them apart, so each set-point is a whole number of
    clusters, each switched by ``evs_per_cluster x rate_kw``: every request
    cluster's P (W) and Q (var) deviation is rounded to the nearest multiple of that
    unit, or towards zero where the nearest would exceed the cluster's capacity.

    Parameters
    ----------
    evs_per_cluster : int    EVs per utility cluster (paper: 10), >= 1
    rate_kw : float          charging / V2G rate per EV, kW (paper: 24 kW average)
    """

    def __init__(self, evs_per_cluster: int, rate_kw: float):
        if int(evs_per_cluster) != evs_per_cluster or evs_per_cluster < 1:
            raise CmsError(f"evs_per_cluster must be an integer >= 1, got {evs_per_cluster}")
        if not (np.isfinite(rate_kw) and rate_kw > 0):
            raise CmsError(f"rate_kw must be finite and > 0, got {rate_kw}")
        self.unit_w = float(evs_per_cluster) * float(rate_kw) * 1e3    # W per cluster

    def quantize(self, p_w, q_var, limit_w, limit_var):
        """Whole clusters of every channel: arrays (or scalars) of W / var -> the same shapes."""
        u = self.unit_w

        def whole(x, limit):
            q = np.round(x / u) * u
            over = np.abs(q) > np.asarray(limit) * (1 + 1e-12)
            return np.where(over, np.trunc(x / u) * u, q)
        return whole(p_w, limit_w), whole(q_var, limit_var)

    def quantize_one(self, p_w: float, q_var: float, limit_w: float,
                     limit_var: float) -> tuple[float, float]:
        """:meth:`quantize` of one channel on Python floats (a charging station's own law;
        ``round`` and ``np.round`` both round half to even), about 20x cheaper on scalars."""
        u = self.unit_w

        def whole(x: float, limit: float) -> float:
            q = round(x / u) * u
            return math.trunc(x / u) * u if abs(q) > limit * (1 + 1e-12) else float(q)
        return whole(p_w, limit_w), whole(q_var, limit_var)


class OcppSink(Protocol):
    """Where requests go (a CSMS connection later)."""

    def send(self, payloads: list[dict]) -> None:
        """``payloads`` are SetChargingProfileRequest JSON objects (camelCase dicts)."""


class CountingSink:
    """Keeps a count and the last batch (no network)."""

    def __init__(self):
        self.sent = 0
        self.last: list[dict] = []

    def send(self, payloads: list[dict]) -> None:
        self.sent += len(payloads)
        self.last = payloads


# --------------------------------------------------------------------------
# OCPP


def build_request(evse_id: int, profile_id: int, p_w: float, q_var: float, limit_w: float,
                  reactive: bool = True):
    """One ``ocpp.v21.call.SetChargingProfile`` for a cluster (a dataclass).

    Parameters
    ----------
    evse_id : int           0 = the whole station (the cluster controller)
    profile_id : int        charging profile id (one per cluster)
    p_w : float             signed active set-point, W (negative = discharge / V2G)
    q_var : float           reactive set-point, var
    limit_w : float         cluster capacity, W (> 0): limit = +capacity, dischargeLimit = -capacity
    """
    from ocpp.v21 import call, datatypes, enums

    period = datatypes.ChargingSchedulePeriodType(
        start_period=0, operation_mode=enums.OperationModeEnumType.central_setpoint,
        setpoint=float(p_w), setpoint_reactive=float(q_var) if reactive else None,
        limit=float(limit_w), discharge_limit=-float(limit_w))
    schedule = datatypes.ChargingScheduleType(
        id=profile_id, charging_rate_unit=enums.ChargingRateUnitEnumType.w,
        charging_schedule_period=[period])
    profile = datatypes.ChargingProfileType(
        id=profile_id, stack_level=0,
        charging_profile_purpose=enums.ChargingProfilePurposeEnumType.tx_default_profile,
        charging_profile_kind=enums.ChargingProfileKindEnumType.dynamic,
        charging_schedule=[schedule])
    return call.SetChargingProfile(charging_profile=profile, evse_id=evse_id)


def request_payload(request) -> dict:
    """The JSON payload (camelCase, no None fields) of a request dataclass, as ocpp's ChargePoint sends it."""
    from ocpp.charge_point import remove_nones, serialize_as_dict, snake_to_camel_case

    return snake_to_camel_case(remove_nones(serialize_as_dict(request)))


def validate_payload(payload: dict) -> None:
    """Validate a SetChargingProfileRequest payload against the ocpp library's OCPP 2.1 JSON schema.

    Raises
    ------
    CmsError
        If the payload does not validate.
    """
    from ocpp.messages import MessageType, get_validator
    import jsonschema

    try:
        get_validator(MessageType.Call, ACTION, OCPP_VERSION).validate(payload)
    except jsonschema.ValidationError as exc:
        raise CmsError(f"SetChargingProfile payload invalid: {exc.message}") from None


class OcppRequestBuilder:
    """One SetChargingProfile request per cluster, rebuilt cheaply every frame.

    In ``template`` mode each cluster's request is built once with the
    ``ocpp.v21`` dataclasses, serialized and validated against the schema;
    per frame only its ``setpoint`` / ``setpointReactive`` numbers are
    rewritten (the payload dicts are what would go on the wire).  In
    ``dataclass`` mode every request is rebuilt from the dataclasses each
    frame (about 0.1 ms per request).  ``off`` builds nothing.

    Parameters
    ----------
    cluster_limit_w : (n_clusters,) array   capacity of each cluster, W
    mode : {'template', 'dataclass', 'off'}
    validate_every : int                    validate every n-th batch (0 = only the templates)
    """

    MODES = ("template", "dataclass", "off")

    def __init__(self, cluster_limit_w: np.ndarray, mode: str = "template", validate_every: int = 0):
        if mode not in self.MODES:
            raise CmsError(f"ocpp_mode must be one of {self.MODES}, got {mode!r}")
        self.mode = mode
        self.limit_w = np.asarray(cluster_limit_w, dtype=float)
        self.validate_every = int(validate_every)
        self.n = self.limit_w.size
        self.batches = 0
        self._templates: list[dict] = []
        self._periods: list[dict] = []
        if mode == "template":
            for i in range(self.n):
                payload = request_payload(build_request(0, i + 1, 0.0, 0.0, self.limit_w[i]))
                validate_payload(payload)
                self._templates.append(payload)
                self._periods.append(payload["chargingProfile"]["chargingSchedule"][0]
                                     ["chargingSchedulePeriod"][0])

    def build(self, p_w: np.ndarray, q_var: np.ndarray) -> list[dict]:
        """Payloads for this frame's cluster set-points (W / var)."""
        self.batches += 1
        if self.mode == "off":
            return []
        if self.mode == "template":
            for period, p, q in zip(self._periods, p_w.tolist(), q_var.tolist()):
                period["setpoint"] = p
                period["setpointReactive"] = q
            out = self._templates
        else:
            out = [request_payload(build_request(0, i + 1, p, q, lim))
                   for i, (p, q, lim) in enumerate(zip(p_w.tolist(), q_var.tolist(), self.limit_w.tolist()))]
        if self.validate_every and self.batches % self.validate_every == 0:
            for payload in out:
                validate_payload(payload)
        return out

    def snapshot(self) -> list[dict]:
        """Deep copy of the last batch (templates are reused in place)."""
        return copy.deepcopy(self._templates)


# --------------------------------------------------------------------------
# configuration and core


@dataclasses.dataclass(frozen=True)
class CmsConfig:
    """Validated CMS settings.

    Attributes
    ----------
    capacity_p_mw, capacity_q_mvar : (n_ev,) array   EV capacity per bus (cluster limits), MW / Mvar
    clusters_per_bus : (n_ev,) int array             EVCS clusters at each bus (>= 1)
    delay_mode : {'fixed', 'gaussian'}
    delay_s : float                                   fixed delay, s
    delay_mean_s, delay_std_s, delay_max_s : float    Gaussian delay, truncated to [0, delay_max_s], s
    delay_per : {'bus', 'channel'}                    one delay per bus (P and Q together) or per channel
    uncertainty : float                               multiplicative uncertainty half-width (0.05 = +/-5 %)
    uncertainty_per_frame : bool                      redraw every frame (else drawn once)
    resource_cap_mw : float                           total |P| available to the defender, MW (0 = no cap)
    baseline_p_mw : (n_ev,) array                     set-point baseline per bus, MW (default 0)
    seed : int
    ocpp_mode : str, validate_every : int             see :class:`OcppRequestBuilder`
    """

    capacity_p_mw: np.ndarray
    capacity_q_mvar: np.ndarray
    clusters_per_bus: np.ndarray
    delay_mode: str = "fixed"
    delay_s: float = 0.0
    delay_mean_s: float = 0.005
    delay_std_s: float = 0.0025
    delay_max_s: float = 0.01
    delay_per: str = "bus"
    uncertainty: float = 0.0
    uncertainty_per_frame: bool = True
    resource_cap_mw: float = 0.0
    baseline_p_mw: np.ndarray | None = None
    seed: int = 0
    ocpp_mode: str = "template"
    validate_every: int = 0
    validity_s: float = 0.5
    expiry_ramp_s: float = 0.5
    stale_frames: int = 3

    def __post_init__(self):
        p = np.asarray(self.capacity_p_mw, float).reshape(-1)
        q = np.asarray(self.capacity_q_mvar, float).reshape(-1)
        n = p.size
        cl = np.asarray(self.clusters_per_bus).reshape(-1)
        if cl.size == 1:
            cl = np.full(n, int(cl[0]))
        if n == 0 or q.size != n or cl.size != n:
            raise CmsError(f"capacity_p_mw ({p.size}), capacity_q_mvar ({q.size}) and "
                           f"clusters_per_bus ({cl.size}) need one value per EV bus")
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q)) and p.min() >= 0 and q.min() >= 0):
            raise CmsError("EV capacities must be finite and >= 0")
        if not np.all(cl == np.round(cl)) or cl.min() < 1:
            raise CmsError(f"clusters_per_bus must be integers >= 1, got {cl.tolist()}")
        base = np.zeros(n) if self.baseline_p_mw is None or len(self.baseline_p_mw) == 0 \
            else np.asarray(self.baseline_p_mw, float).reshape(-1)
        if base.size != n or not np.all(np.isfinite(base)):
            raise CmsError(f"baseline_p_mw needs {n} finite values")
        if self.delay_mode not in ("fixed", "gaussian"):
            raise CmsError(f"delay_mode must be 'fixed' or 'gaussian', got {self.delay_mode!r}")
        if self.delay_per not in ("bus", "channel"):
            raise CmsError(f"delay_per must be 'bus' or 'channel', got {self.delay_per!r}")
        if self.stale_frames < 0:
            raise CmsError(f"stale_frames must be >= 0, got {self.stale_frames}")
        if not (np.isfinite(self.validity_s) and self.validity_s > 0):
            raise CmsError(f"validity_s must be finite and > 0, got {self.validity_s}")
        for name in ("delay_s", "delay_mean_s", "delay_std_s", "delay_max_s", "resource_cap_mw",
                     "expiry_ramp_s"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise CmsError(f"{name} must be finite and >= 0, got {v}")
        if self.delay_mode == "gaussian" and self.delay_max_s <= 0:
            raise CmsError("delay_max_s must be > 0 for Gaussian delays")
        if self.delay_mode == "gaussian" and self.delay_std_s == 0 and not self.delay_mean_s <= self.delay_max_s:
            raise CmsError("delay_mean_s must be <= delay_max_s")
        if not 0 <= self.uncertainty < 1:
            raise CmsError(f"uncertainty must be in [0, 1), got {self.uncertainty}")
        object.__setattr__(self, "capacity_p_mw", p)
        object.__setattr__(self, "capacity_q_mvar", q)
        object.__setattr__(self, "clusters_per_bus", cl.astype(int))
        object.__setattr__(self, "baseline_p_mw", base)

    @property
    def n_ev(self) -> int:
        return self.capacity_p_mw.size


@dataclasses.dataclass
class CmsCounters:
    commands: int = 0
    rejected: int = 0            # wrong size / non-finite command
    requests: int = 0            # OCPP requests built
    capped: int = 0              # commands scaled down by the resource cap
    clipped: int = 0             # commands with a channel beyond its EV capacity (clipped)
    old_commands: int = 0        # repeats, or older than the newest command (never used)
    late_commands: int = 0       # commands for a frame already answered without them
    stale_answers: int = 0       # frames answered without a command (held set-points)
    expired_answers: int = 0     # ... of which past the set-points' validity


@dataclasses.dataclass
class CmsResult:
    """Applied set-points for one command.

    Attributes
    ----------
    applied : (2 n_ev,) ndarray    what the EVs apply, MW / Mvar, ``u`` order
    delay_s : (2 n_ev,) ndarray    per-channel delay after the frame stamp, s
    payloads : list of dict        the OCPP requests of this frame (reused objects in template
                                   mode; empty until :meth:`CmsBridge.send_requests` sent them)
    validity_s : (2 n_ev,) ndarray per-channel validity after the effect time, s (<= 0: a held
                                   set-point re-sent without refreshing it)
    cluster_p_w, cluster_q_var : (n_clusters,) ndarray or None
                                   the clusters' set-points the requests carry, W / var
    """

    applied: np.ndarray
    delay_s: np.ndarray
    payloads: list
    validity_s: np.ndarray | None = None
    cluster_p_w: np.ndarray | None = None
    cluster_q_var: np.ndarray | None = None


class CmsBridge:
    """Command in, OCPP requests out, applied set-points back.

    Parameters
    ----------
    config : CmsConfig
    quantizer : Quantizer, optional
    sink : OcppSink, optional
    """

    def __init__(self, config: CmsConfig, quantizer: Quantizer | None = None,
                 sink: OcppSink | None = None):
        self.config = config
        self.quantizer = quantizer or IdentityQuantizer()
        self.sink = sink or CountingSink()
        self.counters = CmsCounters()
        self.rng = np.random.default_rng(config.seed)
        n = config.n_ev
        cl = config.clusters_per_bus
        #: cluster -> bus index, (n_clusters,)
        self.cluster_bus = np.repeat(np.arange(n), cl)
        self._share = 1.0 / cl[self.cluster_bus]          # each cluster's share of its bus
        limit_w = config.capacity_p_mw[self.cluster_bus] * self._share * 1e6
        self._limit_w = limit_w
        self._limit_var = config.capacity_q_mvar[self.cluster_bus] * self._share * 1e6
        self._baseline_w = config.baseline_p_mw[self.cluster_bus] * self._share * 1e6
        self.builder = OcppRequestBuilder(limit_w, config.ocpp_mode, config.validate_every)
        self._factor = self._draw_factor()
        self._cap = np.empty(2 * n)                      # channel limits in u order
        self._cap[0::2], self._cap[1::2] = config.capacity_p_mw, config.capacity_q_mvar
        if config.delay_mode == "fixed":
            self._fixed_delay = np.full(2 * n, config.delay_s)

    @property
    def n_clusters(self) -> int:
        return self.cluster_bus.size

    def _draw_factor(self) -> np.ndarray:
        u = self.config.uncertainty
        if u == 0:
            return np.ones(2 * self.config.n_ev)
        return 1.0 + self.rng.uniform(-u, u, 2 * self.config.n_ev)

    def _draw_delay(self) -> np.ndarray:
        c = self.config
        if c.delay_mode == "fixed":
            return self._fixed_delay
        n = c.n_ev if c.delay_per == "bus" else 2 * c.n_ev
        d = self.rng.normal(c.delay_mean_s, c.delay_std_s, n)
        bad = (d < 0) | (d > c.delay_max_s)
        for _ in range(100):                 # truncation by redrawing
            if not bad.any():
                break
            d[bad] = self.rng.normal(c.delay_mean_s, c.delay_std_s, int(bad.sum()))
            bad = (d < 0) | (d > c.delay_max_s)
        d = np.clip(d, 0.0, c.delay_max_s)   # in the (unlikely) case redrawing did not finish
        return np.repeat(d, 2) if c.delay_per == "bus" else d

    def limit(self, u: np.ndarray) -> np.ndarray:
        """Check a command ``u`` (2 n_ev,) MW / Mvar and apply the resource cap and each channel's
        EV capacity (the OCPP limit of its clusters); counted in :attr:`counters`.

        Raises
        ------
        CmsError
            Wrong size or non-finite command.
        """
        c = self.config
        u = np.asarray(u, dtype=float)
        if u.shape != (2 * c.n_ev,) or not np.isfinite(u).all():
            self.counters.rejected += 1
            raise CmsError(f"command must be {2 * c.n_ev} finite values")
        self.counters.commands += 1
        if c.resource_cap_mw > 0:
            total = float(np.abs(u[0::2]).sum())
            if total > c.resource_cap_mw:
                u = u * (c.resource_cap_mw / total)
                self.counters.capped += 1
        clipped = np.clip(u, -self._cap, self._cap)
        if (clipped != u).any():
            self.counters.clipped += 1
            u = clipped
        return u

    def process(self, u: np.ndarray, send: bool = True) -> CmsResult:
        """Handle one defender command ``u`` (2 n_ev,) MW / Mvar.

        ``send`` False leaves the OCPP requests to :meth:`send_requests` (the node sends them
        after publishing the applied set-points, which do not depend on them: off the chain).

        Raises
        ------
        CmsError
            Wrong size or non-finite command (nothing is sent).
        """
        c = self.config
        u = self.limit(u)
        # bus -> clusters (W / var): the deviation is quantized (whole clusters switched from
        # the operating point, never beyond a cluster's capacity), the baseline added, sent
        dp_w = u[0::2][self.cluster_bus] * self._share * 1e6
        q_var = u[1::2][self.cluster_bus] * self._share * 1e6
        dp_w, q_var = self.quantizer.quantize(dp_w, q_var, self._limit_w, self._limit_var)
        # clusters -> bus: what the EVs apply (deviation from the operating point)
        n = c.n_ev
        realized = np.empty(2 * n)
        realized[0::2] = np.bincount(self.cluster_bus, weights=dp_w, minlength=n) * 1e-6
        realized[1::2] = np.bincount(self.cluster_bus, weights=q_var, minlength=n) * 1e-6
        if c.uncertainty_per_frame and c.uncertainty > 0:
            self._factor = self._draw_factor()
        applied = realized * self._factor
        res = CmsResult(applied=applied, delay_s=self._draw_delay(), payloads=[],
                        cluster_p_w=self._baseline_w + dp_w, cluster_q_var=q_var)
        if send:
            self.send_requests(res)
        return res

    def send_requests(self, res: CmsResult) -> None:
        """Build and send the OCPP requests of a :meth:`process` result (``res.payloads``)."""
        res.payloads = self.builder.build(res.cluster_p_w, res.cluster_q_var)
        if res.payloads:
            self.sink.send(res.payloads)
            self.counters.requests += len(res.payloads)


class SetpointKeeper:
    """Joins PMU frames and commands by ``seq``; answers frames whose command is missing.

    Parameters
    ----------
    bridge : CmsBridge

    Each method returns the :class:`CmsResult` answering a frame, or None
    when there is nothing to send now.  A frame is answered at most once.
    """

    def __init__(self, bridge: CmsBridge):
        self.bridge = bridge
        c = bridge.config
        self.validity_ns = int(round(c.validity_s * NS_PER_S))
        self.ramp_ns = int(round(c.expiry_ramp_s * NS_PER_S))
        self.commands = SeqGate()
        self.answered = -1
        n = 2 * c.n_ev
        self._held = np.zeros(n)                   # last applied set-points, MW / Mvar
        self._until = np.zeros(n, dtype=np.int64)  # their end of validity, sim ns
        self._zero = np.zeros(n)
        self._frames_seen = 0                      # PMU frames seen
        self._cmd_at = 0                           # ... when the newest command came

    def on_command(self, seq: int, stamp_ns: int, u: np.ndarray, send: bool = True) -> CmsResult | None:
        """The defender's command for frame ``seq``: processed unless old or already answered
        (``send``: :meth:`CmsBridge.process`'s).

        Raises
        ------
        CmsError
            Wrong size or non-finite command.
        """
        if not self.take_command(seq):
            return None
        res = self.bridge.process(u, send)
        res.validity_s = np.full(res.applied.shape, self.validity_ns / NS_PER_S)
        return self.commit(stamp_ns, res)

    def take_command(self, seq: int) -> bool:
        """The command for frame ``seq`` came: True if it is to be processed (not old, the frame
        not answered yet); the frame then counts as answered."""
        if not self.commands.take(seq):
            self.bridge.counters.old_commands += 1
            return False
        self._cmd_at = self._frames_seen
        if seq <= self.answered:
            self.bridge.counters.late_commands += 1
            return False
        self.answered = seq
        return True

    def commit(self, stamp_ns: int, res: CmsResult) -> CmsResult:
        """What the EVs apply for a taken command's frame (``res.validity_s`` per channel, s):
        held from now on for frames that come without a command."""
        self._held = res.applied.copy()
        self._until = (stamp_ns + np.rint(res.delay_s * NS_PER_S).astype(np.int64)
                       + np.rint(np.asarray(res.validity_s) * NS_PER_S).astype(np.int64))
        return res

    def on_frame(self, seq: int, stamp_ns: int, again: bool = False) -> CmsResult | None:
        """PMU frame ``seq`` arrived (``again``: the plant sent it again, its answer is missing).

        Answered now, with the held set-points, when the commands have been missing for more
        than ``stale_frames`` frames or when the frame came again without its command.
        """
        if not again:
            self._frames_seen += 1
        if seq <= self.answered:
            return None
        if not again and self._frames_seen - self._cmd_at <= self.bridge.config.stale_frames:
            return None                              # its command should come
        c = self.bridge.counters
        c.stale_answers += 1
        factor = expiry_factor(stamp_ns, self._until, self.ramp_ns)
        if np.any(factor < 1):
            c.expired_answers += 1
        self.answered = seq
        return CmsResult(applied=self._held * factor, delay_s=self._zero, payloads=[],
                         validity_s=(self._until - stamp_ns) / NS_PER_S)


def default_clusters(n_ev: int, clusters: Sequence[int] | int) -> np.ndarray:
    """Clusters per bus from a parameter: one int for all buses, or one per bus."""
    arr = np.atleast_1d(np.asarray(clusters, dtype=float))
    return np.full(n_ev, arr[0]) if arr.size == 1 else arr


__all__ = ["SetpointKeeper", "CmsBridge", "CmsConfig", "CmsError", "ClusterQuantizer", "CmsResult", "CountingSink", "IdentityQuantizer",
           "OcppRequestBuilder", "Quantizer", "build_request", "request_payload", "validate_payload",
           "default_clusters", "EV_BUSES"]
