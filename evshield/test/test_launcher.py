"""Process management: ordered shutdown by signal, death reports, shared-memory cleanup."""

import fcntl
import os
import signal
import sys
import time

import pytest

from evshield.launcher import (FASTDDS_PROFILE, FIFO_PRIORITY, OFF_CHAIN_FIFO_PRIORITY,
                               CpuLatencyRequest, LaunchError, NodeSpec, ProcessGroup, ShmJanitor,
                               describe_returncode, plant_cpus, ros_env)

GRACEFUL = ("import signal, sys, time\n"
            "signal.signal(signal.SIGINT, lambda *a: (print('bye', flush=True), sys.exit(0)))\n"
            "print('up', flush=True)\n"
            "while True: time.sleep(0.01)\n")
STUBBORN = ("import signal, time\nsignal.signal(signal.SIGINT, signal.SIG_IGN)\n"
            "signal.signal(signal.SIGTERM, signal.SIG_IGN)\nprint('up', flush=True)\n"
            "while True: time.sleep(0.01)\n")
CRASH = "import sys\nprint('line 1'); print('something broke', file=sys.stderr); sys.exit(3)\n"


def wait_for_line(node, text, timeout=10.0):
    t0 = time.monotonic()
    while text not in "\n".join(node.tail(50)):
        assert time.monotonic() - t0 < timeout, node.tail()
        time.sleep(0.01)


def test_ros_env_sets_domain_and_localhost():
    env = ros_env(66, {"ROS_LOCALHOST_ONLY": "1", "PATH": "/bin"})
    assert env["ROS_DOMAIN_ID"] == "66" and env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert "ROS_LOCALHOST_ONLY" not in env and env["PATH"] == "/bin"
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(FASTDDS_PROFILE)
    mine = ros_env(66, {"FASTRTPS_DEFAULT_PROFILES_FILE": "/etc/my_profile.xml"})
    assert mine["FASTRTPS_DEFAULT_PROFILES_FILE"] == "/etc/my_profile.xml"   # a user's own is kept


def test_shutdown_escalates_and_reports(tmp_path):
    g = ProcessGroup([NodeSpec("nice", [sys.executable, "-c", GRACEFUL]),
                      NodeSpec("stubborn", [sys.executable, "-c", STUBBORN])],
                     tmp_path, dict(os.environ))
    g.start()
    wait_for_line(g["nice"], "up")
    wait_for_line(g["stubborn"], "up")
    out = g.shutdown(["nice"], sigint_s=1.0, sigterm_s=0.5)
    assert out == {"nice": "stopped by SIGINT", "stubborn": "killed (SIGKILL)"}
    assert "bye" in g["nice"].tail()
    assert not g.dead()          # asked to stop: not a failure


def _may_use_fifo() -> bool:
    """Can this process give a child SCHED_FIFO (root, CAP_SYS_NICE or an RLIMIT_RTPRIO)?"""
    import resource

    return os.geteuid() == 0 or resource.getrlimit(resource.RLIMIT_RTPRIO)[0] >= FIFO_PRIORITY


def test_priority_is_raised_for_the_run_and_reported(tmp_path):
    """A 'fifo' process starts normal (its set-up shares the cores fairly); raise_priority
    moves every thread it has to SCHED_FIFO at its spec's rt_priority (where permitted, else
    it stays normal and that is what is reported), and a restart comes back at that priority
    from its exec; a 'normal' one keeps the normal policy throughout."""
    prog = ("import threading, time\n"
            "threading.Thread(target=time.sleep, args=(3600,), daemon=True).start()\n"
            "print('up', flush=True)\n"
            "while True: time.sleep(0.01)\n")
    g = ProcessGroup([NodeSpec("chain", [sys.executable, "-c", prog], priority="fifo"),
                      NodeSpec("off_chain", [sys.executable, "-c", prog], priority="fifo",
                               rt_priority=OFF_CHAIN_FIFO_PRIORITY),
                      NodeSpec("other", [sys.executable, "-c", prog])],
                     tmp_path, dict(os.environ))
    fifo = _may_use_fifo()
    want = {"chain": f"SCHED_FIFO {FIFO_PRIORITY}" if fifo else "normal",
            "off_chain": f"SCHED_FIFO {OFF_CHAIN_FIFO_PRIORITY}" if fifo else "normal",
            "other": "normal"}

    def policies(node):
        tids = [int(t) for t in os.listdir(f"/proc/{node.pid}/task")]
        assert len(tids) >= 2                         # the main thread and the sleeper
        return {(os.sched_getscheduler(t), os.sched_getparam(t).sched_priority) for t in tids}

    g.start()
    try:
        for node in g:
            wait_for_line(node, "up")
            assert node.applied_priority() == "normal"
        for node in g:
            node.raise_priority()
        assert {n.name: n.applied_priority() for n in g} == want
        assert policies(g["chain"]) == ({(os.SCHED_FIFO, FIFO_PRIORITY)} if fifo
                                        else {(os.SCHED_OTHER, 0)})
        assert policies(g["off_chain"]) == ({(os.SCHED_FIFO, OFF_CHAIN_FIFO_PRIORITY)} if fifo
                                            else {(os.SCHED_OTHER, 0)})
        assert policies(g["other"]) == {(os.SCHED_OTHER, 0)}
        for name in ("chain", "off_chain"):           # a restart while the run goes on
            g[name].signal(signal.SIGKILL)
            assert g[name].wait(10)
            g[name].start(append=True)
            wait_for_line(g[name], "up")
            assert g[name].applied_priority() == want[name]
    finally:
        g.shutdown(sigint_s=0.5, sigterm_s=0.5)
    assert g["chain"].applied_priority() == ""      # not running: nothing to report


