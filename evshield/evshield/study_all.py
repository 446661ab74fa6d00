"""``evshield study all``: every study of the paper through the ROS graph, in one report.

The rows are data (:class:`evshield.studies.Case`): the case studies and the
delay study of :mod:`evshield.studies`, plus the families of sections 4.6-5.5
defined here (Table 2 magnitudes, EV-feedback uncertainty, defender resources
(Fig. 26), clustering, the engagement threshold, operating points, the EV
fleet at its daily minimum).  Every row runs on the nonlinear ANDES plant; the
normal-fluctuation study (section 4.9) runs on the full-order linear model.
:func:`run_all` runs everything (finished rows are cached by their scenario and
file hashes, see :func:`evshield.studies.run_stamp`) and :func:`report_all`
writes ``REPORT.md`` with the paper's figure beside ours.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
from offline_synthesis import operating_points as op

from . import studies as st
from .studies import Case, CaseResult, _attack, _ctl, _fmt, _merge

# ------------------------------------------------------------------------ rows

#: Paper Table 2: attack magnitude (MW) -> (no mitigation, mixed) max |Δf| in Hz.
PAPER_TABLE2 = {
    2: {800: (1.08, 0.006), 700: (0.97, 0.006), 600: (0.87, 0.005), 500: (0.79, 0.004),
        400: (0.65, 0.003), 300: (0.54, 0.003), 200: (0.32, 0.001), 100: (0.17, 0.001)},
    3: {800: (1.58, 0.01), 700: (1.42, 0.01), 600: (1.21, 0.009), 500: (1.03, 0.008),
        400: (0.91, 0.006), 300: (0.76, 0.004), 200: (0.46, 0.002), 100: (0.26, 0.001)},
}
MAGNITUDES_MW = (100, 200, 300, 400, 500, 600, 700, 800)
RESOURCE_PCTS = (10, 20, 30, 40, 50, 60, 70, 80, 90, 100)
UNCERTAINTY = 0.05
CLUSTER_EVS = 10
#: Operating points (paper section 5.5, NSW December 2021): low, average, peak total load, MW.
OPERATING_POINTS_MW = tuple(int(mw) for mw in op.OPERATING_POINTS_MW)
AVERAGE_POINT_MW = int(op.AVERAGE_LOAD_MW)
OP_ATTACKS = (1, 3)
FLEET_MIN_HOUR = 3.5


def _sized(n: int, mw: float) -> dict:
    out = _attack(n)
    out["attack"]["magnitude_mw"] = float(mw)
    return out


def magnitude_case_list() -> list[Case]:
    """Paper Table 2: attacks 2 and 3 capped at 100-800 MW, without and with the mixed controller."""
    rows = []
    for n in (2, 3):
        for mw in MAGNITUDES_MW:
            p_no, p_mix = PAPER_TABLE2[n][mw]
            rows.append(Case(f"t2_a{n}_{mw}_nomit", "Table 2", f"attack {n}, {mw} MW, no mitigation",
                             _merge(_sized(n, mw), _ctl(None)), paper=f"max {p_no} Hz"))
            rows.append(Case(f"t2_a{n}_{mw}_mixed", "Table 2", f"attack {n}, {mw} MW, robust mixed",
                             _merge(_sized(n, mw), _ctl("mixed")), f"t2_a{n}_{mw}_nomit",
                             f"max {p_mix} Hz"))
    return rows


def uncertainty_case_list() -> list[Case]:
    """Section 5.1 / Fig. 25: attack 3, ±5 % per-channel EV-feedback error, robust vs nominal mixed."""
    nominal = {"controller": {"enabled": True,
                              "gain_file": "package://offline_synthesis/gains/mixed_nominal"}}
    unc = {"uncertainty": {"ev_response": UNCERTAINTY, "per_frame": True}}
    return [
        Case("u0_nominal_a3", "uncertainty", "attack 3, nominal mixed, exact EV feedback",
             _merge(_attack(3), nominal), "cs2_a3", "about the same as robust"),
        Case("u0_robust_a3", "uncertainty", "attack 3, robust mixed, exact EV feedback",
             _merge(_attack(3), _ctl("mixed")), "cs2_a3"),
        Case("u5_nominal_a3", "uncertainty", "attack 3, nominal mixed, ±5 % EV feedback",
             _merge(_attack(3), nominal, unc), "cs2_a3", "worse than robust (Fig. 25)"),
        Case("u5_robust_a3", "uncertainty", "attack 3, robust mixed, ±5 % EV feedback",
             _merge(_attack(3), _ctl("mixed"), unc), "cs2_a3", "better than nominal (Fig. 25)"),
    ]


def resource_case_list() -> list[Case]:
    """Section 5.2 / Fig. 26: attack 2 with the defender's EVs capped at 10-100 % of the attack load.

    0 % is the no-mitigation row (``cs2_a2``)."""
    mw = st.ATTACKS[2]["magnitude_mw"]
    paper = {75: "0.25 Hz (75 % reduction)", 20: "no positive impact from 20 % down"}
    return [Case(f"res_{pct}", "Fig. 26", f"attack 2, robust mixed, EVs capped at {pct} % of the attack",
                 _merge(_attack(2), _ctl("mixed"), {"ev": {"resource_cap_mw": pct / 100 * mw}}),
                 "cs2_a2", paper.get(pct, "")) for pct in RESOURCE_PCTS]


def clustering_case_list() -> list[Case]:
    """Section 5.4: the CMS sends whole clusters of 10 EVs x 24 kW; attack 2."""
    return [Case("cluster_a2", "clustering", f"attack 2, robust mixed, clusters of {CLUSTER_EVS} EVs",
                 _merge(_attack(2), _ctl("mixed"), {"ev": {"cluster_evs": CLUSTER_EVS}}), "cs2_a2",
                 "max 0.05 Hz (95.4 %), mean 0.019 Hz (97.4 %)")]


def fleet_case_list() -> list[Case]:
    """The EV fleet model feeding the defender: attack 2 at the fleet's daily minimum (03:30)."""
    return [Case("fleet_0330_a2", "EV fleet", "attack 2, robust mixed, EV fleet at 03:30",
                 _merge(_attack(2), _ctl("mixed"), {"ev": {"time_of_day_h": FLEET_MIN_HOUR,
                                                             "include_private": True}}),
                 "cs2_a2", "1,196 MW of EV load at 03:30 (Fig. 3)")]


