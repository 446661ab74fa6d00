"""Property-based tests (hypothesis) of grid_sim_node.core with the small synthetic LinearPlant.

Applied EV set-points and attack loads offered in any seq order, with NaN / inf values, wrong
sizes, any effect times and validities: the plant state stays finite, an input that is not
newer than the newest one taken (or answers a frame not yet published) is never applied,
and EV set-points nobody refreshes ramp monotonically to zero after their validity.
"""

import copy
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings, strategies as st

sys.path.insert(0, str(Path(__file__).resolve().parent))
import synthetic  # noqa: E402

from evshield_base import contract as ct  # noqa: E402
from grid_sim_node.core import GridSimConfig, GridSimCore, InputSchedule, LinearPlant  # noqa: E402

PROPS = settings(max_examples=200, deadline=None, database=None, derandomize=True,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

MODEL = synthetic.make_model()
PERIOD_NS = 10_000_000
QUANTUM_NS = 1_000_000
PLANT = LinearPlant(MODEL, QUANTUM_NS, PERIOD_NS)       # ZOH matrices made once, copied per run
N_EV, N_ATT = 2 * PLANT.n_ev, PLANT.n_attack
MS = 1_000_000


def make_core(timing, ramp_s, absent_after):
    # random inputs of any size: the trip band (which would end the run) is off here
    cfg = GridSimConfig(end_time_s=1000.0, input_timing=timing, expiry_ramp_s=ramp_s,
                        absent_after=absent_after, trip_band_hz=())
    return GridSimCore(copy.deepcopy(PLANT), cfg)


core_args = st.tuples(st.sampled_from(["average", "exact"]), st.sampled_from([0.0, 0.02, 0.05]),
                      st.integers(1, 3))


@st.composite
def offers(draw, source):
    """One input: (source, seq offset from the current frame, values, effect offsets, validity)."""
    n = N_EV if source == "ev" else N_ATT
    dseq = draw(st.integers(-4, 1))
    size = draw(st.sampled_from([n] * 6 + [0, n - 1, n + 1]))
    values = np.full(size, draw(st.floats(-300.0, 300.0)))
    if size and draw(st.integers(0, 3)) == 0:
        values[draw(st.integers(0, size - 1))] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
    offs = np.resize(np.array(draw(st.lists(st.integers(-20 * MS, 30 * MS), min_size=1,
                                            max_size=3))), n)
    validity = draw(st.one_of(st.none(), st.integers(-10 * MS, 200 * MS)))
    return source, dseq, values, offs, validity


ops = st.lists(st.one_of(offers("ev"), offers("att"), st.just(("step",))), max_size=40)


class Model:
    """Which inputs the core must take: finite, right size, not for a future frame, newer."""

    def __init__(self):
        self.newest = {"ev": -1, "att": -1}
        self.taken = {"ev": {0.0}, "att": {0.0}}   # values that may be in force

    def offer(self, core, source, inp):
        n = N_EV if source == "ev" else N_ATT
        ok = (inp.values.shape == (n,) and np.all(np.isfinite(inp.values))
              and inp.seq <= core.seq and inp.seq > self.newest[source])
        if ok:
            self.newest[source] = inp.seq
            self.taken[source].add(float(inp.values[0]))
        return ok


def apply(core, model, op, tag):
    if op[0] == "step":
        core.step(complete=core.answered())
        assert np.all(np.isfinite(core.plant._x)), "plant state not finite"
        assert np.all(np.isfinite(core.plant.freq_hz()))
        return
    source, dseq, values, offs, validity = op
    if values.size and np.all(np.isfinite(values)):
        values = values + tag                       # tell the inputs apart by their values
    seq = core.seq + dseq
    eff = core.t_ns + offs
    inp = ct.PlantInput(seq, seq * PERIOD_NS, eff, values, (),
                        None if validity is None else eff + validity)
    expected = model.offer(core, source, inp)
    got = (core.offer_ev if source == "ev" else core.offer_attack)(inp)
    assert got == (expected and seq == core.seq)
    assert core._newest_in["attack" if source == "att" else "ev"] == model.newest[source]


def check_in_force(core, model):
    for sched, source in ((core.ev, "ev"), (core.attack, "att")):
        stray = set(sched.current.tolist()) - model.taken[source]
        assert not stray, f"{source}: values of inputs never taken are in force: {stray}"


@PROPS
@given(core_args, ops, st.integers(0, 30))
def test_inputs_in_any_order_keep_the_plant_finite_and_old_inputs_unused(args, prefix, quiet):
    core, model = make_core(*args), Model()
    for i, op in enumerate(prefix):
        apply(core, model, op, tag=1000.0 * (i + 1))
        check_in_force(core, model)
    # no EV input any more: first let every queued input take effect (offsets <= 30 ms)
    for _ in range(4):
        apply(core, model, ("step",), 0.0)
    check_in_force(core, model)
    prev_eff = np.abs(core.ev.effective(core.t_ns))
    prev_plant = np.abs(core.plant._v[:N_EV])
    for _ in range(quiet):
        apply(core, model, ("step",), 0.0)
        eff = np.abs(core.ev.effective(core.t_ns))
        plant_in = np.abs(core.plant._v[:N_EV])
        assert np.all(eff <= prev_eff), "an expiring EV set-point grew"
        assert np.all(plant_in <= prev_plant), "the EV input applied to the plant grew"
        gone = ((core.ev.until != ct.NEVER_NS)
                & (core.t_ns - core.ev.until >= max(core.ev.ramp_ns, 1)))   # ns: past the ramp
        assert not eff[gone].any(), "EV set-point applied after its validity and ramp"
        prev_eff, prev_plant = eff, plant_in


@PROPS
@given(st.integers(0, np.iinfo(np.int64).max), st.integers(0, 10**12))
@example(effect_ns=np.iinfo(np.int64).max, t_ns=0)
def test_an_input_never_takes_effect_before_its_effect_time(effect_ns, t_ns):
    sched = InputSchedule(1, QUANTUM_NS)
    sched.offer(np.array([effect_ns], dtype=np.int64), np.array([1.0]))
    sched.apply_until(min(t_ns, effect_ns - 1))
    assert sched.current[0] == 0.0