def test_plant_cpu_choices():
    """``ros.plant_cpu``: 'last' is the highest CPU the launcher may use (none with one CPU),
    'none' is none, a number is that CPU if the launcher may use it, else a launch error."""
    assert plant_cpus("last", {0, 1}) == (1,) and plant_cpus("last", {2, 5, 3}) == (5,)
    assert plant_cpus("last", {0}) == () and plant_cpus("none", {0, 1}) == ()
    assert plant_cpus(0, {0, 1}) == (0,)
    with pytest.raises(LaunchError, match="CPU 4 is not one this process may run on"):
        plant_cpus(4, {0, 1})


def test_pinned_process_keeps_every_thread_on_its_cpus(tmp_path):
    """pin_cpus moves every thread of a process with ``cpus`` onto them when the run starts
    (its start-up keeps every CPU), a restart during the run comes back on them, and a
    process without ``cpus`` keeps the launcher's."""
    mine = os.sched_getaffinity(0)
    if len(mine) < 2:
        pytest.skip("one CPU: nothing to pin to")
    cpu = max(mine)
    prog = ("import threading, time\n"
            "threading.Thread(target=time.sleep, args=(3600,), daemon=True).start()\n"
            "print('up', flush=True)\n"
            "while True: time.sleep(0.01)\n")
    g = ProcessGroup([NodeSpec("plant", [sys.executable, "-c", prog], cpus=(cpu,)),
                      NodeSpec("other", [sys.executable, "-c", prog])], tmp_path, dict(os.environ))

    def affinities(node):
        return {frozenset(os.sched_getaffinity(int(t))) for t in os.listdir(f"/proc/{node.pid}/task")}

    g.start()
    try:
        for node in g:
            wait_for_line(node, "up")
        assert affinities(g["plant"]) == {frozenset(mine)}         # not yet: the start-up
        for node in g:
            node.pin_cpus()
        assert affinities(g["plant"]) == {frozenset({cpu})}
        assert affinities(g["other"]) == {frozenset(mine)}
        assert g["plant"].applied_cpus() == str(cpu)
        assert g["other"].applied_cpus() == ",".join(map(str, sorted(mine)))
        g["plant"].signal(signal.SIGKILL)
        assert g["plant"].wait(10)
        g["plant"].start(append=True)
        wait_for_line(g["plant"], "up")
        assert affinities(g["plant"]) == {frozenset({cpu})}
    finally:
        g.shutdown(sigint_s=0.5, sigterm_s=0.5)
    assert g["plant"].applied_cpus() == ""


def test_cpu_latency_limit_holds_until_released():
    """The PM QoS limit applies while it is held (the kernel reports the lowest limit of all
    holders, so 0 reads back as 0) and is gone when released."""
    req = CpuLatencyRequest(0)
    before = req.effective_us()
    why = req.hold()
    if why:
        assert req.effective_us() == before and not req.held
        pytest.skip(f"the CPU latency limit cannot be held here: {why}")
    try:
        assert req.held and req.effective_us() == 0
        assert req.hold() == ""                       # holding twice is holding once
    finally:
        req.release()
    assert not req.held
    if before != 0:                                   # nobody else holds 0 at the same time
        assert req.effective_us() != 0
    req.release()                                     # releasing twice is harmless
    with pytest.raises(ValueError):
        CpuLatencyRequest(-1)
    missing = CpuLatencyRequest(0, device="/nonexistent/cpu_dma_latency")
    assert "cannot open" in missing.hold() and missing.effective_us() is None


