"""Time the offline synthesis stages on the real model (or a synthetic stand-in).

Usage:  .venv/bin/python bench/bench_synthesis.py [--model PATH | --synthetic]
        [--order 30] [--only mixed-robust,...] [--solver AUTO]

Without ``--model`` the grid is loaded and linearized with ANDES (timed).
Prints one table: linearization, reduction, observer, disk margins, and each of the six
syntheses (h2 / hinf / mixed x nominal / robust) with solver time, the
solver that produced the accepted solution, the LMI bounds and the
independently verified norms.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from offline_synthesis.linear import LinearModel
from offline_synthesis.lmi import SynthesisOptions, synthesize
from offline_synthesis.margins import disk_margins
from offline_synthesis.observer import lqr_observer
from offline_synthesis.reduction import balanced_truncation, energy_share
from offline_synthesis.verify import verify_gain


def synthetic(n=60, m=38, q=4, p=10, seed=3) -> LinearModel:
    """Stable stand-in with lightly damped modes (same recipe as tests/conftest.py)."""
    rng = np.random.default_rng(seed)
    J = np.zeros((n, n))
    i = 0
    for _ in range(n // 3):
        w, z = 2 * np.pi * rng.uniform(0.3, 2.0), rng.uniform(0.02, 0.15)
        J[i:i + 2, i:i + 2] = [[-z * w, w], [-w, -z * w]]
        i += 2
    for k in range(i, n):
        J[k, k] = -rng.uniform(0.3, 20.0)
    Qm, _ = np.linalg.qr(rng.normal(size=(n, n)))
    V = Qm * rng.uniform(0.5, 2.0, size=n)
    B = rng.normal(size=(n, m)) * 0.02
    B[:, 1::2] *= 0.3
    return LinearModel(A=V @ J @ np.linalg.inv(V), B=B, Bd=-rng.normal(size=(n, q)) * 0.02,
                       C=rng.normal(size=(p, n)) * 0.05, D=np.zeros((p, m)), Dd=np.zeros((p, q)),
                       state_names=tuple(f"x{k}" for k in range(n)),
                       input_names=tuple(f"u{k}" for k in range(m)),
                       disturbance_names=tuple(f"w{k}" for k in range(q)),
                       output_names=tuple(f"y{k}" for k in range(p)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, default=None, help="a LinearModel .npz (default: linearize)")
    ap.add_argument("--synthetic", action="store_true", help="a 60-state synthetic stand-in")
    ap.add_argument("--order", type=int, default=30)
    ap.add_argument("--only", default="", help="comma list like mixed-robust,h2-nominal")
    ap.add_argument("--solver", default="AUTO")
    args = ap.parse_args(argv)

    rows = []
    if args.synthetic:
        full, source = synthetic(), "synthetic stand-in (60 states)"
    elif args.model is not None:
        full, source = LinearModel.load(args.model), str(args.model)
    else:
        from offline_synthesis.grid import GridCase
        t = time.perf_counter()
        grid = GridCase()
        grid.init()
        t_load = time.perf_counter() - t
        t = time.perf_counter()
        full, source = grid.linearize(), "the ANDES 39-bus case, linearized"
        rows.append(("ANDES load + power flow + TDS init", t_load, "", ""))
        rows.append(("linearization", time.perf_counter() - t, "", ""))
    print(f"model: {source}: {full.n_states} states, {full.n_inputs} inputs, "
          f"{full.Bd.shape[1]} attacks, {full.n_outputs} outputs")

    t = time.perf_counter()
    red = balanced_truncation(full, args.order)
    rows.append(("reduction", time.perf_counter() - t, "", ""))
    orders = [o for o in (10, 20, 30, 40, 50) if o <= full.n_states]
    print("HSV share kept, plain sum  :", " ".join(f"{o}:{100 * s:.2f}%" for o, s in
                                                   zip(orders, energy_share(red.hsv, orders))))
    print("HSV share kept, sum squares:", " ".join(f"{o}:{100 * s:.3f}%" for o, s in
                                                   zip(orders, energy_share(red.hsv, orders, True))))
    model = red.reduced
    t = time.perf_counter()
    L = lqr_observer(model.A, model.C, np.eye(args.order), 1e-6 * np.eye(model.n_outputs))
    rows.append(("observer", time.perf_counter() - t, "", ""))

    cases = [(c, r) for r in (False, True) for c in ("h2", "hinf", "mixed")]
    if args.only:
        want = set(args.only.split(","))
        cases = [(c, r) for c, r in cases if f"{c}-{'robust' if r else 'nominal'}" in want]
    robust_mixed = None
    for c, r in cases:
        name = f"{c}-{'robust' if r else 'nominal'}"
        t = time.perf_counter()
        try:
            res = synthesize(model, c, r, SynthesisOptions(solver=args.solver))
        except Exception as exc:  # report and go on
            rows.append((name, time.perf_counter() - t, "FAILED", str(exc)[:80]))
            continue
        wall = time.perf_counter() - t
        ver = verify_gain(model, res.K, res, full_model=full, L=L, frame_period_s=0.01)
        b = (f"g2={res.gamma2:.3g} " if res.gamma2 is not None else "") + \
            (f"rho={res.rho:.3g}" if res.rho is not None else "")
        v = (f"h2={ver.h2_norm:.3g} " if ver.h2_norm is not None else "") + \
            (f"hinf={ver.hinf_norm:.3g} " if ver.hinf_norm is not None else "") + \
            f"|K|={ver.gain_norm:.3g} MC20%={ver.mc_fraction_stable[-1]:.2f} " \
            f"full={ver.full_loop_abscissa:.3f} {'PASS' if ver.passed else 'FAIL'}"
        rows.append((name, wall, f"{res.solver} solve {res.solve_time_s:.1f}s {b}", v))
        if c == "mixed" and r:
            robust_mixed = res
    if robust_mixed is not None:
        t = time.perf_counter()
        table = disk_margins(model.A, model.B, robust_mixed.K, input_names=model.input_names)
        rows.append(("disk margins (mixed-robust)", time.perf_counter() - t, "", ""))
        print("disk margins of mixed-robust (min/max stable gain factor F_j):")
        print(table.format())
    print(f"\n{'stage':28s} {'wall s':>8s}  details")
    for name, wall, a, b in rows:
        print(f"{name:28s} {wall:8.2f}  {a}  {b}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
