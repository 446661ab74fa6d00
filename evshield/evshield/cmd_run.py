"""``evshield run SCENARIO.yaml``: run a scenario, record it, print the result table.

The run folder holds ``bag/`` (rosbag2, MCAP), ``logs/<node>.log``,
``params/<node>.yaml``, ``scenario.yaml`` (validated, with defaults),
``run.json`` (how the run went), ``metrics.json`` and ``frequencies.png``;
with ``compare_no_mitigation`` also ``no_mitigation/`` (same layout).
Exit status: 0 when the run reached its end, 1 when a node died or the
graph did not connect, 2 for bad input.
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path

import yaml

from . import scenario as scn


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("run", help="run a scenario (every node its own process)",
                              description=__doc__.splitlines()[0])
    p.add_argument("scenario", nargs="?", help="scenario YAML file")
    p.add_argument("-o", "--output", help="run folder (default <output_dir>/<name>-<UTC time>)")
    p.add_argument("--domain-id", type=int, help="override ros.domain_id")
    p.add_argument("--duration", type=float, help="override duration_s")
    p.add_argument("--no-compare", action="store_true",
                   help="skip the no-mitigation run even if the scenario asks for it")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    from .live import add_live_arguments
    add_live_arguments(p)
    p.add_argument("--from-install", metavar="DIR", type=Path,
                   help="start every node from this colcon install tree, as `ros2 run PKG EXE "
                        "--ros-args --params-file <installed params.yaml> --params-file <run's>`")
    p.add_argument("--params-only", metavar="DIR", type=Path,
                   help="write every node's parameter file into DIR, print the `ros2 run` command "
                        "of each node and how to start the run, and exit (the full-ROS way)")
    p.add_argument("--check", action="store_true", help="validate the scenario and exit")
    p.add_argument("--schema", action="store_true", help="print the scenario schema and exit")
    p.set_defaults(func=main)


def _overrides(args, sc: scn.Scenario) -> scn.Scenario:
    changes = {}
    if args.domain_id is not None:
        changes["ros.domain_id"] = args.domain_id
    if args.duration is not None:
        changes["duration_s"] = args.duration
    if args.no_compare:
        changes["compare_no_mitigation"] = False
    if not changes:
        return sc
    try:
        return sc.with_values(**changes)
    except scn.ScenarioError as exc:
        raise scn.ScenarioError(f"command line: {exc}") from None


def preflight(sc: scn.Scenario) -> None:
    """Refuse, before any node starts or anything is written, a scenario whose attack the
    attacker node could not build (e.g. a dynamic attack that cannot reach its region), or
    whose plant CPU this machine does not let the launcher use."""
    from attacker_node.core import PARAMS, AttackError, strategy_from_params
    from offline_synthesis.errors import EVShieldError

    from .launcher import LaunchError, plant_cpus
    from .session import node_parameters

    try:
        plant_cpus(sc["ros.plant_cpu"])
    except LaunchError as exc:
        raise ValueError(str(exc)) from None

    if sc["ocpp.transport"] == "websocket" and sc["ocpp.pki_dir"]:
        from .ocpp_link import check_pki
        check_pki(sc)
    params = {**PARAMS, **node_parameters(sc, Path("bag"))["attacker"]}
    try:
        strategy_from_params(params)
    except (AttackError, EVShieldError) as exc:
        raise ValueError(f"attack: {exc}") from None


def check_install_tree(install_dir: Path) -> None:
    """Every node's executable and installed parameters are in the tree (else one line)."""
    from . import install_tree
    from .launcher import ros_env

    env = install_tree.install_env(install_dir, ros_env(0))
    for role in install_tree.EXECUTABLES:
        install_tree.node_argv(role, Path("params.yaml"), env)


def write_ros2_run_kit(sc: scn.Scenario, out_dir: Path) -> int:
    """The parameter files of the scenario's (mitigated) run, and the commands to run it with
    ``ros2 run``, one terminal per node, on a machine with a full ROS 2 install."""
    from .install_tree import EXECUTABLES
    from .session import node_parameters, run_roles, write_params_file

    out_dir = Path(out_dir).resolve()
    if (out_dir / "bag").exists():
        raise ValueError(f"{out_dir / 'bag'} already exists (the recorder would refuse it)")
    params = node_parameters(sc, out_dir / "bag")
    env = (f"export ROS_DOMAIN_ID={sc['ros.domain_id']} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST"
           "   # in every terminal")
    print(f"# {sc.name}: one terminal per node, after `source install/setup.bash` of ros_ws/")
    print(env)
    for role in run_roles(sc):
        pfile = write_params_file(out_dir / f"{role}.yaml", params[role])
        pkg, exe = EXECUTABLES[role]
        print(f"ros2 run {pkg} {exe} --ros-args --params-file {pfile}")
    qos = "--qos-reliability reliable --qos-durability transient_local"
    print("# when every node is up: start the run (the plant waits for it); it stops by itself "
          f"at {sc['duration_s']:g} s")
    print(f"ros2 topic pub --once -w 1 {qos} /evshield/run_control std_msgs/msg/String "
          "\"{data: start}\"")
    print(f"# the bag: {out_dir / 'bag'}; results: evshield replay {out_dir / 'bag'} --evaluate GAIN")
    return 0


