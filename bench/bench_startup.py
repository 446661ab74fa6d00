"""Start-up of a run: Fast DDS's stock discovery timing against the run's profile, the ANDES
case read from its xlsx against its JSON twin, and nodes started from scratch against forked
from the launcher's fork server, in one invocation.

Every study row and every integration test starts a graph, so its start-up is paid ~130 times by
``evshield study all``.  This runs the default attack-1 scenario for ``--duration`` simulated
seconds (ANDES, lock-step, no unmitigated twin), ``--repeats`` times in each of four set-ups,
alternating them so that the VM's speed swings hit all four alike:

* DDS ``stock``: ``FASTRTPS_DEFAULT_PROFILES_FILE`` names a profile that changes nothing (Fast
  DDS's defaults); ``evshield``: the launcher's own (:data:`evshield.launcher.FASTDDS_PROFILE`);
* case ``xlsx``: an empty ``EVSHIELD_CACHE_DIR`` for each run (no JSON twin, so ANDES reads the
  xlsx); ``twin``: a cache holding the twin (written by a first, unmeasured run);
* start ``exec``: ``ros.node_start: exec``, every node a new interpreter; ``fork``: forks of the
  fork server (:mod:`evshield.forkserver`), which each ``evshield run`` starts anew.

``--dds``, ``--case`` and ``--start`` take a comma-separated subset of each axis (default: all
of them, eight set-ups).

It prints, per set-up, the median over the repeats of ``ready_s`` (spawn of the nodes to the
graph connected, from ``run.json``) and of the wall time of the whole ``evshield run`` command.

    python bench/bench_startup.py [--repeats 3] [--duration 1] [--domain-id 61]
                                  [--dds stock,evshield] [--case xlsx,twin] [--start exec,fork]
"""

from __future__ import annotations

import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml
from _common import attack1_scenario, env, machine_speed_ms, run_arguments

STOCK_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="stock" is_default_profile="true"><rtps/></participant>
  </profiles>
</dds>
"""


def one_run(scenario: Path, out: Path, extra: dict) -> tuple[float, float]:
    """(ready_s, wall s of the command) of one ``evshield run``; exits if the run fails."""
    e = env()
    e.update(extra)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "evshield.cli", "run", str(scenario), "-o",
                           str(out), "--quiet"], env=e, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.exit(f"bench: the run failed (exit {proc.returncode}); see {out}")
    return json.loads((out / "run.json").read_text())["ready_s"], wall


def main() -> None:
    ap = run_arguments(__doc__, "andes", 1.0, 61)
    ap.add_argument("--repeats", type=int, default=3)
    axes = {"dds": ("stock", "evshield"), "case": ("xlsx", "twin"), "start": ("exec", "fork")}
    for axis, values in axes.items():
        ap.add_argument(f"--{axis}", default=",".join(values),
                        help=f"comma-separated subset of {', '.join(values)}")
    a = ap.parse_args()
    if a.repeats < 1:
        sys.exit("bench: --repeats must be >= 1")
    chosen = {axis: [v for v in getattr(a, axis).split(",") if v] for axis in axes}
    for axis, values in chosen.items():
        bad = sorted(set(values) - set(axes[axis])) or ([] if values else ["(none)"])
        if bad:
            sys.exit(f"bench: --{axis} {','.join(bad)}: choose from {', '.join(axes[axis])}")
    from evshield.launcher import FASTDDS_PROFILE

    work = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="evshield-bench-startup-"))
    work.mkdir(parents=True, exist_ok=True)
    sc = attack1_scenario(a, "startup", "lockstep", a.priority)
    sc["attack"]["start_s"] = a.duration / 2          # the run is about its start, not the attack
    scenarios = {}
    for start in axes["start"]:
        scenarios[start] = work / f"scenario-{start}.yaml"
        sc["ros"]["node_start"] = start
        scenarios[start].write_text(yaml.safe_dump(sc))
    stock = work / "stock_profile.xml"
    stock.write_text(STOCK_PROFILE)
    twin_cache = work / "cache-twin"
    profiles = {"stock": str(stock), "evshield": str(FASTDDS_PROFILE)}
    setups = [(dds, case, start) for dds in chosen["dds"] for case in chosen["case"]
              for start in chosen["start"]]
    print(f"machine speed {machine_speed_ms():.0f} ms; {a.plant} plant, {a.duration:g} s runs, "
          f"{a.repeats} of each set-up, alternating", file=sys.stderr)
    one_run(scenarios["exec"], work / "warm-up", {"EVSHIELD_CACHE_DIR": str(twin_cache)})
    ready: dict = {s: [] for s in setups}
    wall: dict = {s: [] for s in setups}
    for k in range(a.repeats):
        for dds, case, start in setups:
            cache = twin_cache if case == "twin" else work / "cache-empty"
            if case == "xlsx":
                shutil.rmtree(cache, ignore_errors=True)
            out = work / f"{dds}-{case}-{start}-{k}"
            shutil.rmtree(out, ignore_errors=True)
            r, w = one_run(scenarios[start], out, {"FASTRTPS_DEFAULT_PROFILES_FILE": profiles[dds],
                                                   "EVSHIELD_CACHE_DIR": str(cache)})
            ready[(dds, case, start)].append(r)
            wall[(dds, case, start)].append(w)
            print(f"  {dds:8s} {case:4s} {start:4s} #{k + 1}: ready {r:.2f} s, command {w:.2f} s",
                  file=sys.stderr)
    print("\n| DDS profile | ANDES case | node start | ready_s median (min-max) | "
          "`evshield run` wall median |")
    print("|---|---|---|---:|---:|")
    for s in setups:
        print(f"| {s[0]} | {s[1]} | {s[2]} | {statistics.median(ready[s]):.2f} "
              f"({min(ready[s]):.2f}-{max(ready[s]):.2f}) | {statistics.median(wall[s]):.2f} s |")
    if not a.out:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
