"""Where one frame's wall time goes: a per-stage profile of the control room's chain.

Runs a scenario with ``EVSHIELD_TRACE`` set (every node records monotonic time stamps at its
trace points, :func:`evshield_base.rosnode.trace`, and writes ``<dir>/<node>.trace`` at exit;
CLOCK_MONOTONIC is one clock for every process of the machine), then splits each frame k
into the stages of the two chains that answer it:

    plant:   grid_pmu_out(k) ............................................ grid_pmu_out(k+1)
    control: -> obs_pmu_in -> obs_est_out -> def_est_in -> def_cmd_out -> cms_cmd_in
             -> cms_applied_out -> grid_applied_in
    attack:  -> att_pmu_in -> att_out -> grid_attack_in
    step:    last answer in -> grid_pmu_out(k+1)   (the plant's integration of the frame)

``grid_pmu_out`` is stamped when the frame is ready, before it is packed and published, so a
hop (``->`` between two processes) is packing + publishing + transport + wake-up +
deserialization up to the receiving callback's first line; a core stage is the callback's
work up to its publish call.  Prints the
median, p90 and p99 of each stage (ms) and its share of the median frame, for lock-step
(default) or realtime mode.  The recorder and the off-path subscriptions (defender's PMU,
observer's command) are not traced: they show up as CPU competing for the two cores.

    python bench/bench_profile.py [--plant andes|linear] [--mode lockstep|realtime]
                                  [--priority fifo|normal] [--duration 30] [--domain-id 63]
                                  [--out DIR]
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml
from _common import attack1_scenario, env, run_arguments

NODES = ("grid_sim", "observer", "defender", "cms_ocpp_bridge", "attacker")


def load_traces(trace_dir: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{tag: (times s, seqs)} over every node's trace file, each sorted by time."""
    events: dict[str, list[tuple[float, int]]] = {}
    for node in NODES:
        path = trace_dir / f"{node}.trace"
        if not path.exists():
            sys.exit(f"bench: {path} is missing (did the {node} node exit cleanly?)")
        for line in path.read_text().splitlines():
            t, tag, seq = line.split()
            events.setdefault(tag, []).append((float(t), int(seq)))
    return {tag: (np.array([e[0] for e in ev]), np.array([e[1] for e in ev]))
            for tag, ev in ((k, sorted(v)) for k, v in events.items())}


def first_after(times: np.ndarray, t: np.ndarray) -> np.ndarray:
    """For each t, the first time in ``times`` at or after it (NaN if none)."""
    i = np.searchsorted(times, t)
    out = np.full(t.shape, np.nan)
    ok = i < times.size
    out[ok] = times[i[ok]]
    return out


def by_seq(tr, tag: str, seqs: np.ndarray) -> np.ndarray:
    """Time of ``tag`` for each frame seq (the first such event; NaN if none)."""
    t, s = tr[tag]
    first = {}
    for ti, si in zip(t, s):
        first.setdefault(int(si), ti)
    return np.array([first.get(int(k), np.nan) for k in seqs])


