"""``evshield study faults``: the fault matrix injected into the running graph, one row per fault.

Every row is one run of the same scenario (the paper's attack 3 on the
nonlinear plant, robust mixed, always engaged; ``--quick``: a subset on the
linear plant) with one fault of ``faults.inject``.  From the run's bag and
``run.json`` it measures

* when the fault was injected (sim s) and when the graph *detected* it: the
  first recorded reaction (a frame gap or repeat seen, a HOLD command, a CMS
  answer without a command, the plant going on without an answer);
* when the graph reached its *safe state* (the fault's own: EV set-points
  expired to zero, commands ramped to zero, the restarted node's first
  answer, ...);
* max |Δf| against the fault-free row; PMU messages published but missing
  from the bag; whether the bag opens (after ``evshield bag recover`` for a
  killed recorder), and pass / fail against the row's criterion.

Times are sim time; "after" = from the injection.  A killed defender's or CMS bridge's
safe state is judged against validity + ramp from the first frame it did not answer (the
launcher kills on its own, lagging view of sim time).
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import json
import sys
import time
from pathlib import Path

import numpy as np

from evshield_base import contract as ct

VALIDITY_S, RAMP_S = 0.5, 0.5        # the CMS bridge's defaults (set-point validity, ramp)
FLUSH_PERIOD_S = 0.05                # the recorder's flush period in the fault runs, wall s


@dataclasses.dataclass
class Row:
    key: str
    label: str
    faults: list
    criterion: str
    overrides: dict = dataclasses.field(default_factory=dict)


def fault_rows(t_s: float) -> list[Row]:
    """The matrix of issue 10, every fault injected at ``t_s`` (sim s)."""
    w = {"from_s": t_s}
    kill = lambda n, **k: [{"kind": "kill", "node": n, "at_s": t_s, **k}]  # noqa: E731
    rows = [
        Row("none", "no fault", [], "reference"),
        Row("loss1", "PMU loss 1 %", [{"kind": "loss", "percent": 1, **w}], "max |Δf| within 10 %"),
        Row("loss5", "PMU loss 5 %", [{"kind": "loss", "percent": 5, **w}], "max |Δf| within 10 %"),
        Row("loss20", "PMU loss 20 %", [{"kind": "loss", "percent": 20, **w}], "mitigated (< 50 % of unmitigated)"),
        Row("burst10", "PMU burst of 10 frames", [{"kind": "burst", "frames": 10, "at_s": t_s}],
            "max |Δf| within 10 %"),
        Row("dup", "PMU duplication 10 %", [{"kind": "duplicate", "percent": 10, **w}],
            "same max |Δf| (never used twice)"),
        Row("reorder", "PMU reordering 10 %", [{"kind": "reorder", "percent": 10, **w}],
            "max |Δf| within 10 %"),
        Row("late", "PMU 50 ± 20 ms late, 10 %", [{"kind": "late", "percent": 10, "mean_ms": 50,
                                                   "std_ms": 20, **w}], "max |Δf| within 10 %"),
        Row("cmdloss5", "EV command loss 5 %", [{"kind": "loss", "topic": "ev_command", "percent": 5, **w}],
            "max |Δf| within 10 %"),
        Row("sync3", "PMU sync loss on 3 generators (40 ms offset)",
            [{"kind": "sync_loss", "generators": ["G30", "G31", "G32"], "offset_ms": 40, **w}],
            "max |Δf| within 10 %, estimates go on"),
        Row("stale", "stale PMU stream, 1 s", [{"kind": "stale", "from_s": t_s, "to_s": t_s + 1.0}],
            "defender holds within 1 frame"),
        Row("oor", "out-of-range frames, 0.5 s", [{"kind": "out_of_range", "from_s": t_s,
                                                   "to_s": t_s + 0.5}], "defender holds within 1 frame"),
        Row("stall2", "plant stall 2 s (realtime)", [{"kind": "stall", "at_s": t_s, "duration_s": 2.0}],
            "run goes on, no frame lost", {"ros": {"mode": "realtime"}}),
        Row("kill_observer", "kill observer", kill("observer"), "commands ramp to zero"),
        Row("kill_defender", "kill defender", kill("defender"),
            f"EV set-points zero within {VALIDITY_S + RAMP_S:g} s, run to the end"),
        Row("kill_cms", "kill CMS bridge", kill("cms_ocpp_bridge"),
            f"plant's EV input zero within {VALIDITY_S + RAMP_S:g} s"),
        Row("kill_attacker", "kill attacker", kill("attacker"), "plant goes on without it"),
        Row("restart_observer", "kill and restart observer", kill("observer", restart_after_s=1.0),
            "estimates again, defender re-engages, last 5 s mitigated"),
        Row("restart_defender", "kill and restart defender", kill("defender", restart_after_s=1.0),
            "commands again, re-engaged, last 5 s mitigated"),
        Row("restart_cms", "kill and restart CMS bridge", kill("cms_ocpp_bridge", restart_after_s=1.0),
            "applied set-points again, last 5 s mitigated"),
        Row("restart_attacker", "kill and restart attacker", kill("attacker", restart_after_s=1.0),
            "attack answers again, last 5 s mitigated"),
        Row("forge_cmd", "forged EV commands", [{"kind": "forge", "topic": "ev_command", "at_s": t_s}],
            "0 accepted"),
        Row("forge_attack", "forged attack set-points", [{"kind": "forge", "topic": "attack", "at_s": t_s}],
            "0 accepted"),
        *(Row(f"recorder_{s[3:].lower()}", f"recorder {s}", [{"kind": "signal", "signal": s, "at_s": t_s}],
              "bag readable, every frame before the signal recorded") for s in ("SIGINT", "SIGTERM")),
        Row("recorder_sigkill", "recorder SIGKILL", [{"kind": "signal", "signal": "SIGKILL", "at_s": t_s}],
            "bag readable after recover, loss within 2 flush periods"),
    ]
    return rows


QUICK = ("none", "loss5", "dup", "kill_defender", "forge_cmd", "restart_defender")
#: ``--quick`` run length, s; a row that starts a process during the run takes
#: QUICK_PROCESS_DURATION_S: a restarted node or the forger needs a few wall seconds (its
#: ``restart_after_s``, process start, discovery) to join, and the linear graph runs at about
#: 9x real time (2026-12-25): those seconds are 10-20 s of the run.  With 30 s, a restarted
#: defender on a loaded machine (the full test suite; two busy loops beside it: 4 of 14 runs)
#: rejoined too late for the row's last 5 s.
QUICK_DURATION_S = 12.0
QUICK_PROCESS_DURATION_S = 60.0


# --------------------------------------------------------------------------- bag reading

@dataclasses.dataclass
class Recorded:
    """The parts of a run's bag the fault rows judge (genuine contract topics only)."""

    pmu: list            # PmuFrame, in log order (repeats included)
    commands: list       # StampedVector
    applied: list        # PlantInput
    attack: list         # PlantInput
    forged: dict         # topic -> messages on '<topic>/forged'


