"""Benign frequency fluctuations under random load blocks (paper section 4.9, Fig. 23).

The block recursion is checked against plain time stepping from the same draws, and against
properties any correct simulator of this linear model has: same seed -> same result, chunking
irrelevant, maxima exactly proportional to sigma, coarser sampling never above finer sampling.
"""

import dataclasses
from importlib import resources

import numpy as np
import pytest

from offline_synthesis.errors import EVShieldError
from offline_synthesis.fluctuations import (NE39_LOAD_MW, FluctuationError, FluctuationParams,
                                            MinuteMaxima, brute_force_minute_maxima,
                                            load_blocks, load_channels, simulate_minute_maxima,
                                            threshold_hz)
from offline_synthesis.grid import LOAD_BUSES
from offline_synthesis.linear import LinearModel

CASE = resources.files("offline_synthesis") / "case"
MIN = 1 / 1440  # one minute, in days


@pytest.fixture(scope="module")
def model() -> LinearModel:
    return LinearModel.load(CASE / "ieee39_linear.npz")


def _rel(a: MinuteMaxima, b: MinuteMaxima) -> float:
    return float(np.abs(a.per_generator_hz - b.per_generator_hz).max()
                 / np.abs(b.per_generator_hz).max())


# ------------------------------------------------------------------ two methods
@pytest.mark.parametrize("params, with_d", [
    (FluctuationParams(days=4 * MIN, seed=11), False),
    (FluctuationParams(days=3 * MIN, seed=12, block_s=0.5, output_dt_s=0.05, warmup_s=0,
                       bit_generator="PCG64"), False),
    (FluctuationParams(days=2 * MIN, seed=13, block_s=2.0, output_dt_s=0.02), True),
], ids=["defaults-100Hz", "half-second-blocks-PCG64", "2s-blocks-nonzero-D"])
def test_block_recursion_matches_time_stepping(model, params, with_d):
    if with_d:  # a feedthrough term must appear in both methods, at every sample
        D = np.random.default_rng(0).normal(size=model.D.shape) * 1e-5
        model = dataclasses.replace(model, D=D)
    fast = simulate_minute_maxima(model, params)
    ref = brute_force_minute_maxima(model, params)
    assert fast.n_minutes == ref.n_minutes == params.n_minutes
    assert fast.per_generator_hz.shape == (params.n_minutes, model.n_outputs)
    assert ref.max_abs_dev_hz.max() > 1e-3  # a real signal (mHz range), not zeros
    assert _rel(fast, ref) < 1e-9


def test_finer_reference_never_lower_and_close(model):
    """1 kHz time stepping samples a superset of the 100 Hz instants: its maxima are >= the
    100 Hz ones, and the gap measures what 100 Hz sampling misses (measured < 0.6 %)."""
    params = FluctuationParams(days=3 * MIN, seed=5)
    coarse = simulate_minute_maxima(model, params)
    fine = brute_force_minute_maxima(model, params.replace(output_dt_s=0.001))
    ratio = coarse.per_generator_hz / fine.per_generator_hz
    assert ratio.max() <= 1 + 1e-9
    assert ratio.min() > 0.99


def test_10hz_output_never_above_100hz(model):
    params = FluctuationParams(days=20 * MIN, seed=6)
    fine = simulate_minute_maxima(model, params)
    coarse = simulate_minute_maxima(model, params.replace(output_dt_s=0.1))
    ratio = coarse.max_abs_dev_hz / fine.max_abs_dev_hz
    assert ratio.max() <= 1 + 1e-9  # 10 Hz instants are a subset of the 100 Hz ones
    assert ratio.min() > 0.9  # measured over 1 day: min 0.951, median 0.9986


# ------------------------------------------------------------------ properties
def test_reproducible_by_seed(model):
    params = FluctuationParams(days=3 * MIN, seed=7, output_dt_s=0.05)
    a = simulate_minute_maxima(model, params)
    b = simulate_minute_maxima(model, params)
    c = simulate_minute_maxima(model, params.replace(seed=8))
    np.testing.assert_array_equal(a.per_generator_hz, b.per_generator_hz)
    assert np.abs(a.per_generator_hz - c.per_generator_hz).max() > 1e-4
    fresh = simulate_minute_maxima(model, params.replace(seed=None))  # OS seed, recorded
    again = simulate_minute_maxima(model, params.replace(seed=fresh.seed))
    np.testing.assert_array_equal(fresh.per_generator_hz, again.per_generator_hz)


