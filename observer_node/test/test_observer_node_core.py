"""Unit tests of observer_node.core (no ROS)."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "grid_sim_node" / "test"))
import synthetic  # noqa: E402

from evshield_base import contract as ct  # noqa: E402
from observer_node.core import ObserverError, ObserverMatrices, StateObserver  # noqa: E402
from offline_synthesis.gainfile import load_gain_file  # noqa: E402
from offline_synthesis.errors import GainFileError  # noqa: E402
from offline_synthesis.linear import c2d_zoh  # noqa: E402

DT = 0.01


@pytest.fixture(scope="module")
def setup():
    model = synthetic.make_model()
    K, L = synthetic.make_gains(model)
    mats = ObserverMatrices.from_continuous(model.A, model.B, model.C, L, DT)
    return model, mats


def simulate(model, n, u_fn, x0):
    Ad, Bd = c2d_zoh(model.A, model.B, DT)
    x, xs = x0.copy(), []
    for k in range(n):
        xs.append(x.copy())
        x = Ad @ x + Bd @ u_fn(k)
    return xs


def test_current_form_equals_predictor_form(setup):
    """x[k|k] from the node's form, propagated, equals the offline predictor recursion."""
    model, m = setup
    rng = np.random.default_rng(0)
    obs = StateObserver(m)
    xp = np.zeros(m.n_states)                  # predictor-form x[k|k-1]
    for k in range(30):
        y = 0.01 * rng.standard_normal(m.n_outputs)
        u = rng.standard_normal(m.n_inputs)
        xf = obs.on_frame(k, 60 + y, np.zeros(m.n_outputs))
        np.testing.assert_allclose(m.Ad @ xf, m.Ad @ xp + m.Ld @ (y - m.C @ xp), atol=1e-9)
        obs.on_command(k, u)
        xp = m.Ad @ xp + m.Bd @ u + m.Ld @ (y - m.C @ xp)


def test_estimate_converges_to_the_plant_state(setup):
    model, m = setup
    obs = StateObserver(m)
    x0 = 0.01 * np.ones(model.n_states)
    u_fn = lambda k: 5.0 * np.sin(0.1 * k) * np.ones(model.n_inputs)  # noqa: E731
    xs = simulate(model, 300, u_fn, x0)
    err = []
    for k, x in enumerate(xs):
        xh = obs.on_frame(k, 60 + model.C @ x, np.zeros(10))
        obs.on_command(k, u_fn(k))
        err.append(np.linalg.norm(xh - x))
    assert err[-1] < 1e-3 * err[0]


@pytest.mark.parametrize("mutate, counter", [
    (lambda f, s: (np.where(np.arange(10) == 2, np.nan, f), s), "rejected_nonfinite"),
    (lambda f, s: (f, s | ct.STAT_PMU_ERROR), "rejected_stat"),
    (lambda f, s: (f, s | ct.STAT_SYNC_ERROR), "rejected_stat"),
    (lambda f, s: (f + 10.0, s), "rejected_range"),
    (lambda f, s: (f[:9], s[:9]), "rejected_size"),
], ids=["nan", "stat", "sync", "range", "size"])
def test_bad_frames_give_no_update(setup, mutate, counter):
    model, m = setup
    obs = StateObserver(m)
    f, s = np.full(10, 60.01), np.zeros(10, dtype=np.int64)
    obs.on_frame(0, f, s)
    obs.on_command(0, np.zeros(m.n_inputs))
    x_before = obs.x_hat
    bf, bs = mutate(f, s)
    assert obs.on_frame(1, bf, bs) is None
    assert getattr(obs.counters, counter) == 1 and obs.counters.rejected == 1
    np.testing.assert_allclose(obs.x_hat, m.Ad @ x_before)     # prediction only
    assert np.all(np.isfinite(obs.x_hat))


def test_missing_command_holds_the_last_and_counts(setup):
    _, m = setup
    obs = StateObserver(m)
    obs.on_frame(0, np.full(10, 60.0), np.zeros(10))
    obs.on_command(0, np.ones(m.n_inputs))
    assert obs.needs_input(2) is None          # frame 1 never came: nobody answers it
    obs.on_frame(1, np.full(10, 60.0), np.zeros(10))
    assert obs.needs_input(2) == 1             # frame 1 came: its command should follow
    obs.on_frame(2, np.full(10, 60.0), np.zeros(10))
    assert obs.counters.missing_inputs == 1
    assert obs.on_frame(2, np.full(10, 60.0), np.zeros(10)) is None     # repeated frame
    assert obs.counters.stale_frames == 1


def test_gain_file_roundtrip_and_case_check(tmp_path, setup):
    model, _ = setup
    K, L = synthetic.make_gains(model)
    p = synthetic.save_gains(tmp_path / "g", K, L, model.A, model.B, model.C, DT, case_hash="abc")
    g = load_gain_file(p, "abc")
    np.testing.assert_array_equal(g.K, K)
    with pytest.raises(GainFileError, match="case"):
        load_gain_file(p, "other")
    with pytest.raises(GainFileError):
        load_gain_file(str(tmp_path / "missing.npz"))


def test_bad_matrices():
    with pytest.raises(ObserverError, match="do not fit"):
        ObserverMatrices.from_discrete(np.eye(2), np.ones((2, 1)), np.ones((3, 1)), np.ones((1, 2)))


def test_unsynced_generators_are_left_out_of_the_correction_and_stale_frames_rejected(setup):
    model, m = setup
    a, b = StateObserver(m), StateObserver(m)
    y = 60.0 + 0.01 * np.arange(m.n_outputs)
    stat = np.zeros(m.n_outputs, dtype=np.int64)
    stat[[2, 4]] = ct.STAT_SYNC_ERROR
    wrong = y.copy()
    wrong[[2, 4]] = 61.0                                      # unsynced values: ignored
    xa = a.on_frame(0, wrong, stat, stamp_ns=0)
    x_pred = np.zeros(m.n_states)
    innov = (y - 60.0) - m.C @ x_pred
    innov[[2, 4]] = 0.0
    np.testing.assert_allclose(xa, x_pred + m.M @ innov, atol=1e-12)
    assert a.counters.unsynced_values == 2
    b.on_frame(0, y, np.zeros(m.n_outputs, dtype=np.int64), stamp_ns=0)
    assert b.on_frame(1, y, np.zeros(m.n_outputs, dtype=np.int64), stamp_ns=0) is None
    assert b.last_reject is ct.FrameReject.STALE and b.counters.rejected_stale == 1