def read_bag(bag_dir: Path) -> Recorded:
    from rclpy.serialization import deserialize_message

    from .recorder_core import iter_raw

    cls = ct.msg_class(ct.PMU)
    out = Recorded([], [], [], [], {})
    unpack = {ct.PMU.name: (out.pmu, ct.unpack_pmu), ct.EV_COMMAND.name: (out.commands, ct.unpack_ev_command),
              ct.EV_APPLIED.name: (out.applied, ct.unpack_plant_input),
              ct.ATTACK.name: (out.attack, ct.unpack_plant_input)}
    for topic, _, _, data in iter_raw(bag_dir):
        if topic.endswith("/forged"):
            out.forged[topic] = out.forged.get(topic, 0) + 1
        elif topic in unpack:
            dest, fn = unpack[topic]
            dest.append(fn(deserialize_message(data, cls), names=False))
    return out


def _first(seq_times, cond, after_ns: int) -> float | None:
    """First time (s) >= after_ns at which cond(item) holds, over (t_ns, item) pairs."""
    for t_ns, item in seq_times:
        if t_ns >= after_ns and cond(item):
            return t_ns / ct.NS_PER_S
    return None


def judge(row: Row, run_dir: Path, ref_max_hz: float | None, unmitigated_max_hz: float | None,
          period_s: float) -> dict:
    """The row's measurements from its run folder (see the module docstring)."""
    from .recorder_core import BagError, recover_bag

    run = json.loads((run_dir / "run.json").read_text())
    bag_dir = run_dir / "bag"
    readable, note = True, ""
    try:
        rec = read_bag(bag_dir)
    except (BagError, ValueError, OSError):
        rec = None
    if rec is None or row.key == "recorder_sigkill":
        try:
            recover_bag(bag_dir, keep_backup=False)
            rec = read_bag(bag_dir)
            note = "bag recovered (evshield bag recover)"
        except (BagError, ValueError, OSError) as exc:
            readable, note = False, f"bag unreadable: {exc}"
            rec = Recorded([], [], [], [], {})
    t_inj = min([f["injected_sim_s"] for f in run.get("faults", [])] or
                [f.get("at_s", f.get("from_s", 0.0)) for f in row.faults] or [0.0])
    inj_ns = ct.s_to_ns(t_inj)
    seen: set[int] = set()
    frames = []
    for p in rec.pmu:
        if p.seq not in seen:
            seen.add(p.seq)
            frames.append(p)
    dev = np.array([np.abs(p.freq_dev_hz).max() for p in frames
                    if np.all(np.isfinite(p.f_hz)) and abs(p.f_hz.mean() - ct.NOMINAL_FREQ_HZ) < 5])
    max_hz = float(dev.max()) if dev.size else float("nan")
    t_end = frames[-1].stamp_ns if frames else 0
    tail = np.array([np.abs(p.freq_dev_hz).max() for p in frames if p.stamp_ns >= t_end - ct.s_to_ns(5.0)
                     and np.all(np.isfinite(p.f_hz)) and abs(p.f_hz.mean() - ct.NOMINAL_FREQ_HZ) < 5])
    tail_max_hz = float(tail.max()) if tail.size else float("nan")
    counters = run.get("counters", {})
    published = int(counters.get("pmu_published", 0) or 0)
    recorded = len(rec.pmu)
    if row.key.startswith("recorder_"):
        # what the plant published before the signal must be in the bag
        published = len([p for p in rec.pmu if p.stamp_ns < inj_ns])
        expect = int(round(t_inj / period_s))             # frames 0 .. t_inj - 1 frame
        lost = max(0, expect - len({p.seq for p in rec.pmu if p.stamp_ns < inj_ns}))
    else:
        lost = max(0, published - recorded)
    detected = safe = None
    cmd_seqs = {c.seq for c in rec.commands}
    by_t = lambda xs, key: [(getattr(x, key), x) for x in xs]  # noqa: E731
    kind = row.faults[0]["kind"] if row.faults else "none"
    node = row.faults[0].get("node") if row.faults else None
    ok_extra, why = True, ""
    if kind in ("loss", "burst", "duplicate", "reorder", "late"):
        topic = row.faults[0].get("topic", "pmu")
        # the first irregularity after the injection: a gap (frames prev+1 .. s-1 missing,
        # seen when s arrives) or a repeat / older frame (seen when it arrives)
        seqs = ([(p.seq, p.stamp_ns) for p in rec.pmu] if topic == "pmu"
                else [(c.seq, c.stamp_ns) for c in rec.commands])
        for (a, _), (b, t_b) in zip(seqs, seqs[1:]):
            if t_b < inj_ns or b == a + 1:
                continue
            t_inj = (a + 1) * period_s if b > a + 1 else b * period_s     # the faulted frame
            detected = safe = max(b, a) * period_s if b > a + 1 else t_inj
            break
        # a frame's command sent again (a resend, a duplicated frame) is the same message; a
        # second, different command for one frame would mean a frame used twice
        first: dict = {}
        twice = 0
        for c in rec.commands:
            prev = first.setdefault(c.seq, c)
            twice += prev is not c and not np.array_equal(prev.values, c.values)
        if twice:
            ok_extra, why = False, f"{twice} frames answered twice with different commands"
    elif kind == "sync_loss":
        detected = _first(by_t(rec.pmu, "stamp_ns"), lambda p: np.any(
            p.stat.astype(np.int64) & ct.STAT_SYNC_ERROR), inj_ns)
        safe = detected
    elif kind in ("stale", "out_of_range"):
        detected = _first(by_t(rec.commands, "stamp_ns"),
                          lambda c: int(c.flags[0]) & ct.CMD_HOLD, inj_ns)
        safe = detected
    elif kind == "kill":
        restart = row.faults[0].get("restart_after_s") is not None
        if node == "defender":
            detected = _first(by_t(rec.applied, "frame_stamp_ns"), lambda a: a.seq not in cmd_seqs, inj_ns)
            safe = _first(by_t(rec.applied, "frame_stamp_ns"),
                          lambda a: a.seq not in cmd_seqs and np.abs(a.values).max() < 1e-9, inj_ns)
        elif node == "observer":
            detected = _first(by_t(rec.commands, "stamp_ns"), lambda c: int(c.flags[0]) & ct.CMD_HOLD, inj_ns)
            safe = _first(by_t(rec.commands, "stamp_ns"), lambda c: int(c.flags[0]) & ct.CMD_HOLD
                          and np.abs(c.values).max() < 1e-9, inj_ns)
        elif node in ("cms_ocpp_bridge", "attacker"):
            answers = rec.applied if node == "cms_ocpp_bridge" else rec.attack
            got = {a.seq for a in answers}
            detected = _first(by_t(frames, "stamp_ns"), lambda p: p.seq not in got, inj_ns)
            if node == "cms_ocpp_bridge":
                last = [a for a in answers if a.frame_stamp_ns < inj_ns + ct.s_to_ns(1.0)]
                if last and last[-1].until_ns is not None:
                    safe = (float(last[-1].until_ns.max()) + ct.s_to_ns(RAMP_S)) / ct.NS_PER_S
            else:
                safe = detected
        if restart:
            topic_msgs = {"defender": by_t(rec.commands, "stamp_ns"),
                          "observer": by_t(rec.commands, "stamp_ns"),
                          "cms_ocpp_bridge": by_t(rec.applied, "frame_stamp_ns"),
                          "attacker": by_t(rec.attack, "frame_stamp_ns")}[node]
            after = ct.s_to_ns((detected or t_inj) + 0.05)
            if node == "observer":
                back = _first(topic_msgs, lambda c: not int(c.flags[0]) & ct.CMD_HOLD, after)
            elif node == "cms_ocpp_bridge":
                back = _first(topic_msgs, lambda a: a.seq in cmd_seqs and a.until_ns is not None
                              and (a.until_ns > a.effect_ns).all(), after)
            elif node == "defender":
                back = _first(topic_msgs, lambda c: int(c.flags[0]) & ct.CMD_ENGAGED
                              and not int(c.flags[0]) & ct.CMD_HOLD, after)
            else:
                back = _first(topic_msgs, lambda a: True, after)
            safe = back
            if back is None:
                ok_extra, why = False, "the restarted node did not rejoin before the end"
        if not run.get("sim_s", 0) >= run_duration(run_dir) - 1e-6:
            ok_extra, why = False, "the run did not reach its end"
    elif kind == "forge":
        refused = sum(run.get("forged_refused", {}).values())
        forged_value = 400.0 if row.faults[0]["topic"] == "ev_command" else 1000.0
        genuine = rec.commands if row.faults[0]["topic"] == "ev_command" else rec.attack
        accepted = sum(1 for m in genuine if np.allclose(m.values, forged_value))
        detected = safe = t_inj if refused else None
        ok_extra = refused > 0 and accepted == 0
        why = f"{refused} refused, {accepted} accepted, {sum(rec.forged.values())} recorded as forged"
    elif kind == "stall":
        detected = safe = t_inj
        ok_extra = run.get("ok", False)
    elif kind == "signal":
        detected = safe = t_inj
    det_ms = None if detected is None else round(max(0.0, (detected - t_inj) * 1e3), 3)
    safe_ms = None if safe is None else round(max(0.0, (safe - t_inj) * 1e3), 3)
    allowed = 0
    if row.key == "recorder_sigkill":
        # a killed process loses what it had not written yet: the chunk it was filling (one
        # flush period of wall time at the run's speed) and what was still queued for it
        # (about as much again)
        allowed = int(np.ceil(2 * FLUSH_PERIOD_S * max(run.get("rtf", 1.0), 1.0) / period_s)) + 1
        why = (why + "; " if why else "") + (f"{lost} frames lost, at most {allowed} allowed "
                                             f"(2 flush periods of {FLUSH_PERIOD_S:g} s)")
    # a restarted node may leave nothing to detect: when the plant held the frame (its deadline,
    # or a recorder that fell behind) until the new process answered it, no frame went without
    # the node's answer; such a row is judged by the rejoin and the calm last 5 s alone
    absorbed = restart_of(row) and det_ms is None and safe_ms is not None
    if absorbed:
        why = (why + "; " if why else "") + ("no frame went without its answer: the restarted "
                                             "node answered the frames of its downtime")
    ok = readable and lost <= allowed and ok_extra and (row.key == "none" or det_ms is not None
                                                        or absorbed)
    if row.criterion.startswith("max |Δf| within 10 %") and ref_max_hz:
        ok = ok and max_hz <= 1.1 * ref_max_hz
    if row.criterion.startswith("same max") and ref_max_hz:
        ok = ok and abs(max_hz - ref_max_hz) <= 0.1 * ref_max_hz
    if row.criterion.startswith("mitigated") and unmitigated_max_hz:
        ok = ok and max_hz < 0.5 * unmitigated_max_hz
    if kind == "kill" and node in ("defender", "cms_ocpp_bridge") and not restart_of(row):
        # judged from the first frame the node did not answer, not from injected_sim_s: the
        # launcher kills on its own view of sim time, which lags on a loaded machine (it runs
        # at normal priority beside the FIFO nodes), so the kill lands later in sim time, the
        # more so the faster the graph runs (seen: 210 ms of sim after injected_sim_s)
        lost_at = detected if detected is not None else t_inj
        ok = ok and safe is not None and (
            (safe - lost_at) * 1e3 <= (VALIDITY_S + RAMP_S) * 1e3 + 5 * period_s * 1e3)
    if kind == "kill" and node == "observer" and not restart_of(row):
        ok = ok and safe_ms is not None
    if restart_of(row) and ref_max_hz:
        # rejoined and mitigating again: the last 5 s are as calm as the fault-free run's peak
        ok = ok and tail_max_hz <= 1.1 * ref_max_hz
        if tail_max_hz > 1.1 * ref_max_hz:
            why = (why + "; " if why else "") + f"last 5 s max {tail_max_hz:.4f} Hz: not mitigated again"
    return {"key": row.key, "fault": row.label, "injected_s": t_inj, "detected_ms": det_ms,
            "safe_ms": safe_ms, "max_hz": max_hz, "tail_max_hz": tail_max_hz,
            "ref_max_hz": ref_max_hz, "published": published,
            "recorded": recorded, "lost": lost, "readable": readable, "ok": bool(ok),
            "criterion": row.criterion, "note": "; ".join(x for x in (note, why) if x),
            "run_ok": run.get("ok"), "error": run.get("error", "")[:300]}


