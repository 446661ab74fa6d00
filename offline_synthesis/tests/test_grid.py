"""GridCase: case data, stepping, linearization checked against the nonlinear simulation."""

import numpy as np
import pytest

from offline_synthesis.errors import CaseError, DimensionError
from offline_synthesis.grid import (ATTACK_BUSES, LOAD_BUSES, GridCase, count_evaluations,
                                    jit_available)
from offline_synthesis.modes import electromechanical_modes, inter_area_mode
from step_check import step_against_linear

DT_S = 0.01


@pytest.fixture(scope="module")
def grid():
    g = GridCase()
    g.init()
    return g


@pytest.fixture(scope="module")
def model(grid):
    return grid.linearize()


def test_case_loads_are_matpower(grid):
    assert grid.ev_buses == LOAD_BUSES
    by_bus = dict(zip(grid.ev_buses, grid.load_mw))
    assert by_bus[3] == pytest.approx(322.0)
    assert by_bus[4] == pytest.approx(500.0)
    assert by_bus[24] == pytest.approx(308.6)
    assert by_bus[29] == pytest.approx(283.5)
    assert grid.load_mw.sum() == pytest.approx(6150.13)


def test_model_shapes_and_stability(model):
    assert model.B.shape == (model.n_states, 2 * len(LOAD_BUSES))
    assert model.Bd.shape == (model.n_states, len(ATTACK_BUSES))
    assert model.C.shape == (10, model.n_states)
    assert np.linalg.eigvals(model.A).real.max() < 0
    assert model.input_names[:2] == ("P_EV3_MW", "Q_EV3_Mvar")


def test_attack_column_equals_ev_p_column(model):
    """An attack MW at bus 4 and an EV MW at bus 4 enter the same balance equation."""
    j_ev = model.input_names.index("P_EV4_MW")
    j_atk = model.disturbance_names.index("P_ATK4_MW")
    np.testing.assert_allclose(model.B[:, j_ev], model.Bd[:, j_atk], rtol=1e-12, atol=0)


def test_linear_matches_nonlinear_50mw_step_bus4(model):
    y_nl, rel_rms = step_against_linear(GridCase(), model, np.array([0.0, 50.0, 0.0, 0.0]),
                                        dt_s=DT_S)
    assert y_nl.min() < -0.01  # the step really moved the frequency
    assert rel_rms < 0.02


def test_ev_load_acts_like_attack_load():
    """+50 MW of EV load at bus 4 moves the grid like +50 MW of attack at bus 4."""
    runs = []
    for use_ev in (True, False):
        g = GridCase()
        g.init()
        p = np.zeros(len(g.ev_buses))
        if use_ev:
            p[g.ev_buses.index(4)] = 50.0
            g.set_ev(p, np.zeros_like(p))
        else:
            g.set_attack([0.0, 50.0, 0.0, 0.0])
        g.advance(2.0)
        runs.append(g.freq_hz())
    np.testing.assert_allclose(runs[0], runs[1], atol=1e-9)
    assert runs[0].max() < 60.0


def test_pss_flag_changes_the_model(model):
    g = GridCase(pss=False)
    g.init()
    no_pss = g.linearize()
    assert no_pss.A.shape != model.A.shape or not np.allclose(no_pss.A, model.A)


def test_inter_area_mode_involves_many_generators(grid, model):
    modes = electromechanical_modes(model, grid.gen_names)
    eigs = np.linalg.eigvals(model.A)
    for m in modes:
        assert np.min(np.abs(eigs - m.eigenvalue)) < 1e-8
        assert m.damping_ratio == pytest.approx(-m.eigenvalue.real / abs(m.eigenvalue))
    ia = inter_area_mode(modes)
    assert ia is not None
    assert len(ia.group_a) + len(ia.group_b) >= 5
    assert ia.group_a and ia.group_b


