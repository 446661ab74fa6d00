"""A grid as an ANDES case: stepped simulation and linearization.

A :class:`GridCase` is the case data (a case file, :mod:`case_spec`: by default the New
England 39-bus ``case/ieee39_evshield.xlsx``, see ``case/README.md``) plus one controllable
constant-power EV load at each EV bus and one attack load at each attacked bus.  It serves two routines:

* nonlinear fixed-step simulation, advanced from Python with the EV and
  attack set-points changed between steps (:meth:`GridCase.advance`);
* linearization to a :class:`~offline_synthesis.linear.LinearModel`
  (:meth:`GridCase.linearize`).

Units at the interface: MW, Mvar, Hz, seconds.  ANDES works in per unit on
the 100 MVA system base; conversions happen here and nowhere else.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import numpy as np

from .case_spec import (NEW_ENGLAND, case_digest,  # noqa: F401 (case_digest: API)
                        quiet_andes_logging, resolve_case)
from .errors import CaseError, DimensionError
from .linear import LinearModel

#: Buses that carry a load in the New England case, its active loads (MW) and the default
#: attacked buses (paper, attacks 1-3): from the case file ``case/new_england.yaml``.
LOAD_BUSES = NEW_ENGLAND.load_buses
LOAD_MW: dict[int, float] = dict(NEW_ENGLAND.loads_mw)
ATTACK_BUSES = NEW_ENGLAND.attack_buses
#: System base, MVA.
S_BASE_MVA = 100.0
#: Nominal frequency, Hz.
F_NOMINAL_HZ = 60.0
#: Integration steps between Jacobian refreshes in :meth:`GridCase.advance`.
JACOBIAN_REFRESH_STEPS = 10
#: Bus voltage, pu, below which a case load is a constant impedance instead of a
#: constant power (low-voltage load conversion, as ``pq2z`` with ``PQ.vmin`` does
#: in ANDES's power flow and PQBRAK in PSS/E; ANDES's TDS has no such switch).
LOW_VOLTAGE_PU = 0.8
#: Load-model re-solves allowed per step before its modes are accepted.
LOAD_MODE_PASSES = 4

DEFAULT_CASE = NEW_ENGLAND.andes_case


def _quiet():
    """Context manager silencing ANDES's prints and progress bars."""
    return contextlib.redirect_stdout(io.StringIO())


def jit_available() -> bool:
    """Whether numba is installed, so ANDES can compile its models' generated functions
    (:class:`GridCase` ``jit``)."""
    import importlib.util

    return importlib.util.find_spec("numba") is not None


def _one_dispatcher_per_function() -> None:
    """Make ANDES keep one numba dispatcher per generated function for the whole process.

    ANDES reloads its generated code (``~/.andes/pycode``) for every System and wraps each
    function in a new ``numba.jit`` dispatcher, which loads its machine code from numba's
    disk cache again on first call: 0.8 s per System of New England.  The functions of
    every reload have the same code, so the dispatcher of the first is kept, keyed by the
    code object (which changes when ANDES generates the code again).  A process forked after
    a System was initialized (:mod:`evshield.forkserver`) inherits the compiled functions.
    """
    from andes.core.model import model as andes_model

    if hasattr(andes_model.to_jit, "kept"):
        return
    to_jit, kept = andes_model.to_jit, {}

    def one_per_function(func, parallel=False, cache=False, nopython=True):
        if func is None:
            return None
        key = (func.__module__, func.__qualname__, func.__code__, parallel, cache, nopython)
        if key not in kept:
            kept[key] = to_jit(func, parallel=parallel, cache=cache, nopython=nopython)
        return kept[key]

    one_per_function.kept = kept        # the dispatchers, by generated function
    andes_model.to_jit = one_per_function


def compile_models(cases=(None,)) -> None:
    """Initialize each of ``cases`` (:func:`case_spec.resolve_case` values; None: New
    England) once with ``jit``, so that numba has compiled their models' functions: into its
    disk cache on the first call on a machine (30 s for New England), and into this
    process's dispatchers, which every later :class:`GridCase` of the process (or of a
    process forked from it) uses.  Nothing happens without numba."""
    if not jit_available():
        return
    for case in cases:
        GridCase(case, jit=True).init()


class _ResidualCollector:
    """ANDES's ``System._e_to_dae`` (collect every model's equation values into ``dae.f`` and
    ``dae.g``) with one ``np.add.at`` per equation kind over all adding variables at once,
    instead of one per variable: 12 instead of 89 us per collection (54 variables), 3.6
    collections per step.

    ``np.add.at`` adds its elements in order, so concatenating the variables' addresses and
    values in ANDES's order adds the same numbers in the same order: the same sums to the
    bit.  The addresses are taken again whenever ANDES rebuilds its lists of variables
    (:meth:`andes.system.System.store_adder_setter`).  Values that do not line up with the
    addresses one to one (a scalar or a broadcast value) go through ANDES's own loop.
    """

    def __init__(self, ss):
        self.ss = ss
        self.plans: dict = {}           # equation kind -> (adders list, addresses)

    def addresses(self, name: str) -> np.ndarray:
        """The DAE addresses of the adding variables of ``name`` ('f' or 'g'; it has some), in
        order."""
        adders = self.ss._adders[name]
        plan = self.plans.get(name)
        if plan is None or plan[0] is not adders:
            addr = np.concatenate([np.asarray(v.a, dtype=np.intp).ravel() for v in adders])
            plan = self.plans[name] = (adders, addr)
        return plan[1]

    def __call__(self, eq_name=("f", "g")) -> None:
        ss = self.ss
        for name in ((eq_name,) if isinstance(eq_name, str) else eq_name):
            out, adders = ss.dae.__dict__[name], ss._adders[name]
            if adders:
                addr = self.addresses(name)
                try:
                    values = np.concatenate([v.e for v in adders])
                except ValueError:      # a 0-d value
                    values = None
                if values is not None and values.size == addr.size:
                    np.add.at(out, addr, values)
                else:
                    for var in adders:
                        np.add.at(out, var.a, var.e)
            for var in ss._setters[name]:
                np.put(out, var.a, var.e)