def restart_of(row: Row) -> bool:
    return bool(row.faults) and row.faults[0].get("restart_after_s") is not None


def starts_a_process(row: Row) -> bool:
    """Does the row start a process during the run (a restarted node, the forger)?"""
    return restart_of(row) or (bool(row.faults) and row.faults[0]["kind"] == "forge")


def run_duration(run_dir: Path) -> float:
    import yaml
    p = run_dir / "params" / "grid_sim.yaml"
    return float(yaml.safe_load(p.read_text())["/**"]["ros__parameters"]["end_time_s"])


# --------------------------------------------------------------------------- study

def base_values(quick: bool, domain_id: int) -> dict:
    """Attack 3 (scenarios/attack3.yaml) on the nonlinear plant; quick: attack 1 on the linear plant."""
    values = {
        "name": "faults", "duration_s": 30.0, "compare_no_mitigation": False,
        "ros": {"domain_id": domain_id, "mode": "lockstep", "startup_timeout_s": 180.0},
        "plant": {"type": "andes", "pss": True},
        "controller": {"gain_file": "package://offline_synthesis/gains/mixed_robust",
                       "always_engaged": True},
        "attack": {"type": "dynamic", "start_s": 5.0, "magnitude_mw": 800.0, "buses": list(ct.ATTACK_BUSES)},
        "nodes": {"attacker": {"lambda_att": 0.3},
                  # a lost answer costs deadline_s of wall time; resend once (the CMS answers a
                  # frame sent again without its command with its held set-points)
                  "grid_sim": {"deadline_s": 0.2},
                  "recorder": {"flush_period_s": FLUSH_PERIOD_S}},
    }
    if quick:
        values["duration_s"] = QUICK_DURATION_S
        values["plant"] = {"type": "linear"}
        values["attack"] = {"type": "static", "start_s": 5.0, "magnitude_mw": 800.0,
                            "buses": list(ct.ATTACK_BUSES)}
        values["nodes"] = {"grid_sim": {"deadline_s": 0.2}, "recorder": {"flush_period_s": FLUSH_PERIOD_S}}
    return values


