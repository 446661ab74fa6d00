"""Smoke test: the five nodes as real processes on the linear plant, frames flowing in lock-step.

Starts grid_sim (plant linear, synthetic model), observer, defender,
cms_ocpp_bridge and attacker with ``python -m <pkg>.node --ros-args ...`` in
their own ROS domain, waits on matched publisher/subscriber counts (not
sleeps), sends ``start`` on /evshield/run_control and checks, from an
in-process monitor node, that

* PMU frames 0..N arrive in order, each answered by exactly one EV command
  and one applied set-point message with the same seq (lock-step),
* no deadline was missed and the grid reports ``finished`` and exits 0,
* the defender engages after the attack and the other nodes exit 0 on SIGINT.

Run alone: ``python grid_sim_node/test/test_smoke_lockstep.py`` (prints the
per-frame figures).  Domain id: ``EVSHIELD_SMOKE_DOMAIN`` (default 47).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
PKGS = ("grid_sim_node", "observer_node", "defender_node", "cms_ocpp_bridge", "attacker_node")
DOMAIN = int(os.environ.get("EVSHIELD_SMOKE_DOMAIN", "47"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
for _p in (ROOT / "evshield", ROOT / "offline_synthesis"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))


def _env() -> dict:
    env = dict(os.environ)
    paths = [str(ROOT / "evshield"), str(ROOT / "offline_synthesis")] + [str(ROOT / p) for p in PKGS]
    env["PYTHONPATH"] = os.pathsep.join(paths + [env.get("PYTHONPATH", "")])
    env["ROS_DOMAIN_ID"] = str(DOMAIN)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("AMENT_PREFIX_PATH", str(ROOT / ".venv"))
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _start(pkg: str, params: dict, log_dir: Path) -> subprocess.Popen:
    args = [sys.executable, "-m", f"{pkg}.node", "--ros-args"]
    for k, v in params.items():
        if isinstance(v, bool):
            v = "true" if v else "false"
        args += ["-p", f"{k}:={v}"]
    log = open(log_dir / f"{pkg}.log", "w")
    return subprocess.Popen(args, env=_env(), stdout=log, stderr=subprocess.STDOUT)


def run_smoke(end_time_s: float = 3.0, attack_s: float = 1.0, timeout_s: float = 120.0,
              extra: dict | None = None, watch_data: bool = True, total_mw: float = 800.0,
              log_dir: Path | None = None) -> dict:
    """Run the five nodes once; return what the monitor saw.  Their model, gains and logs go
    to ``log_dir`` (a new temporary folder by default)."""
    import synthetic

    os.environ.update({k: v for k, v in _env().items()
                       if k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "AMENT_PREFIX_PATH")})
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from evshield_base import contract as ct

    extra = extra or {}
    tmp = log_dir or Path(tempfile.mkdtemp(prefix="evshield_smoke_"))
    model_path, gain_path = synthetic.write_files(tmp)
    procs = {
        "grid_sim_node": _start("grid_sim_node", dict(
            plant=extra.get("plant", "linear"), linear_model_path=str(model_path), end_time_s=end_time_s,
            min_subscribers=3, deadline_s=2.0, **extra.get("grid_sim_node", {})), tmp),
        "observer_node": _start("observer_node", dict(gain_file=str(gain_path),
                                                      **extra.get("observer_node", {})), tmp),
        "defender_node": _start("defender_node", dict(gain_file=str(gain_path),
                                                      **extra.get("defender_node", {})), tmp),
        "cms_ocpp_bridge": _start("cms_ocpp_bridge", dict(extra.get("cms_ocpp_bridge", {})), tmp),
        "attacker_node": _start("attacker_node", dict(total_mw=total_mw, start_s=attack_s), tmp),
    }
    seen = dict(pmu=[], cmd=[], applied=[], attack=[], status=[], dev=[], engaged=[], t_start=None,
                logs=tmp)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    node = rclpy.create_node("smoke_monitor", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)

    def on_pmu(msg):
        f = ct.unpack_pmu(msg, names=False)
        seen["pmu"].append(f.seq)
        seen["dev"].append(float(np.max(np.abs(f.freq_dev_hz))))

    def on_cmd(msg):
        c = ct.unpack_ev_command(msg, names=False)
        seen["cmd"].append(c.seq)
        seen["engaged"].append(ct.command_engaged(c))
        seen["cmd_finite"] = seen.get("cmd_finite", True) and bool(np.all(np.isfinite(c.values)))
        seen.setdefault("hold", []).append(bool(c.flags[0] & ct.CMD_HOLD))

    def on_applied(msg):
        a = ct.unpack_plant_input(msg, False)
        seen["applied"].append(a.seq)
        seen["applied_finite"] = seen.get("applied_finite", True) and bool(np.all(np.isfinite(a.values)))

    def deep(topic):
        # the contract's QoS with a deep reader history: this monitor is not in the loop, and
        # under load its executor can fall more than 10 frames behind the plant
        q = ct.qos_profile(topic)
        q.depth = 5000
        return q

    subs = [] if not watch_data else [
        node.create_subscription(ct.msg_class(ct.PMU), ct.PMU.name, on_pmu, deep(ct.PMU)),
        node.create_subscription(ct.msg_class(ct.EV_COMMAND), ct.EV_COMMAND.name, on_cmd,
                                 deep(ct.EV_COMMAND)),
        node.create_subscription(ct.msg_class(ct.EV_APPLIED), ct.EV_APPLIED.name,
                                 on_applied,
                                 deep(ct.EV_APPLIED)),
        node.create_subscription(ct.msg_class(ct.ATTACK), ct.ATTACK.name,
                                 lambda m: seen["attack"].append(ct.unpack_plant_input(m, False).seq),
                                 deep(ct.ATTACK))]
    subs += [
        node.create_subscription(ct.msg_class(ct.RUN_STATUS), ct.RUN_STATUS.name,
                                 lambda m: seen["status"].append(ct.unpack_status(m)),
                                 ct.qos_profile(ct.RUN_STATUS)),
    ]
    start_pub = node.create_publisher(ct.msg_class(ct.RUN_CONTROL), ct.RUN_CONTROL.name,
                                      ct.qos_profile(ct.RUN_CONTROL))
    from evshield_base.rosnode import MATCHED_KEY
    matched: dict[tuple[str, str], int] = {}        # (node, topic) -> its writer's own match count

    def on_diag(msg):
        for st in msg.status:
            name, _, _, values = ct.unpack_status(st)
            matched.update({(name, k[len(MATCHED_KEY):]): int(v) for k, v in values.items()
                            if k.startswith(MATCHED_KEY)})
    node.create_subscription(ct.msg_class(ct.DIAGNOSTICS), ct.DIAGNOSTICS.name, on_diag,
                             ct.qos_profile(ct.DIAGNOSTICS))

    def writers_matched(topic: str, n: int) -> bool:
        """Every writer of ``topic`` has matched ``n`` subscriptions itself (its diagnostics)."""
        return all(matched.get((i.node_name, topic), -1) >= n
                   for i in node.get_publishers_info_by_topic(topic)
                   if i.node_name != node.get_name())
    deadline = time.monotonic() + timeout_s
    try:
        # graph ready: every publisher/subscriber of the data flow is matched (incl. this
        # monitor), on both ends: discovery seen from here can run ahead of a writer's or a
        # reader's own matching (the monitor once missed frames 1-90)
        want = [(ct.PMU.name, "sub", 4 if watch_data else 3), (ct.STATE_ESTIMATE.name, "pub", 1), (ct.STATE_ESTIMATE.name, "sub", 1),
                (ct.EV_COMMAND.name, "pub", 1), (ct.EV_COMMAND.name, "sub", 2 + watch_data),
                (ct.EV_APPLIED.name, "pub", 1), (ct.EV_APPLIED.name, "sub", 1 + watch_data),
                (ct.ATTACK.name, "pub", 1), (ct.ATTACK.name, "sub", 1 + watch_data), (ct.PMU.name, "pub", 1),
                (ct.RUN_CONTROL.name, "sub", 1)]
        while time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
            dead = {k: p.returncode for k, p in procs.items() if p.poll() is not None}
            if dead:
                raise RuntimeError(f"node exited early: {dead}; logs in {tmp}")
            if (all((node.count_subscribers(t) if kind == "sub" else node.count_publishers(t)) >= n
                    for t, kind, n in want)
                    and all(writers_matched(t, n) for t, kind, n in want if kind == "sub")
                    and all(s.get_publisher_count() >= 1 for s in subs)):   # and this monitor
                break
        else:
            raise RuntimeError(f"graph not ready; logs in {tmp}")
        start_pub.publish(ct.pack_run_control("start"))
        seen["t_start"] = time.monotonic()
        while time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
            if any(s[1] == "finished" for s in seen["status"]) and procs["grid_sim_node"].poll() is not None:
                break
        seen["t_end"] = time.monotonic()
        # let the last answers arrive
        t_drain = time.monotonic() + 0.3
        while time.monotonic() < t_drain:
            ex.spin_once(timeout_sec=0.05)
    finally:
        codes = {}
        for k, p in procs.items():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for k, p in procs.items():
            try:
                codes[k] = p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                # still running 10 s after SIGINT: SIGABRT makes faulthandler (the events
                # executor enables it) write every thread's stack into the node's log
                p.send_signal(signal.SIGABRT)
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
                codes[k] = "hung after SIGINT"
        seen["codes"] = codes
        for s in subs:
            node.destroy_subscription(s)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return seen


def _exits(seen) -> str:
    """The nodes that did not exit 0, each with the end of its log (a hung node's stacks)."""
    logs = seen["logs"]
    return "\n".join(f"{k}: {code}\n" + "".join((logs / f"{k}.log").read_text(errors="replace")
                                                  .splitlines(keepends=True)[-40:])
                     for k, code in seen["codes"].items() if code != 0)


def _final_counters(seen) -> dict:
    final = [s for s in seen["status"] if s[1] == "finished"]
    return final[-1][3] if final else {}


def test_five_nodes_lockstep_linear(tmp_path):
    end_time_s = 3.0
    seen = run_smoke(end_time_s=end_time_s, attack_s=1.0, log_dir=tmp_path)
    n_frames = int(round(end_time_s / 0.01)) + 1
    assert seen["pmu"] == list(range(n_frames)), f"logs in {seen['logs']}"
    assert seen["cmd"] == list(range(n_frames))
    assert seen["applied"] == list(range(n_frames))
    assert seen["attack"] == list(range(n_frames))
    counters = _final_counters(seen)
    assert counters["missed_deadlines"] == "0"
    assert counters["late_inputs"] == "0"
    assert not _exits(seen), _exits(seen)
    # the attack at 1 s pushes a deviation above 0.03 Hz and the defender engages
    assert not any(seen["engaged"][:100])
    assert any(seen["engaged"][100:])


def test_injected_nan_frame_never_reaches_cms_or_plant(tmp_path):
    seen = run_smoke(end_time_s=2.0, attack_s=0.5, extra={"grid_sim_node": {"inject_nan_seq": 120}},
                     log_dir=tmp_path)
    assert seen["pmu"] == list(range(201)) and seen["applied"] == list(range(201))
    assert seen["cmd_finite"] and seen["applied_finite"]
    assert seen["hold"][120] and not seen["hold"][119] and not seen["hold"][121]
    assert _final_counters(seen)["missed_deadlines"] == "0"
    assert all(np.isfinite(seen["dev"][121:]))           # the plant never saw NaN
    assert not _exits(seen), _exits(seen)


if __name__ == "__main__":
    end = float(sys.argv[1]) if len(sys.argv) > 1 else 3.0
    watch = "--quiet-monitor" not in sys.argv
    extra = {}
    if "--andes" in sys.argv:   # timing only: synthetic gains on the nonlinear plant, defender kept idle
        extra = {"plant": "andes", "defender_node": {"threshold_hz": 50.0}}
    s = run_smoke(end_time_s=end, attack_s=1.0, watch_data=watch, extra=extra)
    c = _final_counters(s)
    n = int(c.get("frames", 0))
    wall = float(c.get("wall_s", "nan"))
    plant = float(c.get("plant_wall_s", "nan"))
    print(f"frames {n}, applied {len(s['applied'])}, missed {c.get('missed_deadlines')}, exit codes {s['codes']}")
    print(f"grid wall {wall:.3f} s for {end} s sim ({end / wall:.1f}x real time); "
          f"per frame {wall / n * 1e3:.3f} ms total, plant {plant / n * 1e3:.3f} ms, "
          f"round-trip overhead {(wall - plant) / n * 1e3:.3f} ms")
    if watch:
        print(f"max |df| {max(s['dev']):.4f} Hz, engaged frames {sum(s['engaged'])}; logs {s['logs']}")
