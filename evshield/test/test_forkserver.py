"""Nodes forked from the launcher's fork server: what a node sees, how it ends, and that a
killed launcher takes its forked nodes with it."""

import json
import os
import resource
import signal
import subprocess
import sys
import textwrap
import time

import psutil
import pytest

from evshield import forkserver
from offline_synthesis.grid import jit_available
from evshield.launcher import OFF_CHAIN_FIFO_PRIORITY, NodeSpec, ProcessGroup

NODE = textwrap.dedent("""
    import json, os, sys, time
    PRELOADED = "rclpy" in sys.modules          # before this module imported anything of its own
    SECOND_STAGE = "andes" in sys.modules
    # the plant's models compiled by the second stage (GridCase jit): dispatchers the fork carries
    COMPILED = len(getattr(getattr(sys.modules.get("andes.core.model.model"), "to_jit", None), "kept", {}))
    def main():
        with open(os.environ["FACTS"], "w") as fh:
            json.dump({"preloaded": PRELOADED, "second_stage": SECOND_STAGE, "compiled": COMPILED,
                       "argv": sys.argv,
                       "cwd": os.getcwd(), "var": os.environ.get("FS_VAR"), "sid": os.getsid(0), "pid": os.getpid(),
                       "ppid": os.getppid(), "stdin": os.readlink("/proc/self/fd/0"),
                       "cmdline": open("/proc/self/cmdline").read().replace("\\0", " ")}, fh)
        print("node says hello", flush=True)
        if "--sleep" in sys.argv:
            time.sleep(60)
        if "--kill-self" in sys.argv:
            os.kill(os.getpid(), 9)
        return 3
""")


@pytest.fixture()
def node_env(tmp_path):
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "fs_node.py").write_text(NODE)
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(tmp_path / "pkg"), env.get("PYTHONPATH", "")])
    env["FS_VAR"] = "from the request"
    return env


def spec(name, *args):
    return NodeSpec(name, [sys.executable, "-m", "evshield.noderun", "fs_node", *args],
                    start="fork")


def test_a_forked_node_runs_as_a_fresh_one_would(tmp_path, node_env, monkeypatch):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    node_env["FACTS"] = str(tmp_path / "facts.json")
    g = ProcessGroup([spec("a", "--flag")], tmp_path / "logs", node_env)
    g.start()
    node = g["a"]
    assert node.started_by == "fork", node.tail()
    assert node.wait(30) and node.poll() == 3
    facts = json.loads((tmp_path / "facts.json").read_text())
    assert facts["preloaded"]                                   # a fork of the warm server
    assert not facts["second_stage"]                # the first run's nodes are not held back
    assert facts["argv"] == ["fs_node", "--flag"] and facts["cwd"] == str(work)
    assert facts["var"] == "from the request" and facts["stdin"] == "/dev/null"
    assert facts["sid"] == facts["pid"]                          # its own session
    assert facts["pid"] == node.pid and facts["ppid"] != os.getpid()
    assert "evshield.noderun fs_node --flag" in facts["cmdline"]    # ps shows the node
    assert "node says hello" in "\n".join(node.tail())
    assert g.dead() == [node] and "exited with status 3" in node.describe_exit()


def test_signals_reach_a_forked_node_by_pid_and_its_status_says_so(tmp_path, node_env):
    node_env["FACTS"] = str(tmp_path / "facts.json")
    g = ProcessGroup([spec("sleeper", "--sleep"), spec("suicide", "--kill-self")],
                     tmp_path / "logs", node_env)
    g.start()
    assert g["suicide"].wait(30) and g["suicide"].poll() == -signal.SIGKILL
    deadline = time.monotonic() + 30
    while "hello" not in "\n".join(g["sleeper"].tail()):
        assert time.monotonic() < deadline, g["sleeper"].tail()
        time.sleep(0.05)
    assert g.shutdown() == {"sleeper": "stopped by SIGINT",
                            "suicide": "had already ended: killed by SIGKILL"}


def test_a_node_forked_during_the_run_starts_at_its_rt_priority(tmp_path, node_env):
    """A restart while the run goes on (``append``) is forked at its spec's SCHED_FIFO
    priority, as an exec'd one is; the first start stays normal.  (The priority is set in the
    child before the node's module runs, so it holds once the node speaks.)"""
    if os.geteuid() != 0 and resource.getrlimit(resource.RLIMIT_RTPRIO)[0] < OFF_CHAIN_FIFO_PRIORITY:
        pytest.skip("SCHED_FIFO is not permitted here")
    node_env["FACTS"] = str(tmp_path / "facts.json")
    g = ProcessGroup([NodeSpec("n", spec("n", "--sleep").argv, priority="fifo", start="fork",
                               rt_priority=OFF_CHAIN_FIFO_PRIORITY)], tmp_path / "logs", node_env)
    try:
        for hellos, (append, want) in enumerate(((False, "normal"),
                                                 (True, f"SCHED_FIFO {OFF_CHAIN_FIFO_PRIORITY}")), 1):
            if append:
                g["n"].signal(signal.SIGKILL)
                assert g["n"].wait(30)
            g["n"].start(append=append)
            assert g["n"].started_by == "fork", g["n"].tail()
            deadline = time.monotonic() + 30           # its main() runs after the set-up
            while "\n".join(g["n"].tail()).count("hello") < hellos:     # the log goes on
                assert time.monotonic() < deadline, g["n"].tail()
                time.sleep(0.05)
            assert g["n"].applied_priority() == want
    finally:
        g.shutdown(sigint_s=0.5, sigterm_s=0.5)