def threshold_case(threshold_hz: float) -> Case:
    """Section 4.9 / Fig. 24: attack 3 with the threshold from the normal-fluctuation study."""
    return Case("threshold_a3", "threshold",
                f"attack 3, robust mixed, engaged above {threshold_hz:.4f} Hz",
                _merge(_attack(3), _ctl("mixed"), {"controller": {"threshold_hz": threshold_hz,
                                                                  "always_engaged": False}}),
                "cs2_a3", "rises to the 0.03 Hz threshold, then back to 0.01 Hz")


def operating_point_case_list() -> list[Case]:
    """Section 5.5: the grid at 5,897 / 6,968 / 8,214 MW with its own re-synthesized gain, and
    the average point's gain used at the other two (the observer's case check off on purpose)."""
    rows = []
    avg = op.operating_point_files(AVERAGE_POINT_MW)
    for mw in OPERATING_POINTS_MW:
        f = op.operating_point_files(mw)
        plant = {"plant": {"case": str(f.case)}, "attack": {"model": str(f.linear)}}
        for n in OP_ATTACKS:
            a = _merge(_attack(n), plant)
            if n != 3:
                a["attack"].pop("model")
            nomit = f"op{mw}_a{n}_nomit"
            rows.append(Case(nomit, "operating point", f"{mw} MW, attack {n}, no mitigation",
                             _merge(a, _ctl(None))))
            rows.append(Case(f"op{mw}_a{n}_own", "operating point",
                             f"{mw} MW, attack {n}, robust mixed of this point",
                             _merge(a, {"controller": {"enabled": True, "gain_file": str(f.gain_stem)}}),
                             nomit, "very little impact of the operating point"))
            if mw != AVERAGE_POINT_MW:
                rows.append(Case(f"op{mw}_a{n}_avg", "operating point",
                                 f"{mw} MW, attack {n}, robust mixed of the {AVERAGE_POINT_MW} MW point",
                                 _merge(a, {"controller": {"enabled": True, "gain_file": str(avg.gain_stem),
                                                           "case_check": False}}), nomit))
    return rows


def all_case_list() -> list[Case]:
    """Every ROS-graph row of ``evshield study all`` except the threshold row (which needs the
    normal-fluctuation study first)."""
    return (st.case_list() + st.delay_case_list() + magnitude_case_list() + uncertainty_case_list()
            + resource_case_list() + clustering_case_list() + fleet_case_list()
            + operating_point_case_list())