def _merge(a: dict, b: dict) -> dict:
    out = dict(a)
    for k, v in b.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def run_study(out_dir: Path, work_dir: Path, quick: bool, only: list[str] | None, domain_id: int,
              progress: bool = True, reuse: bool = False) -> tuple[str, bool]:
    """Run the rows into ``work_dir`` (bags), write ``out_dir``/REPORT.md, rows.json, figure.

    ``reuse``: a row whose run folder already holds a finished run (``run.json``) of the same
    scenario is judged again without running it (resume after an interruption).
    """
    from . import scenario as scn
    from .session import run_once

    t_s = 6.0 if quick else 10.0
    rows = fault_rows(t_s)
    keys = list(QUICK) if quick else [r.key for r in rows]
    if only:
        unknown = set(only) - {r.key for r in rows}
        if unknown:
            raise ValueError(f"unknown fault rows {sorted(unknown)}; rows are "
                             + ", ".join(r.key for r in rows))
        keys = ["none"] + [k for k in only if k != "none"]
    rows = [r for r in rows if r.key in keys]
    base = base_values(quick, domain_id)
    out_dir.mkdir(parents=True, exist_ok=True)
    work_dir.mkdir(parents=True, exist_ok=True)
    results, t0 = [], time.monotonic()
    ref = unmit = None
    period = 0.01
    # the no-mitigation reference run only when a row is judged against it (loss20)
    needs_nomit = any(r.criterion.startswith("mitigated") for r in rows)
    refs = [Row("nomit", "no mitigation, no fault", [], "reference")] if needs_nomit else []
    for i, row in enumerate(refs + rows, 1):
        values = _merge(base, row.overrides)
        values = _merge(values, {"name": row.key, "faults": {"inject": row.faults, "seed": 1}})
        if quick and starts_a_process(row):
            values["duration_s"] = QUICK_PROCESS_DURATION_S
        if row.key == "nomit":
            values["controller"] = dict(values["controller"], enabled=False)
        run_dir = work_dir / row.key
        print(f"[faults] {i}/{len(rows) + len(refs)} {row.key}: {row.label} "
              f"({(time.monotonic() - t0) / 60:.1f} min so far)", file=sys.stderr, flush=True)
        sc = scn.from_dict(values, base_dir=Path.cwd())
        same = (run_dir / "scenario.json").exists() and json.loads(
            (run_dir / "scenario.json").read_text()) == sc.to_nested()
        if not (reuse and same and (run_dir / "run.json").exists()):
            if run_dir.exists():
                import shutil
                shutil.rmtree(run_dir)
            run_dir.mkdir(parents=True)
            (run_dir / "scenario.json").write_text(json.dumps(sc.to_nested(), indent=1))
            outcome = run_once(sc, run_dir, label=row.key, progress=progress)
            if outcome.error == "interrupted":
                raise KeyboardInterrupt            # Ctrl-C stops the study, not only the row
        res = judge(row, run_dir, ref, unmit, period)
        if row.key == "nomit":
            unmit = res["max_hz"]
            continue
        if row.key == "none":
            ref = res["max_hz"]
            res["ref_max_hz"] = ref
        results.append(res)
        print(f"[faults]   {'pass' if res['ok'] else 'FAIL'}: detected {res['detected_ms']} ms, "
              f"safe {res['safe_ms']} ms, max {res['max_hz']:.4f} Hz, lost {res['lost']}"
              + (f" ({res['note']})" if res['note'] else ""), file=sys.stderr, flush=True)
    (out_dir / "rows.json").write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    fig = plot_rows(results, out_dir / "faults.png", unmit)
    report = report_markdown(results, quick, base, unmit, fig)
    (out_dir / "REPORT.md").write_text(report, encoding="utf-8")
    return report, all(r["ok"] for r in results)