@pytest.mark.parametrize("kwargs, match", [
    (dict(ev_buses=(3, 99)), "no such bus"),
    (dict(attack_buses=(3, 3)), "repeated bus"),
    (dict(case_path="/nonexistent.xlsx"), "not found"),
    (dict(step_s=0.0), "positive"),
], ids=["unknown-bus", "repeated-bus", "missing-case", "zero-step"])
def test_bad_case_arguments(kwargs, match):
    with pytest.raises(CaseError, match=match):
        GridCase(**kwargs)


def test_bad_setpoints(grid):
    with pytest.raises(DimensionError, match="expected 4"):
        grid.set_attack([1.0, 2.0])
    with pytest.raises(ValueError, match="non-finite"):
        grid.set_attack([np.nan, 0, 0, 0])


def test_advance_requires_init():
    g = GridCase()
    with pytest.raises(CaseError, match="init"):
        g.advance(0.1)


def test_topic_contract_uses_the_case_loads(grid):
    """The ROS side's copy of the bus loads (no ANDES import there) matches the case."""
    contract = pytest.importorskip("evshield_base.contract")
    assert contract.EV_BUSES == grid.ev_buses
    np.testing.assert_allclose([contract.NE39_LOAD_MW[b] for b in grid.ev_buses], grid.load_mw)


def test_newton_tolerance_does_not_move_the_frequencies():
    """The default (loose, fast) Newton tolerance against a tight one, attack + EV action."""
    runs = []
    for tol in (None, 1e-7):
        g = GridCase() if tol is None else GridCase(newton_tol=tol)
        g.init()
        g.set_attack([200.0] * 4)
        y = []
        for k in range(300):
            p = np.zeros(len(g.ev_buses))
            p[:4] = -150.0 * np.sin(0.05 * k)
            g.set_ev(p, np.zeros_like(p))
            g.advance((k + 1) * DT_S)
            y.append(g.freq_hz())
        runs.append(np.array(y))
    assert np.abs(runs[1] - 60.0).max() > 0.05
    assert np.abs(runs[0] - runs[1]).max() < 1e-5


def test_line_trip_disturbs_and_settles():
    g = GridCase()
    g.init()
    g.advance(0.5)
    g.trip_line(4, 5)
    y = []
    for k in range(300):
        g.advance(0.5 + (k + 1) * DT_S)
        y.append(g.freq_hz() - 60.0)
    y = np.array(y)
    assert np.abs(y).max() > 1e-3  # the trip moved the machines
    assert np.abs(y).max() < 0.1
    with pytest.raises(CaseError, match="no in-service line"):
        g.trip_line(4, 5)


def test_generator_trip_of_a_pv_machine():
    g = GridCase()
    g.init()
    g.advance(0.2)
    g.trip_generator(38)
    g.advance(2.0)
    f = g.freq_hz()
    survivors = [i for i, n in enumerate(g.gen_names) if n != "G38"]
    assert np.all(f[survivors] < 60.0 - 0.01)  # lost generation: frequency falls
    with pytest.raises(CaseError, match="no in-service generator"):
        g.trip_generator(38)


def test_generator_39_trip_integrates_with_the_low_voltage_load_conversion():
    """Losing G39 leaves no constant-power solution at bus 39 (1,104 MW of load fed by two
    lines): the case loads below LOW_VOLTAGE_PU become impedances and the run goes on."""
    g = GridCase()
    g.init()
    g.advance(0.5)
    g.trip_generator(39)
    g.advance(4.0)
    f = g.freq_hz()
    assert np.all(np.isfinite(f))
    on = [i for i, n in enumerate(g.gen_names) if n != "G39"]
    assert np.all(f[on] < 60.0 - 0.05)                       # 866 MW lost: frequency falls
    i39 = g.gen_names.index("G39")
    assert f[on].min() <= f[i39] <= f[on].max()               # the tripped machine reads the COI
    assert g._low_v.any()                                     # some case loads were converted