def test_chunking_does_not_change_the_result(model):
    params = FluctuationParams(days=5 * MIN, seed=9, output_dt_s=0.05)
    calls = []
    whole = simulate_minute_maxima(model, params)
    split = simulate_minute_maxima(model, params, chunk_minutes=2,
                                   progress=lambda done, total: calls.append((done, total)))
    assert _rel(split, whole) < 1e-12
    assert calls == [(2, 5), (4, 5), (5, 5)]


def test_maxima_scale_linearly_with_sigma(model):
    params = FluctuationParams(days=2 * MIN, seed=10, output_dt_s=0.05, sigma_frac=0.005)
    one = simulate_minute_maxima(model, params)
    two = simulate_minute_maxima(model, params.replace(sigma_frac=0.01))
    np.testing.assert_allclose(two.per_generator_hz, 2 * one.per_generator_hz, rtol=1e-10)
    zero = simulate_minute_maxima(model, params.replace(sigma_frac=0.0))
    assert np.all(zero.per_generator_hz == 0)


def test_load_blocks_statistics(model):
    params = FluctuationParams(seed=3, sigma_frac=0.01)
    w = load_blocks(model, params, 20000)
    _, buses, load = load_channels(model)
    assert w.shape == (20000, len(buses))
    # sample std of 20000 normals is within 3 % of sigma with overwhelming probability (~17 sd)
    np.testing.assert_allclose(w.std(axis=0), 0.01 * load, rtol=0.03)
    assert np.abs(np.corrcoef(w.T) - np.eye(len(buses))).max() < 0.05  # independent buses


# ------------------------------------------------------------------ model and loads
def test_load_channels_cover_every_load_bus(model):
    columns, buses, load = load_channels(model)
    assert buses == LOAD_BUSES
    assert [model.input_names[c] for c in columns] == [f"P_EV{b}_MW" for b in buses]
    assert load.sum() == pytest.approx(6150.13, abs=0.01)  # case/README.md: 6,150.1 MW


def test_load_table_matches_case_file():
    pd = pytest.importorskip("pandas")
    pq = pd.read_excel(CASE / "ieee39_evshield.xlsx", sheet_name="PQ")
    from_case = {int(b): 100.0 * float(p) for b, p in zip(pq["bus"], pq["p0"])}  # pu on 100 MVA
    assert from_case.keys() == NE39_LOAD_MW.keys()
    for bus, mw in NE39_LOAD_MW.items():
        assert from_case[bus] == pytest.approx(mw, abs=1e-9)


def test_load_enters_like_an_attack_load(model):
    """Sign convention: an EV P channel is a load (same column as the attack load at that bus),
    and more load lowers every generator's steady-state frequency."""
    for k, name in enumerate(model.disturbance_names):
        bus = name.removeprefix("P_ATK").removesuffix("_MW")
        col = model.input_names.index(f"P_EV{bus}_MW")
        np.testing.assert_allclose(model.B[:, col], model.Bd[:, k], rtol=0, atol=1e-12)
    columns, _, _ = load_channels(model)
    dc = -model.C @ np.linalg.solve(model.A, model.B[:, columns])  # Hz per MW
    assert np.all(dc < 0)


# ------------------------------------------------------------------ threshold
@pytest.mark.parametrize("benign_hz, q, expected", [
    (0.022, 100.0, 0.03),   # the paper: maximum 0.022 Hz -> threshold 0.03 Hz
    (0.024, 100.0, 0.03),   # 1.25 * 0.024 = 0.03 exactly: not rounded up to 0.035
    (0.0241, 100.0, 0.035),
    (0.001, 100.0, 0.005),
], ids=["paper", "exact-multiple", "just-above", "tiny"])
def test_threshold_rule(benign_hz, q, expected):
    maxima = np.linspace(0.0, benign_hz, 30240)
    assert threshold_hz(maxima, q=q) == pytest.approx(expected, abs=1e-15)