class _VariableGather:
    """ANDES's ``System.vars_to_models`` (copy the DAE's values into every variable whose value
    array is not a view of the DAE) with one ``np.take`` per kind instead of one fancy index
    per variable: 3 instead of 50 us per copy (New England: 66 algebraic and 3 state
    variables, 922 values), about 1.9 copies per step.

    The variables' value arrays (``var.v``) are made views of one buffer per kind, in
    ANDES's order, holding their present values, and every model that owns one has its
    cached input lists (the arrays its compiled functions are called with) refreshed; a copy
    is then one ``np.take`` of the concatenated addresses into the buffer: the same values.
    The plan is made again whenever ANDES rebuilds its lists of variables
    (:meth:`andes.system.System.store_adder_setter`); where a kind's variables do not all hold a
    1-D float array of their size, ANDES's own copy is used.  Installed as the system's
    ``vars_to_models`` after the time-domain initialization, which allocates the arrays.
    """

    def __init__(self, ss):
        self.ss = ss
        self.plans: dict = {}           # kind ('x', 'y') -> (getters list, addresses, buffer)

    def _plan(self, code: str):
        getters = self.ss._getters[code]
        plan = self.plans.get(code)
        if plan is not None and plan[0] is getters:
            return plan
        used = [v for v in getters if v.n > 0]
        if not all(isinstance(v.v, np.ndarray) and v.v.shape == (v.n,) and v.v.dtype == float
                   for v in used):
            plan = self.plans[code] = (getters, None, None)
            return plan
        addr = (np.concatenate([np.asarray(v.a, dtype=np.intp).ravel() for v in used])
                if used else np.zeros(0, dtype=np.intp))
        buf = np.empty(addr.size)
        owners, o = {}, 0
        for var in used:
            buf[o:o + var.n] = var.v
            var.v = buf[o:o + var.n]
            o += var.n
            owners[id(var.owner)] = var.owner
        for mdl in owners.values():
            mdl.refresh_inputs()
            mdl.refresh_inputs_arg()
        plan = self.plans[code] = (getters, addr, buf)
        return plan

    def __call__(self) -> None:
        plans = [(code, self._plan(code)) for code in ("y", "x")]
        if any(plan[1] is None for _, plan in plans):
            type(self.ss).vars_to_models(self.ss)   # ANDES's own copy (it fills the views too)
            return
        for code, (_, addr, buf) in plans:
            np.take(self.ss.dae.__dict__[code], addr, out=buf)


class _Evaluation:
    """ANDES's ``TDS.fg_update`` (one evaluation of every model: variable services,
    limiters, ``f``, equation-dependent limiters, ``g``, then the residuals into the DAE)
    calling only the models that have something to do in each pass.

    ANDES calls each pass's method on every model through ``System.call_models``, which also
    builds a dictionary of their returns: on New England 5 passes over 13 models, of which
    1, 7, 5, 2 and 11 have variable services, variable-checked limiters, differential
    equations, equation-checked limiters and algebraic equations.  Which ones do is fixed
    by each model's definition (its generated functions, numeric flags and discrete
    components), so it is taken once per set of models; each model's own method is the
    same call ANDES makes, in the same order.  Installed as the ``TDS`` object's
    ``fg_update`` after the initialization (whose ``init=True`` evaluation, and the saving
    of call statistics, take ANDES's own).
    """

    def __init__(self, tds):
        self.tds = tds
        self.plans: dict = {}           # id(models) -> (models, passes)

    @staticmethod
    def _passes(models) -> tuple[list, ...]:
        def numeric(m, flag):
            return getattr(m.flags, flag) is True or any(getattr(b.flags, flag) is True
                                                          for b in m.blocks.values())
        mdls = list(models.values())
        return ([m for m in mdls if len(m.services_var)],
                [m for m in mdls if any(d.has_check_var for d in m.discrete.values())],
                [m for m in mdls if callable(m.calls.f) or numeric(m, "f_num")],
                [m for m in mdls if any(d.has_check_eq for d in m.discrete.values())],
                [m for m in mdls if callable(m.calls.g) or numeric(m, "g_num")])

    def __call__(self, models, init=False) -> None:
        tds = self.tds
        ss = tds.system
        if init or ss.runtime.save_stats:
            return type(tds).fg_update(tds, models, init=init)
        plan = self.plans.get(id(models))
        if plan is None or plan[0] is not models:
            plan = self.plans[id(models)] = (models, self._passes(models))
        services, var_limiters, f_models, eq_limiters, g_models = plan[1]
        dae = ss.dae
        dae.clear_fg()
        for m in services:
            m.s_update_var()
        niter, err = tds.niter, tds.mis[-1]
        for m in var_limiters:
            m.l_update_var(dae_t=dae.t, niter=niter, err=err)
        for m in f_models:
            m.f_update()
        for m in eq_limiters:
            m.l_check_eq(init=False, niter=niter)
        for m in g_models:
            m.g_update()
        ss.fg_to_dae()


def residuals_reusable(ss) -> bool:
    """Whether the models of ANDES system ``ss`` let a step start from the last step's
    residuals (:meth:`GridCase._start_residuals`): each discrete component of theirs must
    give the same flags when evaluated again at the same state and a later time.

    True where every one is memoryless (limiters, anti-windup limiters, comparisons,
    switchers; sorted limiters switched off).  A derivative remembers the last step: it
    qualifies only in the stabilizers that do not use it (``IEEEST`` with ``MODE`` other
    than 6, bus voltage derivative), where its output is multiplied by a zero switch.
    Dead bands and rate limiters (which are limiters with memory), delays, averages,
    samplers, selectors and shunt adjusters do not.
    """
    from andes.core import discrete as d

    memoryless = (d.LessThan, d.IsEqual, d.Limiter, d.Switcher)
    for mdl in ss.exist.pflow_tds.values():
        for comp in mdl.discrete.values():
            if isinstance(comp, d.SortedLimiter):
                if comp.enable:
                    return False
            elif isinstance(comp, d.Derivative):
                if not (mdl.class_name == "IEEEST" and np.all(mdl.MODE.v != 6)):
                    return False
            elif isinstance(comp, (d.DeadBand, d.RateLimiter)) or not isinstance(comp, memoryless):
                return False
    return True


