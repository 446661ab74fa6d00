"""EV fleet model: how much EV load is connected, and where, at each time of day.

The paper's data-driven fleet model (section 4, Fig. 3): every EV charging
station (EVCS) receives EVs as an independent Poisson process whose rate is
constant over each 1-hour window of the day (24 rates), and each EV stays
connected for a time drawn from a truncated Gaussian whose parameters also
depend on the window of its arrival.  Two populations share this model with
their own parameters: public EVCS (peak in the afternoon) and private (home)
EVCS (peak in the evening).  Defaults and their sources: ``fleet/ev_fleet.yaml``
and ``fleet/README.md``.

Conventions
-----------
* Times are hours of local time; a day is ``[0, 24)``; window ``h`` is
  ``[h, h + 1)`` and repeats every day.
* An EVCS holds at most one EV.  An EV arriving at an occupied EVCS is lost
  (it goes elsewhere and is not counted), so each EVCS is an M(t)/G/1/1 loss
  system.
* A connected EV draws the population's ``rate_kw`` for its whole connection
  time: the load is ``connected * rate_kw``.
* Power in MW, rates in kW per EV, arrival rates in EVs per hour per EVCS,
  durations in hours.

Pure numpy/scipy, no ROS.  Everything that draws random numbers takes a
:class:`numpy.random.Generator` (or an ``int`` seed) explicitly.
"""

from __future__ import annotations

import argparse
import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import yaml
from scipy.special import ndtr, ndtri

from .errors import EVShieldError

#: The packaged default parameters (see ``fleet/README.md``).
DEFAULT_FLEET = resources.files("offline_synthesis") / "fleet" / "ev_fleet.yaml"
#: Windows per day (one arrival rate and duration law per window).
N_WINDOWS = 24
#: Simulated warm-up before the reported day starts (from empty stations), hours.
WARMUP_H = 24.0
#: Keys holding one value per 1-hour window.
HOURLY_KEYS = ("arrival_rate_per_h", "duration_mean_h", "duration_std_h",
               "duration_min_h", "duration_max_h")
_POPULATION_KEYS = ("n_stations", "rate_kw", "sample_stations") + HOURLY_KEYS
_POPULATIONS = ("public", "private")


class FleetError(EVShieldError, ValueError):
    """Fleet parameters, profile or query are invalid."""


# --------------------------------------------------------------------------- validation helpers

def _is_real(x) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, (bool, np.bool_))


def _real(key: str, value, *, positive: bool = False) -> float:
    if not _is_real(value) or not math.isfinite(float(value)):
        raise FleetError(f"{key}: expected a finite number, found {value!r}")
    if positive and not float(value) > 0:
        raise FleetError(f"{key}: must be > 0, found {value!r}")
    return float(value)


def _count(key: str, value) -> int:
    if not isinstance(value, numbers.Integral) or isinstance(value, (bool, np.bool_)):
        raise FleetError(f"{key}: expected a positive integer, found {value!r}")
    if value < 1:
        raise FleetError(f"{key}: must be >= 1, found {value!r}")
    return int(value)


def _hourly(key: str, value) -> np.ndarray:
    """One value per window: a scalar (same in every window) or 24 numbers -> (24,) float."""
    if _is_real(value):
        values = [value]
    elif isinstance(value, np.ndarray) and value.ndim == 1 and value.dtype.kind in "iuf":
        values = list(value)
    elif isinstance(value, (list, tuple)):
        values = list(value)
    else:
        raise FleetError(f"{key}: expected a number or a list of {N_WINDOWS} hourly numbers, "
                         f"found {value!r}")
    bad = [v for v in values if not _is_real(v) or not math.isfinite(float(v))]
    if bad:
        raise FleetError(f"{key}: expected finite numbers, found {bad[0]!r}")
    if len(values) == 1 and _is_real(value):
        return np.full(N_WINDOWS, float(values[0]))
    if len(values) != N_WINDOWS:
        raise FleetError(f"{key}: expected {N_WINDOWS} hourly values, found {len(values)}")
    return np.array(values, dtype=float)


