"""Normal frequency fluctuations under random consumer load (paper section 4.9, Figs. 22-23).

The paper sets the EV controller's engagement threshold from the benign
frequency fluctuations of the grid: random Gaussian "load blocks" at all load
buses, 21 days simulated, the largest generator frequency deviation of every
1-minute window collected (Fig. 23), maximum 0.022 Hz, threshold 0.03 Hz.
This module reproduces that study on the project's full-order linear model
(:class:`~offline_synthesis.linear.LinearModel`, ``case/ieee39_linear.npz``)
with the EV controller disengaged (open loop, which is the situation the
threshold is meant for).

Load model
----------
At each load bus ``i`` the load deviates from its nominal value ``P_i`` by a
piecewise-constant amount, redrawn every ``block_s`` seconds, independent
across buses and blocks:

    dP_i(t) = sigma_frac * P_i * e_{i,k},   k = floor(t / block_s),   e ~ N(0, 1) i.i.d.

Q is not perturbed (the paper speaks of load, i.e. active power; in this
model 1 Mvar moves the steady-state frequency by ~2e-6 Hz against ~2.8e-4 Hz
for 1 MW).  The load deviation enters through the model's EV ``P`` channels
(``B[:, input_names == "P_EV<bus>_MW"]``): an EV at a bus is a constant-power
``PQ`` load there (``grid.GridCase``, ``set_ev``: "positive = more charging
load"), so a load change of +1 MW at a bus is exactly an EV input of +1 MW
(checked: the ``P_EV<b>`` columns of ``B`` equal the ``P_ATK<b>`` columns of
``Bd``, and the steady-state gain ``-C A^-1 B`` of every ``P`` channel is
negative, about -2.8e-4 Hz/MW: more load, lower frequency).

``P_i`` comes from :data:`offline_synthesis.grid.LOAD_MW` (MATPOWER ``case39``, the values
the case file uses, ``case/README.md``); another table can be passed as
``load_mw``.

Defaults and why (assumptions, not fitted to the paper's 0.022 Hz):

* ``block_s = 1 s``: the paper gives no block length.  1 s is a whole
  number of PMU frames, short against the governor response (slowest mode
  -0.13 1/s) and of the order of the electromechanical swing periods
  (0.5-3 s), so each redraw excites the swings as a step would.  The result
  depends little on it (measured, 1 day, seed 1: median per-minute maximum
  14.7 / 14.3 / 15.7 / 13.7 mHz and 99.99th percentile 23.7 / 23.7 / 27.7 /
  27.9 mHz for blocks of 0.5 / 1 / 2 / 5 s): the load level itself has
  variance ``sigma^2`` whatever the block length, and both the quasi-static
  droop response (~2.8e-4 Hz/MW) and the swing after each step contribute.
* ``sigma_frac = 0.01`` (1 % of each bus's load, standard deviation, per
  block): an assumption, the paper gives no magnitude.  It is the top of the
  0.5-1 % range considered for this study, the cautious end for a threshold
  (a higher benign level means fewer false engagements).  Buses
  are independent, so the system total varies with standard deviation
  ``sigma_frac * sqrt(sum P_i^2)`` = 17.6 MW (0.29 % of the 6,150 MW total).
  The model is linear and the draws are scaled standard normals, so every
  result scales exactly with ``sigma_frac``: one run gives all.
* ``output_dt_s = 0.01 s``: the PMU rate (100 frames/s), so the per-minute
  maxima are what the defender's measurements would see.  No coarser rate is
  needed for speed (21 days take well under a minute, see Notes).
* ``warmup_s = 60 s`` simulated and discarded, so the record starts near the
  stationary regime rather than at the operating point.
* Random numbers: Mersenne Twister as in the paper
  (``np.random.Generator(np.random.MT19937(seed))``; numpy seeds it through
  ``SeedSequence``, so the stream is not MATLAB's ``rng(seed, 'twister')``);
  ``bit_generator="PCG64"`` selects numpy's default instead.  ``seed=None``
  draws a fresh seed from the OS ("we shuffle the random generator's seed
  before each simulation"); the seed used is recorded in the result.

Notes
-----
Both simulators below are exact for the same discrete-time model: inputs
piecewise constant over blocks, outputs sampled every ``dt = output_dt_s``
at ``t = k block_s + j dt``.  With ``Phi_j, Gamma_j`` the zero-order-hold
maps over ``j dt`` (``linear.c2d_zoh``; ``Phi_0 = I``, ``Gamma_0 = 0``) and
``Phi, Gamma`` those over one block,

    x_{k+1} = Phi x_k + Gamma w_k,
    y(k block_s + j dt) = C Phi_j x_k + (C Gamma_j + D) w_k,   j = 0 .. J-1.

:func:`simulate_minute_maxima` evaluates this in chunks of whole minutes:
minute-start states by the lifted recursion
``x_{m+1} = Phi^L x_m + sum_i Phi^(L-1-i) Gamma w_{m,i}`` (``L`` blocks per
minute, one vector step per minute), the ``L`` block states of all minutes of
the chunk together (one matrix product per block index), then all outputs of
the chunk by one product with the stacked ``[C Phi_j, C Gamma_j + D]``.  The
Python loop runs ``n_minutes + L`` times per chunk instead of once per
sample, and the state is carried across chunks.  A modal decomposition is
not used: the model's eigenvector matrix has condition number ~3e17
(repeated eigenvalues with numerically parallel eigenvectors, e.g. at
-50 1/s: a defective matrix).

:func:`brute_force_minute_maxima` is the reference: the full state stepped
sample by sample with the ZOH maps over ``dt``.  From the same seed both
draw the same numbers in the same order (block by block, buses in the
model's channel order, warm-up first) and agree to rounding
(``test_fluctuations.py``).

Measured on the 2-core development machine, one BLAS thread
(:func:`blas_threads`): 21 days at 100 Hz in 26 s (about 1.2 s per day plus
1.4 s of set-up, mostly the 100 ``expm`` of the within-block maps); the
brute-force reference runs about 5 us per sample (1 hour: 1.7 s).  10 Hz
output would be 4x faster but misses up to 5 % of a minute's maximum
(1 day: ratio to 100 Hz min 0.951, median 0.9986); 100 Hz misses at most
0.55 % against 1 kHz (6 hours: ratio min 1, max 1.0055).  Commands:
``python -m offline_synthesis.fluctuations --days 21 --seed 1``, add
``--compare-output-dt 0.1`` (or ``0.001``) or ``--brute-force``.

Examples
--------
>>> from importlib import resources
>>> from offline_synthesis.linear import LinearModel
>>> model = LinearModel.load(resources.files("offline_synthesis") / "case" / "ieee39_linear.npz")
>>> res = simulate_minute_maxima(model, FluctuationParams(days=1 / 24, seed=1))
>>> res.max_abs_dev_hz.shape
(60,)
>>> threshold_hz(res) >= res.percentile(99.99)
True
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import re
import sys
import time
from typing import Callable

import numpy as np

from .errors import EVShieldError
from .grid import LOAD_MW as NE39_LOAD_MW
from .linear import LinearModel, c2d_zoh

#: Length of the window of each maximum, s (paper: "each 1-minute window").
MINUTE_S = 60.0
#: Seconds per day.
DAY_S = 86400.0
#: Bit generators accepted by :class:`FluctuationParams`.
BIT_GENERATORS = ("MT19937", "PCG64")
#: Model input names that are active-power load channels; group 1 is the bus.
P_CHANNEL = re.compile(r"^P_EV(\d+)_MW$")
#: Upper bound on the output buffer of one chunk, bytes (auto chunk size).
CHUNK_BYTES = 64 * 2**20


class FluctuationError(EVShieldError, ValueError):
    """Invalid parameters or inputs of the fluctuation study."""


def _whole(name: str, num: float, den: float, what: str) -> int:
    """``num / den`` as an int, or :class:`FluctuationError` if it is not whole."""
    ratio = num / den
    k = round(ratio)
    if k < 1 or abs(ratio - k) > 1e-9 * max(1.0, abs(ratio)):
        raise FluctuationError(f"{name}: must be a whole multiple of {what} "
                               f"({den:g}), got {num:g}")
    return int(k)


@dataclasses.dataclass(frozen=True)
class FluctuationParams:
    """Random load-block model and simulation settings (defaults: module docstring).

    Attributes
    ----------
    days : float
        Simulated time after the warm-up, days (> 0, a whole number of minutes).
        Paper: 21.
    block_s : float
        Load-block length, s (> 0, divides 60 s).
    sigma_frac : float
        Standard deviation of each bus's load deviation per block, as a
        fraction of its nominal load (>= 0).
    output_dt_s : float
        Output sample period, s (> 0, divides ``block_s``).  0.01 = PMU rate.
    warmup_s : float
        Simulated before the record starts and discarded, s (>= 0, a whole
        number of blocks).
    seed : int or None
        Seed of the bit generator (>= 0); ``None`` draws one from the OS.
    bit_generator : {"MT19937", "PCG64"}
        Mersenne Twister (as in the paper) or numpy's default.
    """

    days: float = 21.0
    block_s: float = 1.0
    sigma_frac: float = 0.01
    output_dt_s: float = 0.01
    warmup_s: float = 60.0
    seed: int | None = None
    bit_generator: str = "MT19937"

    def __post_init__(self):
        for name in ("days", "block_s", "sigma_frac", "output_dt_s", "warmup_s"):
            value = getattr(self, name)
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise FluctuationError(f"{name}: expected a number, got {value!r}") from None
            if not math.isfinite(value):
                raise FluctuationError(f"{name}: expected a finite number, got {value}")
            object.__setattr__(self, name, value)
        for name in ("days", "block_s", "output_dt_s"):
            if not getattr(self, name) > 0:
                raise FluctuationError(f"{name}: must be > 0, got {getattr(self, name):g}")
        for name in ("sigma_frac", "warmup_s"):
            if getattr(self, name) < 0:
                raise FluctuationError(f"{name}: must be >= 0, got {getattr(self, name):g}")
        minutes = self.days * DAY_S / MINUTE_S
        if abs(minutes - round(minutes)) > 1e-9 * max(1.0, minutes) or round(minutes) < 1:
            raise FluctuationError(f"days: must be a whole number of minutes, got {self.days:g} "
                                   f"days = {minutes:g} min")
        _whole("60 s (one minute)", MINUTE_S, self.block_s, "block_s")
        _whole("block_s", self.block_s, self.output_dt_s, "output_dt_s")
        if self.warmup_s > 0:
            _whole("warmup_s", self.warmup_s, self.block_s, "block_s")
        if self.seed is not None:
            if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) \
                    or self.seed < 0:
                raise FluctuationError(f"seed: expected a non-negative int or None, "
                                       f"got {self.seed!r}")
            object.__setattr__(self, "seed", int(self.seed))
        if self.bit_generator not in BIT_GENERATORS:
            raise FluctuationError(f"bit_generator: expected one of {BIT_GENERATORS}, "
                                   f"got {self.bit_generator!r}")

    @property
    def n_minutes(self) -> int:
        """Number of 1-minute windows in the record."""
        return int(round(self.days * DAY_S / MINUTE_S))

    @property
    def blocks_per_minute(self) -> int:
        return _whole("60 s (one minute)", MINUTE_S, self.block_s, "block_s")

    @property
    def samples_per_block(self) -> int:
        return _whole("block_s", self.block_s, self.output_dt_s, "output_dt_s")

    @property
    def warmup_blocks(self) -> int:
        return 0 if self.warmup_s == 0 else _whole("warmup_s", self.warmup_s,
                                                   self.block_s, "block_s")

    def replace(self, **changes) -> "FluctuationParams":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


@dataclasses.dataclass(frozen=True)
class MinuteMaxima:
    """Per-minute maxima of the generator frequency deviations.

    Attributes
    ----------
    per_generator_hz : (n_minutes, p) ndarray
        ``max |df_g|`` over the samples of each minute, Hz, per generator.
    max_abs_dev_hz : (n_minutes,) ndarray
        ``max_g max |df_g|`` per minute, Hz (the paper's Fig. 23 data).
    output_names : tuple of str
        Generator output names, ``p`` of them.
    buses : tuple of int
        The perturbed load buses, in channel order.
    load_mw : (n_buses,) ndarray
        Their nominal loads, MW.
    params : FluctuationParams
        The settings used (``params.seed`` may be None: see ``seed``).
    seed : int
        The seed actually used; ``params.replace(seed=seed)`` reproduces the run.
    method : str
        ``"block"`` (:func:`simulate_minute_maxima`) or ``"brute-force"``.
    wall_s : float
        Wall-clock time of the simulation, s.
    """

    per_generator_hz: np.ndarray
    output_names: tuple[str, ...]
    buses: tuple[int, ...]
    load_mw: np.ndarray
    params: FluctuationParams
    seed: int
    method: str
    wall_s: float
    max_abs_dev_hz: np.ndarray = dataclasses.field(init=False)

    def __post_init__(self):
        object.__setattr__(self, "max_abs_dev_hz", self.per_generator_hz.max(axis=1))

    @property
    def n_minutes(self) -> int:
        return self.per_generator_hz.shape[0]

    def percentile(self, q: float) -> float:
        """``q``-th percentile (0-100) of :attr:`max_abs_dev_hz`, Hz (linear interpolation)."""
        return _percentile(self.max_abs_dev_hz, q)

    def histogram(self, bins=50, range=None) -> tuple[np.ndarray, np.ndarray]:
        """Fraction of minutes per bin of :attr:`max_abs_dev_hz` (the paper's Fig. 23).

        Returns
        -------
        probability : (n_bins,) ndarray
            Fraction of the minutes in each bin (sums to 1 over the range).
        edges_hz : (n_bins + 1,) ndarray
            Bin edges, Hz.
        """
        counts, edges = np.histogram(self.max_abs_dev_hz, bins=bins, range=range)
        return counts / self.n_minutes, edges

    def summary(self) -> str:
        """One-paragraph text summary."""
        q = self.max_abs_dev_hz
        return (f"{self.method}: {self.n_minutes} minutes, seed {self.seed}, "
                f"sigma_frac {self.params.sigma_frac:g}, block {self.params.block_s:g} s, "
                f"output dt {self.params.output_dt_s:g} s, wall {self.wall_s:.1f} s\n"
                f"per-minute max |df|: median {np.median(q) * 1e3:.3f} mHz, "
                f"p99 {self.percentile(99) * 1e3:.3f} mHz, "
                f"p99.99 {self.percentile(99.99) * 1e3:.3f} mHz, "
                f"max {q.max() * 1e3:.3f} mHz (worst generator "
                f"{self.output_names[int(np.argmax(self.per_generator_hz.max(axis=0)))]})")


def _percentile(values: np.ndarray, q: float) -> float:
    if not 0 <= q <= 100:
        raise FluctuationError(f"q: expected a percentile in [0, 100], got {q}")
    if values.size == 0:
        raise FluctuationError("no minutes to take a percentile of")
    return float(np.percentile(values, q))


def threshold_hz(maxima, q: float = 99.99, margin: float = 1.25,
                 resolution_hz: float = 0.005) -> float:
    """Recommended engagement threshold from benign per-minute maxima.

    Parameters
    ----------
    maxima : MinuteMaxima or (n_minutes,) array_like
        Per-minute maxima of ``|df|``, Hz.
    q : float
        Percentile (0-100) taken as the benign level.  99.99 of 30,240
        minutes (21 days) is about the 4th largest; 100 is the maximum, what
        the paper quotes.
    margin : float
        Safety factor (>= 1) on the benign level.
    resolution_hz : float
        The threshold is rounded up to a multiple of this, Hz (> 0).

    Returns
    -------
    float
        ``ceil(margin * P_q / resolution_hz) * resolution_hz``, Hz.

    Notes
    -----
    The defaults reproduce the paper's choice from its own figure: benign
    maximum 0.022 Hz -> 1.25 * 0.022 = 0.0275 -> 0.03 Hz.
    """
    if not margin >= 1:
        raise FluctuationError(f"margin: expected >= 1, got {margin}")
    if not resolution_hz > 0:
        raise FluctuationError(f"resolution_hz: expected > 0, got {resolution_hz}")
    values = maxima.max_abs_dev_hz if isinstance(maxima, MinuteMaxima) \
        else np.asarray(maxima, dtype=float).ravel()
    if not np.all(np.isfinite(values)) or np.any(values < 0):
        raise FluctuationError("maxima: expected finite non-negative values, Hz")
    level = margin * _percentile(values, q)
    steps = math.ceil(level / resolution_hz - 1e-9)
    return round(max(steps, 1) * resolution_hz, 12)


def load_channels(model: LinearModel, load_mw=None) -> tuple[np.ndarray, tuple[int, ...],
                                                             np.ndarray]:
    """The model's active-power load channels and their nominal loads.

    Parameters
    ----------
    model : LinearModel
        Its inputs named ``P_EV<bus>_MW`` are the load channels.
    load_mw : None, dict {bus: MW} or (n_buses,) array_like
        Nominal loads; ``None`` looks the buses up in :data:`NE39_LOAD_MW`,
        an array gives them in channel order.

    Returns
    -------
    columns : (n_buses,) int ndarray
        Column indices of the channels in ``model.B``.
    buses : tuple of int
        Their buses.
    load_mw : (n_buses,) ndarray
        Their nominal loads, MW (finite, >= 0).
    """
    if not isinstance(model, LinearModel):
        raise FluctuationError(f"model: expected a LinearModel, got {type(model).__name__}")
    found = [(k, int(m.group(1))) for k, name in enumerate(model.input_names)
             if (m := P_CHANNEL.match(name))]
    if not found:
        raise FluctuationError("model: no active-power load channels (inputs named "
                               "'P_EV<bus>_MW')")
    columns = np.array([k for k, _ in found], dtype=int)
    buses = tuple(b for _, b in found)
    if load_mw is None:
        load_mw = NE39_LOAD_MW
    if isinstance(load_mw, dict):
        missing = [b for b in buses if b not in load_mw]
        if missing:
            raise FluctuationError(f"load_mw: no load given for buses {missing}")
        load = np.array([load_mw[b] for b in buses], dtype=float)
    else:
        load = np.array(load_mw, dtype=float, ndmin=1)
        if load.shape != (len(buses),):
            raise FluctuationError(f"load_mw: expected shape ({len(buses)},) (one per load "
                                   f"channel), found {load.shape}")
    if not np.all(np.isfinite(load)) or np.any(load < 0):
        raise FluctuationError("load_mw: expected finite non-negative loads, MW")
    return columns, buses, load


def _generator(params: FluctuationParams) -> tuple[np.random.Generator, int]:
    seed = params.seed if params.seed is not None else int(np.random.SeedSequence().entropy)
    bitgen = {"MT19937": np.random.MT19937, "PCG64": np.random.PCG64}[params.bit_generator]
    return np.random.Generator(bitgen(seed)), seed


def _draw(rng: np.random.Generator, n_blocks: int, sigma_mw: np.ndarray) -> np.ndarray:
    """Next ``n_blocks`` load blocks, (n_blocks, n_buses) MW; block-major, so any
    split of the same total gives the same numbers."""
    return rng.standard_normal((n_blocks, sigma_mw.size)) * sigma_mw


def load_blocks(model: LinearModel, params: FluctuationParams, n_blocks: int, *,
                load_mw=None) -> np.ndarray:
    """The first ``n_blocks`` load deviations both simulators use (warm-up first).

    Returns
    -------
    (n_blocks, n_buses) ndarray
        Load deviation per block and bus, MW, buses in channel order.
    """
    _, _, load = load_channels(model, load_mw)
    if params.seed is None:
        raise FluctuationError("load_blocks: params.seed must be set to reproduce draws")
    rng, _ = _generator(params)
    return _draw(rng, int(n_blocks), params.sigma_frac * load)


Progress = Callable[[int, int], None]


@contextlib.contextmanager
def blas_threads(n: int | None):
    """Limit the BLAS libraries of this process to ``n`` threads inside the block.

    The simulators make many small matrix products; with OpenBLAS's threads
    competing with other processes for the cores they ran 10-15x slower than
    on one thread (1-day run: 22-29 s against 1.7 s on the 2-core machine),
    and even uncontended one thread was as fast.  ``threadpoolctl`` sets the
    count and restores it on exit; a no-op if ``n`` is None.  The setting is
    process-wide while it lasts.
    """
    if n is None:
        yield
        return
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=int(n), user_api="blas"):
        yield


def _prepare(model, params, load_mw):
    if not isinstance(params, FluctuationParams):
        raise FluctuationError(f"params: expected FluctuationParams, got "
                               f"{type(params).__name__}")
    columns, buses, load = load_channels(model, load_mw)
    Bp = model.B[:, columns]
    Dp = model.D[:, columns]
    return columns, buses, load, Bp, Dp


def simulate_minute_maxima(model: LinearModel, params: FluctuationParams | None = None, *,
                           load_mw=None, chunk_minutes: int | None = None,
                           progress: Progress | None = None,
                           threads: int | None = 1) -> MinuteMaxima:
    """Per-minute maxima of ``|df|`` under random load blocks, block recursion (exact).

    Parameters
    ----------
    model : LinearModel
        Grid model; ``A`` (n, n) 1/s, load channels ``P_EV<bus>_MW`` of ``B``
        (n, n_buses) per MW, ``C`` (p, n) Hz per state unit.
    params : FluctuationParams, optional
        Load model and settings; default ``FluctuationParams()`` (21 days).
    load_mw : None, dict or (n_buses,) array_like
        Nominal loads, see :func:`load_channels`.
    chunk_minutes : int, optional
        Minutes per chunk (memory ~ ``chunk_minutes * 60 / output_dt_s * p * 8``
        bytes); default: as many as fit in 64 MiB, at most 60.
    progress : callable(minutes_done, minutes_total), optional
        Called after each chunk.
    threads : int or None
        BLAS threads during the run (:func:`blas_threads`); None: leave as is.

    Returns
    -------
    MinuteMaxima

    Notes
    -----
    See the module Notes: ``x_{k+1} = Phi x_k + Gamma w_k`` per block, outputs
    ``C Phi_j x_k + (C Gamma_j + D) w_k`` at the ``J`` samples of the block.
    """
    params = FluctuationParams() if params is None else params
    _, buses, load, Bp, Dp = _prepare(model, params, load_mw)
    if chunk_minutes is not None and (isinstance(chunk_minutes, bool) or not isinstance(
            chunk_minutes, (int, np.integer)) or chunk_minutes < 1):
        raise FluctuationError(f"chunk_minutes: expected a positive int, got {chunk_minutes!r}")
    t0 = time.perf_counter()
    with blas_threads(threads):
        per_gen, seed = _block_recursion(model, params, load, Bp, Dp, chunk_minutes, progress)
    return MinuteMaxima(per_generator_hz=per_gen, output_names=model.output_names,
                        buses=buses, load_mw=load, params=params, seed=seed, method="block",
                        wall_s=time.perf_counter() - t0)


def _block_recursion(model, params, load, Bp, Dp, chunk_minutes, progress):
    A, C = model.A, model.C
    n, r, p = A.shape[0], Bp.shape[1], C.shape[0]
    L, J, n_min = params.blocks_per_minute, params.samples_per_block, params.n_minutes
    if chunk_minutes is None:
        chunk_minutes = int(max(1, min(60, CHUNK_BYTES // (8 * L * J * (p + 1)))))

    Phi, Gam = c2d_zoh(A, Bp, params.block_s)
    PhiT, GamT = Phi.T.copy(), Gam.T.copy()
    # outputs within a block: Y[k, j*p + g] = [x_k, w_k] @ M[:, j*p + g]
    M = np.empty((n + r, J, p))
    M[:n, 0, :], M[n:, 0, :] = C.T, Dp.T
    for j in range(1, J):
        Pj, Gj = c2d_zoh(A, Bp, j * params.output_dt_s)
        M[:n, j, :] = (C @ Pj).T
        M[n:, j, :] = (C @ Gj + Dp).T
    M = M.reshape(n + r, J * p)
    # one minute lifted: x_{m+1} = x_m @ PhiL^T + w_m.ravel() @ H
    H = np.empty((L, r, n))
    PG = Gam.copy()  # Phi^i Gamma
    for i in range(L - 1, -1, -1):
        H[i] = PG.T
        PG = Phi @ PG
    H = H.reshape(L * r, n)
    PhiLT = np.linalg.matrix_power(Phi, L).T.copy()

    rng, seed = _generator(params)
    sigma = params.sigma_frac * load
    x = np.zeros(n)
    for w in _draw(rng, params.warmup_blocks, sigma):
        x = x @ PhiT + w @ GamT

    per_gen = np.empty((n_min, p))
    done = 0
    while done < n_min:
        cm = min(chunk_minutes, n_min - done)
        W = _draw(rng, cm * L, sigma)                       # (cm L, r) MW
        GW = (W @ GamT).reshape(cm, L, n).transpose(1, 0, 2)  # (L, cm, n)
        F = W.reshape(cm, L * r) @ H                        # (cm, n)
        X = np.empty((L, cm, n))                            # X[i, m] = state of block i of minute m
        for m in range(cm):                                 # minute-start states
            X[0, m] = x
            x = x @ PhiLT + F[m]
        for i in range(1, L):                               # block states, all minutes at once
            np.dot(X[i - 1], PhiT, out=X[i])
            X[i] += GW[i - 1]
        Z = np.concatenate([X.transpose(1, 0, 2).reshape(cm * L, n), W], axis=1)
        Y = (Z @ M).reshape(cm, L * J, p)                   # Hz, every output sample
        per_gen[done:done + cm] = np.maximum(Y.max(axis=1), -Y.min(axis=1))
        done += cm
        if progress is not None:
            progress(done, n_min)
    return per_gen, seed


def brute_force_minute_maxima(model: LinearModel, params: FluctuationParams, *,
                              load_mw=None, progress: Progress | None = None,
                              threads: int | None = 1) -> MinuteMaxima:
    """Reference for :func:`simulate_minute_maxima`: plain time stepping at the output rate.

    ``x <- Ad x + Bd w_k`` sample by sample (``Ad, Bd = c2d_zoh(A, B_P,
    output_dt_s)``, ``w_k`` held over each block), ``y = C x + D w_k`` before
    each step.  Same draws as :func:`simulate_minute_maxima` for the same
    seed.  About 10 us per sample: meant for windows of up to an hour.

    Parameters and return value as :func:`simulate_minute_maxima`;
    ``progress`` is called after every minute.
    """
    _, buses, load, Bp, Dp = _prepare(model, params, load_mw)
    t0 = time.perf_counter()
    with blas_threads(threads):
        per_gen, seed = _time_stepping(model, params, load, Bp, Dp, progress)
    return MinuteMaxima(per_generator_hz=per_gen, output_names=model.output_names,
                        buses=buses, load_mw=load, params=params, seed=seed,
                        method="brute-force", wall_s=time.perf_counter() - t0)


def _time_stepping(model, params, load, Bp, Dp, progress):
    A, C = model.A, model.C
    n, p = A.shape[0], C.shape[0]
    L, J, n_min = params.blocks_per_minute, params.samples_per_block, params.n_minutes
    Ad, Bd = c2d_zoh(A, Bp, params.output_dt_s)
    rng, seed = _generator(params)
    sigma = params.sigma_frac * load
    x = np.zeros(n)
    for w in _draw(rng, params.warmup_blocks, sigma):
        u = Bd @ w
        for _ in range(J):
            x = Ad @ x + u
    per_gen = np.empty((n_min, p))
    X = np.empty((L * J, n))
    for minute in range(n_min):
        W = _draw(rng, L, sigma)
        U = W @ Bd.T
        for k in range(L):
            for j in range(J):
                X[k * J + j] = x
                x = Ad @ x + U[k]
        Y = X @ C.T + np.repeat(W @ Dp.T, J, axis=0)
        per_gen[minute] = np.abs(Y).max(axis=0)
        if progress is not None:
            progress(minute + 1, n_min)
    return per_gen, seed


# --------------------------------------------------------------------- command line
def main(argv=None) -> int:
    """``python -m offline_synthesis.fluctuations``: run the study, print the figures."""
    from importlib import resources

    ap = argparse.ArgumentParser(prog="python -m offline_synthesis.fluctuations",
                                 description=__doc__.splitlines()[0])
    d = FluctuationParams()
    ap.add_argument("--model", default=None, help="LinearModel .npz (default: the case's)")
    ap.add_argument("--days", type=float, default=d.days)
    ap.add_argument("--block-s", type=float, default=d.block_s)
    ap.add_argument("--sigma-frac", type=float, default=d.sigma_frac)
    ap.add_argument("--output-dt", type=float, default=d.output_dt_s)
    ap.add_argument("--warmup-s", type=float, default=d.warmup_s)
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--bit-generator", default=d.bit_generator, choices=BIT_GENERATORS)
    ap.add_argument("--q", type=float, default=99.99, help="threshold percentile")
    ap.add_argument("--brute-force", action="store_true",
                    help="also run the brute-force reference on the same window and compare")
    ap.add_argument("--compare-output-dt", type=float, default=None,
                    help="also run at this output period (same draws) and compare")
    ap.add_argument("--save", default=None, help="write the per-generator maxima to this .npz")
    args = ap.parse_args(argv)

    path = args.model or resources.files("offline_synthesis") / "case" / "ieee39_linear.npz"
    model = LinearModel.load(path)
    params = FluctuationParams(days=args.days, block_s=args.block_s, sigma_frac=args.sigma_frac,
                               output_dt_s=args.output_dt, warmup_s=args.warmup_s,
                               seed=args.seed, bit_generator=args.bit_generator)

    def report(done, total):
        if done % 1440 == 0 or done == total:
            print(f"  {done / 1440:.2f} / {total / 1440:.2f} days", file=sys.stderr, flush=True)

    res = simulate_minute_maxima(model, params, progress=report)
    params = params.replace(seed=res.seed)
    print(res.summary())
    print(f"threshold (q={args.q:g}, margin 1.25, up to 5 mHz): {threshold_hz(res, args.q):g} Hz")
    if args.brute_force:
        ref = brute_force_minute_maxima(model, params)
        rel = np.abs(res.per_generator_hz - ref.per_generator_hz).max() / \
            np.abs(ref.per_generator_hz).max()
        print(f"brute force: wall {ref.wall_s:.1f} s, max relative difference {rel:.2e}")
    if args.compare_output_dt is not None:
        other = simulate_minute_maxima(model, params.replace(output_dt_s=args.compare_output_dt))
        ratio = other.max_abs_dev_hz / res.max_abs_dev_hz
        print(f"output dt {args.compare_output_dt:g} s vs {params.output_dt_s:g} s: "
              f"per-minute max ratio min {ratio.min():.4f} median {np.median(ratio):.4f} "
              f"max {ratio.max():.4f}; p99.99 {other.percentile(args.q) * 1e3:.3f} vs "
              f"{res.percentile(args.q) * 1e3:.3f} mHz; wall {other.wall_s:.1f} s")
    if args.save:
        np.savez(args.save, per_generator_hz=res.per_generator_hz, seed=str(res.seed),
                 output_names=np.array(res.output_names),
                 params=np.array(repr(dataclasses.asdict(params))))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
