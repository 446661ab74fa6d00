"""Effort-weight sweep: the choice among candidates, failing designs, the linear loop simulation.

The candidates are real gain files of a sampled-loop design on a 14-state synthetic model
(reduced to 10 states); ``design(r_rel)`` looks them up (or raises) so a sweep costs no
synthesis.
"""

import math

import numpy as np
import pytest

from offline_synthesis.errors import SynthesisError
from offline_synthesis.linear import c2d_zoh
from offline_synthesis.lmi import SynthesisOptions
from offline_synthesis.pipeline import design_controller
from offline_synthesis.tune import (PAPER_SIGMA0, TABLE_HEAD, LinearAttack, TuneRow, evaluate,
                                    format_table, reductions, simulate_loop, tune)
from offline_synthesis.verify import discrete_loop_matrix, sampled_io

from synthetic_systems import synthetic_model

WEIGHTS = (0.3, 0.1, 0.03)
P_COLUMNS = np.array([0, 2, 4])
STEP_MW = np.array([100.0, 60.0])
START_K = 50


@pytest.fixture(scope="module")
def full():
    return synthetic_model(n=14, m=6, q=2, p=3, seed=4)


@pytest.fixture(scope="module")
def gains(full):
    """r_rel -> verified GainFile of the robust mixed sampled-loop design (about 1 s each)."""
    out = {}
    for w in WEIGHTS:
        opts = SynthesisOptions(r_rel=w, frame_period_s=0.01)
        out[w] = design_controller(full, "mixed", True, order=10, frame_period_s=0.01,
                                   options=opts, margins=True, n_draws=20)
    return out


@pytest.fixture(scope="module")
def attacks(full):
    def static(k, t, y):
        return STEP_MW if k >= START_K else 0 * STEP_MW

    def feedback(k, t, y):  # a small frequency-feedback attack on top of a kick
        return (STEP_MW if k >= START_K else 0 * STEP_MW) - 50.0 * np.array([y[0], y[1]])

    return [LinearAttack("static", full.Bd, static), LinearAttack("feedback", full.Bd, feedback)]


def design_from(gains, failing=()):
    """A ``design(r_rel)``: the stored gain, or SynthesisError for the weights in ``failing``."""
    calls = []

    def design(r_rel):
        calls.append(r_rel)
        if r_rel in failing:
            raise SynthesisError(f"mixed robust: verification failed: made-up failure {r_rel:g}")
        return gains[r_rel]
    design.calls = calls
    return design


def peak_mw(full, gain, attacks):
    """Largest total |P_EV| over the attacks, from the simulated loop."""
    return max(float(np.abs(simulate_loop(full, gain, a, 10.0)[2][:, P_COLUMNS]).sum(axis=1).max())
               for a in attacks)


def passes_disk(gain, controller="mixed"):
    m = gain.margins
    k0 = m["skews"].index(0.0)
    lo, hi = PAPER_SIGMA0[controller]
    return m["multiloop_gain_min"][k0] <= lo and m["multiloop_gain_max"][k0] >= hi


def hinf_ratio(gain):
    v = gain.verification
    return v["sampled_hinf_closed_loop"] / v["sampled_hinf_open_loop"]


@pytest.mark.parametrize("fleet", ["ample", "between"], ids=["ample-fleet", "tight-fleet"])
def test_chosen_is_passing_row_with_smallest_ratio(full, gains, attacks, fleet):
    peaks = {w: peak_mw(full, g, attacks) for w, g in gains.items()}
    # 'between': the fleet covers the smallest peak only
    low = sorted(peaks.values())
    fleet_mw = 1e9 if fleet == "ample" else 0.5 * (low[0] + low[1])
    best, rows = tune(design_from(gains), full, "mixed", attacks, fleet_mw, P_COLUMNS, WEIGHTS,
                      duration_s=10.0)
    assert [r.r_rel for r in rows] == list(WEIGHTS)
    expect_pass = {w: peaks[w] <= fleet_mw and passes_disk(g) for w, g in gains.items()}
    assert {r.r_rel: r.passed for r in rows} == expect_pass
    assert any(expect_pass.values()) and not all(expect_pass.values())  # a real choice
    passing = [w for w in WEIGHTS if expect_pass[w]]
    assert best.r_rel == min(passing, key=lambda w: hinf_ratio(gains[w]))
    assert best.gain is gains[best.r_rel] and best.passed and best.reason == ""
    for r in rows:
        assert r.hinf_ratio == pytest.approx(hinf_ratio(gains[r.r_rel]), rel=1e-12)
        assert r.peak_ev_mw == pytest.approx(peaks[r.r_rel], rel=1e-9)
        if not r.passed:
            assert r.reason
        if peaks[r.r_rel] > fleet_mw:
            assert f"exceeds the {fleet_mw:.0f} MW fleet" in r.reason
        if not passes_disk(gains[r.r_rel]):
            assert "disk margin at sigma=0 below the paper's" in r.reason