def _gauss_mass(a, b):
    """P(a <= Z < b) for standard normal Z, accurate in either tail.  (n,) -> (n,)."""
    a, b = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float))
    upper = a > 0
    return np.where(upper, ndtr(-a) - ndtr(-b), ndtr(b) - ndtr(a))


# --------------------------------------------------------------------------- parameters

@dataclass(frozen=True, eq=False)
class PopulationParams:
    """Parameters of one EVCS population (public or private).

    Parameters
    ----------
    name : str
        Population name, used in messages (``"public"``, ``"private"``).
    n_stations : int
        Number of EVCS in the grid.
    rate_kw : float
        Charging power of a connected EV, kW (> 0).
    arrival_rate_per_h : (24,) array_like or float
        Poisson arrival rate at one EVCS in window ``h``, EVs per hour (>= 0).
    duration_mean_h, duration_std_h : (24,) array_like or float
        Mean and standard deviation (> 0) of the Gaussian, before truncation,
        of the connection time of an EV arriving in window ``h``, hours.
    duration_min_h, duration_max_h : (24,) array_like or float
        Truncation bounds of that Gaussian, hours; ``0 <= min < max <= 24``.
    sample_stations : int, optional
        Simulate this many stations drawn as a random sample of the
        population and scale their counts by ``n_stations / sample_stations``;
        ``None`` (default): simulate every station.

    Notes
    -----
    A scalar for an hourly key means the same value in every window.  The
    realised mean connection time is the mean of the truncated law, not
    ``duration_mean_h``.  With ``duration_max_h <= 24`` the one-day warm-up
    of :func:`simulate_day` covers every connection that can reach midnight.
    """

    name: str
    n_stations: int
    rate_kw: float
    arrival_rate_per_h: np.ndarray
    duration_mean_h: np.ndarray
    duration_std_h: np.ndarray
    duration_min_h: np.ndarray
    duration_max_h: np.ndarray
    sample_stations: int | None = None

    def __post_init__(self):
        p = f"{self.name}."
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731  (frozen dataclass)
        set_("n_stations", _count(p + "n_stations", self.n_stations))
        set_("rate_kw", _real(p + "rate_kw", self.rate_kw, positive=True))
        if self.sample_stations is not None:
            n = _count(p + "sample_stations", self.sample_stations)
            if n > self.n_stations:
                raise FleetError(f"{p}sample_stations: {n} exceeds n_stations ({self.n_stations})")
            set_("sample_stations", n)
        for key in HOURLY_KEYS:
            arr = _hourly(p + key, getattr(self, key))
            arr.setflags(write=False)
            set_(key, arr)

        def check(key, ok, what):
            bad = np.flatnonzero(~ok)
            if bad.size:
                h = int(bad[0])
                raise FleetError(f"{p}{key}: {what} (window {h}: {getattr(self, key)[h]!r})")

        check("arrival_rate_per_h", self.arrival_rate_per_h >= 0, "must be >= 0")
        check("duration_std_h", self.duration_std_h > 0, "must be > 0")
        check("duration_min_h", self.duration_min_h >= 0, "must be >= 0")
        check("duration_max_h", self.duration_max_h > self.duration_min_h,
              "must be > duration_min_h")
        check("duration_max_h", self.duration_max_h <= 24.0,
              "must be <= 24 (the warm-up is one day)")
        a, b = self._bounds_z()
        check("duration_mean_h", _gauss_mass(a, b) > 0,
              "truncation interval [duration_min_h, duration_max_h] has no probability "
              "under this Gaussian")

    def _bounds_z(self):
        """Truncation bounds in standard units, ((24,), (24,))."""
        mu, sd = self.duration_mean_h, self.duration_std_h
        return (self.duration_min_h - mu) / sd, (self.duration_max_h - mu) / sd

    @property
    def n_simulated(self) -> int:
        """Number of stations actually simulated."""
        return self.n_stations if self.sample_stations is None else self.sample_stations

    @property
    def scale(self) -> float:
        """Stations represented by each simulated station, ``n_stations / n_simulated``."""
        return self.n_stations / self.n_simulated

    def mean_duration_h(self) -> np.ndarray:
        """(24,) mean connection time after truncation, hours, per arrival window."""
        a, b = self._bounds_z()
        phi = lambda z: np.exp(-0.5 * z * z) / math.sqrt(2 * math.pi)  # noqa: E731
        return self.duration_mean_h + self.duration_std_h * (phi(a) - phi(b)) / _gauss_mass(a, b)