def test_dead_node_is_described_with_its_log(tmp_path):
    g = ProcessGroup([NodeSpec("crashy", [sys.executable, "-c", CRASH])], tmp_path, dict(os.environ))
    g.start()
    assert g["crashy"].wait(10)
    assert [n.name for n in g.dead()] == ["crashy"]
    text = g["crashy"].describe_exit()
    assert "node crashy" in text and "exited with status 3" in text
    assert "something broke" in text and "line 1" in text
    assert describe_returncode(-signal.SIGKILL) == "killed by SIGKILL"


def test_shm_janitor_removes_only_new_orphans(tmp_path):
    old = tmp_path / "fastrtps_old"
    old.write_bytes(b"x")
    (tmp_path / "fastrtps_old_el").write_bytes(b"")
    j = ShmJanitor(tmp_path, domain_id=66)
    j.snapshot()
    for name in ("fastrtps_dead", "fastrtps_dead_el", "fastrtps_live", "fastrtps_live_el",
                 "fastrtps_port23913", "sem.fastrtps_port23913_mutex", "fastrtps_port7411",
                 "sem.fastrtps_dead_mutex"):
        (tmp_path / name).write_bytes(b"")
    held = os.open(tmp_path / "fastrtps_live_el", os.O_RDWR)
    pid = os.fork()
    if pid == 0:           # a "live participant" in another process holds its lock
        fcntl.flock(held, fcntl.LOCK_EX)
        time.sleep(5)
        os._exit(0)
    try:
        time.sleep(0.2)
        removed = set(j.clean())
    finally:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        os.close(held)
    # domain 66 ports are 7400 + 250*66 = 23900 .. 24149
    assert removed == {"fastrtps_dead", "fastrtps_dead_el", "sem.fastrtps_dead_mutex",
                       "fastrtps_port23913", "sem.fastrtps_port23913_mutex"}
    assert (tmp_path / "fastrtps_old").exists() and (tmp_path / "fastrtps_live").exists()
    assert (tmp_path / "fastrtps_port7411").exists()      # another domain's port: left alone


def test_start_failure_is_a_launch_error(tmp_path):
    from evshield.launcher import LaunchError
    g = ProcessGroup([NodeSpec("ghost", ["/nonexistent/binary"])], tmp_path, dict(os.environ))
    with pytest.raises(LaunchError, match="cannot start ghost"):
        g.start()


def test_params_file_has_no_yaml_aliases(tmp_path):
    """rcl cannot parse anchors/aliases, which PyYAML writes for a shared list."""
    from evshield.session import write_params_file
    cap = [1.0, 2.0]
    path = write_params_file(tmp_path / "p.yaml", {"ev_capacity_mw": cap, "ev_capacity_mvar": cap})
    text = path.read_text()
    assert "&id" not in text and "*id" not in text
    assert text.count("- 2.0") == 2


def test_a_second_writer_of_a_single_writer_topic_voids_the_run():
    """check_exclusive: the PMU topic with more publishers than the run's own plant (another
    run in the same ROS domain) fails the run, naming them; the names are asked for only then."""
    from types import SimpleNamespace

    from evshield.rungraph import GraphTimeout, RunGraph
    from evshield_base import contract

    asked = []

    def info(topic):
        asked.append(topic)
        return [SimpleNamespace(node_name=n) for n in writers[topic]]

    writers = {contract.PMU.name: ["grid_sim"], contract.EV_COMMAND.name: ["defender"]}
    graph = RunGraph.__new__(RunGraph)
    graph.node = SimpleNamespace(count_publishers=lambda t: len(writers[t]),
                                 get_publishers_info_by_topic=info,
                                 get_subscriptions_info_by_topic=lambda t: [])
    expected = {contract.PMU.name: (1, 1), contract.EV_COMMAND.name: (1, 1)}
    graph.check_exclusive(expected)
    assert asked == []
    writers[contract.PMU.name].append("grid_sim")           # another run's plant
    with pytest.raises(GraphTimeout, match="shared with another run.*2 publishers"):
        graph.check_exclusive(expected)
    assert asked == [contract.PMU.name]