def test_failed_design_is_a_failing_row(full, gains, attacks):
    design = design_from(gains, failing=(0.1,))
    best, rows = tune(design, full, "mixed", attacks, 1e9, P_COLUMNS, WEIGHTS, duration_s=10.0)
    assert design.calls == list(WEIGHTS)  # the sweep goes on after a failure
    row = rows[WEIGHTS.index(0.1)]
    assert not row.passed and row.gain is None and row.hinf_ratio is None
    assert row.reason == "verification failed: made-up failure 0.1"
    assert best.r_rel != 0.1 and best.passed


def test_no_passing_weight_raises_listing_each(full, gains, attacks):
    design = design_from(gains, failing=(0.1,))
    weights = (0.1, 0.03)  # 0.03 fails the disk margin (checked), 0.1 its design
    assert not passes_disk(gains[0.03])
    with pytest.raises(SynthesisError,
                       match=r"no effort weight passes: r_rel 0\.1: verification failed: made-up "
                             r"failure 0\.1; r_rel 0\.03: disk margin at sigma=0 below"):
        tune(design, full, "mixed", attacks, 1e9, P_COLUMNS, weights, duration_s=10.0)


@pytest.mark.parametrize("weights", [(0.1, -1.0), (0.0,), (float("nan"),), (float("inf"),), ()],
                         ids=["negative", "zero", "nan", "inf", "empty"])
def test_bad_weights_raise_before_designing(full, gains, attacks, weights):
    design = design_from(gains)
    with pytest.raises(ValueError, match="effort weights must be positive numbers"):
        tune(design, full, "mixed", attacks, 1e9, P_COLUMNS, weights)
    assert design.calls == []


def test_simulated_step_reaches_dc_steady_state(full, gains, attacks):
    """simulate_loop of a static step vs the closed-loop DC gain of the loop matrix."""
    g = gains[0.1]
    T = g.frame_period_s
    reduced = g.observer_model()  # the model K and L act on (with the disturbance state)
    F = discrete_loop_matrix(full, reduced, g.K, g.L, T)
    Bw, Cy = sampled_io(full, F.shape[0], T)
    rad = float(np.max(np.abs(np.linalg.eigvals(F))))
    duration = 0.5 + math.log(1e-9) / math.log(rad) * T  # transient below 1e-9 of the step
    t, y, u = simulate_loop(full, g, attacks[0], duration)
    z_ss = np.linalg.solve(np.eye(F.shape[0]) - F, Bw @ STEP_MW)
    y_ss = Cy @ z_ss
    n = full.n_states
    # u = K x_hat[k|k] = K (x_p + M (y - Cr x_p)) with the observer of the gain file
    M = np.linalg.solve(g.Ad_obs, g.Ld_obs)
    xp = z_ss[n:]
    u_ss = g.K @ (xp + M @ (y_ss - g.C_obs @ xp))
    np.testing.assert_allclose(y[-1], y_ss, rtol=0, atol=1e-6 * np.abs(y_ss).max())
    np.testing.assert_allclose(u[-1], u_ss, rtol=0, atol=1e-6 * np.abs(u_ss).max())
    assert np.all(y[:START_K] == 0) and np.all(u[:START_K] == 0)
    np.testing.assert_allclose(t, np.arange(len(t)) * T)


def test_simulated_loop_matches_loop_matrix_each_frame(full, gains, attacks):
    """Frame by frame, z_{k+1} = F z_k + Bw w_k with the feedback attack's w_k."""
    g = gains[0.03]
    T = g.frame_period_s
    reduced = g.observer_model()  # the model K and L act on (with the disturbance state)
    F = discrete_loop_matrix(full, reduced, g.K, g.L, T)
    Bw, Cy = sampled_io(full, F.shape[0], T)
    _, y, _ = simulate_loop(full, g, attacks[1], 3.0)
    z = np.zeros(F.shape[0])
    for k in range(len(y)):
        yk = Cy @ z
        np.testing.assert_allclose(y[k], yk, rtol=0, atol=1e-9 * np.abs(y).max())
        z = F @ z + Bw @ attacks[1].law(k, k * T, yk)