def stages(tr) -> tuple[list[tuple[str, np.ndarray]], np.ndarray]:
    """[(stage, seconds per frame)], frame wall seconds."""
    t_out, seq = tr["grid_pmu_out"]
    order = np.argsort(seq, kind="stable")
    t_out, seq = t_out[order], seq[order]
    keep = np.r_[np.diff(seq) > 0, True]            # a frame sent again: its last sending
    t_out, seq = t_out[keep], seq[keep]
    obs_in = first_after(tr["obs_pmu_in"][0], t_out)
    obs_out = by_seq(tr, "obs_est_out", seq)
    def_in = first_after(tr["def_est_in"][0], obs_out)
    def_out = by_seq(tr, "def_cmd_out", seq)
    cms_in = first_after(tr["cms_cmd_in"][0], def_out)
    cms_out = by_seq(tr, "cms_applied_out", seq)
    grid_ev = first_after(tr["grid_applied_in"][0], cms_out)
    att_in = first_after(tr["att_pmu_in"][0], t_out)
    att_out = by_seq(tr, "att_out", seq)
    grid_att = first_after(tr["grid_attack_in"][0], att_out)
    nxt = np.r_[t_out[1:], np.nan]
    answered = np.fmax(grid_ev, grid_att)
    rows = [
        ("hop  plant -> observer (PMU)", obs_in - t_out),
        ("core observer", obs_out - obs_in),
        ("hop  observer -> defender (estimate)", def_in - obs_out),
        ("core defender", def_out - def_in),
        ("hop  defender -> CMS bridge (command)", cms_in - def_out),
        ("core CMS bridge", cms_out - cms_in),
        ("hop  CMS bridge -> plant (applied)", grid_ev - cms_out),
        ("hop  plant -> attacker (PMU)", att_in - t_out),
        ("core attacker", att_out - att_in),
        ("hop  attacker -> plant (attack)", grid_att - att_out),
        ("control chain, PMU out -> applied in", grid_ev - t_out),
        ("attack chain, PMU out -> attack in", grid_att - t_out),
        ("plant step (last answer in -> next frame ready)", nxt - answered),
    ]
    return rows, nxt - t_out


def traced_run(sc: dict, out: Path) -> tuple[dict, dict]:
    """Run scenario ``sc`` into ``out/run`` with every node tracing into ``out/trace``;
    returns (run.json, the traces of :func:`load_traces`).  Exits on a failed run."""
    trace_dir = out / "trace"
    trace_dir.mkdir(parents=True, exist_ok=True)
    path = out / "scenario.in.yaml"
    path.write_text(yaml.safe_dump(sc), encoding="utf-8")
    e = env()
    e["EVSHIELD_TRACE"] = str(trace_dir)
    proc = subprocess.run([sys.executable, "-m", "evshield.cli", "run", str(path), "-o",
                           str(out / "run"), "--quiet"], env=e, stdout=subprocess.DEVNULL)
    if proc.returncode != 0:
        sys.exit(f"bench: the run failed (exit {proc.returncode}); see {out / 'run'}")
    return json.loads((out / "run" / "run.json").read_text()), load_traces(trace_dir)


def main() -> int:
    ap = run_arguments(__doc__, plant="andes", duration_s=30.0, domain_id=63)
    ap.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    a = ap.parse_args()
    out = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="evshield-bench-profile-"))
    sc = attack1_scenario(a, "bench-profile", a.mode, a.priority)
    info, traces = traced_run(sc, out)
    rows, frame = stages(traces)
    med_frame = float(np.nanmedian(frame))
    print(f"\nplant {a.plant}, {a.mode}, {info['sim_s']:.2f} s simulated in {info['wall_s']:.2f} s "
          f"wall ({info['rtf']:.2f}x real time); {np.isfinite(frame).sum()} frames")
    print(f"{'stage':<50} {'median ms':>9} {'p90 ms':>8} {'p99 ms':>8} {'share':>6}")
    for name, s in rows:
        s = s[np.isfinite(s)] * 1e3
        med = float(np.median(s))
        print(f"{name:<50} {med:9.3f} {np.percentile(s, 90):8.3f} {np.percentile(s, 99):8.3f} "
              f"{med / (med_frame * 1e3):6.1%}")
    f_ms = frame[np.isfinite(frame)] * 1e3
    print(f"{'frame (PMU out k -> PMU out k+1)':<50} {np.median(f_ms):9.3f} "
          f"{np.percentile(f_ms, 90):8.3f} {np.percentile(f_ms, 99):8.3f} {1:6.0%}")
    cpu = info.get("cpu_s", {})
    if cpu:
        print("CPU s per process (incl. start-up): " + ", ".join(f"{k} {v:.2f}" for k, v in cpu.items()))
    c = info.get("counters", {})
    print(f"plant integration {float(c.get('plant_wall_s', 'nan')):.2f} s of {info['wall_s']:.2f} s wall")
    print(f"traces: {out / 'trace'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