@dataclass(frozen=True, eq=False)
class FleetParams:
    """The two EVCS populations and where they were read from."""

    public: PopulationParams
    private: PopulationParams
    source: str = "<mapping>"


def parse_fleet_params(data, source: str = "<mapping>") -> FleetParams:
    """Validate a mapping shaped like ``fleet/ev_fleet.yaml`` and build :class:`FleetParams`.

    Parameters
    ----------
    data : mapping
        ``{"public": {...}, "private": {...}}``, each with the keys of
        :class:`PopulationParams` except ``name`` (``sample_stations`` optional).
    source : str
        Where ``data`` came from, prefixed to error messages.

    Raises
    ------
    FleetError
        A key is missing or unknown, or a value is invalid; the message names
        the key (e.g. ``public.duration_std_h``).
    """
    try:
        if not isinstance(data, Mapping):
            raise FleetError(f"expected a mapping with keys {list(_POPULATIONS)}, "
                             f"found {type(data).__name__}")
        _check_keys("", data, _POPULATIONS, _POPULATIONS)
        pops = {}
        for name in _POPULATIONS:
            sub = data[name]
            if not isinstance(sub, Mapping):
                raise FleetError(f"{name}: expected a mapping, found {sub!r}")
            _check_keys(name + ".", sub, _POPULATION_KEYS,
                        tuple(k for k in _POPULATION_KEYS if k != "sample_stations"))
            pops[name] = PopulationParams(name=name, **{k: sub[k] for k in sub})
    except FleetError as exc:
        raise FleetError(f"{source}: {exc}") from None
    return FleetParams(public=pops["public"], private=pops["private"], source=str(source))


def _check_keys(prefix, mapping, allowed, required):
    unknown = sorted(str(k) for k in mapping if k not in allowed)
    if unknown:
        raise FleetError(f"{prefix}{unknown[0]}: unknown key (allowed: {', '.join(allowed)})")
    missing = [k for k in required if k not in mapping]
    if missing:
        raise FleetError(f"{prefix}{missing[0]}: missing key")


def load_fleet_params(path=None) -> FleetParams:
    """Read and validate fleet parameters from YAML.

    Parameters
    ----------
    path : path-like, optional
        YAML file; default :data:`DEFAULT_FLEET` (``fleet/ev_fleet.yaml``
        inside the package).

    Returns
    -------
    FleetParams

    Raises
    ------
    FleetError
        The file cannot be read or parsed, or its contents are invalid.

    Examples
    --------
    >>> params = load_fleet_params()
    >>> params.public.n_stations
    260387
    """
    path = Path(str(DEFAULT_FLEET)) if path is None else Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise FleetError(f"{path}: cannot read fleet parameters: {exc}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise FleetError(f"{path}: not valid YAML: {exc}") from None
    return parse_fleet_params(data, source=str(path))


# --------------------------------------------------------------------------- drawing

def _generator(rng) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, numbers.Integral) and not isinstance(rng, bool):
        return np.random.default_rng(int(rng))
    raise FleetError(f"rng: expected a numpy.random.Generator or an int seed, found {rng!r}")


def _window(t_h):
    """Window index (0..23) of times ``t_h`` (h, any real, periodic)."""
    return np.floor(np.asarray(t_h, float)).astype(np.int64) % N_WINDOWS


