"""The cost of each stage against grid size: New England 39, NPCC 140 and WECC 179 buses.

Usage:  .venv/bin/python bench/bench_grid_size.py [--grids new_england,npcc,wecc]
        [--orders 30,60] [--synthesis-orders 30] [--no-graph] [--domain-id 61]

Per grid (its packaged case file, offline_synthesis/case/<grid>.yaml):

* ANDES load (case file, raw/dyr or xlsx, changes, EV and attack loads added), power flow and
  linearization, and the full model's size;
* balanced truncation to each of ``--orders``;
* the robust mixed H2/Hinf design of ``evshield synthesize`` (``pipeline.design_controller``,
  default weights, the case file's effort weight ``r_rel``) at each of ``--synthesis-orders``:
  its LMI solve and its independent verification (a failed verification is reported, not
  raised);
* the nonlinear plant's step per 10 ms frame (300 frames, a 50 MW load step at frame 50);
* one lock-step run of the whole graph (the grid's attack 1, 30 s, no unmitigated twin): its
  real-time factor, the recorder's MB per wall second and the bag's MB per simulated minute.

Prints one Markdown table (stages as rows, grids as columns) and what grows fastest.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from _common import REPO, run

from offline_synthesis.case_spec import load_case_spec
from offline_synthesis.errors import SynthesisError
from offline_synthesis.grid import GridCase
from offline_synthesis.lmi import SynthesisOptions
from offline_synthesis.pipeline import design_controller
from offline_synthesis.reduction import balanced_truncation

GAINS = REPO / "offline_synthesis" / "offline_synthesis" / "gains"
#: Gain file of each grid (the graph run); New England's is the project's default.
GAIN_OF = {"new_england": "mixed_robust", "npcc": "mixed_robust_npcc", "wecc": "mixed_robust_wecc"}
PMU_NOISE_HZ = 8e-4


def _timed(f, *a, **kw):
    t = time.perf_counter()
    out = f(*a, **kw)
    return out, time.perf_counter() - t


def offline(name: str, orders, synth_orders, say) -> dict:
    row: dict = {}
    say(f"{name}: load")
    grid, row["load_s"] = _timed(GridCase, name)
    _, t_init = _timed(grid.init)
    model, t_lin = _timed(grid.linearize)
    row["linearize_s"] = t_init + t_lin
    row["size"] = (f"{len(grid.system.Bus.idx.v)} buses, {model.n_states} states, "
                   f"{model.n_inputs} EV + {model.Bd.shape[1]} attack inputs, {model.n_outputs} outputs")
    for r in sorted(set(orders) | set(synth_orders)):
        say(f"{name}: reduction to {r}")
        _, row[f"reduce{r}_s"] = _timed(balanced_truncation, model, r)
        if r not in synth_orders:
            continue
        say(f"{name}: robust mixed design at order {r} (the pipeline of evshield synthesize)")
        try:
            gain = design_controller(model, "mixed", True, order=r, case_hash=grid.case_hash,
                                     options=SynthesisOptions(r_rel=grid.spec.r_rel),
                                     pmu_noise_hz=PMU_NOISE_HZ, margins=False)
        except SynthesisError as exc:                 # reported in the table
            row[f"synth{r}_s"], row[f"verify{r}"] = "-", f"FAILED: {str(exc)[:80]}"
            continue
        t = gain.extra["timings_s"]
        row[f"synth{r}_s"] = f"{t['synthesis_s']:.1f} ({gain.solver})"
        row[f"verify{r}"] = f"{t['verification_s']:.1f} (passed)"
    say(f"{name}: plant steps")
    g = GridCase(name)
    g.init()
    t0 = time.perf_counter()
    for k in range(300):
        if k == 50:
            g.set_attack(np.full(len(g.attack_buses), 50.0 / len(g.attack_buses)))
        g.advance((k + 1) * 0.01)
    row["step_ms"] = (time.perf_counter() - t0) / 300 * 1e3
    return row


def graph(name: str, domain_id: int, say) -> dict:
    spec = load_case_spec(name)
    say(f"{name}: lock-step graph run, attack 1 ({spec.attack_mw:g} MW), 30 s")
    sc = {"name": f"bench-size-{name}", "duration_s": 30.0,
          "ros": {"domain_id": domain_id, "mode": "lockstep", "startup_timeout_s": 180.0},
          "plant": {"type": "andes", "case": name},
          "controller": {"gain_file": str(GAINS / GAIN_OF[name])},
          "attack": {"type": "static", "start_s": 5.0, "magnitude_mw": spec.attack_mw}}
    run_dir, info = run(sc, None)
    bag = sum(f.stat().st_size for f in (run_dir / "bag").rglob("*") if f.is_file()) / 1e6
    return {"rtf": info["rtf"], "rec_mb_s": bag / info["wall_s"], "bag_mb_min": bag / info["sim_s"] * 60}


ROWS = [("size", "model", "{}"), ("load_s", "ANDES load, s", "{:.2f}"),
        ("linearize_s", "power flow + linearization, s", "{:.2f}")]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grids", default="new_england,npcc,wecc")
    ap.add_argument("--orders", default="30,60", help="balanced-truncation orders timed")
    ap.add_argument("--synthesis-orders", default="30", help="orders synthesized and verified")
    ap.add_argument("--no-graph", action="store_true", help="skip the graph runs")
    ap.add_argument("--domain-id", type=int, default=61)
    a = ap.parse_args(argv)
    grids = [g for g in a.grids.split(",") if g]
    orders = [int(o) for o in a.orders.split(",") if o]
    synth = [int(o) for o in a.synthesis_orders.split(",") if o]
    say = lambda msg: print(f"[bench] {msg}", flush=True)  # noqa: E731
    cols = {}
    for g in grids:
        cols[g] = offline(g, orders, synth, say)
        if not a.no_graph:
            cols[g].update(graph(g, a.domain_id, say))
    rows = list(ROWS)
    for r in sorted(set(orders) | set(synth)):
        rows.append((f"reduce{r}_s", f"balanced truncation to {r}, s", "{:.2f}"))
    for r in synth:
        rows += [(f"synth{r}_s", f"robust mixed synthesis at order {r}, s (solver)", "{}"),
                 (f"verify{r}", f"verification at order {r}, s", "{}")]
    rows += [("step_ms", "plant step per 10 ms frame, ms", "{:.1f}"),
             ("rtf", "lock-step graph, real-time factor", "{:.2f}x"),
             ("rec_mb_s", "recorder, MB per wall s", "{:.2f}"),
             ("bag_mb_min", "bag, MB per simulated minute", "{:.1f}")]
    print("\n| stage | " + " | ".join(grids) + " |")
    print("|---|" + "---|" * len(grids))
    for key, label, fmt in rows:
        if not any(key in cols[g] for g in grids):
            continue
        cells = [fmt.format(cols[g][key]) if key in cols[g] else "-" for g in grids]
        print(f"| {label} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