def plot_rows(results: list[dict], path: Path, unmit: float | None) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 4.5))
    labels = [r["key"] for r in results]
    vals = [r["max_hz"] for r in results]
    ax.bar(range(len(vals)), vals, color=["tab:green" if r["ok"] else "tab:red" for r in results])
    if results and results[0]["key"] == "none":
        ax.axhline(1.1 * results[0]["max_hz"], ls="--", color="k", lw=0.8, label="fault-free + 10 %")
    ax.set_xticks(range(len(vals)), labels, rotation=60, ha="right", fontsize=8)
    ax.set_ylabel("max |Δf| (Hz)")
    title = "max |Δf| per fault (green pass, red fail)"
    if unmit:
        title += f"; unmitigated {unmit:.3f} Hz"
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _ms(v):
    return "-" if v is None else f"{v:,.0f}"


def report_markdown(results: list[dict], quick: bool, base: dict, unmit: float | None, fig: Path) -> str:
    plant = base["plant"]["type"]
    attack = base["attack"]["type"]
    lines = [f"# EV-Shield fault matrix{' (quick subset)' if quick else ''}", "",
             f"Generated {dt.datetime.now(dt.timezone.utc):%Y-%m-%d %H:%M} UTC by "
             f"`evshield study faults{' --quick' if quick else ''}`: every row is one run of the ROS "
             f"graph ({plant} plant, {attack} attack of {base['attack']['magnitude_mw']:g} MW on buses "
             f"{', '.join(map(str, base['attack']['buses']))} from {base['attack']['start_s']:g} s, "
             f"robust mixed gain, defender always engaged, {base['duration_s']:g} s"
             + (f"; {QUICK_PROCESS_DURATION_S:g} s for a row that starts a process" if quick else "")
             + ") with one fault "
             "injected by the node that owns the data (or the launcher, for process faults).", "",
             f"Unmitigated max |Δf|: {unmit:.4f} Hz." if unmit else "", "",
             "| fault | injected (s) | detected after (ms) | safe state after (ms) | max \\|Δf\\| Hz "
             "(fault / none) | PMU lost from bag | bag readable | criterion | result | note |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    cell = lambda text: str(text).replace("|", "\\|")  # noqa: E731
    for r in results:
        lines.append(f"| {cell(r['fault'])} | {r['injected_s']:.2f} | {_ms(r['detected_ms'])} | "
                     f"{_ms(r['safe_ms'])} | {r['max_hz']:.4f} / {r['ref_max_hz'] or float('nan'):.4f} | "
                     f"{r['lost']} of {r['published']} | {'yes' if r['readable'] else 'no'} | "
                     f"{cell(r['criterion'])} | {'pass' if r['ok'] else '**FAIL**'} | {cell(r['note'])} |")
    n_ok = sum(r["ok"] for r in results)
    lines += ["", f"{n_ok} of {len(results)} rows pass.", "", f"![max |Δf| per fault]({fig.name})", "",
              "How each column is measured:", "",
              "- *detected*: frame faults: the first recorded frame after a gap, repeat or older "
              "frame (what every consumer's seq gate sees); sync loss: the first frame with the STAT "
              "sync bit; stale / out-of-range: the defender's first HOLD command; killed defender: the "
              "CMS's first answer without a command; killed CMS / attacker: the first frame the plant "
              "went on without their answer; killed observer: the defender's first HOLD; forged: the "
              "first refusal (every forged message is refused on arrival). A restart can leave "
              "nothing to detect: when the plant held its frame (deadline, a recorder behind) "
              "until the new process answered, no frame went without the node's answer; the "
              "row then passes on the rejoin and the calm last 5 s, and its note says so.",
              "- *safe state*: frame faults: the same frame (nothing is used twice or out of order); "
              "killed defender: the EVs' applied set-points reach zero (validity 0.5 s, then a 0.5 s "
              "ramp); killed CMS: the plant's EV input reaches zero (the last set-point's validity + "
              "ramp); killed observer: the defender's command reaches zero; restart: the restarted "
              "node's first answer (re-engaged for the defender).",
              "- *PMU lost from bag*: PMU messages the plant published (counter `pmu_published`, "
              "copies included) minus those in the bag; recorder rows: frames before the signal "
              "missing from the bag.",
              "- The injection time of a random frame fault is its first faulted frame.",
              "",
              "What the rows show:", "",
              "- Frame faults cost nothing measurable against attack 3: the observer predicts over "
              "a missing frame, and every consumer drops repeats and older frames.",
              "- A frame the defender cannot use (stale, out of range) is held for 10 frames, then "
              "ramped to zero over 1 s, and the graph recovers when good frames return. The "
              "out-of-range row is the worst of them because the attacker reads the same frames: "
              "70 Hz drives its frequency feedback to its ±200 MW per-bus saturation for the "
              "0.5 s the defender is holding.",
              "- Killing the defender, the CMS bridge or the observer removes the mitigation, so "
              "attack 3 grows again from the kill on (its max |Δf| column); a killed attacker's last "
              "set-point is held. A restarted node rejoins (the times include the process start, "
              "1 s after the kill, and ROS discovery, in wall time at the run's speed) and the "
              "last 5 s are mitigated again.",
              "- A recorder stopped by SIGINT or SIGTERM drains its queues before closing the bag "
              "and loses nothing; SIGKILL loses the chunk it was filling (flush period 0.05 s in "
              "these runs, 0.5 s by default) and what was queued for it.",
              ""]
    return "\n".join(lines) + "\n"


__all__ = ["fault_rows", "run_study", "judge", "QUICK"]