def draw_durations(pop: PopulationParams, arrival_h, rng) -> np.ndarray:
    """Draw connection times for EVs arriving at times ``arrival_h``.

    Parameters
    ----------
    pop : PopulationParams
    arrival_h : (n,) array_like
        Arrival times, hours (any real; the window is ``floor(t) mod 24``).
    rng : numpy.random.Generator or int

    Returns
    -------
    (n,) ndarray
        Connection times, hours, each inside its window's
        ``[duration_min_h, duration_max_h]``.

    Notes
    -----
    Inverse-CDF sampling of the truncated Gaussian,
    ``z = Phi^-1(Phi(a) + u (Phi(b) - Phi(a)))``, with the interval reflected
    into the lower tail when ``a > 0`` so that far-tail bounds keep their
    accuracy.
    """
    rng = _generator(rng)
    w = _window(arrival_h)
    mu, sd = pop.duration_mean_h[w], pop.duration_std_h[w]
    lo, hi = pop.duration_min_h[w], pop.duration_max_h[w]
    a, b = (lo - mu) / sd, (hi - mu) / sd
    u = rng.random(w.shape)
    upper = a > 0
    # Z in [a, b); for a > 0 draw -Z in (-b, -a] from the lower tail instead.
    fa = np.where(upper, ndtr(-b), ndtr(a))
    fb = np.where(upper, ndtr(-a), ndtr(b))
    z = ndtri(fa + u * (fb - fa))
    z = np.where(upper, -z, z)
    return np.clip(mu + sd * z, lo, hi)


def _next_arrival(knots_h, cum, t_from, e):
    """First Poisson arrival after ``t_from`` given Exp(1) draws ``e``; inf past the horizon.

    ``cum`` is the cumulative intensity (expected arrivals) at ``knots_h``.
    """
    target = np.interp(t_from, knots_h, cum) + e
    t = np.interp(target, cum, knots_h)
    return np.where(target < cum[-1], t, np.inf)


@dataclass(frozen=True, eq=False)
class Sessions:
    """Accepted connections of one simulated population.

    Attributes
    ----------
    station : (k,) int ndarray
        Simulated station index, ``0 <= station < n_stations``.
    start_h, end_h : (k,) ndarray
        Connection start (arrival) and end, hours; ``end_h`` may exceed the horizon.
    n_stations : int
        Number of simulated stations.
    t0_h, t1_h : float
        Simulated horizon (stations empty at ``t0_h``; arrivals up to ``t1_h``).
    """

    station: np.ndarray
    start_h: np.ndarray
    end_h: np.ndarray
    n_stations: int
    t0_h: float
    t1_h: float


def simulate_sessions(pop: PopulationParams, rng, t0_h: float = -WARMUP_H, t1_h: float = 24.0,
                      n_stations: int | None = None) -> Sessions:
    """Simulate the connections of ``n_stations`` EVCS over ``[t0_h, t1_h)``.

    Parameters
    ----------
    pop : PopulationParams
    rng : numpy.random.Generator or int
    t0_h, t1_h : float
        Horizon, hours; every station is empty at ``t0_h``.
    n_stations : int, optional
        Stations to simulate; default ``pop.n_simulated``.

    Returns
    -------
    Sessions

    Notes
    -----
    Vectorized over stations, one connection per station per pass: a station
    free from time ``s`` receives its next EV at ``Lambda^-1(Lambda(s) + E)``,
    ``E ~ Exp(1)``, where ``Lambda`` is the cumulative arrival intensity
    (piecewise linear, slope ``arrival_rate_per_h`` of each window).  By the
    memorylessness of the Poisson process this is the first arrival after
    ``s``; the arrivals while the station was occupied are the lost ones.
    The EV then stays ``draw_durations`` hours.  Cost: about one pass per
    connection of the busiest station.
    """
    rng = _generator(rng)
    t0_h, t1_h = _real("t0_h", t0_h), _real("t1_h", t1_h)
    if not t1_h > t0_h:
        raise FleetError(f"t1_h ({t1_h}) must exceed t0_h ({t0_h})")
    n = pop.n_simulated if n_stations is None else _count("n_stations", n_stations)
    knots = np.arange(math.floor(t0_h), math.ceil(t1_h) + 1, dtype=float)
    cum = np.concatenate(([0.0], np.cumsum(pop.arrival_rate_per_h[_window(knots[:-1])])))
    cum[-1] = np.interp(t1_h, knots, cum)  # arrivals after t1_h are beyond the horizon
    knots[-1] = t1_h
    st, s0, s1 = [], [], []
    active = np.arange(n)
    free = np.full(n, t0_h)
    while active.size:
        t = _next_arrival(knots, cum, free, rng.exponential(size=active.size))
        ok = t < t1_h
        active, t = active[ok], t[ok]
        end = t + draw_durations(pop, t, rng)
        st.append(active)
        s0.append(t)
        s1.append(end)
        free = end
        keep = end < t1_h
        active, free = active[keep], free[keep]
    cat = lambda xs, dt: np.concatenate(xs) if xs else np.zeros(0, dt)  # noqa: E731
    return Sessions(station=cat(st, np.int64), start_h=cat(s0, float), end_h=cat(s1, float),
                    n_stations=n, t0_h=t0_h, t1_h=t1_h)


