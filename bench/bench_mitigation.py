"""Issue 8's acceptance figures: how well the committed tuned gains eliminate the attacks.

Runs (through the ROS graph, nonlinear ANDES plant, rows cached like ``evshield study``'s in
the output folder) the paper's attacks 1-4 without mitigation and against the robust mixed
controller always engaged, attack 3 with Gaussian 0-10 ms per-channel delays, and a
frequency-feedback attack designed on four load buses no study uses; then prints each
figure beside its goal, and the attack-gain margins stored in the committed gain files.

    python bench/bench_mitigation.py [--out reports/bench-mitigation] [--quiet]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from _common import REPO  # noqa: F401  (puts the packages on sys.path)

from evshield import studies as st

#: Four load buses that neither the paper's attacks, the studies nor the tests attack.
BENCH_BUSES = [8, 16, 23, 26]
GOALS = {1: 95.0, 2: 95.0, 3: 97.0, 4: 97.0}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(REPO / "reports" / "bench-mitigation"))
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args()
    out = Path(a.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    base = st.base_scenario(REPO / "scenarios" / "cases" / "base.yaml")
    rows = {c.key: c for c in st.case_list() + st.delay_case_list()}
    keep = [f"cs2_a{n}" for n in (1, 2, 3, 4)] + [f"cs4_mixed_a{n}" for n in (1, 2, 3, 4)] + [
        "d_nomit", "d_mixed_gauss"]
    cases = [rows[k] for k in keep]
    other = st._merge(st._attack(3), {"attack": {"buses": BENCH_BUSES}})
    cases += [st.Case("bench_other_nomit", "bench", f"attack 3 design on buses {BENCH_BUSES}, "
                      "no mitigation", st._merge(other, st._ctl(None))),
              st.Case("bench_other_mixed", "bench", f"attack 3 design on buses {BENCH_BUSES}, "
                      "robust mixed", st._merge(other, st._ctl("mixed")), "bench_other_nomit")]
    hz = st.reconnaissance(base, out, progress=not a.quiet)
    res = {r.case.key: r for r in st.run_cases(cases, out, base, hz, progress=not a.quiet)}

    def fig(key):
        m = res[key].metrics
        if m is None:
            return None
        return (m["overall"]["max_abs_dev_hz"], m.get("reduction_pct"), m["tail"]["max_abs_dev_hz"])

    ok = True
    print(f"\nswitching frequency found by reconnaissance: {hz:.3f} Hz")
    print("\n| row | max |Δf| Hz | reduction max / mean | last 10 s max Hz | goal | met |")
    print("|---|---|---|---|---|---|")
    for n in (1, 2, 3, 4):
        f = fig(f"cs4_mixed_a{n}")
        if f is None:
            print(f"| attack {n} | failed: {res[f'cs4_mixed_a{n}'].error} | | | | no |")
            ok = False
            continue
        mx, red, tail = f
        met = red["max"] >= GOALS[n] and red["mean"] >= 97.0 and (n < 3 or tail <= 0.005)
        ok &= met
        goal = f">= {GOALS[n]:g} % max, >= 97 % mean" + (", tail <= 0.005 Hz" if n >= 3 else "")
        print(f"| attack {n}, robust mixed | {mx:.4f} | {red['max']:.1f} % / {red['mean']:.1f} % | "
              f"{tail:.5f} | {goal} | {'yes' if met else 'no'} |")
    for key, goal, test in (("d_mixed_gauss", ">= 95 % max", lambda f: f[1]["max"] >= 95.0),
                            ("bench_other_mixed", "tail <= 0.005 Hz", lambda f: f[2] <= 0.005)):
        f = fig(key)
        met = f is not None and test(f)
        ok &= met
        cells = ("failed | | " if f is None else
                 f"{f[0]:.4f} | {f[1]['max']:.1f} % / {f[1]['mean']:.1f} % | {f[2]:.5f}")
        print(f"| {res[key].case.label} | {cells} | {goal} | {'yes' if met else 'no'} |")
    print("\nattack-gain margins of the committed gains (sampled loop; goal >= 20x):")
    for name in ("mixed_robust", "h2_robust", "hinf_robust"):
        meta = json.loads((REPO / "offline_synthesis" / "offline_synthesis" / "gains" /
                           f"{name}.json").read_text())
        margins = meta.get("extra", {}).get("attack_gain_margin", [])
        text = ", ".join(f"{m['direction']} {float(m['ratio']):.1f}x "
                         f"({float(m['defended_mw_per_hz']):.0f} vs "
                         f"{float(m['undefended_mw_per_hz']):.0f} MW/Hz)" for m in margins)
        worst = [float(m["ratio"]) for m in margins if m["direction"] == "worst"]
        met = bool(worst) and worst[0] >= 20
        ok &= met
        print(f"- {name}: {text or 'not stored'} -> {'yes' if met else 'no'}")
    print(f"\nall goals met: {'yes' if ok else 'no'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