def count_evaluations(grid: "GridCase") -> list[int]:
    """Count the evaluations of every model (ANDES's ``TDS.fg_update``) ``grid`` makes from
    now on, its own Newton loop's and ANDES's; returns the counter, a one-element list
    (tests and benchmarks)."""
    tds = grid.system.TDS
    calls = [0]
    fg_update = tds.fg_update

    def counted(*args, **kwargs):
        calls[0] += 1
        return fg_update(*args, **kwargs)

    tds.fg_update = counted
    return calls


def generator_names(buses) -> tuple[str, ...]:
    """``G<bus>`` per machine, in order; a second machine at a bus is ``G<bus>_2``, and so on."""
    seen: dict[int, int] = {}
    names = []
    for b in buses:
        k = seen[int(b)] = seen.get(int(b), 0) + 1
        names.append(f"G{int(b)}" if k == 1 else f"G{int(b)}_{k}")
    return tuple(names)


class GridCase:
    """A grid case with EV and attack loads, for simulation and linearization.

    Parameters
    ----------
    case_path : path, str or CaseSpec, optional
        The grid (:func:`case_spec.resolve_case`): a case name (``new_england``, ``npcc``,
        ``wecc``), a case file (.yaml), or an ANDES case file of the New England grid;
        default: New England.
    pss : bool, optional
        Keep the power system stabilizers in service (``False``: case study 1); default:
        the case file's ``pss``.
    ev_buses : sequence of int, optional
        Buses with a controllable EV load; default: the case file's.
    attack_buses : sequence of int, optional
        Buses with an attack load; default: the case file's.
    step_s : float
        Integration step of :meth:`advance`, seconds.
    jit : bool, optional
        Compile the models' equations, Jacobians and services with numba (ANDES
        ``runtime.numba``, cached on disk beside ANDES's generated code); default: when
        numba is installed (:func:`jit_available`).  The same numbers to the bit (1,500
        steps under attack 1, ``test_grid.py``) at 0.78 instead of 0.94-1.1 ms before the
        frame and 1.5 instead of 1.9-2.2 ms per step; the first compilation takes 30 s.
    newton_tol : float
        Newton convergence tolerance of each step (largest increment, pu).
        ANDES's default 1e-4 costs 2.95 iterations per step here; 1e-3 costs
        2.5 and moves the frequencies by < 1e-5 Hz against 1e-7 under an
        800 MW attack with +-150 MW of EV action (``test_grid.py`` checks it).

    Notes
    -----
    Every EV and attack load is an extra ANDES ``PQ`` device with zero
    initial power, converted to constant power in time-domain simulation
    (``p2p = q2q = 1``).  The case loads become constant impedances below
    :data:`LOW_VOLTAGE_PU` (see :meth:`_step`); above it, which is every
    scenario that keeps the voltages up, the results are unchanged.
    Without that setting ANDES turns loads into constant impedances at
    ``t = 0`` and silently ignores later changes of their power.
    """

    def __init__(self, case_path=None, *, pss: bool | None = None, ev_buses=None,
                 attack_buses=None, step_s: float = 0.01, jit: bool | None = None,
                 newton_tol: float = 1e-3):
        import andes

        quiet_andes_logging()
        #: The case file (:class:`case_spec.CaseSpec`).
        self.spec = spec = resolve_case(case_path)
        self.case_path = spec.andes_case
        if not self.case_path.is_file():
            raise CaseError(f"grid case not found: {self.case_path}")
        self.pss = spec.pss if pss is None else bool(pss)
        self.ev_buses = tuple(int(b) for b in (spec.ev_buses if ev_buses is None else ev_buses))
        self.attack_buses = tuple(int(b) for b in (spec.attack_buses if attack_buses is None
                                                   else attack_buses))
        if not step_s > 0:
            raise CaseError(f"step_s must be positive, got {step_s}")
        self.step_s = float(step_s)

        ss = spec.load_andes()
        if spec.checked:
            spec.check_against(ss)
        if not ss.GENROU.n:
            raise CaseError(f"{self.case_path.name}: no GENROU machine (the PMUs measure GENROU "
                            "rotor speeds)")
        bus_ids = set(int(b) for b in ss.Bus.idx.v)
        for name, buses in (("ev_buses", self.ev_buses), ("attack_buses", self.attack_buses)):
            unknown = sorted(set(buses) - bus_ids)
            if unknown:
                raise CaseError(f"{name}: no such bus in the case: {unknown}")
            if len(set(buses)) != len(buses):
                raise CaseError(f"{name}: repeated bus in {list(buses)}")
        for bus in self.ev_buses:
            ss.add("PQ", dict(idx=f"EV_{bus}", name=f"EV_{bus}", bus=bus, p0=0.0, q0=0.0))
        for bus in self.attack_buses:
            ss.add("PQ", dict(idx=f"ATK_{bus}", name=f"ATK_{bus}", bus=bus, p0=0.0, q0=0.0))
        ss.PQ.config.p2p = 1.0
        ss.PQ.config.p2i = 0.0
        ss.PQ.config.p2z = 0.0
        ss.PQ.config.q2q = 1.0
        ss.PQ.config.q2i = 0.0
        ss.PQ.config.q2z = 0.0
        ss.PQ.config.pq2z = 0
        ss.TDS.config.no_tqdm = 1
        ss.TDS.config.save_every = 0
        ss.TDS.config.criteria = 0
        ss.TDS.config.tol = float(newton_tol)
        # ANDES accepts a step as converged when its Newton increments alternate
        # (anti-windup limiters flipping, "chattering") after chatter_iter
        # iterations, even with large increments: the algebraic outputs then keep
        # unlimited values (a SEXS field voltage of 16 pu against EMAX = 7 while the
        # limited state sat at 7).  Never accepting it sends such steps to the
        # step halving of advance() instead.
        ss.TDS.config.chatter_iter = ss.TDS.config.max_iter + 1
        if not self.pss:
            ss.IEEEST.u.v[:] = [0] * ss.IEEEST.n
        #: whether the models' functions are compiled with numba (``jit``)
        available = jit_available()
        self.jit = available if jit is None else bool(jit)
        if self.jit and not available:
            raise CaseError("jit=True needs numba, which is not installed")
        if self.jit:
            _one_dispatcher_per_function()
        ss.runtime.numba = int(self.jit)
        with _quiet():
            ss.setup()
        ss._e_to_dae = _ResidualCollector(ss)
        self.system = ss

        pq_idx = list(ss.PQ.idx.v)
        self._ev_uid = np.array([pq_idx.index(f"EV_{b}") for b in self.ev_buses], dtype=int)
        self._atk_uid = np.array([pq_idx.index(f"ATK_{b}") for b in self.attack_buses], dtype=int)
        load_p = {int(b): p for b, p, i in zip(ss.PQ.bus.v, ss.PQ.p0.v, pq_idx)
                  if not str(i).startswith(("EV_", "ATK_"))}
        #: Base load of each EV bus, MW (0 where the bus has no load).
        self.load_mw = np.array([load_p.get(b, 0.0) * S_BASE_MVA for b in self.ev_buses])
        #: Generator names in output order: ``G<bus>``, the k-th further machine at a bus
        #: ``G<bus>_<k+1>``.
        self.gen_names = generator_names(ss.GENROU.bus.v)
        #: Identity of the case file and options (hex), recorded in gain files.
        self.case_hash = spec.digest(pss=self.pss, ev_buses=self.ev_buses)
        self._initialized = False

    # ------------------------------------------------------------------ set-up
    def init(self) -> None:
        """Solve the power flow and initialize the time-domain simulation at t = 0."""
        ss = self.system
        with _quiet():
            ss.PFlow.run()
        if not ss.PFlow.converged:
            raise CaseError("power flow did not converge")
        with _quiet():
            ss.TDS.init()
        if not ss.TDS.initialized:
            raise CaseError("time-domain initialization failed")
        self._ppf0 = ss.PQ.Ppf.v.copy()
        self._qpf0 = ss.PQ.Qpf.v.copy()
        # the impedance part carries the low-voltage conversion only: with
        # Req = Xeq = 0 unless a load is converted, P = Ppf + Req v^2 = Ppf
        ss.PQ.Req.v[:] = 0.0
        ss.PQ.Xeq.v[:] = 0.0
        ss.PQ.config.p2z = 1.0
        ss.PQ.config.q2z = 1.0
        ss.PQ.refresh_inputs()
        ss.PQ.refresh_inputs_arg()
        #: case loads (not EV or attack loads) and their bus-voltage addresses
        self._base_uid = np.array([k for k, i in enumerate(ss.PQ.idx.v)
                                   if not str(i).startswith(("EV_", "ATK_"))], dtype=int)
        self._base_vaddr = np.asarray(ss.PQ.v.a)[self._base_uid]
        self._low_v = np.zeros(self._base_uid.size, dtype=bool)
        self._omega_addr = ss.GENROU.omega.a.copy()
        self._steps = 0
        #: whether every model's residuals (``var.e``) and ``dae.f`` are those of the
        #: present state, so that a step may start from them (:meth:`_start_residuals`)
        self._residuals_current = False
        #: whether the case's models allow that at all (:func:`residuals_reusable`)
        self._reuse_residuals = residuals_reusable(ss)
        #: a converged step whose end (:meth:`finish_step`) is still to be done
        self._unfinished = False
        #: (step size and residual scale, KLU numeric factorization) of ``TDS.Ac``
        self._factors = None
        # the frequencies may be read before that only if no limiter can peg a rotor speed
        pegged = {int(a) for item in ss.antiwindups for a in np.atleast_1d(item.state.a)}
        self._may_defer = not pegged & {int(a) for a in self._omega_addr}
        ss.vars_to_models = _VariableGather(ss)
        ss.vars_to_models()
        ss.TDS.fg_update = _Evaluation(ss.TDS)
        self._initialized = True

    def _require_init(self):
        if not self._initialized:
            raise CaseError("GridCase.init() has not been called")

    # ------------------------------------------------------------- simulation
    @property
    def t_s(self) -> float:
        """Current simulation time, seconds."""
        return float(self.system.dae.t)

    def set_ev(self, p_mw, q_mvar) -> None:
        """Set the EV loads (positive = more charging load).

        Parameters
        ----------
        p_mw : (n_ev,) array_like
            Active power of each EV load, MW, in :attr:`ev_buses` order.
        q_mvar : (n_ev,) array_like
            Reactive power, Mvar.
        """
        self._require_init()
        self.finish_step()
        p = self._vector("p_mw", p_mw, len(self.ev_buses))
        q = self._vector("q_mvar", q_mvar, len(self.ev_buses))
        pq = self.system.PQ
        pq.Ppf.v[self._ev_uid] = self._ppf0[self._ev_uid] + p / S_BASE_MVA
        pq.Qpf.v[self._ev_uid] = self._qpf0[self._ev_uid] + q / S_BASE_MVA

    def set_attack(self, p_mw) -> None:
        """Set the attack loads, MW per attacked bus (positive = more load)."""
        self._require_init()
        self.finish_step()
        p = self._vector("p_mw", p_mw, len(self.attack_buses))
        pq = self.system.PQ
        pq.Ppf.v[self._atk_uid] = self._ppf0[self._atk_uid] + p / S_BASE_MVA

    @staticmethod
    def _vector(name, v, n):
        arr = np.asarray(v, dtype=float).reshape(-1)
        if arr.shape != (n,):
            raise DimensionError(f"{name}: expected {n} values, found {arr.size}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name}: non-finite value")
        return arr

    def advance(self, t_end_s: float, defer_finish: bool = False) -> None:
        """Integrate the nonlinear DAE from :attr:`t_s` to ``t_end_s``.

        Implicit trapezoidal steps of :attr:`step_s` (the last one shortened
        to land on ``t_end_s`` exactly), driven directly rather than through
        ``TDS.run`` (whose per-call set-up costs more than a step); a step
        that does not converge is retried at half size, down to 1/64 of it.
        The Jacobian is refreshed every :data:`JACOBIAN_REFRESH_STEPS` steps.

        Parameters
        ----------
        t_end_s : float
            Time to integrate to, s.
        defer_finish : bool
            Leave the end of the last step (:meth:`finish_step`) to the caller: the state
            and :meth:`freq_hz` are final, and the caller can publish them first.  Every
            other method finishes the step before it reads or changes the case.

        Raises
        ------
        CaseError
            If the integration fails.
        """
        self._require_init()
        ss = self.system
        tds, dae = ss.TDS, ss.dae
        models = ss.exist.pflow_tds
        while t_end_s - dae.t > 1e-9:
            self.finish_step()
            h = min(self.step_s, t_end_s - dae.t)
            self._steps += 1
            for _ in range(7):
                tds.h = h
                dae.t += h
                if self._step():
                    break
                dae.t -= h
                h *= 0.5
                dae.x[:] = tds.x0
                dae.y[:] = tds.y0
                ss.vars_to_models()
            else:
                raise CaseError(f"integration failed at t = {float(dae.t):.4f} s")
        if not (defer_finish and self._may_defer):
            self.finish_step()

    def finish_step(self) -> None:
        """End the last converged step: copy its state into the models, evaluate every model
        there (the residuals the next step starts from), the observables and the switches
        due, and the Jacobians when the next step is one that refreshes them.

        Nothing of the step's state depends on it but anti-windup limiters' pegs, which
        ANDES applies with the evaluation (never to a rotor speed: :meth:`advance` does not
        defer this otherwise).  In the control room the plant publishes the frame first and
        does this while the frame travels (``grid_sim_node``): 0.65 ms of a 1.9 ms step off
        the lock-step chain.  A no-op when there is nothing to finish.
        """
        if not self._unfinished:
            return
        self._unfinished = False
        ss = self.system
        tds, models = ss.TDS, ss.exist.pflow_tds
        ss.vars_to_models()
        tds.niter -= 1              # as the Newton loop's own last evaluation sees it
        tds.fg_update(models=models)
        tds.niter += 1
        # the next step may start from these residuals unless an anti-windup limiter pegged
        # a state (its residuals were taken before the peg) or the limiters were locked
        # against chattering (ANDES: after 4 iterations)
        self._residuals_current = (self._reuse_residuals and tds.niter <= 4
                                   and not any(item.x_set for item in ss.antiwindups))
        ss.b_update(models)
        if tds.do_switch():
            self._residuals_current = False
        if (self._steps + 1) % JACOBIAN_REFRESH_STEPS == 0:
            self._refresh_jacobian()        # the next step's, ahead of it

    def _refresh_jacobian(self) -> None:
        """Evaluate the Jacobians at the present state; the next solve factorizes them.

        ANDES reuses the t = 0 Jacobian until a step fails; a fresher one every
        :data:`JACOBIAN_REFRESH_STEPS` steps saves about one Newton iteration per step
        (profiled: -25 % time)."""
        ss = self.system
        ss.j_update(models=ss.exist.pflow_tds)
        ss.TDS.solver.worker.factorize = True
        self._factors = None

    def _newton_increment(self, g_scale: float) -> np.ndarray:
        """Solve the step's Newton system for the increment (ANDES's ``TDS.Ac`` and ``qg``).

        The matrix depends on the Jacobians and the step size only, so it and its KLU
        factorization are kept until either changes: the same factors, and the same
        increment to the bit, as building and factorizing it again in every iteration as
        ANDES does (0.1 ms of each iteration here).  Other linear solvers than KLU go through
        ANDES.  A singular matrix gives NaN (the step is then halved).
        """
        from kvxopt import matrix

        from andes.linsolvers.suitesparse import KLUSolver

        tds, dae = self.system.TDS, self.system.dae
        worker = tds.solver.worker
        key = (tds.h, g_scale)
        if not isinstance(worker, KLUSolver):
            tds.Ac = tds.method.calc_jac(tds, g_scale * dae.gx, g_scale * dae.gy)
            return np.asarray(tds.solver.solve(tds.Ac, matrix(tds.qg))).ravel()
        if self._factors is None or self._factors[0] != key or worker.factorize:
            tds.Ac = tds.method.calc_jac(tds, g_scale * dae.gx, g_scale * dae.gy)
            if worker.factorize or worker.F is None:
                worker.F = worker._symbolic(tds.Ac)
                worker.factorize = False
            try:
                try:
                    numeric = worker._numeric(tds.Ac, worker.F)
                except ValueError:          # the pattern changed: analyse it again
                    worker.F = worker._symbolic(tds.Ac)
                    numeric = worker._numeric(tds.Ac, worker.F)
            except ArithmeticError:         # singular
                self._factors = None
                return np.full(dae.n + dae.m, np.nan)
            self._factors = (key, numeric)
        b = matrix(tds.qg)
        worker._solve(tds.Ac, worker.F, self._factors[1], b)
        return np.ravel(b)

    def _step(self) -> bool:
        """One trapezoid step with the case loads' low-voltage conversion.

        A case load is a constant power at or above :data:`LOW_VOLTAGE_PU` and,
        below it, the impedance that draws that power at :data:`LOW_VOLTAGE_PU`
        (continuous at the limit).  A converged step is re-solved if its
        voltages call for other load modes.  A step with no solution with the
        present modes (constant power past the network's loadability, e.g.
        losing the generator at bus 39) converts loads one by one, lowest
        voltage first as seen in a step with every case load an impedance at
        its present voltage, until it converges.  Returns whether it converged.
        """
        dae = self.system.dae
        if self._itm_step():
            return self._settle_load_modes()
        modes = self._low_v.copy()
        self._set_load_modes(np.ones_like(modes), v_pu=dae.y[self._base_vaddr])
        if self._base_uid.size and self._itm_step():
            order = np.argsort(dae.y[self._base_vaddr])
            self._restore_step()
            low = modes.copy()
            for k in order:
                if low[k]:
                    continue
                low[k] = True
                self._set_load_modes(low)
                if self._itm_step():
                    return self._settle_load_modes()
        self._set_load_modes(modes)
        return False

    def _settle_load_modes(self) -> bool:
        """Re-solve a converged step until the load modes match its voltages."""
        for _ in range(LOAD_MODE_PASSES):
            want = self.system.dae.y[self._base_vaddr] < LOW_VOLTAGE_PU
            if np.array_equal(want, self._low_v):
                break
            prev = self._low_v.copy()
            self._restore_step()
            self._set_load_modes(want)
            if not self._itm_step():
                # e.g. a converted load whose voltage is back above the limit but
                # cannot be a constant power yet: keep the modes that converged
                self._set_load_modes(prev)
                return self._itm_step()
        return True

    def _itm_step(self) -> bool:
        """One implicit trapezoid step of ``TDS.h`` by Newton's method; returns whether it converged.

        ANDES's ``ImplicitIter.step`` (same start, Jacobian refreshes, residuals, anti-windup
        resets and tolerance on the largest increment) without its line search, which ANDES
        2.0 enables: where the residual is already at rounding level (nothing moves, e.g.
        before an attack) its merit test never passes and it spent three more residual
        evaluations per step.  A step that does not converge is halved by :meth:`advance`
        instead.  The default run's inputs replayed: 2.11 residual evaluations per step
        against 2.60 (-13 % stepping time); frequencies within 1e-5 Hz of ANDES's step, also
        with exciters on their limits (``tests/test_grid.py``,
        ``tests/test_static_exciter_case.py``).  Starting Newton from an extrapolation of the
        last steps saved another 8 % but let the stabilizer-less static-exciter case's field
        voltages past their limits (0.10 pu), so it is not done.  On failure the step's start
        is restored.
        """
        ss = self.system
        tds, dae = ss.TDS, ss.dae
        models = ss.exist.pflow_tds
        tds.niter = 0
        tds.converged = False
        tds.mis, tds.mis_inc = [1], [1]
        tds.x0[:] = dae.x
        tds.y0[:] = dae.y
        tds.f0[:] = dae.f
        self._start_residuals()
        g_scale = tds.config.g_scale * tds.h if tds.config.g_scale > 0 else 1.0
        while True:
            if (dae.t == 0 or tds.custom_event or not tds.last_converged
                    or (tds.niter > 4 and (tds.niter + 1) % 3 == 0)
                    or dae.t - tds._last_switch_t < 0.1):
                self._refresh_jacobian()
            tds.qg[:dae.n] = tds.method.calc_q(dae.x, dae.f, dae.Tf, tds.h, tds.x0, tds.f0)
            for item in ss.antiwindups:
                for key, _, eqval in item.x_set:
                    np.put(tds.qg, key, eqval)
            tds.qg[dae.n:] = g_scale * dae.g
            inc = self._newton_increment(g_scale)
            if np.isnan(inc).any():
                break
            if tds.config.reset_tiny:
                inc[np.abs(inc) < tds.tol_zero] = 0.0
            mis = float(np.abs(inc).max())
            mis_qg = float(np.abs(tds.qg).max())
            if tds.niter == 0:
                tds.mis[0], tds.mis_inc[0] = mis_qg, mis
            else:
                tds.mis.append(mis_qg)
                tds.mis_inc.append(mis)
            dae.x -= inc[:dae.n]
            dae.y -= inc[dae.n:dae.n + dae.m]
            if mis <= tds.config.tol:
                tds.niter += 1
                tds.converged = True
                self._unfinished = True     # the models' copy and last evaluation: finish_step
                break
            ss.vars_to_models()
            tds.fg_update(models=models)
            tds.niter += 1
            if tds.niter > tds.config.max_iter or (mis > 1e6 and mis > 1e6 * tds.mis[0]):
                break
        if not tds.converged:
            self._restore_step()
        tds.last_converged = tds.converged
        return tds.converged

    def _start_residuals(self) -> None:
        """The residuals a step starts from: those of its start state with the present inputs.

        The start state is the last step's converged state, where that step's Newton loop
        last evaluated every model.  Between steps only the loads' powers change
        (:meth:`set_ev`, :meth:`set_attack`), and only the ``PQ`` model's equations read
        them, so when those residuals are current only ``PQ`` is evaluated again and the
        algebraic residuals are collected anew: about 0.1 ms against ANDES's 0.65 ms for
        every model, one of the 2.1 evaluations of a step.  The result is the same to the
        bit (``tests/test_grid.py``).  Anything else (a restored or halved step, a switch,
        a trip, a load-mode change) makes them stale and the step evaluates every model.
        """
        ss = self.system
        tds, dae = ss.TDS, ss.dae
        if not self._residuals_current or tds.custom_event:
            tds.fg_update(models=ss.exist.pflow_tds)
            return
        pq = ss.PQ
        pq.s_update_var()
        pq.l_update_var(dae_t=dae.t, niter=tds.niter, err=tds.mis[-1])
        pq.g_update()
        dae.g[:] = 0.0
        ss._e_to_dae("g")
        ss.g_islands()

    def _restore_step(self) -> None:
        ss = self.system
        self._residuals_current = self._unfinished = False
        ss.dae.x[:] = ss.TDS.x0
        ss.dae.y[:] = ss.TDS.y0
        ss.dae.f[:] = ss.TDS.f0
        ss.vars_to_models()

    def _set_load_modes(self, low, v_pu=None) -> None:
        """Case loads with ``low`` set become impedances (at ``v_pu``, default the limit)."""
        low = np.asarray(low, dtype=bool)
        pq, k = self.system.PQ, self._base_uid
        v2 = (np.full(k.size, LOW_VOLTAGE_PU) if v_pu is None else np.asarray(v_pu)) ** 2
        pq.Ppf.v[k] = np.where(low, 0.0, self._ppf0[k])
        pq.Qpf.v[k] = np.where(low, 0.0, self._qpf0[k])
        pq.Req.v[k] = np.where(low, self._ppf0[k] / v2, 0.0)
        pq.Xeq.v[k] = np.where(low, self._qpf0[k] / v2, 0.0)
        if not np.array_equal(low, self._low_v) or v_pu is not None:
            self.system.TDS.custom_event = True  # fresh Jacobian in every iteration
        self._low_v = low.copy() if v_pu is None else self._low_v

    def trip_line(self, bus_a: int, bus_b: int) -> None:
        """Open every in-service line between ``bus_a`` and ``bus_b`` from now on."""
        ss = self.system
        idx = [i for i, a, b, u in zip(ss.Line.idx.v, ss.Line.bus1.v, ss.Line.bus2.v, ss.Line.u.v)
               if {int(a), int(b)} == {int(bus_a), int(bus_b)} and u]
        if not idx:
            raise CaseError(f"no in-service line between buses {bus_a} and {bus_b}")
        self._trip("Line", idx)

    def trip_generator(self, bus: int) -> None:
        """Take the generator at ``bus`` out of service from now on."""
        ss = self.system
        idx = [i for i, b, u in zip(ss.GENROU.idx.v, ss.GENROU.bus.v, ss.GENROU.u.v)
               if int(b) == int(bus) and u]
        if not idx:
            raise CaseError(f"no in-service generator at bus {bus}")
        self._trip("GENROU", idx)

    def _trip(self, model: str, idx: list) -> None:
        """Switch devices off like ANDES's Toggle: status, switch actions, fresh Jacobian."""
        self._require_init()
        self.finish_step()
        ss = self.system
        for i in idx:
            ss.set_status(model, i, 0)
        ss.switch_action(ss.exist.pflow_tds)
        ss.vars_to_models()
        ss.TDS.custom_event = True
        self._residuals_current = False

    def freq_hz(self) -> np.ndarray:
        """Generator rotor frequencies, Hz, shape (n_gen,), in :attr:`gen_names` order.

        A tripped machine's states freeze; its entry is then the inertia-weighted
        centre-of-inertia frequency of the machines in service (what a PMU at its
        bus, still connected to the grid, would see).
        """
        self._require_init()
        gen = self.system.GENROU
        f = self.system.dae.x[self._omega_addr] * F_NOMINAL_HZ
        on = np.asarray(gen.u.v) > 0
        if not on.all() and on.any():
            m = np.asarray(gen.M.v)
            f = np.where(on, f, float(np.sum(m[on] * f[on]) / np.sum(m[on])))
        return f

    # ---------------------------------------------------------- linearization
    def linearize(self) -> LinearModel:
        """Linearize at the initialized operating point.

        Returns
        -------
        LinearModel
            ``x' = A x + B u + Bd w``, ``y = C x`` with ``u`` = (P_EV1 MW,
            Q_EV1 Mvar, ...), ``w`` = attack MW per attacked bus, ``y`` =
            generator frequency deviations, Hz.  ``A`` is Hurwitz: the
            angle-reference zero mode and states that neither move nor
            influence anything are removed.

        Notes
        -----
        ANDES's own state reduction (``EIG.calc_As``: zero-time-constant
        states folded into the algebraic set, dead algebraic variables
        eliminated, state constraints applied) is run on Jacobians augmented
        with the inputs as constant pseudo-states, so that

            [A B; 0 0] = T^-1 (f_x - f_y g_y^-1 g_x)   on (x, u),

        i.e. ``B = -T^-1 f_y g_y^-1 dg/du``, with the same reduction as ``A``.
        A unit EV/attack power enters the active (``a``) or reactive (``v``)
        power balance of its bus with derivative ``1/S_base``.
        """
        self._require_init()
        self.finish_step()
        A, B_all, names = self._reduced_state_matrix()
        n_ev = len(self.ev_buses)
        B, Bd = B_all[:, :2 * n_ev], B_all[:, 2 * n_ev:]
        ss = self.system
        C = np.zeros((len(self.gen_names), A.shape[0]))
        index = {name: i for i, name in enumerate(names)}
        for k, xname in enumerate(ss.dae.x_name[a] for a in self._omega_addr):
            if xname not in index:
                raise CaseError(f"rotor speed {xname} was eliminated by the reduction")
            C[k, index[xname]] = F_NOMINAL_HZ
        A, B, Bd, C, names = _remove_reference_and_constant_states(A, B, Bd, C, names)
        return LinearModel(
            A=A, B=B, Bd=Bd, C=C, D=np.zeros((C.shape[0], B.shape[1])),
            Dd=np.zeros((C.shape[0], Bd.shape[1])), state_names=tuple(names),
            input_names=tuple(f"{pq}_EV{b}_{u}" for b in self.ev_buses
                              for pq, u in (("P", "MW"), ("Q", "Mvar"))),
            disturbance_names=tuple(f"P_ATK{b}_MW" for b in self.attack_buses),
            output_names=tuple(f"df_{g}_Hz" for g in self.gen_names))

    def _reduced_state_matrix(self):
        """(A, B_all, state names) on ANDES's reduction, B_all = [B_ev | B_attack]."""
        from kvxopt import matrix, sparse, spmatrix

        ss = self.system
        dae = ss.dae
        with _quiet():
            ss.j_update(models=ss.exist.pflow_tds)
        self._factors = None                # the stepping's matrix goes with the Jacobians
        # input columns: P then Q of each EV bus, then P of each attack bus
        bus_uid = {int(b): i for i, b in enumerate(ss.Bus.idx.v)}
        rows = []
        for b in self.ev_buses:
            rows += [int(ss.Bus.a.a[bus_uid[b]]), int(ss.Bus.v.a[bus_uid[b]])]
        rows += [int(ss.Bus.a.a[bus_uid[b]]) for b in self.attack_buses]
        n, m, k = dae.n, dae.m, len(rows)
        gu = spmatrix([1.0 / S_BASE_MVA] * k, rows, list(range(k)), (m, k))
        fx = sparse([[dae.fx, spmatrix([], [], [], (k, n))],
                     [spmatrix([], [], [], (n, k)), spmatrix([], [], [], (k, k))]])
        fy = sparse([dae.fy, spmatrix([], [], [], (k, m))])
        gx = sparse([[dae.gx], [gu]])
        gy = dae.gy
        Tf = np.concatenate([np.asarray(dae.Tf, dtype=float), np.ones(k)])

        eig = ss.EIG
        eig.x_name = np.array(list(dae.x_name) + [f"u{i}" for i in range(k)])
        eig.x_tex_name = eig.x_name.copy()
        zs = np.where(Tf == 0)[0]
        eig.zstate_idx = zs
        if len(zs):
            fx, fy, gx, gy, Tf = eig._fold_zstates(fx, fy, gx, gy, Tf)
        eig.find_dead_algebs(gy, gx)
        Cs = eig._extract_state_constraints(gx)
        if len(eig.dead_algeb_idx):
            fx, fy, gx, gy = eig._eliminate_algebs(fx, fy, gx, gy)
        eig._regularize_dead_columns(gy)
        As = np.array(matrix(eig._reduce(fx, fy, gx, gy, Tf, dense=True)))
        names = [str(nm) for nm in eig.x_name]
        if Cs is not None:
            C_np = np.zeros(Cs.size)
            C_np[list(Cs.I), list(Cs.J)] = list(Cs.V)
            As, names = apply_state_constraints(As, C_np, names, n_fixed=k)
        if names[-k:] != [f"u{i}" for i in range(k)]:
            raise CaseError("state reduction eliminated an input pseudo-state")
        if np.abs(As[-k:, :]).max() > 1e-12:
            raise CaseError("input pseudo-states are not constant after reduction")
        return As[:-k, :-k], As[:-k, -k:], names[:-k]


