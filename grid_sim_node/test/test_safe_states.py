"""grid_sim core under faults: EV set-points that expire, absent sources, withheld frames, old
inputs never used, and the PMU faults it injects (sync loss, stale, out of range)."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import synthetic  # noqa: E402

from evshield_base import contract as ct  # noqa: E402
from evshield_base.faults import parse_faults  # noqa: E402
from grid_sim_node.core import GridSimConfig, GridSimCore, InputSchedule, LinearPlant  # noqa: E402

MS = 1_000_000


@pytest.fixture(scope="module")
def model():
    return synthetic.make_model()


def make_core(model, **kw):
    cfg = GridSimConfig(end_time_s=kw.pop("end_time_s", 3.0), **kw)
    return GridSimCore(LinearPlant(model, cfg.quantum_ns, cfg.frame_period_ns), cfg)


def ev_input(core, u, validity_ns=None, seq=None):
    n = u.size
    eff = np.full(n, core.t_ns, dtype=np.int64)
    until = None if validity_ns is None else eff + validity_ns
    return ct.PlantInput(core.seq if seq is None else seq, core.t_ns, eff, u, until_ns=until)


def attack_input(core, seq=None):
    q = core.plant.n_attack
    return ct.PlantInput(core.seq if seq is None else seq, core.t_ns, np.full(q, core.t_ns), np.zeros(q))


def test_schedule_holds_a_set_point_for_its_validity_then_ramps_it_to_zero():
    s = InputSchedule(2, MS, ramp_ns=100 * MS)
    s.offer(np.array([0, 0]), np.array([10.0, -4.0]), np.array([50 * MS, 50 * MS]))
    s.apply_until(0)
    got = [s.effective(t * MS)[0] for t in (0, 50, 100, 150, 200)]
    assert np.allclose(got, [10, 10, 5, 0, 0])
    # a re-sent set-point whose validity is over does not refresh the channel ...
    s.offer(np.array([120 * MS] * 2), np.array([10.0, -4.0]), np.array([60 * MS] * 2))
    s.apply_until(120 * MS)
    assert np.allclose(s.effective(130 * MS), [2.0, -0.8])
    # ... a fresh one does
    s.offer(np.array([140 * MS] * 2), np.array([3.0, 3.0]), np.array([400 * MS] * 2))
    s.apply_until(140 * MS)
    assert np.allclose(s.effective(300 * MS), [3.0, 3.0])


def test_plant_ev_input_expires_when_the_cms_stops_answering(model):
    core = make_core(model, expiry_ramp_s=0.2)
    u = np.full(core.ev.n, 30.0)
    for k in range(100):
        if k < 10:
            assert core.offer_ev(ev_input(core, u, validity_ns=100 * MS))
        core.offer_attack(attack_input(core))
        core.step(complete=k < 10)
    eff = [np.abs(core.ev.effective(t * 10 * MS)).max() for t in range(0, 100)]
    assert eff[9] == 30.0 and eff[19] == 30.0 and eff[40] == 0.0
    assert np.all(np.diff(eff) <= 1e-12)                      # never grows back
    assert core.counters.expired_ev_frames > 0


def test_absent_source_is_not_waited_for_until_it_answers_again(model):
    core = make_core(model, absent_after=3)
    u = np.zeros(core.ev.n)
    for k in range(5):
        core.offer_attack(attack_input(core))
        if k == 0:
            core.offer_ev(ev_input(core, u))
        waiting = not core.answered()
        core.step(complete=not waiting)
    # the CMS missed frames 1..3 (3 in a row): from then on the plant does not wait for it
    assert core.absent("ev")
    core.offer_attack(attack_input(core))
    assert core.answered()
    core.step()
    core.offer_ev(ev_input(core, u))                          # the restarted CMS answers
    assert not core.absent("ev")
    core.offer_attack(attack_input(core))
    core.step()
    assert not core.answered()                                # waited for again


def test_a_source_the_run_does_not_have_is_never_missing(model):
    """An open-loop run has no CMS bridge (sources ('attack',)): its frames without EV
    set-points are neither missing nor absent ones, and the EV inputs stay zero."""
    bare, full = make_core(model, sources=("attack",)), make_core(model, absent_after=3)
    for core in (bare, full):
        for _ in range(10):
            core.offer_attack(attack_input(core))
            core.step(complete=True)
    assert bare.counters.absent_ev_frames == 0 and not bare.absent("ev")
    assert full.counters.absent_ev_frames == 7 and full.absent("ev")
    assert np.all(bare.ev.effective(bare.t_ns) == 0.0)
    with pytest.raises(ValueError, match="sources must be among"):
        GridSimConfig(sources=("ev", "cms"))


def test_old_and_repeated_inputs_are_never_applied_and_withheld_frames_need_no_answer(model):
    core = make_core(model)
    for k in range(3):
        core.offer_ev(ev_input(core, np.full(core.ev.n, float(k))))
        core.offer_attack(attack_input(core))
        core.step()
    assert not core.offer_ev(ev_input(core, np.full(core.ev.n, 99.0), seq=1))   # older
    assert not core.offer_ev(ev_input(core, np.full(core.ev.n, 99.0), seq=2))   # repeat
    assert core.counters.old_inputs == 2
    core.offer_attack(attack_input(core))
    core.step(complete=False)
    assert np.all(core.ev.current == 2.0)
    core.withhold()
    assert core.answered() and core.counters.withheld_frames == 1


def test_pmu_faults_sync_loss_stale_and_out_of_range(model):
    faults = parse_faults([
        {"kind": "sync_loss", "generators": ["G31", 5], "offset_ms": 30, "from_s": 0.1, "to_s": 0.2},
        {"kind": "stale", "from_s": 0.3, "to_s": 0.35},
        {"kind": "out_of_range", "from_s": 0.5, "to_s": 0.52}])
    core = make_core(model, pmu_faults=faults)
    frames, truth = [], []
    u = np.linspace(-80, 80, core.ev.n)
    for k in range(60):
        truth.append(core.plant.freq_hz().copy())
        frames.append(core.frame())
        core.offer_ev(ev_input(core, u))
        core.offer_attack(attack_input(core))
        core.step()
    seq, t, f, stat = frames[15]
    synced = ct.synced_mask(stat)
    assert list(np.flatnonzero(~synced)) == [1, 5]
    np.testing.assert_array_equal(f[[1, 5]], truth[12][[1, 5]])            # 30 ms old values
    np.testing.assert_array_equal(f[synced], truth[15][synced])
    assert ct.check_pmu(f, stat) is None                                     # 2 of 10 unsynced: usable
    stale = [fr for fr in frames if 30 <= fr[0] < 35]
    assert {fr[1] for fr in stale} == {30 * 10 * MS}                        # stamp frozen
    assert all(np.array_equal(fr[2], stale[0][2]) for fr in stale)
    assert all(np.all(fr[2] == 70.0) for fr in frames[50:52])
    assert ct.check_pmu(frames[50][2], frames[50][3]) is ct.FrameReject.OUT_OF_RANGE
    assert core.counters.sync_loss_frames == 10 and core.counters.stale_frames == 5