def test_low_voltage_conversion_leaves_a_normal_run_unchanged(monkeypatch):
    """An 800 MW attack keeps every voltage above the limit: the same frequencies, to the bit,
    as a run that never converts a load."""
    from offline_synthesis import grid as grid_module

    def run():
        g = GridCase()
        g.init()
        g.advance(0.5)
        g.set_attack([200.0] * 4)
        g.advance(3.0)
        assert not g._low_v.any()
        return g.freq_hz()

    f = run()
    monkeypatch.setattr(grid_module, "LOW_VOLTAGE_PU", 0.0)
    assert np.array_equal(f, run())


def _attack_run(g: GridCase, feedback: bool, substeps: bool, n: int = 400):
    """Frequencies (n, n_gen) of 4 x 200 MW from t = 0.5 s, static or following the mean
    frequency (saturated, as attack 3), and residual evaluations per frame.  ``substeps``:
    every third frame in steps of 3 and 7 ms, with the EV set-points changed at each (the
    plant's ``input_timing: exact``)."""
    calls = count_evaluations(g)
    y = []
    for k in range(n):
        if k >= 50:
            df = float(np.mean(g.freq_hz())) - 60.0
            share = np.clip(-df / 0.05, -1.0, 1.0) + (0.25 if k < 60 else 0.0) if feedback else 1.0
            g.set_attack([200.0 * share] * 4)
        if substeps and k % 3 == 0:
            for ms in (3, 7):
                g.set_ev(np.full(len(g.ev_buses), 20.0 * np.sin(0.1 * k + ms)), np.zeros(len(g.ev_buses)))
                g.advance(k * DT_S + ms * 1e-3)
        g.advance((k + 1) * DT_S)
        y.append(g.freq_hz())
    return np.array(y), calls[0] / n


@pytest.mark.parametrize("feedback, substeps", [(False, False), (True, False), (False, True)],
                         ids=["static", "frequency_feedback", "static_substeps"])
def test_newton_step_without_line_search_matches_andes_own_step(feedback, substeps):
    """advance()'s Newton loop (ANDES's step without its line search) against ANDES's own
    ImplicitIter.step on the same case: the frequencies within 1e-5 Hz (issue 14's bound on
    a cheaper ANDES step), with fewer residual evaluations per step (the line search's
    backtracks before the attack), and no more where every step moves (sub-steps)."""
    ours, andes_own = GridCase(), GridCase()
    for g in (ours, andes_own):
        g.init()
    andes_own._itm_step = andes_own.system.TDS.itm_step
    f, evals = _attack_run(ours, feedback, substeps)
    f_ref, evals_ref = _attack_run(andes_own, feedback, substeps)
    assert np.abs(f_ref - 60.0).max() > 0.05                  # the attack moved the machines
    assert np.abs(f - f_ref).max() < 1e-5
    if substeps:
        assert evals <= evals_ref, (evals, evals_ref)
    else:
        assert evals < 0.95 * evals_ref, (evals, evals_ref)   # 3.1 against 3.5


def _step_trace(g: GridCase, fast: bool, events) -> tuple[np.ndarray, int]:
    """Frequencies, states and algebraic variables of a 300-frame run, 4 x 200 MW and
    EV set-points moving from frame 50 (``events``: frame -> callable(g), e.g. a trip);
    ``fast``: each step starts from the last step's residuals, and the frame's frequencies
    are read before the step is finished (as the plant publishes them); and how many steps
    started from those residuals."""
    g.init()
    g._reuse_residuals = fast
    started = [0]
    start = g._start_residuals

    def counted():
        started[0] += g._residuals_current and not g.system.TDS.custom_event
        start()

    g._start_residuals = counted
    out = []
    for k in range(300):
        if k in events:
            events[k](g)
        if k >= 50:
            g.set_attack([200.0] * 4)
            g.set_ev(np.full(len(g.ev_buses), 30.0 * np.sin(0.2 * k)), np.zeros(len(g.ev_buses)))
        g.advance((k + 1) * DT_S, defer_finish=fast)
        f = g.freq_hz()
        g.finish_step()
        out.append(np.concatenate([f, g.system.dae.x, g.system.dae.y]))
    return np.array(out), started[0]


