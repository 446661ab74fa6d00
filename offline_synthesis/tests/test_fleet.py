"""EV fleet model: paper calibration, Poisson/loss statistics, capacity split, bad input.

Reference values: paper section 4 and Fig. 3 (public average 2,064 MW = 86,000 EVs x
24 kW; total minimum 1,196 MW at 3:30 am) and section 5.2 (total average 2,960 MW);
see ``offline_synthesis/fleet/README.md``.
"""

import copy
import dataclasses
import doctest

import numpy as np
import pytest
import yaml

from offline_synthesis import fleet
from offline_synthesis.errors import EVShieldError
from offline_synthesis.fleet import (
    FleetError, FleetProfile, PopulationParams, available_capacity_mw, connected_count,
    connected_evs, draw_durations, expected_occupancy, fleet_mw, load_fleet_params,
    parse_fleet_params, simulate_day, simulate_sessions)


@pytest.fixture(scope="module")
def params():
    return load_fleet_params()


@pytest.fixture(scope="module")
def day(params):
    """One simulated day with the packaged defaults, seed 0."""
    return simulate_day(params, np.random.default_rng(0))


@pytest.fixture
def raw():
    """The packaged YAML as a plain mapping, to be broken by the bad-input table."""
    with open(str(fleet.DEFAULT_FLEET), encoding="utf-8") as f:
        return yaml.safe_load(f)


def small(params, n=20_000):
    """The defaults with few simulated stations (fast, noisier)."""
    return dataclasses.replace(
        params,
        public=dataclasses.replace(params.public, sample_stations=n),
        private=dataclasses.replace(params.private, sample_stations=n))


def pop(**kw):
    base = dict(name="test", n_stations=1000, rate_kw=10.0, arrival_rate_per_h=0.5,
                duration_mean_h=2.0, duration_std_h=0.5, duration_min_h=1.0, duration_max_h=3.0)
    base.update(kw)
    return PopulationParams(**base)


# --------------------------------------------------------------------------- defaults & calibration

def test_defaults_are_the_papers_counts(params):
    assert params.public.n_stations == 260_387          # section 4
    assert params.public.rate_kw == 24.0                # section 4
    assert 2_300_000 < params.private.n_stations < 2_400_000   # "over 2.3 million"
    assert params.private.rate_kw == 7.2
    for p in (params.public, params.private):
        for key in fleet.HOURLY_KEYS:
            assert getattr(p, key).shape == (24,), key


def test_profile_shapes(day):
    assert day.t_h.shape == (1440,)
    np.testing.assert_allclose(day.t_h, np.arange(1440) / 60)
    for name in ("public_mw", "private_mw", "public_connected", "private_connected"):
        assert getattr(day, name).shape == (1440,)
        assert np.all(getattr(day, name) >= 0)
    np.testing.assert_allclose(day.total_mw, day.public_mw + day.private_mw)
    np.testing.assert_allclose(day.public_mw, day.public_connected * 24.0 / 1000)


def test_public_average_matches_paper(day):
    """2,064 MW and 86,000 connected EVs (33 % of 260,387), within 5 %."""
    assert day.public_mw.mean() == pytest.approx(2064, rel=0.05)
    assert day.public_connected.mean() == pytest.approx(86_000, rel=0.05)


def test_total_average_matches_paper(day):
    """2,960 MW (section 5.2), within 5 %."""
    assert day.total_mw.mean() == pytest.approx(2960, rel=0.05)


def test_total_minimum_matches_fig3(day):
    """1,196 MW within 10 %, at 3:30 am within 1.5 h."""
    i = int(np.argmin(day.total_mw))
    assert day.total_mw[i] == pytest.approx(1196, rel=0.10)
    assert abs(day.t_h[i] - 3.5) <= 1.5


def test_peaks_where_the_paper_puts_them(day):
    """Public peak in the afternoon (section 4); private peak in the evening (EVI-Pro-like)."""
    assert 12.0 <= day.t_h[np.argmax(day.public_mw)] < 18.0
    assert 18.0 <= day.t_h[np.argmax(day.private_mw)] < 24.0