#: ``--quick``: one row of every family (with its baselines), 10 s runs, a 1-day fluctuation study.
QUICK_ALL = ("t2_a3_400_mixed", "u5_robust_a3", "res_50", "cluster_a2", "fleet_0330_a2",
             "op8214_a3_own", "cs4_mixed_a3")
QUICK_DURATION_S = 10.0
QUICK_DAYS = 1.0


# ------------------------------------------------------------------------ numerics studies

@dataclasses.dataclass
class ThresholdStudy:
    """Normal-fluctuation study (section 4.9) on the linear model.

    Attributes
    ----------
    days : float                    simulated days
    minute_max_hz : (n,) ndarray    per-minute max over generators of |Δf|, Hz
    p9999_hz : float                99.99th percentile of ``minute_max_hz``
    threshold_hz : float            engagement threshold derived from it
    wall_s : float                  computation time, s
    check : str                     the exact-vs-brute-force comparison, one line
    model_text : str                the load-perturbation model, one line
    """

    days: float
    minute_max_hz: np.ndarray
    p9999_hz: float
    threshold_hz: float
    wall_s: float
    check: str
    model_text: str


def threshold_study(days: float, seed: int, progress: bool = True,
                    check_minutes: int = 10) -> ThresholdStudy:
    """Per-minute max |Δf| of normal operation on the full-order linear model, the threshold
    derived from its 99.99th percentile, and an exact-vs-brute-force check on the first
    ``check_minutes`` minutes."""
    from offline_synthesis import fluctuations as fl
    from offline_synthesis.linear import LinearModel

    from .scenario import resolve_path

    model = LinearModel.load(resolve_path("package://offline_synthesis/case/ieee39_linear.npz",
                                          Path(".")))
    params = fl.FluctuationParams(days=days, seed=seed)
    shown = [0.0]

    def say(done, total):
        now = time.monotonic()
        if progress and (now - shown[0] > 10.0 or done == total):
            shown[0] = now
            print(f"[study] fluctuations: {done / 1440:.2f} of {total / 1440:g} days",
                  file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    res = fl.simulate_minute_maxima(model, params, progress=say)
    wall = time.perf_counter() - t0
    short = params.replace(days=check_minutes / 1440.0)
    fast = fl.simulate_minute_maxima(model, short).max_abs_dev_hz
    slow = fl.brute_force_minute_maxima(model, short).max_abs_dev_hz
    diff = float(np.max(np.abs(fast - slow)) / max(float(np.max(slow)), 1e-30))
    check = (f"exact block recursion vs brute-force time stepping over the first {check_minutes} "
             f"minutes: largest relative difference {diff:.1e}")
    text = (f"every load bus's P deviates by a Gaussian block, redrawn every {params.block_s:g} s, "
            f"std {params.sigma_frac * 100:g} % of the bus load ({params.bit_generator}, seed "
            f"{res.seed}); {params.output_dt_s * 1e3:g} ms samples")
    return ThresholdStudy(days, res.max_abs_dev_hz, float(res.percentile(99.99)),
                          float(fl.threshold_hz(res)), wall, check, text)


def fleet_profile(seed: int):
    """The EV fleet's 24-hour profile (section 4, Fig. 3)."""
    from offline_synthesis import fleet

    return fleet.simulate_day(fleet.load_fleet_params(), np.random.default_rng(seed))


# ------------------------------------------------------------------------ report

def _m(res: dict[str, CaseResult], key: str):
    r = res.get(key)
    return None if r is None or r.metrics is None else r.metrics


def _mx(res, key):
    m = _m(res, key)
    return None if m is None else m["overall"]["max_abs_dev_hz"]


def _mean(res, key):
    m = _m(res, key)
    return None if m is None else m["overall"]["mean_abs_dev_hz"]


def _red(res, key):
    m = _m(res, key)
    return None if m is None or not m.get("reduction_pct") else m["reduction_pct"]["max"]


def table2_markdown(res: dict[str, CaseResult]) -> str:
    head = ("| MW | attack 2 no mitigation | attack 2 robust mixed | attack 3 no mitigation | "
            "attack 3 robust mixed |")
    lines = [head, "|---|---|---|---|---|"]
    for mw in sorted(MAGNITUDES_MW, reverse=True):
        cells = []
        for n in (2, 3):
            p_no, p_mix = PAPER_TABLE2[n][mw]
            cells.append(f"{_fmt(_mx(res, f't2_a{n}_{mw}_nomit'))} ({p_no})")
            red = _red(res, f"t2_a{n}_{mw}_mixed")
            cells.append(f"{_fmt(_mx(res, f't2_a{n}_{mw}_mixed'))} ({p_mix})"
                         + (f", {red:.1f} % less" if red is not None else ""))
        lines.append(f"| {mw} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + ("\n\nMax |Δf| in Hz, ours (paper's Table 2 in brackets); nonlinear "
                               "ANDES plant with PSS, robust mixed controller, 30 s runs.\n")


PAPER_TABLE3 = {"h2": ("0.01/1.50", "0.01/2.00", "0.18/5.56", "0.53/8.34", "0.67/9.08"),
                "hinf": ("0.20/1.44", "0.29/1.70", "0.41/2.17", "0.61/2.62", "0.71/2.91"),
                "mixed": ("0.01/1.50", "0.01/1.99", "0.18/5.45", "0.52/8.35", "0.68/8.96")}


def table3_markdown() -> str:
    """Paper Table 3 from the committed gain files' disk margins."""
    from .scenario import resolve_path

    lines = ["| controller | σ = -2 | σ = -1 | σ = 0 | σ = 1 | σ = 2 |", "|---|---|---|---|---|---|"]
    for ctl in ("h2", "hinf", "mixed"):
        path = resolve_path(f"package://offline_synthesis/gains/{ctl}_robust.json", Path("."))
        mg = json.loads(path.read_text())["margins"]
        cells = []
        for lo, hi, paper in zip(mg["multiloop_gain_min"], mg["multiloop_gain_max"], PAPER_TABLE3[ctl]):
            hi_s = "inf" if hi == "inf" else f"{float(hi):.2f}"
            cells.append(f"{float(lo):.2f}/{hi_s} ({paper})")
        lines.append(f"| robust {ctl} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + (
        "\n\nGain range min/max of the simultaneous multiloop disk margin at the plant input "
        "(eq. 48, all 38 EV channels perturbed independently; ours, the paper's Table 3 in "
        "brackets). Computed by `offline_synthesis.margins.disk_margins` on the full-order "
        "model when the gain was synthesized (the gain files' `margins`).\n")


def uncertainty_markdown(res) -> str:
    lines = ["| EV feedback | nominal mixed max / mean \\|Δf\\| Hz | robust mixed max / mean \\|Δf\\| Hz |",
             "|---|---|---|"]
    for tag, what in (("u0", "exact"), ("u5", f"±{UNCERTAINTY * 100:g} % per channel, per frame")):
        cells = [f"{_fmt(_mx(res, f'{tag}_{c}_a3'))} / {_fmt(_mean(res, f'{tag}_{c}_a3'))}"
                 for c in ("nominal", "robust")]
        lines.append(f"| {what} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + ("\n\nAttack 3, nonlinear plant. The paper (Fig. 25): the two "
                               "controllers respond alike without uncertainty; with ±5 % the "
                               "robust one does better.\n")


def resources_markdown(res, out_dir: Path) -> str:
    from . import plots

    base = _mx(res, "cs2_a2")
    pcts = [0] + list(RESOURCE_PCTS)
    vals = [base] + [_mx(res, f"res_{p}") for p in RESOURCE_PCTS]
    ok = [(p, v) for p, v in zip(pcts, vals) if v is not None]
    lines = ["| defender EVs, % of the attack load | " + " | ".join(str(p) for p, _ in ok) + " |",
             "|---|" + "---|" * len(ok),
             "| max \\|Δf\\| Hz | " + " | ".join(_fmt(v) for _, v in ok) + " |"]
    if len(ok) >= 2:
        plots.line_figure(out_dir / "fig26_resources.png", [p for p, _ in ok],
                          {"robust mixed, attack 2": [v for _, v in ok]},
                          xlabel="defender EV resources (% of the attack load)",
                          ylabel="max |Δf| (Hz)",
                          title="Max frequency deviation vs defender resources (paper Fig. 26)",
                          hlines={"no mitigation": base} if base is not None else None)
        lines += ["", "![Fig. 26](fig26_resources.png)"]
    return "\n".join(lines) + ("\n\n0 % is the no-mitigation run. The CMS scales every channel "
                               "down when the total |P| asked exceeds the cap (section 5.2). "
                               "Paper: 75 % of the attack load -> 0.25 Hz (75 % reduction); no "
                               "positive impact from 20 % down.\n")


def clustering_markdown(res) -> str:
    rows = [("continuous EV load", "cs4_mixed_a2"), (f"clusters of {CLUSTER_EVS} EVs x 24 kW",
                                                     "cluster_a2")]
    lines = ["| CMS set-points | max \\|Δf\\| Hz | mean \\|Δf\\| Hz | reduction max / mean |",
             "|---|---|---|---|"]
    for what, key in rows:
        m = _m(res, key)
        red = m.get("reduction_pct") if m else None
        lines.append(f"| {what} | {_fmt(_mx(res, key))} | {_fmt(_mean(res, key))} | "
                     + (f"{red['max']:.1f} % / {red['mean']:.1f} % |" if red else "- |"))
    return "\n".join(lines) + ("\n\nAttack 2, robust mixed, nonlinear plant. Paper (section 5.4): "
                               "max 0.05 Hz (95.4 %), mean 0.019 Hz (97.4 %).\n")


def threshold_markdown(th: ThresholdStudy | None, res, out_dir: Path) -> str:
    from . import plots

    if th is None:
        return "Not run.\n"
    plots.histogram_figure(out_dir / "fig23_fluctuations.png", th.minute_max_hz,
                           xlabel="per-minute max |Δf| over all generators (Hz)",
                           title=f"Normal operation, {th.days:g} days, linear model (paper Fig. 23)",
                           vlines={f"99.99th percentile {th.p9999_hz:.4f} Hz": th.p9999_hz,
                                   f"threshold {th.threshold_hz:.4f} Hz": th.threshold_hz,
                                   "paper's max 0.022 Hz": 0.022})
    mx = float(np.max(th.minute_max_hz)) if th.minute_max_hz.size else float("nan")
    lines = [f"- Load model: {th.model_text}",
             f"- {th.days:g} days = {th.minute_max_hz.size:,} minutes in {th.wall_s:.0f} s; "
             f"{th.check}",
             f"- Per-minute max |Δf|: largest {mx:.4f} Hz (paper: 0.022 Hz), 99.99th percentile "
             f"**{th.p9999_hz:.4f} Hz**; threshold **{th.threshold_hz:.4f} Hz** (paper: 0.03 Hz).",
             "", "![Fig. 23](fig23_fluctuations.png)", ""]
    key = "threshold_a3"
    if _m(res, key):
        lines.append(f"- Attack 3 with the mixed controller engaged above {th.threshold_hz:.4f} Hz: "
                     f"max {_fmt(_mx(res, key))} Hz, mean {_fmt(_mean(res, key))} Hz, "
                     f"{_red(res, key):.1f} % of the max eliminated "
                     f"([figure]({res[key].run_dir.name}/frequencies.png)).")
    return "\n".join(lines) + "\n"


def operating_points_markdown(res) -> str:
    lines = ["| total load MW | attack | no mitigation max Hz | own gain max Hz (reduction) | "
             f"{AVERAGE_POINT_MW} MW gain max Hz (reduction) |", "|---|---|---|---|---|"]
    for mw in OPERATING_POINTS_MW:
        for n in OP_ATTACKS:
            base_key = f"op{mw}_a{n}_nomit"
            failed = res.get(base_key) is not None and res[base_key].metrics is None
            cells = ["no solution: " + res[base_key].error.rsplit(": ", 1)[-1] if failed
                     else _fmt(_mx(res, base_key))]
            for tag in ("own", "avg"):
                key = f"op{mw}_a{n}_{tag}"
                if tag == "avg" and mw == AVERAGE_POINT_MW:
                    cells.append("(same)")
                    continue
                red = _red(res, key)
                cells.append(f"{_fmt(_mx(res, key))}" + (f" ({red:.1f} %)" if red is not None else ""))
            lines.append(f"| {mw:,} | {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + (
        "\n\nNonlinear ANDES plant with every load, generator dispatch and rating scaled to the total "
        "(`offline_synthesis.operating_points`), re-linearized and re-synthesized per point; the "
        "dynamic attack uses the point's own linear model. Paper (section 5.5): with the correct "
        "matrices the operating point has very little impact.\n")


def fleet_markdown(profile, res, out_dir: Path) -> str:
    from offline_synthesis import fleet

    from . import plots
    from evshield_base.contract import bus_loads_mw

    if profile is None:
        return "Not run.\n"
    plots.line_figure(out_dir / "fig3_fleet.png", profile.t_h,
                      {"public EVCS": profile.public_mw, "private EVCS": profile.private_mw,
                       "total": profile.total_mw},
                      xlabel="time of day (h)", ylabel="EV charging load (MW)",
                      title="EV charging load over 24 h (paper Fig. 3)", marker="")
    total = profile.total_mw
    i_min = int(np.argmin(total))
    cap = fleet.available_capacity_mw(profile, FLEET_MIN_HOUR, bus_loads_mw(), include_private=True)
    lines = [f"- Public EVCS load: average {profile.public_mw.mean():,.0f} MW (paper 2,064 MW); "
             f"total with private: average {total.mean():,.0f} MW (paper 2,960 MW), minimum "
             f"{total[i_min]:,.0f} MW at {profile.t_h[i_min]:.2f} h (paper 1,196 MW at 3.5 h).",
             f"- Defender capacity at {FLEET_MIN_HOUR:g} h (public and private EVCSs, split by bus load): "
             f"{cap.sum():,.0f} MW over {len(cap)} buses.", "", "![Fig. 3](fig3_fleet.png)", ""]
    key = "fleet_0330_a2"
    if _m(res, key):
        lines.append(f"- Attack 2 with that fleet: max {_fmt(_mx(res, key))} Hz, "
                     f"{_red(res, key):.1f} % of the max eliminated (with the average fleet: "
                     f"{_fmt(_mx(res, 'cs4_mixed_a2'))} Hz).")
    return "\n".join(lines) + "\n"


PAPER_EV = {1: "0.4 kWh lost in total (2 miles); about double the cost of attacks 2-3",
            2: "0.001 kWh lost + 0.2 kWh charging missed (1 mile); 6.28 c (24 kW), 5.1 c (50 kW)",
            3: "0.009 kWh lost + 0.2 kWh charging missed (1 mile); 6.28 c (24 kW), 5.1 c (50 kW)"}


def ev_impact_markdown(res, base: dict) -> str:
    from . import metrics as mt
    from . import scenario as scn

    lines = ["| row | EVs used | engaged s | energy lost kWh/EV | charging missed kWh/EV | "
             "range lost miles | cost/EV 24 kW | cost/EV 50 kW | utility total CAD (24 / 50 kW) | paper |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for n in (1, 2, 3):
        key = f"cs4_mixed_a{n}"
        r = res.get(key)
        if r is None or r.metrics is None:
            continue
        sc = scn.from_dict(_merge(base, r.case.values), base_dir=r.run_dir.parent)
        s = mt.load_series(r.run_dir / "bag")
        cap = sc.ev_capacity_mw()
        imp = mt.ev_impact(s.ev_t_s, s.ev_p_mw, cap, sc["ev.rate_kw"], t_end_s=float(s.t_s[-1]))
        c24, c50 = imp.cost_per_ev_cad[24.0], imp.cost_per_ev_cad[50.0]
        u24, u50 = imp.utility_cost_cad[24.0], imp.utility_cost_cad[50.0]
        lines.append(f"| attack {n}, robust mixed | {imp.evs:,} | {imp.engaged_s:.1f} | "
                     f"{imp.energy_lost_kwh:.4f} | {imp.charging_missed_kwh:.3f} | "
                     f"{imp.range_lost_miles:.2f} | {c24 * 100:.2f} c | {c50 * 100:.2f} c | "
                     f"{u24:,.0f} / {u50:,.0f} | {PAPER_EV[n]} |")
    return "\n".join(lines) + (
        f"\n\nEach bus's set-point is shared by its capacity / {base.get('ev', {}).get('rate_kw', 24)} kW "
        "EVs (`evshield.metrics.ev_impact`); energy lost = net V2G energy given, charging missed = "
        "rate x time engaged; range at "
        f"{mt.KWH_PER_MILE} kWh/mile (paper section 3.7); cost = recharging lost + missed at a 24 kW "
        "(7.53 CAD/h) or 50 kW (12.77 CAD/h) Quebec station, billed per whole second (section 4.8). "
        "Paper: 1,683-2,072 CAD in total for attacks 2-3.\n")


DIFFERENCES_ALL = st.DIFFERENCES + [
    "Table 2: the unmitigated impact grows linearly with the magnitude, as in the paper, from "
    "the smaller base of our better-damped grid (0.04-0.35 Hz against the paper's 0.17-1.58 Hz). "
    "Mitigated (defender always engaged, as in the paper's section 4.6), the residual also "
    "scales with the attack, so the reduction stays about the same across magnitudes.",
    "Table 3: for robust H2 and mixed, our gain limits match the paper's at sigma = -2 and -1 "
    "and the lower limits at sigma = 1 and 2; at sigma >= 0 our upper limits are far larger "
    "(the loop tolerates large gain increases) and the sigma = 0 lower limit smaller (0.04 "
    "against 0.18). Our H-inf gain has the same margins as the others at negative sigma, where "
    "the paper's is wider (0.20-0.29 lower limits).",
    "Table 4: the tuned loop is verified stable with up to 10 ms of delay on the sampled "
    "model (its delay margin is in the gain file); against the frequency-feedback attack 3 the "
    "residual is so small that delays up to 10 ms change it little, unlike the paper's 5-13x "
    "growth.",
    "EV-feedback uncertainty: ±5 % per channel, redrawn every frame, averages out through the "
    "grid's inertia; it moves our max |Δf| by < 0.001 Hz for either controller, so Fig. 25's "
    "robust-better-than-nominal is not visible here (the nominal mixed gain is even slightly "
    "better: the robust design is more conservative).",
    "Clustering: whole clusters of 10 EVs x 24 kW = 240 kW change the set-points by at most "
    "0.73 MW (peak command 68 MW per bus), which leaves max and mean |Δf| unchanged to 4 digits; "
    "the paper's drop from 99.5 % to 95.4 % is not reproduced.",
    "Fig. 26: the max |Δf| falls steadily with the defender's resources; even 10 % of the attack "
    "load still helps (the paper: no positive impact from 20 % down).",
    "Threshold: with our assumed load noise (std 1 % of each bus's load per 1-s block) the "
    "per-minute max reaches 0.0265 Hz (paper 0.022 Hz) and the rule (1.25 x the 99.99th "
    "percentile, rounded up to 5 mHz) gives 0.035 Hz; a std of about 0.85 % would reproduce "
    "the paper's 0.022 Hz, which is linear in it.",
    "The operating points scale every load, the generator dispatch and the generator ratings by "
    "one factor (offline_synthesis/offline_synthesis/case/README.md: with the dispatch alone the "
    "8,214 MW point exceeds the case's capacity); the NSW grid's actual dispatch is not known. "
    "As in the paper, the operating point changes the mitigation little, and the average "
    "point's gain works at the other two.",
    "The fleet model's hourly rates and durations are calibrated to the paper's published "
    "aggregates (2,064 MW public average, 2,960 MW total average, 1,196 MW minimum at 03:30), "
    "not to the Hydro-Quebec records, which are not public (offline_synthesis/fleet/README.md).",
    "At 8,214 MW the unmitigated 800 MW static attack drives the grid to a voltage collapse: "
    "the integration has no solution after 16.75 s, even with the case loads turning into "
    "impedances below 0.8 pu; with either mitigating gain the run completes at 0.033 Hz.",
    "Generator-39 trip without mitigation: the post-trip voltages hover at the 0.8 pu load "
    "conversion limit and the loads' switching between constant power and impedance keeps a "
    "slow oscillation (about 0.18 Hz, 0.2-0.4 Hz deep); the mixed controller holds 0.07 Hz "
    "(paper: > 1 Hz without, 0.1 Hz with mitigation).",
    "EV cost: all 85,990 EVs of the average fleet take part (every bus is commanded), against "
    "the paper's implied 33,000, so our utility total is larger; per EV the attack-2 figure "
    "(6.28 c at 24 kW) equals the paper's.",
]


def report_all(results: list[CaseResult], base: dict, out_dir: Path,
               switching_hz: dict[str, float], threshold: ThresholdStudy | None, profile,
               wall_s: float, quick: bool) -> str:
    """``REPORT.md`` of ``evshield study all`` (``switching_hz``: {grid: Hz})."""
    res = {r.case.key: r for r in results}
    failed = [r for r in results if r.metrics is None]
    runs = {r.run_dir.name: r.metrics.get("wall_s") or 0.0 for r in results if r.metrics}
    lines = [f"# EV-Shield: the paper's studies{' (quick subset)' if quick else ''}", "",
             f"{len(results)} rows through the ROS graph ({len(runs)} distinct runs, "
             f"{sum(runs.values()) / 60:.1f} min of lock-step running without process start-up; "
             f"this invocation took {wall_s / 60:.1f} min, finished runs come from the cache; "
             f"{len(failed)} failed). Every row runs on the nonlinear ANDES New England plant "
             "with PSS (unless it says otherwise); the normal-fluctuation study runs on the "
             "full-order linear model. Reproduce: `evshield study all"
             f"{' --quick' if quick else ''}`.", ""]
    if switching_hz:
        lines += ["Switching attack frequency: " + ", ".join(
            f"**{hz:.3f} Hz** ({st.GRIDS[g].label})" for g, hz in switching_hz.items()) + " "
                  + ("(the linear model's inter-area mode: the quick subset skips the "
                     "reconnaissance run)." if quick else "(the attacker's chirp reconnaissance)."),
                  ""]
    sections = [
        ("Table 2: smaller attacks (section 4.6)", table2_markdown(res)),
        ("Table 3: disk margins (section 5.1)", table3_markdown()),
        ("Table 4: communication delay (section 5.3)", st.delay_table_markdown(results)),
        ("EV-feedback uncertainty (section 5.1, Fig. 25)", uncertainty_markdown(res)),
        ("Defender resources (section 5.2, Fig. 26)", resources_markdown(res, out_dir)),
        ("Clustering (section 5.4)", clustering_markdown(res)),
        ("Threshold and normal fluctuations (section 4.9, Figs. 23-24)",
         threshold_markdown(threshold, res, out_dir)),
        ("Operating points (section 5.5)", operating_points_markdown(res)),
        ("EV fleet (section 4, Fig. 3)", fleet_markdown(profile, res, out_dir)),
        ("EV range and cost (sections 4.7-4.8)", ev_impact_markdown(res, base)),
    ]
    grids = st.grids_table(results)
    if grids and any(r.case.grid != "new_england" for r in results):
        sections.insert(0, ("Case studies 1, 2 and 4 on both grids (issue 13)", grids))
    for title, body in sections:
        lines += [f"## {title}", "", body, ""]
    lines += ["## Case studies 1-4 and every row", "", st.results_table(results, base), ""]
    notes = st.checks(results)
    if notes:
        lines += ["## Checks", ""] + [f"- {n}" for n in notes] + [""]
    lines += ["## Where the figures differ from the paper, and why", ""]
    lines += [f"- {n}" for n in DIFFERENCES_ALL] + [""]
    lines += ["## Figures of every run", ""]
    seen = set()
    for r in results:
        if r.metrics is not None and r.run_dir.name not in seen:
            seen.add(r.run_dir.name)
            lines += [f"### {r.case.study}: {r.case.label}", "",
                      f"![{r.case.key}]({r.run_dir.name}/frequencies.png)", ""]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------ runner

def run_all(out_dir: Path, base: dict, quick: bool, progress: bool, switching_hz: float | None,
            only: list[str] | None = None, fanout=None) -> tuple[str, bool]:
    """Run ``evshield study all`` into ``out_dir``; returns (report text, every row ok).

    ``fanout`` (:class:`evshield.study_jobs.Fanout`): how the graph rows run (default: one
    at a time in this process)."""
    t0 = time.monotonic()
    cases = all_case_list()
    keys = set(QUICK_ALL) if quick else set(only or [c.key for c in cases] + ["threshold_a3"])
    known = {c.key for c in cases} | {"threshold_a3"}
    if keys - known:
        raise ValueError(f"unknown rows {sorted(keys - known)}; rows are " + ", ".join(sorted(known)))
    seed = int(base.get("uncertainty", {}).get("seed", 1))
    threshold = None
    if quick or "threshold_a3" in keys:
        print("[study] normal fluctuations on the linear model", file=sys.stderr, flush=True)
        threshold = threshold_study(QUICK_DAYS if quick else 21.0, seed, progress)
        cases.append(threshold_case(threshold.threshold_hz))
        keys.add("threshold_a3")
    keys |= {c.baseline for c in cases if c.key in keys and c.baseline}
    cases = [c for c in cases if c.key in keys]
    hz = st.switching_frequencies(cases, base, out_dir, progress, switching_hz,
                                  estimate=_model_switching_hz if quick else None,
                                  recon_base=fanout.serial_base(base) if fanout else base)
    profile = fleet_profile(seed)
    results = st.run_cases(cases, out_dir, base, hz, progress=progress,
                           duration_s=QUICK_DURATION_S if quick else None, fanout=fanout)
    report = report_all(results, base, out_dir, hz, threshold, profile,
                        time.monotonic() - t0, quick)
    return report, all(r.metrics is not None for r in results)


def _model_switching_hz(grid: str = "new_england") -> float:
    """Frequency of the inter-area mode of the grid's linear model (plant.model), Hz."""
    from offline_synthesis.linear import LinearModel
    from offline_synthesis.modes import electromechanical_modes, inter_area_mode

    from . import scenario as scn

    sc = scn.from_dict(st.GRIDS[grid].values, base_dir=Path("."))
    model = LinearModel.load(sc.linear_model_path)
    mode = inter_area_mode(electromechanical_modes(model))
    if mode is None:
        raise RuntimeError("the linear model has no inter-area mode")
    return float(mode.freq_hz)