def apply_state_constraints(A, C, names, n_fixed=0, tol=1e-12):
    """Eliminate one state per linear constraint ``0 = C x`` from ``x' = A x``.

    Parameters
    ----------
    A : (n, n) array_like
        State matrix from the Schur complement (ANDES ``EIG._reduce``).
    C : (nc, n) array_like
        Constraints on the state perturbations: the dead algebraic rows
        (``g_y`` row zero, ``g_x`` row not) of the folded system.
    names : sequence of str
        State names, length ``n``.
    n_fixed : int
        The last ``n_fixed`` states (input pseudo-states) are never eliminated.

    Returns
    -------
    A_red : (n - nc, n - nc) ndarray
    names_red : list of str

    Notes
    -----
    With dependent states ``d`` and free states ``f``,
    ``x_d = -C_d^-1 C_f x_f`` and ``A_red = A[f, :] R`` (``R`` the
    substitution), as in ANDES ``EIG._apply_state_constraints``.  What
    differs is the choice of ``d``.  ANDES takes the largest coefficient of
    each row, ties broken by an unstable sort.  A constraint such as IEEEST's
    ``0 = F1_y - F2_x2`` (a second-order lead-lag ``F2`` with zero time
    constants, bypassed as ``y = u``) ties, and eliminating ``F1_y`` keeps
    ``F2_x2' = x1`` where ``x1`` is a regularized (zero) algebraic variable of
    the folded system: the stabilizer's input freezes.  Here a state whose
    row of ``A`` is zero (the reduction left its derivative undetermined:
    it is fixed by the constraint, not by a differential equation) is
    preferred, then the largest coefficient, then the first state.
    """
    A = np.asarray(A, dtype=float)
    C = np.atleast_2d(np.asarray(C, dtype=float))
    n = A.shape[0]
    if A.shape != (n, n) or C.shape[1] != n or len(names) != n:
        raise DimensionError(f"state constraints: A {A.shape}, C {C.shape}, {len(names)} names")
    undetermined = np.abs(A).max(axis=1) <= tol
    dep, used = [], set()
    for i, row in enumerate(np.abs(C)):
        cand = [j for j in np.nonzero(row > tol)[0] if j < n - n_fixed and j not in used]
        if not cand:
            raise CaseError(f"state constraint {i} has no state left to eliminate")
        j = min(cand, key=lambda j: (not undetermined[j], -row[j], j))
        dep.append(j)
        used.add(j)
    dep = np.array(dep, dtype=int)
    free = np.setdiff1d(np.arange(n), dep)
    R = np.zeros((n, free.size))
    R[free, np.arange(free.size)] = 1.0
    R[dep, :] = -np.linalg.solve(C[:, dep], C[:, free])
    return A[free, :] @ R, [names[j] for j in free]