@pytest.mark.parametrize("case, pss, events", [
    (None, None, {}),
    (None, None, {120: lambda g: g.trip_line(16, 17)}),
    ("ieee39_static_exciters.xlsx", False, {}),
], ids=["new_england", "line_trip", "static_exciters_on_limits"])
def test_step_from_the_last_residuals_is_bit_identical(case, pss, events):
    """A step starts from the residuals its start state already has (only the loads
    evaluated again, GridCase._start_residuals), and its own end (evaluation at the new
    state, GridCase.finish_step) comes after its frequencies are read: every frequency,
    state and algebraic variable the same to the bit as evaluating every model in every
    step, with a line trip, and in the stabilizer-less static-exciter case whose exciters
    sit on their limits (a pegged state's residuals are not reused); and most steps did
    start from them."""
    from offline_synthesis.grid import DEFAULT_CASE

    path = None if case is None else DEFAULT_CASE.parent / case
    full, _ = _step_trace(GridCase(path, pss=pss), False, events)
    reused, started = _step_trace(GridCase(path, pss=pss), True, events)
    assert np.array_equal(full, reused)
    assert np.abs(full[:, :10] - 60.0).max() > 0.02           # the run moved the machines
    assert started > (200 if case is None else 100), started


@pytest.mark.skipif(not jit_available(), reason="numba is not installed")
@pytest.mark.parametrize("case, pss", [(None, None), ("ieee39_static_exciters.xlsx", False)],
                         ids=["new_england", "static_exciters"])
def test_compiled_models_are_bit_identical(case, pss):
    """The models' functions compiled with numba (jit) give every frequency, state and
    algebraic variable of 300 steps under attack, with moving EV set-points, the same to the
    bit as ANDES's numpy functions; the compiled functions are numba's (one dispatcher per
    generated function, shared by every case of the process)."""
    from numba.core.dispatcher import Dispatcher

    from offline_synthesis.grid import DEFAULT_CASE

    path = None if case is None else DEFAULT_CASE.parent / case
    plain = GridCase(path, pss=pss, jit=False)
    compiled = [GridCase(path, pss=pss, jit=True) for _ in range(2)]
    jitted, _ = _step_trace(compiled[0], True, {})
    assert isinstance(compiled[0].system.GENROU.calls.f, Dispatcher)
    assert np.array_equal(_step_trace(plain, True, {})[0], jitted)
    assert not isinstance(plain.system.GENROU.calls.f, Dispatcher)
    assert np.array_equal(_step_trace(compiled[1], True, {})[0], jitted)
    assert compiled[1].system.GENROU.calls.f is compiled[0].system.GENROU.calls.f


ANDES_OWN = {"_VariableGather": lambda ss: ss.vars_to_models,      # what each part replaces
             "_Evaluation": lambda tds: tds.fg_update}


@pytest.mark.parametrize("part", list(ANDES_OWN))
@pytest.mark.parametrize("case, pss, events", [
    (None, None, {120: lambda g: g.trip_line(16, 17)}),
    ("ieee39_static_exciters.xlsx", False, {}),
], ids=["line_trip", "static_exciters_on_limits"])
def test_copy_and_evaluation_are_andes_own_to_the_bit(monkeypatch, case, pss, events, part):
    """GridCase's copy of the DAE's values into the models' variables (one np.take into a
    buffer the variables' arrays view, ``_VariableGather``) and its evaluation of the models
    (only those with something to do in each pass, ``_Evaluation``) each give every
    frequency, state and algebraic variable of 300 steps under attack the same to the bit
    as ANDES's own, with a line trip and in the static-exciter case on its limits; the
    variables do view the copy's buffers, and the evaluation skipped models."""
    import offline_synthesis.grid as grid_mod
    from offline_synthesis.grid import DEFAULT_CASE

    path = None if case is None else DEFAULT_CASE.parent / case
    ours = GridCase(path, pss=pss)
    trace, _ = _step_trace(ours, True, events)
    if part == "_VariableGather":
        plans = ours.system.vars_to_models.plans
        assert set(plans) == {"x", "y"}
        for code, (getters, addr, buf) in plans.items():
            assert addr.size > 0 and all(v.v.base is buf for v in getters if v.n > 0), code
    else:
        (models, passes), = ours.system.TDS.fg_update.plans.values()
        assert 0 < sum(map(len, passes)) < 5 * len(models)
    monkeypatch.setattr(grid_mod, part, ANDES_OWN[part])
    andes_own, _ = _step_trace(GridCase(path, pss=pss), True, events)
    assert np.array_equal(trace, andes_own)
    assert np.abs(andes_own[:, :10] - 60.0).max() > 0.02        # the run moved the machines