def test_a_node_forked_during_the_run_starts_on_its_cpus(tmp_path, node_env):
    """A restart while the run goes on is forked on its spec's CPUs, as an exec'd one is; the
    first start keeps every CPU (pinned when the run starts, by ``pin_cpus``)."""
    mine = os.sched_getaffinity(0)
    if len(mine) < 2:
        pytest.skip("one CPU: nothing to pin to")
    cpu = max(mine)
    node_env["FACTS"] = str(tmp_path / "facts.json")
    g = ProcessGroup([NodeSpec("n", spec("n", "--sleep").argv, start="fork", cpus=(cpu,))],
                     tmp_path / "logs", node_env)
    try:
        for hellos, (append, want) in enumerate(((False, mine), (True, {cpu})), 1):
            if append:
                g["n"].signal(signal.SIGKILL)
                assert g["n"].wait(30)
            g["n"].start(append=append)
            assert g["n"].started_by == "fork", g["n"].tail()
            deadline = time.monotonic() + 30
            while "\n".join(g["n"].tail()).count("hello") < hellos:
                assert time.monotonic() < deadline, g["n"].tail()
                time.sleep(0.05)
            assert os.sched_getaffinity(g["n"].pid) == set(want)
    finally:
        g.shutdown(sigint_s=0.5, sigterm_s=0.5)


def test_the_server_imports_its_second_stage_between_runs(tmp_path, node_env):
    node_env["FACTS"] = str(tmp_path / "facts.json")
    seen = []
    for run in range(2):
        g = ProcessGroup([spec("n")], tmp_path / f"logs{run}", node_env)
        g.start()
        assert g["n"].started_by == "fork" and g["n"].wait(30) and g["n"].poll() == 3
        facts = json.loads((tmp_path / "facts.json").read_text())
        seen.append((facts["second_stage"], facts["compiled"] > 0))
        time.sleep(forkserver.IDLE_S + 3.0)       # idle: no request, no live node
    assert seen == [(False, False), (True, jit_available())], seen


def test_a_command_line_the_server_cannot_fork_starts_from_scratch(tmp_path):
    g = ProcessGroup([NodeSpec("plain", [sys.executable, "-c", "print('ok')"], start="fork")],
                     tmp_path, dict(os.environ))
    g.start()
    assert g["plain"].started_by == "exec"
    assert g["plain"].wait(30) and g["plain"].poll() == 0
    assert g["plain"].tail() == ["ok"]             # no word of a fork it never tried
    assert forkserver.noderun_module([sys.executable, "-m", "evshield.noderun", "m", "-x"]) == [
        "m", "-x"]
    assert forkserver.noderun_module([sys.executable, "-m", "other", "m"]) is None


def test_nodes_with_another_start_up_environment_get_their_own_server():
    base = {"PYTHONPATH": "/a", "ROS_DOMAIN_ID": "1"}
    assert forkserver.start_env_key(base) == forkserver.start_env_key(
        dict(base, ROS_DOMAIN_ID="2", FASTRTPS_DEFAULT_PROFILES_FILE="/p.xml"))
    assert forkserver.start_env_key(base) != forkserver.start_env_key(dict(base, PYTHONPATH="/b"))
    assert forkserver.start_env_key(base) != forkserver.start_env_key(
        dict(base, OPENBLAS_NUM_THREADS="4"))


LAUNCHER = textwrap.dedent("""
    import os, sys, time
    from pathlib import Path
    from evshield.launcher import OFF_CHAIN_FIFO_PRIORITY, NodeSpec, ProcessGroup
    g = ProcessGroup([NodeSpec("n", [sys.executable, "-m", "evshield.noderun", "fs_node",
                                     "--sleep"], start="fork")],
                     Path(sys.argv[1]), dict(os.environ))
    g.start()
    print(g["n"].started_by, g["n"].pid, flush=True)
    time.sleep(120)
""")


def test_a_killed_launcher_takes_its_forked_nodes_with_it(tmp_path, node_env):
    node_env["FACTS"] = str(tmp_path / "facts.json")
    launcher = subprocess.Popen([sys.executable, "-c", LAUNCHER, str(tmp_path / "logs")],
                                env=node_env, stdout=subprocess.PIPE, text=True)
    try:
        how, pid = launcher.stdout.readline().split()
        assert how == "fork"
        node = psutil.Process(int(pid))
        deadline = time.monotonic() + 30
        while not (tmp_path / "facts.json").exists():
            assert time.monotonic() < deadline
            time.sleep(0.05)
    finally:
        launcher.kill()
        launcher.wait()
    try:
        node.wait(timeout=15)                       # SIGTERM from its PDEATHSIG
    except psutil.NoSuchProcess:
        pass
    except psutil.TimeoutExpired:
        node.kill()
        pytest.fail("the forked node outlived its launcher")