def _remove_reference_and_constant_states(A, B, Bd, C, names, tol=1e-9):
    """Remove the angle-reference zero mode and inert states.

    Inert states have a zero row in ``A`` and zero rows in ``B`` and ``Bd``
    (constant) or a zero column in ``A`` and ``C`` (no influence).  The zero
    mode ``A v0 = 0`` (all angles shifted together) is removed with the
    change of variables ``z = x - v0 x_k`` for the first state ``k`` carrying the
    largest share of ``v0``, after which ``x_k`` drops out.  Every rotor angle carries the
    same share: "largest" is taken to 1e-6, since which of equal entries came out largest
    depends on the rounding of the machine's BLAS (two CPUs dropped different angles).
    """
    keep = np.ones(A.shape[0], dtype=bool)
    changed = True
    while changed:
        changed = False
        for i in np.where(keep)[0]:
            row_zero = (np.abs(A[i, keep]).max() < tol and np.abs(B[i]).max() < tol
                        and np.abs(Bd[i]).max() < tol)
            col_zero = np.abs(A[keep, i]).max() < tol and np.abs(C[:, i]).max() < tol
            if row_zero or col_zero:
                keep[i] = False
                changed = True
    A, B, Bd, C = A[np.ix_(keep, keep)], B[keep], Bd[keep], C[:, keep]
    names = [nm for nm, kp in zip(names, keep) if kp]

    while True:
        w, V = np.linalg.eig(A)
        j = int(np.argmin(np.abs(w)))
        if abs(w[j]) > 1e-6:
            break
        v0 = np.real(V[:, j])
        v0 = v0 / np.abs(v0).max()
        k = int(np.flatnonzero(np.abs(v0) > 1.0 - 1e-6)[0])
        v0 = v0 / v0[k]
        P = np.eye(A.shape[0]) - np.outer(v0, np.eye(A.shape[0])[k])
        sel = np.arange(A.shape[0]) != k
        A = (P @ A)[np.ix_(sel, sel)]
        B, Bd = (P @ B)[sel], (P @ Bd)[sel]
        C = C[:, sel]
        names = [nm for i, nm in enumerate(names) if i != k]
    return A, B, Bd, C, names
