"""The ANDES plant's step per 10 ms frame, and the part of it the lock-step chain waits for.

Usage:  .venv/bin/python bench/bench_plant_step.py [--frames 1500] [--repeats 3]

The New England case (``GridCase``, the plant of ``grid_sim_node``) under the paper's
attack 1 (4 x 200 MW from frame 500) with the EV set-points changed every frame, five ways
in alternation, on one core, no graph; each way adds one change to the one above it:

* ``reference``: every step evaluates every model at its start and at its end, inside
  ``advance``, with ANDES's own collection of the residuals and its numpy functions (what
  52f966b computed, bit for bit);
* ``residuals reused``: a step starts from the residuals its start state already has, only
  the loads evaluated again (``GridCase._start_residuals``);
* ``+ end deferred``: as the plant runs in the graph: ``advance(defer_finish=True)``, the
  frequencies read, then ``finish_step`` (the step's last evaluation of every model, the
  observables, switches and the periodic Jacobian refresh), which in lock-step runs while
  the frame travels;
* ``+ one collection``: the models' residuals collected into the DAE with one ``np.add.at``
  (``grid._ResidualCollector``) instead of ANDES's one per variable;
* ``+ compiled``: the models' functions compiled with numba (``GridCase(jit=True)``; the
  plant's default; the dispatchers are the process's, so only the first way of the first
  repeat loads them);
* ``+ one copy``: the DAE's values copied into the models' variables with one ``np.take``
  into a buffer they view (``grid._VariableGather``) instead of ANDES's one fancy index per
  variable (the ways above use ANDES's ``System.vars_to_models``);
* ``+ fewer calls``: each evaluation calls only the models with something to do in each of
  its passes (``grid._Evaluation``) instead of every model in every pass (the ways above
  use ANDES's ``TDS.fg_update``).

Prints ms per frame (median over the repeats) of the whole step and of its critical part
(``advance`` up to the frequencies), the residual evaluations of every model per step, and
whether the runs' frequencies are the same to the bit.  The reference is measured in the
same invocation.  Then the last two ways' parts alone, mid-run under attack, ANDES's and
GridCase's in alternating blocks (steadier than whole runs on a VM whose speed swings):
one evaluation of the models and one copy of the variables, us.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from offline_synthesis.grid import GridCase, count_evaluations

WAYS = ("reference", "residuals reused", "+ end deferred", "+ one collection", "+ compiled",
        "+ one copy", "+ fewer calls")


def run(way: str, frames: int) -> tuple[float, float, float, np.ndarray]:
    """(critical ms, total ms per frame, full evaluations per step, frequencies (frames, n_gen))."""
    rank = WAYS.index(way)
    g = GridCase(jit=rank >= 4)
    if rank < 3:
        del g.system._e_to_dae          # ANDES's own System._e_to_dae
    g.init()
    if rank < 5:
        del g.system.vars_to_models                     # ANDES's own copy
    if rank < 6:
        del g.system.TDS.fg_update                      # ANDES's own evaluation
    g._reuse_residuals = rank >= 1
    defer = rank >= 2
    evals = count_evaluations(g)
    f = np.empty((frames, len(g.gen_names)))
    critical = total = 0.0
    for k in range(frames):
        if k >= 500:
            g.set_attack([200.0] * 4)
            g.set_ev(np.full(len(g.ev_buses), -5.0 + 0.1 * np.sin(0.05 * k)), np.zeros(len(g.ev_buses)))
        t0 = time.perf_counter()
        g.advance((k + 1) * 0.01, defer_finish=defer)
        f[k] = g.freq_hz()
        t1 = time.perf_counter()
        g.finish_step()
        t2 = time.perf_counter()
        critical += t1 - t0
        total += t2 - t0
    return critical / frames * 1e3, total / frames * 1e3, evals[0] / frames, f


def parts(blocks: int = 30) -> list[tuple[str, float, float]]:
    """(part, ANDES's us, GridCase's us): medians over ``blocks`` alternating blocks."""
    g = GridCase(jit=True)
    g.init()
    for k in range(200):
        g.set_attack([200.0] * 4)
        g.advance((k + 1) * 0.01)
    ss = g.system
    tds, models = ss.TDS, ss.exist.pflow_tds
    pairs = [("evaluation of the models", lambda: type(tds).fg_update(tds, models),
              lambda: tds.fg_update(models), 200),
             ("copy of the variables", lambda: type(ss).vars_to_models(ss), ss.vars_to_models, 500)]
    out = []
    for name, theirs, ours, n in pairs:
        times = ([], [])
        for _ in range(blocks):
            for fn, acc in zip((theirs, ours), times):
                t0 = time.perf_counter()
                for _ in range(n):
                    fn()
                acc.append((time.perf_counter() - t0) / n * 1e6)
        out.append((name, float(np.median(times[0])), float(np.median(times[1]))))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=1500, help="frames per run (default 1500)")
    ap.add_argument("--repeats", type=int, default=3, help="runs of each way, alternating (default 3)")
    a = ap.parse_args()
    if a.frames < 501 or a.repeats < 1:
        ap.error("--frames must be > 500 (the attack starts at frame 500) and --repeats >= 1")
    rows = {w: [] for w in WAYS}
    freqs = {}
    for _ in range(a.repeats):
        for w in WAYS:
            crit, tot, ev, f = run(w, a.frames)
            rows[w].append((crit, tot, ev))
            freqs[w] = f
    print(f"ANDES New England, {a.frames} frames of 10 ms, attack 1 from frame 500, "
          f"median of {a.repeats}")
    print(f"{'':<18} {'step ms':>8} {'critical ms':>12} {'full evaluations/step':>22}")
    for w in WAYS:
        crit, tot, ev = np.median(np.array(rows[w]), axis=0)
        print(f"{w:<18} {tot:8.3f} {crit:12.3f} {ev:22.2f}")
    same = all(np.array_equal(freqs[w], freqs["reference"]) for w in WAYS)
    print(f"frequencies the same to the bit in all {len(WAYS)}: {'yes' if same else 'NO'}")
    for name, theirs, ours in parts():
        print(f"one {name}: ANDES {theirs:.1f} us, GridCase {ours:.1f} us")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