def test_residual_collection_is_andes_own_to_the_bit():
    """GridCase's collection of the models' residuals into dae.f and dae.g (one np.add.at
    over every variable) gives ANDES's own loop's sums to the bit, mid-run under attack,
    including a bus's several contributions; a broadcast value takes ANDES's loop."""
    from andes.system import System

    g = GridCase()
    _step_trace(g, True, {})
    ss = g.system
    ss.TDS.fg_update(models=ss.exist.pflow_tds)
    addr = ss._e_to_dae.addresses("g")
    assert addr.size > np.unique(addr).size                  # sums of several models
    ours = {}
    for name in ("f", "g"):
        ss.dae.__dict__[name][:] = 0.0
        ss._e_to_dae(name)
        ours[name] = ss.dae.__dict__[name].copy()
        ss.dae.__dict__[name][:] = 0.0
        System._e_to_dae(ss, name)
        assert np.array_equal(ours[name], ss.dae.__dict__[name])
    assert np.abs(ours["g"]).max() > 0
    var = ss._adders["g"][0]
    saved, var.e = var.e, np.float64(var.e[0])                 # a scalar: ANDES's loop
    ss.dae.g[:] = 0.0
    ss._e_to_dae("g")
    broadcast = ss.dae.g.copy()
    ss.dae.g[:] = 0.0
    System._e_to_dae(ss, "g")
    var.e = saved
    assert np.array_equal(broadcast, ss.dae.g)


def test_residual_reuse_refused_for_components_with_memory():
    """A model with a delay, a dead band or a sorted limiter that is switched on makes
    every step evaluate every model; the New England models qualify."""
    from types import SimpleNamespace

    from andes.core import discrete as d

    from offline_synthesis.grid import residuals_reusable

    def system(comp, name="X"):
        mdl = SimpleNamespace(class_name=name, discrete={"c": comp})
        return SimpleNamespace(exist=SimpleNamespace(pflow_tds={name: mdl}))

    u = SimpleNamespace(v=np.zeros(1))
    assert not residuals_reusable(system(d.Delay(u=u, mode="step", delay=1)))
    assert not residuals_reusable(system(d.Derivative(u=u)))
    assert not residuals_reusable(system(d.DeadBand(u=u, center=0.0, lower=-1.0, upper=1.0)))
    on = d.SortedLimiter(u=u, lower=u, upper=u, enable=True)
    assert not residuals_reusable(system(on))
    assert residuals_reusable(system(d.LessThan(u=u, bound=u)))
    g = GridCase()
    assert residuals_reusable(g.system)
    g.system.IEEEST.MODE.v[0] = 6                # the voltage derivative as input
    assert not residuals_reusable(g.system)


def test_andes_keeps_no_debug_log_file():
    """A case load leaves nothing in <tmp>/andes-*: no new folder, the ANDES logger has no
    file handler and makes no DEBUG records."""
    import logging
    import tempfile
    from pathlib import Path

    tmp = Path(tempfile.gettempdir())
    before = set(tmp.glob("andes-*"))
    GridCase()
    assert not set(tmp.glob("andes-*")) - before
    lg = logging.getLogger("andes")
    assert not any(isinstance(h, logging.FileHandler) for h in lg.handlers)
    assert not lg.isEnabledFor(logging.DEBUG)