def connected_count(sessions: Sessions, t_h) -> np.ndarray:
    """Number of connected EVs at each time: sessions with ``start <= t < end``.

    Parameters
    ----------
    sessions : Sessions
    t_h : (T,) array_like
        Sorted times, hours.

    Returns
    -------
    (T,) ndarray of float
        Connected EVs among the simulated stations (not scaled).
    """
    t_h = np.asarray(t_h, float)
    if t_h.ndim != 1 or np.any(np.diff(t_h) < 0):
        raise FleetError("t_h: expected a sorted 1-D array of times")
    i0 = np.searchsorted(t_h, sessions.start_h, side="left")
    i1 = np.searchsorted(t_h, sessions.end_h, side="left")
    diff = np.bincount(i0, minlength=t_h.size + 1) - np.bincount(i1, minlength=t_h.size + 1)
    return np.cumsum(diff[:t_h.size]).astype(float)


def expected_occupancy(pop: PopulationParams, step_min: float = 1.0) -> np.ndarray:
    """Expected fraction of occupied stations over the day, without sampling.

    The deterministic (mean-field) counterpart of :func:`simulate_day` for one
    population, on the same grid and from the same one-day warm-up.

    Parameters
    ----------
    pop : PopulationParams
    step_min : float
        Grid step, minutes (must divide a day).

    Returns
    -------
    (T,) ndarray
        Expected occupancy ``p(t)`` (0..1) at ``t_h = arange(T) * step``.

    Notes
    -----
    Arrivals are Poisson, hence independent of a station's past, so an EV
    arriving at ``s`` finds it free with probability ``1 - p(s)`` and

    ``p(t) = int_{-inf}^t lambda(s) (1 - p(s)) S_s(t - s) ds``

    with ``S_s`` the survival function of the connection time of an EV
    arriving at ``s``.  Solved by forward stepping on the grid (midpoint
    rule per step), from ``p = 0`` at ``-WARMUP_H``.
    """
    dt = _step_h(step_min)
    n_day = int(round(24.0 / dt))
    n_warm = int(round(WARMUP_H / dt))
    t_all = (np.arange(n_warm + n_day) - n_warm) * dt
    w_all = _window(t_all + 0.5 * dt)
    lam = pop.arrival_rate_per_h[w_all] * dt                 # expected arrivals per step
    n_lag = int(math.ceil(pop.duration_max_h.max() / dt)) + 1
    tau = (np.arange(n_lag) + 0.5) * dt
    mu, sd = pop.duration_mean_h[:, None], pop.duration_std_h[:, None]
    a, b = pop._bounds_z()
    z = np.clip((tau[None, :] - mu) / sd, a[:, None], b[:, None])
    surv = _gauss_mass(z, np.broadcast_to(b[:, None], z.shape)) / _gauss_mass(a, b)[:, None]
    surv[tau[None, :] < pop.duration_min_h[:, None]] = 1.0   # (24, n_lag)
    p = np.zeros(t_all.size)
    acc = np.zeros(t_all.size)                               # accepted arrivals per step
    lags = np.arange(n_lag)
    for k in range(t_all.size):
        if k:
            m = lags[:min(k, n_lag)]
            j = k - 1 - m
            p[k] = acc[j] @ surv[w_all[j], m]
        acc[k] = lam[k] * (1.0 - p[k])
    return p[n_warm:]


# --------------------------------------------------------------------------- day profile

def _step_h(step_min) -> float:
    step_min = _real("step_min", step_min, positive=True)
    per_day = 1440.0 / step_min
    if step_min > 60.0 or abs(per_day - round(per_day)) > 1e-9 * per_day:
        raise FleetError(f"step_min: must divide a day (1440 min) and be <= 60, found {step_min}")
    return step_min / 60.0


