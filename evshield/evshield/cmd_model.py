"""``evshield model``: linearize the grid, print its electromechanical modes and the HSV table."""

from __future__ import annotations

import sys

import numpy as np

#: The paper's Table 1: reduced order -> percentage of preserved system energy.
PAPER_TABLE1 = {10: 83.93, 20: 98.38, 30: 99.81, 40: 99.93, 50: 99.97}


def progress(msg: str) -> None:
    """One progress line on stderr (stdout carries the result)."""
    print(f"[evshield] {msg}", file=sys.stderr, flush=True)


def add_parser(sub) -> None:
    p = sub.add_parser("model", help="linearize a grid; print modes and Hankel singular values")
    p.add_argument("--case", default=None,
                   help="the grid: a case name (new_england, npcc, wecc), a case file (.yaml), "
                        "or an ANDES case file of the New England grid (default: new_england)")
    p.add_argument("--order", type=int, default=30, help="order of the balanced truncation reported")
    p.add_argument("--save", default=None, metavar="PATH",
                   help="write the full-order LinearModel (with PSS) to PATH (.npz)")
    p.set_defaults(func=main)


def linearized(case=None, pss=True):
    """(GridCase, LinearModel) at the initialized operating point."""
    from offline_synthesis.grid import GridCase

    grid = GridCase(case, pss=pss)
    grid.init()
    return grid, grid.linearize()


def main(args) -> int:
    from offline_synthesis.modes import electromechanical_modes, format_modes, inter_area_mode
    from offline_synthesis.reduction import (balanced_truncation, energy_share,
                                             hankel_singular_values, step_response_error)

    results = {}
    for pss in (True, False):
        progress(f"loading the ANDES case and linearizing ({'with' if pss else 'without'} PSS)")
        grid, model = linearized(args.case, pss)
        results[pss] = (grid, model)
        modes = electromechanical_modes(model, grid.gen_names)
        abscissa = np.linalg.eigvals(model.A).real.max()
        print(f"\n## Electromechanical modes, {'with' if pss else 'without'} PSS "
              f"({model.n_states} states, spectral abscissa {abscissa:.4f} 1/s)\n")
        print(format_modes(modes))
        ia = inter_area_mode(modes)
        if ia is not None:
            print(f"\nInter-area mode: {ia.freq_hz:.3f} Hz, damping ratio {ia.damping_ratio:.3f}: "
                  f"{' '.join(ia.group_a)} against {' '.join(ia.group_b)}")

    grid, model = results[True]
    if args.save:
        model.save(args.save)
        progress(f"full-order model written to {args.save}")
    progress("Hankel singular values")
    hsv = hankel_singular_values(model)
    orders = sorted(PAPER_TABLE1)
    plain = energy_share(hsv, orders)
    squared = energy_share(hsv, orders, squared=True)
    print(f"\n## Hankel singular values (inputs: {model.n_inputs} EV + {model.Bd.shape[1]} attack "
          f"channels, outputs: {model.n_outputs} generator frequencies)\n")
    print("| order | share kept, sum of HSV | share kept, sum of HSV² | paper Table 1 (New England) |")
    print("|---|---|---|---|")
    for r, a, b in zip(orders, plain, squared):
        print(f"| {r} | {100 * a:.2f} % | {100 * b:.2f} % | {PAPER_TABLE1[r]:.2f} % |")
    print("\nLargest 10 HSVs: " + ", ".join(f"{s:.3g}" for s in hsv[:10]))
    progress(f"balanced truncation to {args.order} states")
    bt = balanced_truncation(model, args.order)
    err = step_response_error(model, bt.reduced)
    print(f"\nBalanced truncation to {bt.order} states: H∞ error bound {bt.error_bound:.3g} Hz/MW; "
          f"attack-step relative RMS error per attack bus "
          + ", ".join(f"{n}: {100 * e:.3f} %" for n, e in zip(model.disturbance_names, err.relative_rms)))
    return 0