def test_simulation_agrees_with_mean_field(params, day):
    """Two methods: sampled simulation vs the deterministic expected occupancy, hourly means.

    Tolerance: 4 binomial standard deviations of one sample of the simulated stations (an
    upper bound for an hourly mean) plus 1 % for the mean-field's midpoint discretization.
    """
    for p, sim in ((params.public, day.public_connected), (params.private, day.private_connected)):
        exp = expected_occupancy(p).reshape(24, -1).mean(1)
        got = (sim / p.n_stations).reshape(24, -1).mean(1)
        tol = 4 * np.sqrt(exp * (1 - exp) / p.n_simulated) + 0.01 * exp
        assert np.all(np.abs(got - exp) <= tol), (p.name, got - exp, tol)


def test_midnight_is_steady_state(params):
    """After the warm-up day, the last minutes of the day join up with its first minutes."""
    exp = expected_occupancy(params.public)
    assert exp[0] == pytest.approx(exp[-1], rel=0.02)


# --------------------------------------------------------------------------- reproducibility

def test_same_seed_same_day_other_seed_other_day(params):
    p = small(params)
    a = simulate_day(p, np.random.default_rng(7))
    b = simulate_day(p, np.random.default_rng(7))
    c = simulate_day(p, 7)                       # an int seed means default_rng(seed)
    d = simulate_day(p, np.random.default_rng(8))
    for name in ("public_mw", "private_mw", "public_connected", "private_connected"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        np.testing.assert_array_equal(getattr(a, name), getattr(c, name))
        assert not np.array_equal(getattr(a, name), getattr(d, name)), name


def test_sampled_population_is_scaled(params):
    p = small(params, n=10_000)
    assert p.private.scale == pytest.approx(params.private.n_stations / 10_000)
    prof = simulate_day(p, 3)
    assert prof.private_mw.mean() == pytest.approx(896, rel=0.10)


# --------------------------------------------------------------------------- model statistics

def test_truncated_durations_stay_inside_their_bounds():
    lo = np.linspace(0.25, 2.0, 24)
    hi = lo + np.linspace(0.5, 6.0, 24)
    p = pop(duration_mean_h=np.linspace(0.0, 8.0, 24), duration_std_h=np.linspace(0.3, 3.0, 24),
            duration_min_h=lo, duration_max_h=hi)
    rng = np.random.default_rng(1)
    t = rng.uniform(-24, 48, 200_000)
    d = draw_durations(p, t, rng)
    w = np.floor(t).astype(int) % 24
    assert np.all(d >= lo[w]) and np.all(d <= hi[w])
    # and they follow the truncated law: sample mean per window vs the analytic mean
    mean = np.array([d[w == h].mean() for h in range(24)])
    np.testing.assert_allclose(mean, p.mean_duration_h(), rtol=0.02)


def test_far_tail_truncation_is_accurate():
    """Bounds 8-9 standard deviations above the mean: no NaN, no pile-up at a bound."""
    p = pop(duration_mean_h=0.0, duration_std_h=1.0, duration_min_h=8.0, duration_max_h=9.0)
    d = draw_durations(p, np.zeros(50_000), np.random.default_rng(2))
    assert np.all((d >= 8.0) & (d <= 9.0))
    assert d.mean() == pytest.approx(p.mean_duration_h()[0], abs=0.01)   # about 8.12
    assert np.mean(d > 8.5) < 0.05


def test_simulated_sessions_respect_bounds_and_never_overlap():
    p = pop(arrival_rate_per_h=2.0, duration_min_h=0.5, duration_max_h=4.0)
    s = simulate_sessions(p, np.random.default_rng(3), 0.0, 24.0, n_stations=2000)
    dur = s.end_h - s.start_h
    assert np.all(dur >= 0.5) and np.all(dur <= 4.0)
    assert np.all((s.start_h >= 0) & (s.start_h < 24))
    order = np.lexsort((s.start_h, s.station))
    st, t0, t1 = s.station[order], s.start_h[order], s.end_h[order]
    same = st[1:] == st[:-1]
    assert np.all(t0[1:][same] >= t1[:-1][same])     # one EV at a time per EVCS


def test_poisson_arrivals_per_window():
    """Unoccupied stations (connections of ~0.5 s): arrivals per window ~ Poisson(rate x N x 1 h).

    Checked per window within 4 standard deviations, and the per-station index of
    dispersion (variance / mean of counts) near 1, as for a Poisson count.
    """
    rate = 0.05 + 0.02 * np.arange(24)
    rate[5] = 0.0
    p = pop(arrival_rate_per_h=rate, duration_mean_h=1.5e-4, duration_std_h=1e-4,
            duration_min_h=1e-4, duration_max_h=2e-4)
    n = 20_000
    s = simulate_sessions(p, np.random.default_rng(4), 0.0, 24.0, n_stations=n)
    counts = np.bincount(np.floor(s.start_h).astype(int), minlength=24)
    expected = rate * n * 1.0
    assert counts[5] == 0
    assert np.all(np.abs(counts - expected) <= 4 * np.sqrt(expected) + 1e-9), (counts, expected)
    per_station = np.bincount(s.station[np.floor(s.start_h) == 23], minlength=n)
    assert per_station.var() / per_station.mean() == pytest.approx(1.0, abs=0.05)


def test_occupied_stations_lose_arrivals():
    """Constant rate: steady occupancy is Erlang's loss formula rho / (1 + rho), rho = lambda E[D].

    Here rho = 0.5 /h x 2 h = 1, so half the stations are busy; without losses (EVs queued or
    stacked) the mean number of EVs per station would be rho = 1.
    """
    p = pop(arrival_rate_per_h=0.5, duration_mean_h=2.0, duration_std_h=0.5,
            duration_min_h=1.0, duration_max_h=3.0)
    n = 20_000
    s = simulate_sessions(p, np.random.default_rng(5), -24.0, 24.0, n_stations=n)
    occ = connected_count(s, np.arange(0, 24, 0.25)) / n
    assert occ.max() <= 1.0
    assert occ.mean() == pytest.approx(0.5, abs=0.01)
    assert expected_occupancy(p).mean() == pytest.approx(0.5, abs=0.005)


def test_connected_count_is_start_inclusive_end_exclusive():
    s = fleet.Sessions(station=np.array([0, 1]), start_h=np.array([1.0, 2.0]),
                       end_h=np.array([2.0, 3.5]), n_stations=2, t0_h=0.0, t1_h=24.0)
    np.testing.assert_array_equal(connected_count(s, [0.5, 1.0, 1.5, 2.0, 3.0, 3.5, 4.0]),
                                  [0, 1, 1, 1, 1, 0, 0])


# --------------------------------------------------------------------------- capacity per bus

def test_capacity_split_sums_and_follows_load_shares(day):
    loads = np.array([322.0, 500.0, 0.0, 1104.0, 8.53])
    for hour in (0.0, 3.5, 14.25, 23.99):
        for private in (False, True):
            cap = available_capacity_mw(day, hour, loads, include_private=private)
            assert cap.shape == loads.shape
            total = fleet_mw(day, hour, include_private=private)
            assert cap.sum() == pytest.approx(total, rel=1e-12)
            np.testing.assert_allclose(cap, total * loads / loads.sum(), rtol=1e-12)
            assert cap[2] == 0.0
    assert (available_capacity_mw(day, 14.0, loads, include_private=True).sum()
            > available_capacity_mw(day, 14.0, loads).sum())


def test_queries_read_the_profile(day):
    k = 210                                         # 3:30
    assert fleet_mw(day, day.t_h[k]) == pytest.approx(day.public_mw[k])
    assert fleet_mw(day, day.t_h[k], include_private=True) == pytest.approx(day.total_mw[k])
    assert connected_evs(day, day.t_h[k]) == pytest.approx(day.public_connected[k])
    assert connected_evs(day, day.t_h[k], True) == pytest.approx(day.total_connected[k])
    # between the last sample and midnight the value wraps towards t = 0
    mid = fleet_mw(day, 23.0 + 59.5 / 60)
    assert mid == pytest.approx(0.5 * (day.public_mw[-1] + day.public_mw[0]))


# --------------------------------------------------------------------------- bad input

_DELETE = object()


def _set(path, value):
    def edit(d):
        *head, last = path.split(".")
        for k in head:
            d = d[k]
        if value is _DELETE:
            del d[last]
        else:
            d[last] = value
    return edit


BAD_PARAMS = [
    ("short-list", _set("public.arrival_rate_per_h", [0.1] * 23),
     r"public\.arrival_rate_per_h: expected 24 hourly values, found 23"),
    ("long-list", _set("private.duration_std_h", [1.0] * 25),
     r"private\.duration_std_h: expected 24 hourly values, found 25"),
    ("negative-rate", _set("public.arrival_rate_per_h", [0.1] * 10 + [-0.1] + [0.1] * 13),
     r"public\.arrival_rate_per_h: must be >= 0 \(window 10"),
    ("zero-std", _set("private.duration_std_h", 0.0), r"private\.duration_std_h: must be > 0"),
    ("negative-min", _set("public.duration_min_h", -0.5), r"public\.duration_min_h: must be >= 0"),
    ("min-above-max", _set("public.duration_max_h", 0.2),
     r"public\.duration_max_h: must be > duration_min_h"),
    ("max-above-day", _set("private.duration_max_h", 30.0),
     r"private\.duration_max_h: must be <= 24"),
    ("no-mass", _set("public.duration_mean_h", -100.0), r"public\.duration_mean_h: truncation"),
    ("string-in-list", _set("public.duration_mean_h", [2.0] * 23 + ["two"]),
     r"public\.duration_mean_h: expected finite numbers, found 'two'"),
    ("nan", _set("public.rate_kw", float("nan")), r"public\.rate_kw: expected a finite number"),
    ("mapping-as-list", _set("public.duration_std_h", {"a": 1}),
     r"public\.duration_std_h: expected a number or a list"),
    ("bool-count", _set("public.n_stations", True),
     r"public\.n_stations: expected a positive integer"),
    ("float-count", _set("public.n_stations", 10.5),
     r"public\.n_stations: expected a positive integer"),
    ("zero-count", _set("private.n_stations", 0), r"private\.n_stations: must be >= 1"),
    ("negative-kw", _set("private.rate_kw", -7.2), r"private\.rate_kw: must be > 0"),
    ("sample-too-big", _set("public.sample_stations", 10**7),
     r"public\.sample_stations: 10000000 exceeds n_stations"),
    ("missing-key", _set("private.rate_kw", _DELETE), r"private\.rate_kw: missing key"),
    ("missing-population", _set("private", _DELETE), r"private: missing key"),
    ("unknown-key", _set("public.rate_kW", 24.0), r"public\.rate_kW: unknown key"),
    ("population-not-mapping", _set("public", [1, 2]), r"public: expected a mapping"),
]


@pytest.mark.parametrize("edit, match", [c[1:] for c in BAD_PARAMS], ids=[c[0] for c in BAD_PARAMS])
def test_bad_params_are_refused_by_name(raw, edit, match):
    data = copy.deepcopy(raw)
    edit(data)
    with pytest.raises(FleetError, match=match):
        parse_fleet_params(data, source="test.yaml")


def test_good_params_pass_and_scalars_broadcast(raw):
    data = copy.deepcopy(raw)
    data["public"]["arrival_rate_per_h"] = 0.3
    p = parse_fleet_params(data)
    np.testing.assert_array_equal(p.public.arrival_rate_per_h, np.full(24, 0.3))
    with pytest.raises(ValueError):                 # arrays are read-only
        p.public.arrival_rate_per_h[0] = 1.0


@pytest.mark.parametrize("text, match", [
    ("public: [1, 2\n", r"not valid YAML"),
    ("", r"expected a mapping with keys \['public', 'private'\], found NoneType"),
    ("- 1\n- 2\n", r"expected a mapping"),
    ("public: {}\nprivate: {}\nextra: 1\n", r"extra: unknown key"),
], ids=["syntax", "empty", "list", "extra-top-level"])
def test_bad_files_are_refused(tmp_path, text, match):
    path = tmp_path / "fleet.yaml"
    path.write_text(text)
    with pytest.raises(FleetError, match=match) as err:
        load_fleet_params(path)
    assert str(path) in str(err.value)


def test_missing_file(tmp_path):
    with pytest.raises(FleetError, match="cannot read fleet parameters"):
        load_fleet_params(tmp_path / "nope.yaml")


def test_fleet_error_is_a_value_error():
    assert issubclass(FleetError, ValueError) and issubclass(FleetError, EVShieldError)


def _tiny_profile():
    return FleetProfile(t_h=[0.0, 12.0], public_mw=[100.0, 300.0], private_mw=[10.0, 10.0],
                        public_connected=[1.0, 3.0], private_connected=[1.0, 1.0])


@pytest.mark.parametrize("hour, loads, match", [
    (24.0, [1.0], r"hour: expected a time of day in \[0, 24\)"),
    (-0.1, [1.0], r"hour"),
    (float("nan"), [1.0], r"hour"),
    (True, [1.0], r"hour"),
    ("3", [1.0], r"hour"),
    (3.0, [], r"bus_loads_mw: expected a non-empty 1-D array"),
    (3.0, [[1.0, 2.0]], r"bus_loads_mw: expected a non-empty 1-D array"),
    (3.0, 5.0, r"bus_loads_mw: expected a non-empty 1-D array"),
    (3.0, [1.0, -2.0], r"bus_loads_mw: loads must be finite and >= 0"),
    (3.0, [1.0, float("inf")], r"bus_loads_mw: loads must be finite and >= 0"),
    (3.0, [0.0, 0.0], r"bus_loads_mw: loads sum to zero"),
], ids=["hour-24", "hour-negative", "hour-nan", "hour-bool", "hour-str", "loads-empty",
        "loads-2d", "loads-scalar", "loads-negative", "loads-inf", "loads-zero"])
def test_bad_capacity_queries(hour, loads, match):
    with pytest.raises(FleetError, match=match):
        available_capacity_mw(_tiny_profile(), hour, loads)


@pytest.mark.parametrize("kwargs, match", [
    (dict(rng=None), r"rng: expected a numpy\.random\.Generator or an int seed"),
    (dict(rng=0, step_min=7.0), r"step_min: must divide a day"),
    (dict(rng=0, step_min=0.0), r"step_min: must be > 0"),
    (dict(rng=0, step_min=120.0), r"step_min: must divide a day"),
], ids=["rng-none", "step-7", "step-0", "step-120"])
def test_bad_simulation_arguments(params, kwargs, match):
    with pytest.raises(FleetError, match=match):
        simulate_day(params, **kwargs)


@pytest.mark.parametrize("kwargs, match", [
    (dict(t_h=[0.0, 1.0], public_mw=[1.0]), r"profile: arrays differ in length"),
    (dict(t_h=[1.0, 2.0]), r"profile\.t_h: expected increasing times from 0 h"),
    (dict(t_h=[0.0, 24.0]), r"profile\.t_h"),
    (dict(public_mw=[1.0, float("nan")]), r"profile\.public_mw: expected a non-empty finite"),
], ids=["lengths", "not-from-zero", "reaches-24", "nan"])
def test_bad_profiles(kwargs, match):
    base = dict(t_h=[0.0, 12.0], public_mw=[1.0, 2.0], private_mw=[0.0, 0.0],
                public_connected=[1.0, 1.0], private_connected=[0.0, 0.0])
    base.update(kwargs)
    with pytest.raises(FleetError, match=match):
        FleetProfile(**base)


def test_coarser_step(params):
    prof = simulate_day(small(params, 5_000), 0, step_min=15.0)
    assert prof.t_h.shape == (96,) and prof.t_h[-1] == pytest.approx(23.75)


def test_command_line(capsys, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("public: 1\nprivate: 2\n")
    with pytest.raises(SystemExit) as ex:
        fleet.main(["--params", str(bad)])
    assert ex.value.code == 2
    assert "public: expected a mapping" in capsys.readouterr().err


def test_docstring_examples():
    result = doctest.testmod(fleet, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0 and result.attempted >= 3