def main(args) -> int:
    if args.schema:
        print(scn.schema_markdown())
        return 0
    if not args.scenario:
        raise ValueError("a scenario file is required (see --schema)")
    sc = _overrides(args, scn.load(args.scenario))
    preflight(sc)
    if args.from_install is not None:
        check_install_tree(args.from_install)
    if args.params_only is not None:
        return write_ros2_run_kit(sc, args.params_only)
    if args.check:
        print(f"{args.scenario}: valid ({sc.name}, {sc['plant.type']} plant, "
              f"{sc['attack.type']} attack, {sc['duration_s']:g} s)")
        return 0
    from .live import check_live_arguments
    check_live_arguments(args)          # --live: the port must be free (one line, exit 2)
    live_port = args.port if args.live else None

    from . import metrics as mt
    from .session import new_run_dir, run_once

    def terminate(signum, frame):
        raise KeyboardInterrupt   # SIGTERM: stop the nodes cleanly, like Ctrl-C
    signal.signal(signal.SIGTERM, terminate)
    # also when started with SIGINT ignored (a background job of a script)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    run_dir = new_run_dir(sc, args.output)
    (run_dir / "scenario.yaml").write_text(yaml.safe_dump(sc.to_nested(), sort_keys=False),
                                           encoding="utf-8")
    print(f"evshield run: {sc.name} -> {run_dir}", file=sys.stderr)
    if live_port is not None:
        print(f"evshield run: live view on ws://127.0.0.1:{live_port} (Foxglove: open a "
              "connection; layout evshield/layouts/evshield.foxglove.json)", file=sys.stderr)
    out = run_once(sc, run_dir, label=sc.name, progress=not args.quiet,
                   from_install=args.from_install, live_port=live_port)
    base = None
    if sc["compare_no_mitigation"] and out.ok:
        base_dir = run_dir / "no_mitigation"
        base_dir.mkdir(exist_ok=True)
        base = run_once(sc, base_dir, label=f"{sc.name} (no mitigation)",
                        defender_enabled=False, progress=not args.quiet,
                        from_install=args.from_install, live_port=live_port)

    if out.error == "interrupted" or (base is not None and base.error == "interrupted"):
        print(f"evshield run: interrupted; the nodes were stopped, partial run in {run_dir}",
              file=sys.stderr)
        return 130
    failures = [o for o in (out, base) if o is not None and not o.ok]
    for o in failures:
        print(f"evshield run: error: run in {o.run_dir} stopped: {o.error}", file=sys.stderr)

    # results from whatever the bags hold (also after a failure: what was recorded)
    try:
        m = write_results(sc, run_dir, out, base)
    except (mt.MetricsError, OSError, ValueError, RuntimeError) as exc:
        if not failures:        # after a failure the reason was printed above
            print(f"evshield run: error: no results from {out.bag_dir}: {exc}", file=sys.stderr)
        return 1
    print()
    print(f"{sc.name}: {sc['plant.type']} plant, {sc['attack.type']} attack "
          f"{sc['attack.magnitude_mw']:g} MW on buses {sc.attack_buses} at "
          f"{sc['attack.start_s']:g} s, {controller_label(sc)}, {sc['ros.mode']}")
    print(mt.format_table(m))
    print(f"wall {out.wall_s:.1f} s for {out.sim_s:.2f} s simulated ({out.rtf:.1f}x real time)")
    print(f"results: {run_dir / 'metrics.json'}, {run_dir / 'frequencies.png'}, bag {out.bag_dir}")
    return 1 if failures else 0


def controller_label(sc: scn.Scenario) -> str:
    """'controller mixed_robust' or 'defender disabled'."""
    return ("defender disabled" if not sc["controller.enabled"] else
            f"controller {Path(sc['controller.gain_file']).name}")


def write_results(sc: scn.Scenario, run_dir: Path, out, base=None, baseline_series=None):
    """Metrics JSON and the frequency PNG of a finished run; returns its RunMetrics.

    ``base`` is the no-mitigation RunOutcome (or pass its loaded
    ``baseline_series``); the reduction is computed against it.
    """
    from . import metrics as mt
    from . import plots

    series = mt.load_series(out.bag_dir)
    bseries = baseline_series
    if bseries is None and base is not None and base.ok:
        bseries = mt.load_series(base.bag_dir)
    m = mt.run_metrics(series, sc.window_start_s, bseries)
    extra = {"scenario": sc.name, "run_dir": str(run_dir), "ok": out.ok,
             "error": out.error, "wall_s": out.wall_s, "rtf": out.rtf,
             "discovery_s": out.ready_s}
    if sc["ocpp.transport"] == "websocket":       # the measured link delay per station
        from .ocpp_link import collect
        extra["ocpp_link"] = collect(run_dir)
    m.write_json(run_dir / "metrics.json", extra)
    what = ("no attack" if sc["attack.type"] == "none" else
            f"{sc['attack.type']} attack {sc['attack.magnitude_mw']:g} MW at t = {sc['attack.start_s']:g} s")
    events = [e for e in sc["nodes.grid_sim"].get("events", []) if str(e).strip()]
    if events:
        what += ", " + ", ".join(str(e).replace("_", " ") for e in events)
    title = f"Generator frequency - {what}, {controller_label(sc)}"
    ev_total = (series.ev_t_s, series.ev_p_mw.sum(axis=1)) if series.ev_t_s.size else None
    plots.frequency_figure(
        run_dir / "frequencies.png", series.t_s, series.f_hz, series.gen_names, title=title,
        baseline=(bseries.t_s, bseries.f_hz) if bseries is not None else None,
        baseline_title="same attack, no mitigation",
        attack_s=sc["attack.start_s"] if sc["attack.type"] != "none" else None, ev=ev_total)
    return m