def test_evaluate_peak_is_largest_total_p(full, gains, attacks):
    g = gains[0.1]
    peak, which, fits = evaluate(full, g, attacks, 1e9, P_COLUMNS, 10.0)
    per = {a.name: peak_mw(full, g, [a]) for a in attacks}
    assert peak == max(per.values()) and which == max(per, key=per.get) and fits
    assert evaluate(full, g, attacks, 0.99 * peak, P_COLUMNS, 10.0)[2] is False


def test_reductions_against_the_loop_without_feedback(full, gains, attacks):
    """max / mean |y| of the loop with K against the same loop with K = 0, per attack."""
    g = gains[0.03]
    red = reductions(full, g, attacks, 10.0)
    assert list(red) == ["static", "feedback"]
    Phi, G = c2d_zoh(full.A, np.hstack([full.B, full.Bd]), g.frame_period_s)
    Gw = G[:, full.n_inputs:]
    for atk in attacks:
        # the open loop, simulated here independently of simulate_loop
        x, y_off = np.zeros(full.n_states), []
        for k in range(1000):
            y_off.append(full.C @ x)
            x = Phi @ x + Gw @ atk.law(k, k * g.frame_period_s, y_off[-1])
        y_off = np.abs(np.array(y_off))
        y_on = np.abs(simulate_loop(full, g, atk, 10.0)[1])
        mx, me = red[atk.name]
        assert mx == pytest.approx(100 * (1 - y_on.max() / y_off.max()), rel=1e-9)
        assert me == pytest.approx(100 * (1 - y_on.mean() / y_off.mean()), rel=1e-9)
        assert 0 < mx < 100 and 0 < me < 100   # the gain attenuates, and not perfectly


def test_format_table_one_line_per_row(full, gains, attacks):
    _, rows = tune(design_from(gains, failing=(0.3,)), full, "mixed", attacks, 1e9, P_COLUMNS,
                   WEIGHTS, duration_s=10.0)
    lines = format_table(rows).splitlines()
    assert len(lines) == 2 + len(rows)
    assert all(line.count("|") == len(TABLE_HEAD) + 1 for line in lines[:1] + lines[2:])
    for line, row in zip(lines[2:], rows):
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert cells[TABLE_HEAD.index("r_rel")] == f"{row.r_rel:g}"
        assert cells[-1] == ("pass" if row.passed else f"fail: {row.reason}")
        red = cells[TABLE_HEAD.index("linear-loop reduction max/mean %")]
        assert red == ("–" if row.gain is None else
                       f"static {row.reductions['static'][0]:.1f}/{row.reductions['static'][1]:.1f}, "
                       f"feedback {row.reductions['feedback'][0]:.1f}/"
                       f"{row.reductions['feedback'][1]:.1f}")


def test_row_cells_of_a_failed_design():
    cells = TuneRow(0.5, False, "boom").cells()
    assert len(cells) == len(TABLE_HEAD)
    assert cells[TABLE_HEAD.index("r_rel")] == "0.5" and cells[-1] == "fail: boom"
    assert {c for i, c in enumerate(cells[:-1]) if TABLE_HEAD[i] != "r_rel"} == {"–"}


@pytest.fixture(scope="module")
def continuous_gains(full):
    """r_rel -> GainFile of the continuous-time robust mixed design (0.2 s each)."""
    return {w: design_controller(full, "mixed", True, order=10, frame_period_s=0.01,
                                 options=SynthesisOptions(r_rel=w), margins=True, n_draws=20)
            for w in WEIGHTS}


def test_mapping_of_designs_sweeps_each_kind(full, gains, continuous_gains, attacks):
    """A mapping kind -> design: every weight with each design; the choice is across kinds."""
    designs = {"continuous": design_from(continuous_gains), "sampled": design_from(gains)}
    by_kind = {"continuous": continuous_gains, "sampled": gains}
    best, rows = tune(designs, full, "mixed", attacks, 1e9, P_COLUMNS, WEIGHTS, duration_s=10.0)
    assert [(r.kind, r.r_rel) for r in rows] == [(k, w) for k in designs for w in WEIGHTS]
    for r in rows:
        assert r.gain is by_kind[r.kind][r.r_rel]
        assert r.passed == passes_disk(r.gain)
    passing = [(k, w) for k in designs for w in WEIGHTS if passes_disk(by_kind[k][w])]
    assert passing and len(passing) < len(rows)
    want = min(passing, key=lambda kw: hinf_ratio(by_kind[kw[0]][kw[1]]))
    assert (best.kind, best.r_rel) == want
    with pytest.raises(SynthesisError, match=r"continuous r_rel 0\.03: .*sampled r_rel 0\.03: "):
        tune({k: design_from(by_kind[k]) for k in designs}, full, "mixed", attacks, 1e9,
             P_COLUMNS, (0.03,), duration_s=10.0)