def test_threshold_from_result_and_histogram(model):
    res = simulate_minute_maxima(model, FluctuationParams(days=10 * MIN, seed=4,
                                                          output_dt_s=0.05))
    assert res.percentile(50) <= res.percentile(99.99) <= res.max_abs_dev_hz.max()
    assert threshold_hz(res) >= 1.25 * res.percentile(99.99)
    prob, edges = res.histogram(bins=5)
    assert prob.sum() == pytest.approx(1.0) and edges.shape == (6,)


# ------------------------------------------------------------------ bad inputs
BAD_PARAMS = [
    (dict(sigma_frac=-0.01), "sigma_frac: must be >= 0"),
    (dict(sigma_frac=float("nan")), "sigma_frac: expected a finite"),
    (dict(days=0), "days: must be > 0"),
    (dict(days=-1), "days: must be > 0"),
    (dict(days=1e-5), "days: must be a whole number of minutes"),
    (dict(days=1.5 / 1440), "days: must be a whole number of minutes"),
    (dict(block_s=1.0, output_dt_s=0.3), "block_s: must be a whole multiple of output_dt_s"),
    (dict(block_s=0.5, output_dt_s=1.0), "block_s: must be a whole multiple of output_dt_s"),
    (dict(block_s=7.0, output_dt_s=0.01), "60 s .* multiple of block_s"),
    (dict(block_s=0), "block_s: must be > 0"),
    (dict(output_dt_s=-0.01), "output_dt_s: must be > 0"),
    (dict(warmup_s=1.5), "warmup_s: must be a whole multiple of block_s"),
    (dict(warmup_s=-1), "warmup_s: must be >= 0"),
    (dict(seed=-1), "seed: expected a non-negative int"),
    (dict(seed=1.5), "seed: expected a non-negative int"),
    (dict(bit_generator="MT19938"), "bit_generator: expected one of"),
    (dict(days="three weeks"), "days: expected a number"),
]


@pytest.mark.parametrize("kwargs, match", BAD_PARAMS,
                         ids=[",".join(f"{k}={v!r}" for k, v in kw.items())
                              for kw, _ in BAD_PARAMS])
def test_bad_params(kwargs, match):
    with pytest.raises(FluctuationError, match=match) as info:
        FluctuationParams(**kwargs)
    assert isinstance(info.value, ValueError) and isinstance(info.value, EVShieldError)


def test_bad_inputs(model):
    params = FluctuationParams(days=MIN, seed=1, output_dt_s=0.05)
    no_p = dataclasses.replace(model, input_names=tuple(f"u{i}" for i in range(model.n_inputs)))
    cases = [
        (lambda: simulate_minute_maxima(no_p, params), "no active-power load channels"),
        (lambda: simulate_minute_maxima(model, params, load_mw=[1.0, 2.0]),
         r"load_mw: expected shape \(19,\)"),
        (lambda: simulate_minute_maxima(model, params, load_mw={3: 322.0}),
         "no load given for buses"),
        (lambda: simulate_minute_maxima(model, params, load_mw=-np.ones(19)),
         "finite non-negative loads"),
        (lambda: simulate_minute_maxima(model, params, chunk_minutes=0),
         "chunk_minutes: expected a positive int"),
        (lambda: simulate_minute_maxima(model, {"days": 1}), "params: expected FluctuationParams"),
        (lambda: simulate_minute_maxima("model.npz", params), "model: expected a LinearModel"),
        (lambda: threshold_hz([0.01], margin=0.9), "margin: expected >= 1"),
        (lambda: threshold_hz([0.01], q=101), r"q: expected a percentile in \[0, 100\]"),
        (lambda: threshold_hz([0.01], resolution_hz=0), "resolution_hz: expected > 0"),
        (lambda: threshold_hz([], q=50), "no minutes"),
        (lambda: threshold_hz([-0.01]), "finite non-negative"),
        (lambda: load_blocks(model, params.replace(seed=None), 3), "seed must be set"),
    ]
    for call, match in cases:
        with pytest.raises(FluctuationError, match=match):
            call()
