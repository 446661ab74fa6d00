"""The ROS way: ``colcon build`` of ``ros_ws/`` orders and builds every package, and a lock-step
run starts each node from its installed executable as ``ros2 run`` would, with the installed
``share/PKG/config/params.yaml`` (``evshield run --from-install``)."""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from itest_support import REPO, Bag, explain, run_evshield, scenario, subprocess_env

from evshield import install_tree

COLCON = Path(sys.executable).with_name("colcon")
NODES = ("grid_sim_node", "observer_node", "defender_node", "cms_ocpp_bridge", "attacker_node")


def colcon(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(COLCON), *args], cwd=cwd, env=subprocess_env(), capture_output=True,
                          text=True, timeout=600)


@pytest.fixture(scope="module")
def install_dir(tmp_path_factory) -> Path:
    """``colcon build`` of ros_ws/ into a temporary folder (build, install and log bases)."""
    if not COLCON.exists():
        pytest.fail(f"colcon is not installed next to {sys.executable} (run ./bootstrap.sh)")
    tmp = tmp_path_factory.mktemp("colcon")
    proc = colcon("--log-base", str(tmp / "log"), "build", "--build-base", str(tmp / "build"),
                  "--install-base", str(tmp / "install"), cwd=REPO / "ros_ws")
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "Summary: 9 packages finished" in proc.stdout, proc.stdout[-2000:]
    return tmp / "install"


def test_colcon_orders_the_layers():
    proc = colcon("--log-base", "/dev/null", "list", "--topological-order", "--names-only",
                  cwd=REPO / "ros_ws")
    assert proc.returncode == 0, proc.stderr
    order = proc.stdout.split()
    assert order[:2] == ["offline_synthesis", "evshield_base"] and order[-1] == "evshield", order
    assert sorted(order[2:-1]) == sorted(NODES + ("evcs_sim",))
    assert order.index("cms_ocpp_bridge") < order.index("evcs_sim")     # the stations sit on it


def test_every_node_is_found_through_the_ament_index(install_dir):
    env = install_tree.install_env(install_dir, subprocess_env())
    for role, (pkg, exe) in install_tree.EXECUTABLES.items():
        path = install_tree.executable(pkg, exe, env)
        assert path == install_dir / pkg / "lib" / pkg / exe
        assert install_tree.installed_params(pkg, env).parent == install_dir / pkg / "share" / pkg / "config"
    # what the node processes import is the install tree's copy, not the source folders
    probe = subprocess.run([sys.executable, "-c", "import grid_sim_node, evshield_base; "
                            "print(grid_sim_node.__file__); print(evshield_base.__file__)"],
                           env=env, capture_output=True, text=True, check=True)
    assert all(Path(line).is_relative_to(install_dir) for line in probe.stdout.split()), probe.stdout


def test_lockstep_run_from_the_install_tree(tmp_path, domain_id, real_gains, install_dir):
    sc = scenario(domain_id, real_gains, duration_s=3.0, attack__start_s=1.0)
    proc, run_dir = run_evshield(sc, tmp_path, "--quiet", "--from-install", str(install_dir))
    assert proc.returncode == 0, explain(proc, run_dir)
    run = json.loads((run_dir / "run.json").read_text())
    assert run["ok"] and run["from_install"] == str(install_dir.resolve())
    for role, (pkg, exe) in install_tree.EXECUTABLES.items():
        argv = run["argv"][role]
        assert argv[0] == str(install_dir / pkg / "lib" / pkg / exe), argv
        assert argv[1:4] == ["--ros-args", "--params-file",
                             str(install_dir / pkg / "share" / pkg / "config" / "params.yaml")]
        assert argv[4] == "--params-file" and argv[5] == str(run_dir / "params" / f"{role}.yaml")
    seq, _, f = Bag(run_dir / "bag").pmu()
    assert len(seq) == 301 and (abs(f - 60.0).max(axis=1)[-1] > 0)   # the attack reached the grid
    m = json.loads((run_dir / "metrics.json").read_text())
    assert m["missed_deadlines"] == 0


@pytest.mark.parametrize("folder, message", [
    ("missing", "does not exist"), ("empty", "is not a colcon install tree")])
def test_a_bad_install_folder_is_one_line(tmp_path, domain_id, real_gains, folder, message):
    (tmp_path / "empty").mkdir()
    sc = scenario(domain_id, real_gains, duration_s=2.0, attack__start_s=1.0)
    proc, run_dir = run_evshield(sc, tmp_path, "--from-install", str(tmp_path / folder))
    assert proc.returncode == 2 and message in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not run_dir.exists()


def test_the_readme_full_ros_way_one_process_per_ros2_run_line(tmp_path, domain_id, real_gains,
                                                               install_dir):
    """``evshield run --params-only`` prints one ``ros2 run`` line per node and the start
    command; started exactly so (``ros2 run`` resolved through the ament index), the graph
    runs to its end and the recorder leaves a bag."""
    sc_path = tmp_path / "kit.yaml"
    sc_path.write_text(yaml.safe_dump(scenario(domain_id, real_gains, duration_s=2.0,
                                               attack__start_s=1.0)))
    kit = tmp_path / "kit"
    proc = subprocess.run([sys.executable, "-m", "evshield.cli", "run", str(sc_path),
                           "--params-only", str(kit)], env=subprocess_env(), capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    lines = [shlex.split(line) for line in proc.stdout.splitlines() if line.startswith("ros2 run")]
    assert len(lines) == 6 and any("run_control" in line for line in proc.stdout.splitlines())
    env = install_tree.install_env(install_dir, subprocess_env(domain_id))
    procs = []
    try:
        for _, _, pkg, exe, *rest in lines:
            procs.append(subprocess.Popen([str(install_tree.executable(pkg, exe, env)), *rest],
                                          env=env, stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL))
        publish_start(domain_id)
        plant = procs[1]
        assert plant.wait(timeout=120) == 0
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(2)
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
    seq, _, _ = Bag(kit / "bag").pmu()
    # every frame of the 2 s run; started by hand, the plant may send a frame again (its
    # resend after deadline_s) when an answer's first match came late
    assert sorted(set(seq.tolist())) == list(range(201)), seq


def publish_start(domain_id: int) -> None:
    """``ros2 topic pub --once -w 1 ... /evshield/run_control std_msgs/msg/String "{data: start}"``."""
    import time

    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    from evshield_base import contract

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node("start_publisher", context=ctx)
        pub = node.create_publisher(contract.msg_class(contract.RUN_CONTROL),
                                    contract.RUN_CONTROL.name, contract.qos_profile(contract.RUN_CONTROL))
        deadline = time.monotonic() + 90
        while pub.get_subscription_count() < 2 and time.monotonic() < deadline:   # plant, recorder
            time.sleep(0.05)
        pub.publish(contract.pack_run_control("start"))
        time.sleep(1.0)        # transient local: late joiners get it too; keep the writer a moment
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