@dataclass(frozen=True, eq=False)
class FleetProfile:
    """EV load and connected EVs over one day, on a uniform grid.

    Attributes
    ----------
    t_h : (T,) ndarray
        Time of day, hours: ``arange(T) * step``, starting at 0, below 24.
    public_mw, private_mw : (T,) ndarray
        EV charging load at public and private EVCS, MW.
    public_connected, private_connected : (T,) ndarray
        Connected EVs (float: counts of a sample are scaled to the population).
    """

    t_h: np.ndarray
    public_mw: np.ndarray
    private_mw: np.ndarray
    public_connected: np.ndarray
    private_connected: np.ndarray

    def __post_init__(self):
        arrays = {}
        for name in ("t_h", "public_mw", "private_mw", "public_connected", "private_connected"):
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.ndim != 1 or arr.size == 0 or not np.all(np.isfinite(arr)):
                raise FleetError(f"profile.{name}: expected a non-empty finite 1-D array")
            arrays[name] = arr
        sizes = {k: v.size for k, v in arrays.items()}
        if len(set(sizes.values())) != 1:
            raise FleetError(f"profile: arrays differ in length: {sizes}")
        t = arrays["t_h"]
        if t[0] != 0 or np.any(np.diff(t) <= 0) or t[-1] >= 24:
            raise FleetError("profile.t_h: expected increasing times from 0 h, below 24 h")
        for k, v in arrays.items():
            object.__setattr__(self, k, v)

    @property
    def total_mw(self) -> np.ndarray:
        """(T,) public + private EV load, MW."""
        return self.public_mw + self.private_mw

    @property
    def total_connected(self) -> np.ndarray:
        """(T,) public + private connected EVs."""
        return self.public_connected + self.private_connected


def simulate_day(params: FleetParams, rng, step_min: float = 1.0) -> FleetProfile:
    """Simulate one day of the EV fleet, after a one-day warm-up.

    Parameters
    ----------
    params : FleetParams
    rng : numpy.random.Generator or int
        Source of randomness; the public and private populations get
        independent child streams (``rng.spawn(2)``).
    step_min : float
        Sampling step of the profile, minutes (must divide a day, <= 60).

    Returns
    -------
    FleetProfile
        With ``T = 1440 / step_min`` samples at ``t_h = arange(T) * step``.

    Notes
    -----
    Each population is simulated by :func:`simulate_sessions` over
    ``[-24 h, 24 h)`` from empty stations, so that midnight is in steady
    (periodic) state, and sampled at ``t_h``.  A population with
    ``sample_stations`` set is represented by that many stations whose
    counts are multiplied by ``n_stations / sample_stations``: the expected
    load is unchanged and its relative noise grows as
    ``1 / sqrt(connected EVs in the sample)``.  The default private sample
    of 250,000 of the 2.32 million stations gives about 1 % at 3:30 am and
    2 % at the private minimum (10 am), for a day in 0.5-0.9 s instead of
    1.5-2.4 s on two cores.

    Examples
    --------
    >>> prof = simulate_day(load_fleet_params(), np.random.default_rng(0))
    >>> prof.t_h.shape
    (1440,)
    """
    dt = _step_h(step_min)
    gen = _generator(rng)
    t_h = np.arange(int(round(24.0 / dt))) * dt
    out = {}
    for pop, child in zip((params.public, params.private), gen.spawn(2)):
        sessions = simulate_sessions(pop, child, -WARMUP_H, 24.0)
        connected = connected_count(sessions, t_h) * pop.scale
        out[pop.name + "_connected"] = connected
        out[pop.name + "_mw"] = connected * pop.rate_kw / 1000.0
    return FleetProfile(t_h=t_h, **out)


# --------------------------------------------------------------------------- queries

def _hour(hour) -> float:
    if not _is_real(hour) or not math.isfinite(float(hour)) or not 0 <= float(hour) < 24:
        raise FleetError(f"hour: expected a time of day in [0, 24), found {hour!r}")
    return float(hour)


def _at(profile: FleetProfile, series: np.ndarray, hour) -> float:
    """Periodic linear interpolation of ``series`` at ``hour``."""
    return float(np.interp(_hour(hour), profile.t_h, series, period=24.0))


