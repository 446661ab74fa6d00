"""Unit tests of grid_sim_node.core (no ROS)."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import synthetic  # noqa: E402

from evshield_base import contract as ct  # noqa: E402
from grid_sim_node.core import (GridEvent, GridSimConfig, GridSimCore, GridSimError,  # noqa: E402
                                InputSchedule, LinearPlant, parse_event)
from offline_synthesis.linear import c2d_zoh  # noqa: E402

MS = 1_000_000


@pytest.fixture(scope="module")
def model():
    return synthetic.make_model()


def make_core(model, **kw):
    cfg = GridSimConfig(end_time_s=kw.pop("end_time_s", 1.0), **kw)
    return GridSimCore(LinearPlant(model, cfg.quantum_ns, cfg.frame_period_ns), cfg)


def answer(core, u, delay_ns=0, w=None):
    n = u.size
    core.offer_ev(ct.PlantInput(core.seq, core.t_ns, np.full(n, core.t_ns + delay_ns), u))
    w = np.zeros(core.plant.n_attack) if w is None else w
    core.offer_attack(ct.PlantInput(core.seq, core.t_ns, np.full(w.size, core.t_ns), w))


def test_linear_plant_matches_exact_zoh(model):
    """Stepping 10 frames with a constant input equals one exact ZOH over 0.1 s."""
    core = make_core(model)
    u = np.linspace(-50, 50, model.n_inputs)
    for _ in range(10):
        answer(core, u)
        core.step()
    Phi, Gam = c2d_zoh(model.A, model.B, 0.1)
    x = Gam @ u
    np.testing.assert_allclose(core.plant.freq_hz(), 60 + model.C @ x, rtol=0, atol=1e-12)


def test_delayed_input_splits_the_interval(model):
    """input_timing 'exact': an input taking effect 3 ms into the frame = 3 ms of old input,
    then 7 ms of new."""
    core = make_core(model, input_timing="exact")
    u = np.full(model.n_inputs, 100.0)
    answer(core, u, delay_ns=3 * MS)
    core.step()
    P3, G3 = c2d_zoh(model.A, model.B, 0.003)
    P7, G7 = c2d_zoh(model.A, model.B, 0.007)
    x = P7 @ (P3 @ np.zeros(model.n_states)) + G7 @ u
    np.testing.assert_allclose(core.plant.freq_hz(), 60 + model.C @ x, atol=1e-12)
    assert core.counters.steps == 2


def test_effect_times_round_up_to_the_quantum():
    s = InputSchedule(2, MS)
    s.offer(np.array([2_500_000, 3_000_000]), np.array([1.0, 2.0]))
    assert s.breakpoints(0, 10 * MS) == [3 * MS]
    assert s.apply_until(2_999_999) == 0
    assert s.apply_until(3 * MS) == 2
    np.testing.assert_array_equal(s.current, [1.0, 2.0])


def test_per_channel_effect_times_and_later_update_wins():
    s = InputSchedule(2, MS)
    s.offer(np.array([1 * MS, 5 * MS]), np.array([1.0, 2.0]))
    assert s.apply_until(1 * MS) == 1
    np.testing.assert_array_equal(s.current, [1.0, 0.0])
    s.offer(np.array([5 * MS, 5 * MS]), np.array([3.0, 4.0]))
    s.apply_until(5 * MS)
    np.testing.assert_array_equal(s.current, [3.0, 4.0])
    assert s.breakpoints(0, 10 * MS) == []


def test_lockstep_answers_and_frames(model):
    core = make_core(model, end_time_s=0.05)
    assert not core.answered()
    answer(core, np.zeros(model.n_inputs))
    assert core.answered()
    seqs = []
    while not core.done:
        seqs.append(core.frame()[0])
        core.step()
    assert seqs == [0, 1, 2, 3, 4] and core.seq == 5 and core.config.n_frames == 6


def test_rejects_nan_wrong_size_and_future_inputs(model):
    core = make_core(model)
    n = model.n_inputs
    bad = np.zeros(n)
    bad[3] = np.nan
    assert not core.offer_ev(ct.PlantInput(0, 0, np.zeros(n, np.int64), bad))
    assert not core.offer_ev(ct.PlantInput(0, 0, np.zeros(3, np.int64), np.zeros(3)))
    assert not core.offer_ev(ct.PlantInput(5, 0, np.zeros(n, np.int64), np.zeros(n)))
    assert core.counters.rejected_inputs == 3 and not core.answered(True, False)
    core.step(complete=False)
    assert core.counters.missed_deadlines == 1
    assert np.all(np.isfinite(core.plant.freq_hz()))


def test_late_input_applies_now_and_is_counted(model):
    core = make_core(model)
    core.step(complete=False)
    late = ct.PlantInput(0, 0, np.zeros(model.n_inputs, np.int64), np.ones(model.n_inputs))
    assert not core.offer_ev(late)
    assert core.counters.late_inputs == 1
    core.step()
    np.testing.assert_array_equal(core.ev.current, 1.0)


def test_nan_injection_hook(model):
    core = make_core(model, inject_nan_seq=1, inject_nan_invalid=True)
    assert np.all(np.isfinite(core.frame()[2]))
    core.step()
    _, _, f, stat = core.frame()
    assert np.all(np.isnan(f)) and np.all(stat & ct.STAT_DATA_ERROR_MASK)
    assert ct.check_pmu(f, stat) is ct.FrameReject.STAT_INVALID
    core.step()
    assert np.all(np.isfinite(core.frame()[2]))   # the plant itself never saw NaN


@pytest.mark.parametrize("kw, match", [
    (dict(frame_period_s=0.0), "frame_period_s"),
    (dict(effect_quantum_s=0.003), "divide"),
    (dict(ev_buses=(3, 3)), "distinct"),
    (dict(end_time_s=-1.0), "end_time_s"),
    (dict(trip_band_hz=(61.5, 57.5)), "trip_band_hz"),
    (dict(trip_band_hz=(58.0,)), "trip_band_hz"),
], ids=["period", "quantum", "buses", "end", "band_order", "band_len"])
def test_bad_config(kw, match):
    with pytest.raises(GridSimError, match=match):
        GridSimConfig(**kw)


def test_leaving_the_trip_band_ends_the_run_at_that_frame(model):
    """A load step big enough to take the frequency out of a narrow band: the frame that
    leaves it is the run's last (``done``), counted in ``left_band_frame``; without a band
    the same run goes on."""
    def run(band):
        core = make_core(model, trip_band_hz=band)
        u = np.full(model.n_inputs, 400.0)
        seen = []
        while not core.done:
            answer(core, u)
            core.step()
            seen.append(np.abs(core.frame()[2] - 60.0).max())
        return core, np.array(seen)

    free, dev = run(())
    assert free.counters.left_band_frame == -1 and free.seq == free.config.n_frames - 1
    edge = 0.5 * dev.max()                       # a band the free run leaves half-way up
    core, _ = run((60.0 - edge, 60.0 + edge))
    first_out = int(np.argmax(dev > edge)) + 1   # frame seq k+1 follows step k
    assert core.counters.left_band_frame == first_out == core.seq
    assert core.seq < free.seq


@pytest.mark.parametrize("text, kind, args, t_ns", [
    ("trip_line 4 5 at 10.0", "trip_line", (4, 5), 10_000 * MS),
    ("trip_generator 38 at 2.5", "trip_generator", (38,), 2_500 * MS),
], ids=["line", "generator"])
def test_parse_event(text, kind, args, t_ns):
    assert parse_event(text) == GridEvent(t_ns, kind, args)


@pytest.mark.parametrize("text", ["trip_line 4 at 1", "explode 3 at 1", "trip_generator 38 at -1",
                                  "trip_generator 38 1.0"], ids=["arity", "kind", "negative", "no-at"])
def test_bad_event(text):
    with pytest.raises(GridSimError, match="expected"):
        parse_event(text)


def test_events_fire_at_the_first_frame_at_or_after_their_time(model):
    class Recording(LinearPlant):
        fired = []

        def apply_event(self, event):
            self.fired.append((event, self.t_ns))

    cfg = GridSimConfig(end_time_s=0.1, events=("trip_line 4 5 at 0.025",))
    plant = Recording(model, cfg.quantum_ns, cfg.frame_period_ns)
    core = GridSimCore(plant, cfg)
    zeros = np.zeros(model.n_inputs)
    while not core.done:
        answer(core, zeros)
        core.step()
    assert [e.kind for e, _ in plant.fired] == ["trip_line"]
    assert plant.fired[0][1] == 30 * MS
    assert core.counters.events == 1


def test_events_need_a_plant_that_has_them(model):
    with pytest.raises(GridSimError, match="no topology events"):
        make_core(model, events=("trip_line 4 5 at 1.0",))
