"""Case studies 1-4 and the non-attack events (paper sections 4.2-4.5, 4.9) through the ROS graph.

A study is data: a list of :class:`Case` rows, each a scenario (overrides of
``scenarios/cases/base.yaml``) and, for mitigated rows, the key of the
matching no-mitigation row.  :func:`run_cases` runs every row as its own
graph of node processes, writes one run folder and PNG per row, and
:func:`report_markdown` turns the results into the report.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import json
import re
import shutil
import sys
from pathlib import Path

import numpy as np
from offline_synthesis.case_spec import NEW_ENGLAND, resolve_case

from . import scenario as scn

#: EV buses and the default per-bus capacity come from the topic contract.
from evshield_base import contract
from evshield_base.contract import EV_BUSES, default_ev_capacity_mw

ATTACK_BUSES = list(NEW_ENGLAND.attack_buses)
ATTACK4_BUSES = list(NEW_ENGLAND.attack4_buses)

#: Robust mixed mitigation goals per attack: (max, mean) |Δf| reduction against the unmitigated
#: run, %, as the case-study checks judge them (the paper eliminates every attack).
REDUCTION_GOALS_PCT = {1: (95, 97), 2: (95, 97), 3: (97, 97), 4: (97, 97)}
ATTACK_TYPES = {1: "static", 2: "switching", 3: "dynamic", 4: "dynamic"}


def attacks_of(case) -> tuple[dict, dict]:
    """Attacks 1-4 of the paper on the grid ``case`` (a CaseSpec): the scenario attack sections
    (1-3: ``attack_mw`` over ``attack_buses``; 4: ``attack4_mw`` over ``attack4_buses``) and the
    extra attacker parameters (attack 4: split by load, eigenvalues further right)."""
    sections = {n: {"type": ATTACK_TYPES[n], "magnitude_mw": case.attack_mw,
                    "buses": list(case.attack_buses)} for n in (1, 2, 3)}
    sections[4] = {"type": "dynamic", "magnitude_mw": case.attack4_mw,
                   "buses": list(case.attack4_buses)}
    params = {3: {"lambda_att": 0.3},
              4: {"lambda_att": 0.5, "weights": [case.loads_mw[b] for b in case.attack4_buses]}}
    return sections, params


#: Attack sections of the scenarios: attacks 1-4 of the paper on New England (800 MW; attack 4
#: 395.96 MW, as in the paper), and their extra attacker parameters.
ATTACKS, ATTACKER_PARAMS = attacks_of(NEW_ENGLAND)
#: The estimator attack, beyond the paper (attacker_node 'dynamic_estimator'): its own observer
#: closed with its gain has an eigenvalue at +0.209 1/s, which no feedback defender can move.
ESTIMATOR_ATTACK = {"attack": {"type": "dynamic_estimator", "magnitude_mw": 800.0,
                               "buses": ATTACK_BUSES},
                    "nodes": {"attacker": {"lambda_att": 0.2, "n_modes": 3}}}
#: Rows of the paper's section 4.9 (trips, Fig. 24) keep the engagement threshold; every other
#: study row runs with the defender always engaged, as the paper's sections 4.3-4.8 and 5 do.
THRESHOLD = {"controller": {"always_engaged": False}}
EVENTS = {"line": "trip_line 4 5 at 5.0", "gen": "trip_generator 39 at 5.0"}
#: The defender's engagement threshold in every case-study row (paper section 4.9), Hz.
ENGAGE_HZ = scn.default("controller.threshold_hz")


@dataclasses.dataclass(frozen=True)
class Grid:
    """A grid of the case studies: the scenario overrides that select it, the suffix of its
    gain files (``gains/<name>_robust<suffix>``) and the prefix of its row keys."""

    label: str
    values: dict
    gain_suffix: str = ""
    key_prefix: str = ""
    short: str = ""          # what its rows' labels start with ('' for New England)
    attacker: dict = dataclasses.field(default_factory=dict)   # attack n -> attacker parameters
    case: str = "new_england"   # the case file whose attack buses and sizes its rows use


#: The grids of ``evshield study cases`` (``--case`` picks one): the ANDES New England case,
#: the one with fast static exciters, typical governors and retuned PSS (issue 13,
#: ``offline_synthesis/case/README.md``), and NPCC and WECC (issue 12); on all but New England
#: only the robust mixed gain is synthesized.
GRIDS = {
    "new_england": Grid("New England, ANDES ieee39_full (IEEEX1 exciters)", {}),
    "static_exciters": Grid(
        "New England, static exciters (SEXS, TGOV1, IEEEST)",
        {"plant": {"case": "package://offline_synthesis/case/ieee39_static_exciters.xlsx",
                   "model": "package://offline_synthesis/case/ieee39_linear_static_exciters.npz"}},
        "_static_exciters", "se_", "static exciters",
        # attack 4's buses cannot move more than one swing mode here without pulling an
        # untargeted one unstable (the design refuses that: +0.478 1/s with the inter-area
        # modes as targets): it targets the cheapest, the 0.711 Hz inter-area mode
        {4: {"target_modes": "1"}}),
    # the bigger grids (issue 12): each with its own attack buses and size (case file), its own
    # gain, and the frequency-feedback attacks on the most cheaply moved swing mode (with the
    # inter-area modes as targets the design pulls an untargeted mode unstable on both)
    **{name: Grid(label, {"plant": {"case": name}}, f"_{name}", f"{name}_", short,
                  {3: {"target_modes": "1"}, 4: {"target_modes": "1"}}, name)
       for name, label, short in (("npcc", "NPCC 140-bus (IEEEX1, TGOV1)", "NPCC"),
                                  ("wecc", "WECC 179-bus (IEEEG1, IEEEST)", "WECC"))},
}
#: The grids of ``evshield study cases`` (and ``study all``) unless ``--case`` names another.
DEFAULT_GRIDS = ("new_england", "static_exciters")


@dataclasses.dataclass(frozen=True)
class Case:
    """One row of the report.

    Attributes
    ----------
    key : str              unique id, also the run folder name
    study : str            'CS1', 'CS2', ...
    label : str            what the row shows
    values : dict          scenario overrides (nested, as in the YAML)
    baseline : str or None key of the matching no-mitigation row
    paper : str            the paper's figure for this row ('' if none)
    grid : str             key of :data:`GRIDS` (its values are part of ``values``)
    """

    key: str
    study: str
    label: str
    values: dict
    baseline: str | None = None
    paper: str = ""
    grid: str = "new_england"


def _attack(n: int, case: str = "new_england") -> dict:
    """Attack ``n`` of the paper on the grid of the case file ``case`` (scenario overrides)."""
    sections, params = (ATTACKS, ATTACKER_PARAMS) if case == "new_england" else \
        attacks_of(resolve_case(case))
    return {"attack": dict(sections[n]), "nodes": {"attacker": dict(params.get(n, {}))}}


def _no_ev(buses) -> dict:
    """Defender and CMS parameters for a fleet without EVs on ``buses``."""
    cap = default_ev_capacity_mw()
    cap = [0.0 if b in buses else float(c) for b, c in zip(EV_BUSES, cap)]
    ev = {"ev_capacity_mw": cap, "ev_capacity_mvar": cap}
    return {"nodes": {"defender": dict(ev), "cms_ocpp_bridge": dict(ev)}}


def _merge(*parts: dict) -> dict:
    out: dict = {}
    for part in parts:
        for k, v in part.items():
            if isinstance(v, dict) and isinstance(out.get(k), dict):
                out[k] = _merge(out[k], v)
            else:
                out[k] = copy.deepcopy(v)
    return out


def _ctl(name: str | None, grid: str = "new_england") -> dict:
    if name is None:                    # no mitigation: the grid without its control room
        return {"controller": {"enabled": False, "open_loop": True}}
    return {"controller": {"enabled": True, "gain_file": f"package://offline_synthesis/gains/"
                                                         f"{name}_robust{GRIDS[grid].gain_suffix}"}}


def case_list(grids=DEFAULT_GRIDS) -> list[Case]:
    """Every row of ``evshield study cases`` on ``grids`` (keys of :data:`GRIDS`)."""
    rows = new_england_case_list() if "new_england" in grids else []
    for g in grids:
        if g != "new_england":
            rows += grid_case_list(g)
    return rows


def grid_case_list(grid: str) -> list[Case]:
    """Case studies 1, 2 and 4 on another grid: attacks 1-3 without PSS, attacks 1-4 with PSS
    without mitigation and with its robust mixed gain (paper sections 4.2, 4.3, 4.5)."""
    gr = GRIDS[grid]
    at = lambda n: _merge(gr.values, _attack(n, gr.case),  # noqa: E731
                          {"nodes": {"attacker": gr.attacker[n]}} if n in gr.attacker else {})
    on = f"{gr.short}: " if gr.short else ""
    # without mitigation the observer still runs, on the grid's own gain file (its channels)
    off = _merge(_ctl("mixed", grid), _ctl(None))
    rows = [Case(f"{gr.key_prefix}cs1_a{n}", "CS1", f"{on}attack {n}, no PSS, no mitigation",
                 _merge(at(n), {"plant": {"pss": False}}, off), grid=grid,
                 paper=PAPER[("CS1", n)]) for n in (1, 2, 3)]
    rows += [Case(f"{gr.key_prefix}cs2_a{n}", "CS2" if n < 4 else "CS4",
                  f"{on}attack {n}, PSS, no mitigation", _merge(at(n), off), grid=grid,
                  paper=PAPER.get(("CS2", n), PAPER.get(("nomit", n), ""))) for n in (1, 2, 3, 4)]
    rows += [Case(f"{gr.key_prefix}cs4_mixed_a{n}", "CS4", f"{on}attack {n}, robust mixed",
                  _merge(at(n), _ctl("mixed", grid)), f"{gr.key_prefix}cs2_a{n}",
                  PAPER[("mixed", n)], grid=grid) for n in (1, 2, 3, 4)]
    return rows


#: The paper's figures (sections 4.2-4.5, 4.9).
PAPER = {
    ("CS1", 1): "drop to 59 Hz, growing oscillations", ("CS1", 2): "71 Hz in 10 s",
    ("CS1", 3): "74 Hz", ("CS2", 1): "0.4 Hz drop", ("CS2", 2): "max 1.08, mean 0.74 Hz",
    ("CS2", 3): "max 1.58, mean 1.06 Hz", ("h2", 2): "max 0.065 (93.9 %), mean 0.04 Hz",
    ("h2", 3): "max 0.007 (99.6 %), mean 0.004 Hz", ("hinf", 2): "0.01 Hz, recovers",
    ("hinf", 3): "max 0.1 (93.7 %), mean 0.05 Hz",
    ("hinf", 2, "noev"): "max 0.1 (90.7 %), mean 0.04 Hz",
    ("h2", 3, "noev"): "max 0.06 (96.2 %), mean 0.03 Hz",
    ("mixed", 1): "eliminated", ("mixed", 2): "max 0.006 (99.5 %), mean 0.003 Hz",
    ("mixed", 3): "max 0.01 (99.4 %), mean 0.008 Hz", ("mixed", 4): "< 0.01 Hz",
    ("mixed", 2, "noev"): "max 0.09 Hz (91.7 %)", ("mixed", 3, "noev"): "max 0.07 Hz (95.6 %)",
    ("nomit", 4): "61.25 Hz mean, 61.49 Hz peak", ("line",): "eliminated",
    ("gen",): "> 1 Hz without, 0.1 Hz with mitigation", ("est",): "(beyond the paper)",
}


def new_england_case_list() -> list[Case]:
    """The rows of ``evshield study cases`` on the New England case of the first wave."""
    P = PAPER
    rows: list[Case] = []
    for n in (1, 2, 3):
        rows.append(Case(f"cs1_a{n}", "CS1", f"attack {n}, no PSS, no mitigation",
                         _merge({"plant": {"pss": False}}, _attack(n), _ctl(None)),
                         paper=P[("CS1", n)]))
    for n in (1, 2, 3, 4):
        rows.append(Case(f"cs2_a{n}", "CS2" if n < 4 else "CS4",
                         f"attack {n}, PSS, no mitigation", _merge(_attack(n), _ctl(None)),
                         paper=P.get(("CS2", n), P.get(("nomit", n), ""))))
    for ctl in ("h2", "hinf"):
        for n in (2, 3):
            rows.append(Case(f"cs3_{ctl}_a{n}", "CS3", f"attack {n}, robust {ctl}",
                             _merge(_attack(n), _ctl(ctl)), f"cs2_a{n}", P[(ctl, n)]))
            rows.append(Case(f"cs3_{ctl}_a{n}_noev4", "CS3",
                             f"attack {n}, robust {ctl}, no EVs on bus 4",
                             _merge(_attack(n), _ctl(ctl), _no_ev([4])), f"cs2_a{n}",
                             P.get((ctl, n, "noev"), "")))
    for n in (1, 2, 3, 4):
        rows.append(Case(f"cs4_mixed_a{n}", "CS4", f"attack {n}, robust mixed",
                         _merge(_attack(n), _ctl("mixed")), f"cs2_a{n}", P[("mixed", n)]))
        rows.append(Case(f"cs4_mixed_a{n}_noev", "CS4", f"attack {n}, robust mixed, "
                         f"no EVs on the attacked buses",
                         _merge(_attack(n), _ctl("mixed"), _no_ev(ATTACKS[n]["buses"])),
                         f"cs2_a{n}", P.get(("mixed", n, "noev"), "")))
    rows.append(Case("beyond_est_nomit", "beyond", "estimator attack, no mitigation",
                     _merge(ESTIMATOR_ATTACK, _ctl(None)), paper=P[("est",)]))
    rows.append(Case("beyond_est_mixed", "beyond", "estimator attack, robust mixed",
                     _merge(ESTIMATOR_ATTACK, _ctl("mixed")), "beyond_est_nomit", P[("est",)]))
    for ev, text in EVENTS.items():
        what = "line 4-5 trip" if ev == "line" else "generator 39 trip"
        base = {"attack": {"type": "none"}, "nodes": {"grid_sim": {"events": [text]}}}
        rows.append(Case(f"ev_{ev}_nomit", "events", f"{what}, no mitigation",
                         _merge(base, _ctl(None))))
        rows.append(Case(f"ev_{ev}_mixed", "events", f"{what}, robust mixed, engaged above "
                         f"{ENGAGE_HZ} Hz", _merge(base, _ctl("mixed"), THRESHOLD),
                         f"ev_{ev}_nomit", P[(ev,)]))
    return rows


#: Paper Table 4: max |Δf| (Hz) under attack 3 for equal delays in every channel.
DELAYS_MS = (0, 1, 2, 4, 6, 8, 10)
PAPER_TABLE4 = {"h2": (0.006, 0.012, 0.02, 0.025, 0.029, 0.03, 0.032),
                "hinf": (0.1, 0.13, 0.17, 0.19, 0.21, 0.24, 0.26),
                "mixed": (0.01, 0.04, 0.07, 0.1, 0.11, 0.12, 0.13)}


def delay_case_list() -> list[Case]:
    """Paper Table 4 and section 5.3: attack 3 against the robust controllers with delays."""
    rows = [Case("d_nomit", "delays", "attack 3, no mitigation", _merge(_attack(3), _ctl(None)),
                 paper="max 1.58 Hz")]
    for ctl in ("h2", "hinf", "mixed"):
        for d, paper in zip(DELAYS_MS, PAPER_TABLE4[ctl]):
            rows.append(Case(f"d_{ctl}_{d}ms", "delays", f"attack 3, robust {ctl}, {d} ms delay",
                             _merge(_attack(3), _ctl(ctl), {"delays": {"type": "fixed",
                                                                       "mean_ms": float(d)}}),
                             "d_nomit", f"max {paper} Hz"))
        rows.append(Case(f"d_{ctl}_gauss", "delays",
                         f"attack 3, robust {ctl}, Gaussian delay in [0, 10] ms per channel",
                         _merge(_attack(3), _ctl(ctl), {"delays": {
                             "type": "gaussian", "mean_ms": 5.0, "std_ms": 2.5, "max_ms": 10.0,
                             "per": "channel"}}), "d_nomit",
                         "max 0.026 (98.4 %), mean 0.013 Hz (98.8 %)" if ctl == "mixed" else ""))
    # over the link in realtime: the linear plant (beside the link on this 2-core machine ANDES
    # misses every 10 and 20 ms deadline), at 10 ms frames and at 20 ms, the link's fastest
    # sustained cadence (bench/bench_ocpp_link.py), with a gain designed for 20 ms frames; each
    # beside the same realtime run without the network and the unmitigated run
    # (the observer runs without mitigation too, on the gain file of the frames)
    for sfx, frames in (("", {}), ("_20ms", {"plant": {"frame_period_s": SLOW_FRAME_S},
                                             "controller": {"gain_file": SLOW_GAIN}})):
        lin = _merge({"plant": {"type": "linear"}}, frames)
        rt = {"ros": {"mode": "realtime"}}
        what = "frames every 20 ms (50 rounds/s)" if sfx else "frames every 10 ms"
        rows.append(Case(f"d_lin_nomit{sfx}", "delays",
                         f"attack 3, no mitigation, linear plant, {what}",
                         _merge(_attack(3), _ctl(None), lin)))
        rows.append(Case(f"d_lin_mixed_rt{sfx}", "delays",
                         f"attack 3, robust mixed, no network, linear plant, realtime, {what}",
                         _merge(_attack(3), _ctl("mixed"), lin, rt), f"d_lin_nomit{sfx}"))
    # each link row is its no-network row (plant, frames, mode, gain) over the link
    by_key = {r.key: r for r in rows}
    for key, (what, ref) in OCPP_ROWS.items():
        rows.append(Case(key, "delays",
                         f"attack 3, robust mixed, real OCPP 2.1 link ({OCPP_LINK_LABEL}), {what}",
                         _merge(by_key[ref].values, {"ocpp": dict(OCPP_LINK)}),
                         by_key[ref].baseline))
    return rows


#: The real-link rows of the delay study: WebSocket + TLS with Basic auth, one station per bus,
#: the stations in one process (the CSMS has the other core: shorter round trips than with two).
OCPP_LINK = {"transport": "websocket", "security_profile": 2, "stations_per_bus": 1,
             "processes": 1}
OCPP_LINK_LABEL = "WebSocket + TLS, security profile 2, 19 stations, measured delay"
#: Frame period of the link's fastest sustained cadence, s, and the gain designed for it.
SLOW_FRAME_S = 0.02
SLOW_GAIN = "package://offline_synthesis/gains/mixed_robust_20ms"
#: Link rows: key -> (label, the no-network row it is judged against and runs as, over the link).
OCPP_ROWS = {"d_mixed_ocpp": ("lock-step", "d_mixed_0ms"),
             "d_mixed_ocpp_rt": ("realtime, linear plant, frames every 10 ms", "d_lin_mixed_rt"),
             "d_mixed_ocpp_rt20": ("realtime, linear plant, frames every 20 ms (50 rounds/s)",
                                   "d_lin_mixed_rt_20ms")}


#: The ``--quick`` subset of the delay study: the mixed controller at 0 and 10 ms.
QUICK_DELAYS = ("d_mixed_0ms", "d_mixed_10ms")


def delay_table_markdown(results: list[CaseResult]) -> str:
    """Table 4 layout: one row per controller, ours / paper per delay (max |Δf|, Hz)."""
    m = {r.case.key: r.metrics for r in results if r.metrics is not None}
    head = "| controller | " + " | ".join(f"{d} ms" for d in DELAYS_MS) + " | Gaussian [0, 10] ms |"
    lines = [head, "|---|" + "---|" * (len(DELAYS_MS) + 1)]
    for ctl in ("h2", "hinf", "mixed"):
        cells = []
        for d, paper in zip(DELAYS_MS, PAPER_TABLE4[ctl]):
            v = m.get(f"d_{ctl}_{d}ms")
            cells.append(f"{_fmt(v['overall']['max_abs_dev_hz']) if v else '-'} ({paper})")
        g = m.get(f"d_{ctl}_gauss")
        gs = "-" if not g else (f"{_fmt(g['overall']['max_abs_dev_hz'])}, "
                                f"{g['reduction_pct']['max']:.1f} % / {g['reduction_pct']['mean']:.1f} % "
                                "eliminated (max / mean)")
        lines.append(f"| robust {ctl} | " + " | ".join(cells) + f" | {gs} |")
    out = "\n".join(lines) + "\n\nOurs (paper's Table 4 in brackets), max |Δf| in Hz, nonlinear plant.\n"
    link_rows = [(key, m[key]) for key in OCPP_ROWS if m.get(key)]
    if link_rows:
        out += ("\nOver a real OCPP 2.1 link (" + OCPP_LINK_LABEL + "; attack 3, robust mixed):\n\n"
                "| run | max \\|Δf\\| Hz | vs no network, 0 ms delay | vs no network, Gaussian "
                "0-10 ms delay | link delay p50 / p99 / max ms | reports missing |\n"
                "|---|---|---|---|---|---|\n")

        def vs(mx, ref):
            r = m.get(ref)
            return "-" if not r else (f"{100 * (mx / r['overall']['max_abs_dev_hz'] - 1):+.1f} % "
                                      f"({_fmt(r['overall']['max_abs_dev_hz'])})")
        for key, v in link_rows:
            what, ref = OCPP_ROWS[key]
            d = (v.get("ocpp_link") or {}).get("delay_ms") or {}
            lc = (v.get("ocpp_link") or {}).get("link_counters") or {}
            mx = v["overall"]["max_abs_dev_hz"]
            delay = " / ".join("-" if d.get(k) is None else f"{d[k]:.1f}"
                               for k in ("rtt_p50_ms", "rtt_p99_ms", "rtt_max_ms"))
            miss = lc.get("missing_reports")
            total = (lc.get("reports") or 0) + (miss or 0)
            gauss = vs(mx, "d_mixed_gauss") if ref == "d_mixed_0ms" else "-"
            out += (f"| {what} | {_fmt(mx)} | {vs(mx, ref)} | {gauss} | {delay} | "
                    f"{'-' if miss is None else f'{miss} of {total}'} |\n")
    return out


#: The ``--quick`` subset (CI): attack 1 and attack 3 with and without the mixed controller.
QUICK = ("cs2_a1", "cs4_mixed_a1", "cs2_a3", "cs4_mixed_a3")


@dataclasses.dataclass
class CaseResult:
    """Outcome of one row: its metrics dict (``metrics.json``) or the error."""

    case: Case
    run_dir: Path
    metrics: dict | None
    error: str = ""


def base_scenario(path: Path) -> dict:
    """The common scenario of the case studies (``scenarios/cases/base.yaml``), as a dict."""
    import yaml

    try:
        return yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise scn.ScenarioError(f"case-study base scenario {path}: {exc}") from None


def reconnaissance(base: dict, out_dir: Path, progress: bool, recon_s: float = 60.0,
                   grid: str = "new_england") -> float:
    """Run the switching attacker's chirp reconnaissance through the graph; return its frequency (Hz).

    The attacker identifies the frequency from the PMU frames it sees and logs
    it (``reconnaissance: switching at F Hz``); the run stops just after.  ``grid``
    (a key of :data:`GRIDS`) selects the grid; its run folder is ``recon`` for New England,
    ``recon_<grid>`` for another.
    """
    from .session import run_once

    values = _merge(base, GRIDS[grid].values, {"name": "recon", "duration_s": recon_s + 1.5,
                           "compare_no_mitigation": False, **_ctl(None),
                           "attack": {"type": "switching", "start_s": recon_s + 1.0,
                                      "freq_hz": 0.0,
                                      "magnitude_mw": _attack(2, GRIDS[grid].case)["attack"]
                                      ["magnitude_mw"]},
                           "nodes": {"attacker": {"recon_s": recon_s}}})
    sc = scn.from_dict(values, base_dir=out_dir)
    run_dir = out_dir / ("recon" if grid == "new_england" else f"recon_{grid}")
    log = run_dir / "logs" / "attacker.log"
    stamp = run_stamp(sc)

    def found() -> list[str]:
        return re.findall(r"reconnaissance: switching at ([0-9.]+) Hz",
                          log.read_text(errors="replace") if log.exists() else "")

    if (run_dir / "scenario.json").exists() and (run_dir / "scenario.json").read_text() == stamp \
            and found():
        print("[study] reconnaissance: cached", file=sys.stderr)
        return float(found()[-1])
    if run_dir.exists():                    # a stale or failed attempt
        shutil.rmtree(run_dir)
    out = run_once(sc, run_dir, label="reconnaissance", progress=progress)
    if not out.ok or not found():
        raise RuntimeError(f"reconnaissance run failed ({out.error or 'no frequency in the log'}); "
                           f"see {run_dir}")
    (run_dir / "scenario.json").write_text(stamp)
    return float(found()[-1])


def switching_frequencies(cases: list[Case], base: dict, out_dir: Path, progress: bool,
                          given_hz: float | None = None, estimate=None,
                          recon_base: dict | None = None) -> dict[str, float]:
    """{grid: Hz} of the switching attack for every grid with a switching row in ``cases``:
    ``given_hz`` for all, else ``estimate(grid)`` if given (e.g. the linear model's mode),
    else the grid's :func:`reconnaissance` through the graph (on ``recon_base``, default
    ``base``)."""
    hz: dict[str, float] = {}
    grids = {c.grid for c in cases if _merge(base, c.values)["attack"]["type"] == "switching"}
    for g in sorted(grids):
        if given_hz is not None:
            hz[g] = given_hz
        elif estimate is not None:
            hz[g] = estimate(g)
        else:
            print(f"[study] reconnaissance on {g}: the attacker's chirp through the graph",
                  file=sys.stderr)
            hz[g] = reconnaissance(base if recon_base is None else recon_base, out_dir,
                                   progress=progress, grid=g)
        print(f"[study] {g}: switching at {hz[g]:.3f} Hz", file=sys.stderr)
    return hz


def _sha256(path: Path) -> str:
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def run_stamp(sc: scn.Scenario) -> str:
    """What decides a run's outcome, as JSON: the scenario (without its name and output
    folder) and the SHA-256 of every file it reads (gain file, plant model or case,
    attacker model).  Two rows with the same stamp are the same run."""
    nested = sc.to_nested()
    nested.pop("name", None)
    nested.pop("output_dir", None)
    files = {}
    case = sc.case
    for key in ("controller.gain_file", "plant.model", "plant.case", "attack.model"):
        if key == "plant.case":
            paths = [p for p in (case.source, case.andes_case, case.dyr) if p is not None]
        elif key == "plant.model" and not sc[key] and case.linear_model is not None:
            paths = [case.linear_model]
        elif not sc[key]:
            continue
        elif key == "controller.gain_file":
            paths = [sc.resolve(key).with_suffix(".npz"), sc.resolve(key).with_suffix(".json")]
        else:
            paths = [sc.resolve(key)]
        files[key] = [_sha256(p) if p.is_file() else "missing" for p in paths]
    return json.dumps({"scenario": nested, "files": files}, sort_keys=True, default=str)


def run_cases(cases: list[Case], out_dir: Path, base: dict, switching_hz: dict[str, float],
              progress: bool = True, duration_s: float | None = None,
              fanout: "Fanout | None" = None) -> list[CaseResult]:
    """Run every case (baselines first) and write its metrics JSON and PNG.

    ``switching_hz``: the switching attack's frequency per grid, Hz (``{Case.grid: Hz}``,
    :func:`switching_frequencies`).

    A row that fails is reported with its error; the others go on.  A row
    whose run folder already holds a finished run of the same :func:`run_stamp`
    is not run again (resume after an interruption), and a row with the same
    stamp as an earlier row shares that row's run.

    ``fanout`` (:class:`evshield.study_jobs.Fanout`, default: one row at a time in
    this process, in the base scenario's ROS domain) runs the rows as parallel
    jobs, in a local process pool or on a Dask cluster, each in a ROS domain of
    its own.  The cache check and the bookkeeping stay here, on the client: a
    row is dispatched when its baseline has finished (its series goes with the
    job) and no earlier row with the same stamp is still running.  The rows'
    results do not depend on how they ran.  Ctrl-C (or SIGTERM, turned into
    ``KeyboardInterrupt`` by the command) stops every running row's nodes and
    raises ``KeyboardInterrupt``; finished rows stay cached.
    """
    import time

    from . import metrics as mt
    from .study_jobs import Fanout, RowJob, StudyProgress, new_study_id, unpack

    fanout = fanout or Fanout()
    backend = fanout.backend()
    parallel = not backend.inline
    by_key = {c.key: c for c in cases}
    order = sorted(cases, key=lambda c: c.baseline is not None)
    bags: dict[str, Path] = {}              # row key -> its bag
    load = functools.lru_cache(maxsize=None)(mt.load_series)  # a baseline's bag, read once
    results: dict[str, CaseResult] = {}
    owner: dict[str, str] = {}              # stamp -> key of the row that runs / ran it
    stamps: dict[str, str] = {}
    scenarios: dict[str, dict] = {}
    pending = list(order)                   # rows not yet done or dispatched, in order
    running: dict = {}                      # future -> (case, domain)
    visited = 0
    study_id = new_study_id()
    bar = StudyProgress(len(order)) if parallel else None
    say = bar.note if bar else (lambda text: print(text, file=sys.stderr, flush=True))
    t0 = time.monotonic()
    try:
        domains = fanout.domains(backend.slots, int(_merge(base).get("ros", {}).get("domain_id", scn.default("ros.domain_id"))))
    except Exception:
        backend.close()
        raise
    free = list(domains)
    if parallel:
        say(f"[study] {len(order)} rows on {backend.name}, ROS domains "
            f"{domains[0]}..{domains[-1]}")

    def finish(case: Case, res: CaseResult, ran: bool) -> None:
        results[case.key] = res
        if res.metrics is not None:
            bags.setdefault(case.key, res.run_dir / "bag")
        else:
            say(f"[study] {case.key}: failed: {res.error}")
        if bar:
            bar.finished(ran)

    def visit(case: Case) -> str:
        """Settle a row on the client if possible: 'done', 'wait', or 'run'."""
        if case.key not in stamps:
            values = _merge(base, case.values, {"name": case.key, "compare_no_mitigation": False})
            if duration_s is not None:
                values["duration_s"] = duration_s
            if values["attack"]["type"] == "switching":
                values["attack"]["freq_hz"] = switching_hz.get(case.grid, 0.0)
            scenarios[case.key] = values
            try:
                stamps[case.key] = run_stamp(scn.from_dict(values, base_dir=out_dir))
            except (ValueError, RuntimeError, OSError) as exc:
                stamps[case.key] = f"unstamped:{case.key}"
                _progress_line(case)
                finish(case, CaseResult(case, out_dir / case.key, None,
                                        str(exc).splitlines()[0]), False)
                return "done"
        stamp, run_dir = stamps[case.key], out_dir / case.key
        if owner.setdefault(stamp, case.key) != case.key:
            other = owner[stamp]
            if other not in results:
                return "wait"               # the same run is under way
            if results[other].metrics is not None:
                same = results[other]
                _progress_line(case)
                bags[case.key] = bags[other]
                say(f"[study] {case.key}: same run as {other}")
                finish(case, CaseResult(case, same.run_dir, same.metrics, same.error), False)
                return "done"
            owner[stamp] = case.key         # it failed there: this row runs it again
        done = run_dir / "metrics.json"
        if done.exists() and (run_dir / "scenario.json").exists() and \
                (run_dir / "scenario.json").read_text() == stamp:
            _progress_line(case)
            metrics = json.loads(done.read_text())
            say(f"[study] {case.key}: cached")
            finish(case, CaseResult(case, run_dir, metrics), False)
            return "done"
        if case.baseline in by_key and case.baseline not in results:
            return "wait"                   # its baseline has not finished yet
        return "run"

    def _progress_line(case: Case) -> None:
        nonlocal visited
        visited += 1
        if parallel:
            return
        elapsed = time.monotonic() - t0
        print(f"[study] {visited}/{len(order)} {case.key}: {case.label} "
              f"({elapsed / 60:.1f} min so far)", file=sys.stderr, flush=True)

    def dispatch(case: Case) -> None:
        run_dir = out_dir / case.key
        bser = None
        try:
            bser = load(bags[case.baseline]) if case.baseline in bags else None
        except (ValueError, RuntimeError, OSError) as exc:
            _progress_line(case)
            finish(case, CaseResult(case, run_dir, None, str(exc).splitlines()[0]), False)
            return
        domain = free.pop(0)
        _progress_line(case)
        if parallel:
            say(f"[study] {case.key}: {case.label} (ROS domain {domain})")
            bar.started()
        job = RowJob(case.key, scenarios[case.key], str(out_dir), str(run_dir), bser,
                     progress=progress and not parallel, ship=backend.ship, study_id=study_id)
        running[backend.submit(job, domain)] = (case, domain)

    def collect(fut) -> bool:
        """Book a finished job; False if it was interrupted."""
        case, domain = running.pop(fut)
        free.append(domain)
        free.sort()
        run_dir = out_dir / case.key
        try:
            res = fut.result()
        except Exception as exc:  # noqa: BLE001 - a lost worker fails its row, not the study
            text = (str(exc).splitlines() or [type(exc).__name__])[0]
            finish(case, CaseResult(case, run_dir, None, f"job lost: {text}"), True)
            return True
        if res.interrupted:
            finish(case, CaseResult(case, run_dir, None, "interrupted"), True)
            return False
        try:
            unpack(res, run_dir)
        except (ValueError, RuntimeError, OSError) as exc:
            res.metrics, res.error = None, str(exc).splitlines()[0]
        if res.metrics is not None:
            (run_dir / "scenario.json").write_text(stamps[case.key])
            if parallel:
                say(f"[study] {case.key}: done in {res.wall_s:.0f} s")
        finish(case, CaseResult(case, run_dir, res.metrics, res.error), True)
        return True

    try:
        while pending or running:
            for case in list(pending):
                if len(running) >= backend.slots:
                    break
                state = visit(case)
                if state == "wait":
                    continue
                pending.remove(case)
                if state == "run":
                    dispatch(case)
            finished = [f for f in running if f.done()]
            if not finished and running:
                time.sleep(0.2)
                if bar:
                    bar.draw()
                continue
            if not finished and pending:    # nothing runs and every row waits: a cycle
                case = pending.pop(0)
                _progress_line(case)
                finish(case, CaseResult(case, out_dir / case.key, None,
                                        f"waits for {case.baseline}, which cannot run first"),
                       False)
            for fut in finished:
                if not collect(fut):
                    raise KeyboardInterrupt
    except KeyboardInterrupt:
        _stop(backend, running, study_id, say)
        raise
    finally:
        if bar:
            bar.close()
        backend.close()
    return [results[c.key] for c in cases if c.key in by_key]


def _stop(backend, running: dict, study_id: str, say) -> None:
    """Ctrl-C: stop every running row (its launcher stops its nodes), wait for them."""
    import signal
    import time

    if not running:
        return
    say(f"[study] interrupted: stopping {len(running)} running rows")
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)   # a second Ctrl-C must not orphan them
    try:
        backend.stop(study_id)
        deadline = time.monotonic() + 60.0
        while any(not f.done() for f in running) and time.monotonic() < deadline:
            time.sleep(0.2)
    finally:
        signal.signal(signal.SIGINT, previous)


#: Why the figures differ from the paper (facts of this grid and these controllers).
DIFFERENCES = [
    "The ANDES New England case is much better damped than the paper's Simulink grid: the "
    "inter-area mode (0.68 Hz) has a damping ratio of 0.185 with or without PSS (`evshield "
    "model`), so the unmitigated attacks reach tenths of a Hz, not the paper's 1-14 Hz, and "
    "removing the PSS changes little (CS1 vs CS2; the static-exciter grid below is the one "
    "whose PSS matters).",
    "The dynamic attacks 3 and 4 are the literature's frequency feedback (refs. [11] [12]): "
    "w = sat(-K_att df), K_att the least-norm gain that moves the undefended grid's three "
    "inter-area modes to Re(s) = +0.3 1/s (attack 4: +0.5, on buses 3, 4, 18, 39). Started by "
    "a 10 % kick, the loads saturate within a few seconds; unmitigated, the oscillation then "
    "stays at tenths of a Hz on this well-damped grid instead of the paper's 1.58 Hz.",
    "The estimator attack (the previous attack 3, kept as a row beyond the paper) runs its "
    "own observer of three grid modes closed with its gain; that observer has an eigenvalue at "
    "+0.209 1/s, so it oscillates by itself whatever the grid does and no feedback defender "
    "can make it die out: the defended grid is driven by a saturated 800 MW oscillation and "
    "settles into a forced response of about budget x the defended loop's gain at its "
    "frequency.",
    "The controllers are proportional state feedback through an observer with the control "
    "effort in the performance output (the paper's problems are unbounded without it); the "
    "effort weight is tuned (`evshield synthesize --tune`): the smallest weight whose loop "
    "passes every check at 10 ms frames and up to 10 ms delay, fits the EV fleet and keeps "
    "the paper's disk margin. They still leave a steady offset against a persistent static "
    "load.",
    "The static-exciter grid (issue 13; fast SEXS exciters, typical TGOV1 governors, IEEEST "
    "tuned by phase compensation) behaves like the paper's: without PSS, attacks 1-3 take it "
    "out of the 57.5-61.5 Hz trip band within 13-20 s (the plant ends the run there, as "
    "under-frequency relays would trip the machines); with PSS the unmitigated attacks reach "
    "0.57-1.27 Hz, 1.8-3.6 x the first grid's. On it, attack 4's buses cannot move more than "
    "one swing mode without pulling an untargeted mode unstable (the design refuses that), so "
    "attack 4 targets its 0.711 Hz inter-area mode only.",
    "Rows of sections 4.3-4.8 and 5 run with the defender always engaged, as the paper's do; "
    "the trips and the threshold row (section 4.9) engage above the 0.03 Hz threshold, and so "
    "does the default scenario.",
    "Generator-39 trip: right after it, bus 39's 1,104 MW of constant-power load, fed by two "
    "lines only, has no network solution (at most 98 % of the lost 866 MW can be carried; "
    "voltage collapse at 0.73 pu). Case loads therefore become constant impedances below "
    "0.8 pu (offline_synthesis.grid.LOW_VOLTAGE_PU, as PSS/E's PQBRAK; no other row goes below "
    "it). The outcome depends on that limit: 0.7 pu collapses, 0.9 pu gives a shallower "
    "nadir. The tripped machine's PMU reads the centre-of-inertia frequency.",
]


def _fmt(x, digits=4):
    return "-" if x is None else f"{x:.{digits}f}"


def results_table(results: list[CaseResult], base: dict | None = None) -> str:
    """The Markdown table of rows: max / mean |Δf|, reduction, EV energy and peak, paper.

    With the ``base`` scenario, each row also names its plant and controller."""
    extra = " plant | controller |" if base is not None else ""
    lines = ["| study | row |" + extra + " max \\|Δf\\| Hz | mean \\|Δf\\| Hz | "
             "reduction max / mean | EV energy MWh | peak EV MW | paper |",
             "|---|---|" + ("---|---|" if base is not None else "") + "---|---|---|---|---|---|"]
    for r in results:
        m = r.metrics
        cells = ""
        if base is not None:
            cells = " {} | {} |".format(*plant_and_controller(_merge(base, r.case.values)))
        if m is None:
            lines.append(f"| {r.case.study} | {r.case.label} |{cells} failed: {r.error} | | | | | "
                         f"{r.case.paper} |")
            continue
        red = m.get("reduction_pct")
        red_s = f"{red['max']:.1f} % / {red['mean']:.1f} %" if red else "-"
        ev = m.get("ev", {})
        lines.append(f"| {r.case.study} | [{r.case.label}]({r.run_dir.name}/frequencies.png) |"
                     f"{cells} {_max_cell(m)} | "
                     f"{_fmt(m['overall']['mean_abs_dev_hz'])} | {red_s} | "
                     f"{_fmt(ev.get('energy_mwh'), 3)} | {_fmt(ev.get('peak_mw'), 1)} | "
                     f"{r.case.paper} |")
    lines += ["", "Reductions are against the matching no-mitigation row (same attack, same "
              "plant); mean |Δf| over the attack window (from the attack start)."]
    return "\n".join(lines)


def _band_left(m: dict) -> float | None:
    return (m.get("trip_band") or {}).get("left_s")


def _max_cell(m: dict) -> str:
    """max |Δf| of a row, with the time it left the trip band (the plant ends the run there)."""
    left = _band_left(m)
    text = _fmt(m["overall"]["max_abs_dev_hz"])
    if left is not None:
        low, high = m["trip_band"]["band_hz"]
        text += f" (unstable: left {low:g}-{high:g} Hz at {left:.2f} s)"
    return text


def grids_table(results: list[CaseResult], switching_hz: "dict[str, float] | None" = None) -> str:
    """Case studies 1, 2 and 4 side by side for every grid with rows in ``results``: max / mean
    |Δf| (Hz) per attack without PSS, with PSS, and with the grid's robust mixed gain."""
    m = {r.case.key: r.metrics for r in results}
    grids = [g for g in GRIDS if any(r.case.grid == g for r in results)]
    if not grids:
        return ""

    def cell(key: str) -> str:
        if key not in m:
            return "-"
        if m[key] is None:
            return "failed"
        left = _band_left(m[key])
        if left is not None:
            return f"unstable: left the band at {left:.2f} s"
        o = m[key]["overall"]
        return f"{o['max_abs_dev_hz']:.4f} / {o['mean_abs_dev_hz']:.4f}"

    cols = [("cs1_a{n}", "no PSS"), ("cs2_a{n}", "PSS"), ("cs4_mixed_a{n}", "robust mixed")]
    head = "| attack |" + "".join(f" {GRIDS[g].short or 'New England'}: {c} |"
                                  for g in grids for _, c in cols)
    lines = ["Case studies 1, 2 and 4 on " + " and on ".join(GRIDS[g].label for g in grids)
             + ": max / mean |Δf| in Hz (mean from the attack start); a run whose frequency "
             f"leaves the paper's {contract.TRIP_BAND_HZ[0]:g}-{contract.TRIP_BAND_HZ[1]:g} Hz "
             "trip band is unstable and ends there.", "",
             head + " paper: no PSS / PSS / robust mixed |",
             "|---|" + "---|" * (len(grids) * len(cols) + 1)]
    for n in (1, 2, 3, 4):
        cells = "".join(f" {cell(GRIDS[g].key_prefix + k.format(n=n))} |" for g in grids
                        for k, _ in cols)
        paper = " / ".join(PAPER.get(k, "-") for k in (("CS1", n), ("CS2", n) if n < 4 else
                                                      ("nomit", n), ("mixed", n)))
        lines.append(f"| {n} |{cells} {paper} |")
    if switching_hz:
        lines += ["", "Attack 2 switches at the frequency each grid's reconnaissance found: "
                  + ", ".join(f"{GRIDS[g].label} {hz:.3f} Hz" for g, hz in switching_hz.items())
                  + "."]
    return "\n".join(lines)


def plant_and_controller(values: dict) -> tuple[str, str]:
    """('nonlinear (ANDES) ...' or 'linear ...', gain file name or 'none') of a row's scenario."""
    plant = values.get("plant", {})
    kind = "nonlinear (ANDES)" if plant.get("type") == "andes" else "linear"
    if plant.get("case"):
        kind += f", {Path(plant['case']).stem}"
    if plant.get("type") == "andes" and plant.get("pss") is False:
        kind += ", no PSS"
    ctl = values.get("controller", {})
    if ctl.get("enabled") is False:
        return kind, "none"
    name = Path(ctl.get("gain_file", "mixed_robust")).name
    engaged = ("always engaged" if ctl.get("always_engaged") else
               f"engaged above {ctl.get('threshold_hz', ENGAGE_HZ):g} Hz")
    return kind, f"{name}, {engaged}"


def report_markdown(results: list[CaseResult], switching_hz: float, title: str,
                    notes: list[str], summary: str = "",
                    differences: list[str] | None = None) -> str:
    """The Markdown report: one table, one PNG per run, checks of the expected ordering.

    ``summary`` (Markdown) goes before the table; ``differences`` (default
    :data:`DIFFERENCES`) explains where the figures differ from the paper.
    """
    lines = [f"# {title}", ""]
    if switching_hz > 0:
        lines += [f"Switching frequency identified by the attacker's reconnaissance: "
                  f"**{switching_hz:.3f} Hz**.", ""]
    if summary:
        lines += [summary, ""]
    lines += [results_table(results), ""]
    if notes:
        lines += ["## Checks", ""] + [f"- {n}" for n in notes] + [""]
    lines += ["## Where the figures differ from the paper, and why", ""]
    lines += [f"- {n}" for n in (DIFFERENCES if differences is None else differences)] + [""]
    lines += ["## Figures", ""]
    for r in results:
        if r.metrics is not None:
            lines += [f"### {r.case.study}: {r.case.label}", "",
                      f"![{r.case.key}]({r.run_dir.name}/frequencies.png)", ""]
    return "\n".join(lines) + "\n"


@functools.lru_cache(maxsize=1)
def estimator_bound(gain: str = "mixed_robust") -> dict:
    """What no feedback defender can beat against the estimator attack (linear model).

    Its own abscissa (``attacker_node.dynamic.estimator_attack_bound``) and the forced
    response of the defended loop at that mode's frequency: ``||T_yw(e^{j w T})||_2`` of the
    sampled loop (committed ``gain``) times the budget's 2-norm (200 MW on each of 4 buses).
    """
    from importlib import resources

    from attacker_node.core import attacker_model
    from attacker_node.dynamic import design_dynamic_attack, estimator_attack_bound
    from offline_synthesis.gainfile import load_gain_file
    from offline_synthesis.linear import LinearModel
    from offline_synthesis.verify import discrete_loop_matrix, sampled_io

    pkg = resources.files("offline_synthesis")
    full = LinearModel.load(pkg / "case" / "ieee39_linear.npz")
    g = load_gain_file(pkg / "gains" / gain)
    buses = ESTIMATOR_ATTACK["attack"]["buses"]
    own = attacker_model(full, buses)
    att = design_dynamic_attack(own, **ESTIMATOR_ATTACK["nodes"]["attacker"])
    m = att.modal
    ev = np.linalg.eigvals(m.A + m.B @ att.K - att.L @ m.C)
    top = ev[np.argmax(ev.real)]
    red = g.observer_model()  # the observer's model: K and L act on its state
    dt = float(g.frame_period_s)
    F = discrete_loop_matrix(own, red, g.K, g.L, dt)
    Bw, Cy = sampled_io(own, F.shape[0], dt)
    z = np.exp(1j * abs(top.imag) * dt)
    T = Cy @ np.linalg.solve(z * np.eye(F.shape[0]) - F, Bw)
    gain_hz_per_mw = float(np.linalg.norm(T, 2))
    budget = np.full(len(buses), ESTIMATOR_ATTACK["attack"]["magnitude_mw"] / len(buses))
    return {"abscissa": float(estimator_attack_bound(att)), "freq_hz": abs(top.imag) / (2 * np.pi),
            "gain_hz_per_mw": gain_hz_per_mw,
            "amplitude_hz": gain_hz_per_mw * float(np.linalg.norm(budget))}


def grid_checks(m: dict) -> list[str]:
    """Issue 13's expectations of the static-exciter grid, from the rows' metrics ``m``
    (key -> metrics dict): without PSS, attack 2 or 3 leaves the trip band; with PSS, the
    unmitigated attacks 2 and 3 reach at least twice the New England grid's max |Δf|."""
    pre, out = GRIDS["static_exciters"].key_prefix, []
    left = {n: _band_left(m[f"{pre}cs1_a{n}"]) for n in (1, 2, 3) if f"{pre}cs1_a{n}" in m}
    if left:
        gone = {n: t for n, t in left.items() if t is not None}
        out.append("Static exciters, no PSS, no mitigation: " + (
            ", ".join(f"attack {n} leaves the trip band at {t:.2f} s" for n, t in gone.items())
            or "no attack leaves the trip band") + (
            " (meets" if gone.keys() & {2, 3} else " (below") + " the goal: attack 2 or 3 "
            "leaves it, as in the paper).")
    for n in (2, 3):
        a, b = m.get(f"{pre}cs2_a{n}"), m.get(f"cs2_a{n}")
        if a and b:
            ratio = a["overall"]["max_abs_dev_hz"] / b["overall"]["max_abs_dev_hz"]
            out.append(f"Static exciters with PSS, attack {n} unmitigated: max |Δf| "
                       f"{a['overall']['max_abs_dev_hz']:.4f} Hz = {ratio:.2f} x New England's "
                       f"{b['overall']['max_abs_dev_hz']:.4f} Hz "
                       f"({'meets' if ratio >= 2 else 'below'} the 2 x goal).")
    return out


def checks(results: list[CaseResult]) -> list[str]:
    """The issue's expectations, each stated with the numbers that decide it."""
    m = {r.case.key: r.metrics for r in results if r.metrics is not None}
    out = []

    def mx(key):
        return m[key]["overall"]["max_abs_dev_hz"] if key in m else None

    for g, gr in GRIDS.items():
        pre = gr.key_prefix
        on = "" if g == "new_england" else f" on {gr.label}"
        nomit = {k: mx(pre + k) for k in ("cs2_a1", "cs2_a2", "cs2_a3", "cs2_a4") if pre + k in m}
        if nomit:
            worst = max(nomit, key=nomit.get)
            out.append(f"Most damaging attack without mitigation (PSS){on}: {pre}{worst} "
                       f"({', '.join(f'{pre}{k} {v:.3f} Hz' for k, v in nomit.items())}).")
        for n in (1, 2, 3, 4):
            k = f"{pre}cs4_mixed_a{n}"
            if k in m and m[k].get("reduction_pct"):
                red = m[k]["reduction_pct"]["max"]
                goal, goal_mean = REDUCTION_GOALS_PCT[n]
                mean = m[k]["reduction_pct"]["mean"]
                text = (f"Robust mixed{on}, attack {n}: max |Δf| reduced by {red:.1f} % "
                        f"({'meets' if red >= goal else 'below'} the {goal} % goal), mean by "
                        f"{mean:.1f} % ({'meets' if mean >= goal_mean else 'below'} the "
                        f"{goal_mean} % goal)")
                out.append(text + ".")
        for n in (3, 4):
            tail = m.get(f"{pre}cs4_mixed_a{n}", {}).get("tail", {}).get("max_abs_dev_hz")
            if tail is not None:
                out.append(f"Robust mixed{on}, attack {n}: max |Δf| over the last 10 s {tail:.5f} "
                           f"Hz ({'dies out' if tail <= 0.005 else 'does not die out'}: goal <= "
                           f"0.005 Hz).")
    out += grid_checks(m)
    for n in (2, 3):
        vals = {c: mx(f"cs{3 if c != 'mixed' else 4}_{c}_a{n}") for c in ("h2", "hinf", "mixed")}
        if all(v is not None for v in vals.values()):
            best = min(vals, key=vals.get)
            out.append(f"Attack {n}: best controller {best} "
                       f"({', '.join(f'{c} {v:.4f} Hz' for c, v in vals.items())}).")
    if "beyond_est_mixed" in m:
        b = estimator_bound()
        shown = m["beyond_est_mixed"].get("tail", {}).get("max_abs_dev_hz")
        out.append(f"Estimator attack (beyond the paper): its own observer loop has abscissa "
                   f"{b['abscissa']:+.3f} 1/s at {b['freq_hz']:.3f} Hz, which no feedback defender "
                   f"moves; the defended loop's gain there is {b['gain_hz_per_mw']:.2e} Hz/MW, so "
                   f"a saturated 800 MW oscillation forces about {b['amplitude_hz']:.4f} Hz; the run "
                   f"shows {shown if shown is None else format(shown, '.4f')} Hz over its last 10 s.")
    unstable = [r.case.key for r in results if r.case.baseline and r.metrics is not None
                and r.metrics["overall"]["max_abs_dev_hz"] > 1.0]
    out.append("Mitigated rows with max |Δf| > 1 Hz: " + (", ".join(unstable) or "none") + ".")
    return out