def connected_evs(profile: FleetProfile, hour, include_private: bool = False) -> float:
    """Connected EVs at time of day ``hour`` (h, ``0 <= hour < 24``).

    Public only by default; ``include_private=True`` adds the home EVCS.
    Linear interpolation between samples, wrapping from the last sample to
    midnight.
    """
    series = profile.total_connected if include_private else profile.public_connected
    return _at(profile, series, hour)


def fleet_mw(profile: FleetProfile, hour, include_private: bool = False) -> float:
    """EV load at time of day ``hour``, MW (public only unless ``include_private``)."""
    series = profile.total_mw if include_private else profile.public_mw
    return _at(profile, series, hour)


def available_capacity_mw(profile: FleetProfile, hour, bus_loads_mw,
                          include_private: bool = False) -> np.ndarray:
    """EV load the defender can move at each bus at time of day ``hour``.

    Parameters
    ----------
    profile : FleetProfile
    hour : float
        Time of day, hours, ``0 <= hour < 24``.
    bus_loads_mw : (n_bus,) array_like
        Load at each EV bus, MW (>= 0, not all zero); the EVs are spread in
        proportion to it.
    include_private : bool
        Count the private (home) EVCS too.  Default ``False``: only the
        public EVCS, which the charging-management system already controls
        (paper, section 4.8); private EVCS need an opt-in programme such as
        Hilo (section 3.7).

    Returns
    -------
    (n_bus,) ndarray
        EV load per bus, MW; sums to :func:`fleet_mw` at ``hour``.

    Examples
    --------
    >>> prof = FleetProfile(t_h=[0, 12], public_mw=[100, 300], private_mw=[0, 0],
    ...                     public_connected=[1, 3], private_connected=[0, 0])
    >>> available_capacity_mw(prof, 6.0, [1.0, 3.0])
    array([ 50., 150.])
    """
    loads = np.asarray(bus_loads_mw, dtype=float) if not isinstance(bus_loads_mw, str) else None
    if loads is None or loads.ndim != 1 or loads.size == 0:
        raise FleetError(f"bus_loads_mw: expected a non-empty 1-D array of loads, "
                         f"found {bus_loads_mw!r}")
    if not np.all(np.isfinite(loads)) or np.any(loads < 0):
        raise FleetError(f"bus_loads_mw: loads must be finite and >= 0, found {loads}")
    total = loads.sum()
    if not total > 0:
        raise FleetError("bus_loads_mw: loads sum to zero; no bus to place EVs at")
    return fleet_mw(profile, hour, include_private) * (loads / total)


# --------------------------------------------------------------------------- command line

def describe(profile: FleetProfile) -> str:
    """Averages, minimum and peak of a profile, as text."""
    lines = []
    for label, mw in (("public", profile.public_mw), ("private", profile.private_mw),
                      ("total", profile.total_mw)):
        i_min, i_max = int(np.argmin(mw)), int(np.argmax(mw))
        lines.append(f"{label:8s} mean {mw.mean():7.0f} MW   min {mw[i_min]:7.0f} MW at "
                     f"{_clock(profile.t_h[i_min])}   peak {mw[i_max]:7.0f} MW at "
                     f"{_clock(profile.t_h[i_max])}")
    lines.append(f"connected EVs (mean): public {profile.public_connected.mean():,.0f}, "
                 f"private {profile.private_connected.mean():,.0f}")
    return "\n".join(lines)


def _clock(t_h: float) -> str:
    minutes = int(round(t_h * 60)) % 1440
    return f"{minutes // 60:02d}:{minutes % 60:02d}"


def main(argv=None) -> int:
    """``python -m offline_synthesis.fleet [--seed N] [--params YAML] [--step-min M]``."""
    ap = argparse.ArgumentParser(prog="python -m offline_synthesis.fleet",
                                 description="Simulate one day of the EV fleet and summarize it.")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--params", default=None, help="fleet YAML (default: packaged ev_fleet.yaml)")
    ap.add_argument("--step-min", type=float, default=1.0)
    args = ap.parse_args(argv)
    try:
        params = load_fleet_params(args.params)
        print(describe(simulate_day(params, args.seed, args.step_min)))
    except FleetError as exc:
        ap.exit(2, f"error: {exc}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
