"""SIGKILL the recorder mid-run: after ``evshield bag recover`` every message up to ~1 s
before the kill is readable with rosbags' AnyReader and with mcap + mcap_ros2.  SIGINT /
SIGTERM close the bag; a recorder stopped after the plant is gone keeps every frame and ends
its drain as soon as no other publisher is left."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml
from itest_support import subprocess_env
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from evshield_base import contract
from evshield.launcher import NodeSpec, ProcessGroup, ShmJanitor, ros_env


def pmu_count(bag) -> int:
    """PMU messages the recorder has flushed so far (its metadata.yaml is rewritten per flush)."""
    try:
        meta = yaml.safe_load((bag / "metadata.yaml").read_text())
    except (OSError, yaml.YAMLError):
        return 0
    for t in (meta or {}).get("rosbag2_bagfile_information", {}).get("topics_with_message_count", []):
        if t["topic_metadata"]["name"] == contract.PMU.name:
            return int(t["message_count"])
    return 0


def plant_and_recorder(bag, linear_model, end_time_s=120.0):
    """The recorder and the plant alone, paced to the wall clock (100 frames/s)."""
    py = sys.executable
    return [
        NodeSpec("recorder", [py, "-m", "evshield.noderun", "evshield.recorder", "--ros-args",
                              "-p", f"output:={bag}", "-p", "flush_period_s:=0.5"]),
        NodeSpec("grid_sim", [py, "-m", "evshield.noderun", "grid_sim_node.node", "--ros-args",
                              "-p", "plant:=linear", "-p", f"linear_model_path:={linear_model}",
                              "-p", "realtime:=true", "-p", "expect_ev:=false",
                              "-p", "expect_attack:=false", "-p", "wait_for_start:=false",
                              "-p", "min_subscribers:=1", "-p", f"end_time_s:={end_time_s}"]),
    ]


def wait_for_frames(bag, group, n=300):
    t0 = time.monotonic()
    while pmu_count(bag) < n:                 # >= n / 100 s of frames safely on disk
        dead = group.dead()
        assert not dead, "\n".join(d.describe_exit() for d in dead)
        assert time.monotonic() - t0 < 120, "recorder wrote no frames: " + \
            "\n".join(group["recorder"].tail() + group["grid_sim"].tail())
        time.sleep(0.05)                      # polling the recorder's own progress


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_sigint_and_sigterm_close_the_bag(tmp_path, domain_id, linear_model, sig):
    bag = tmp_path / "bag"
    janitor = ShmJanitor(domain_id=domain_id)
    janitor.snapshot()
    group = ProcessGroup(plant_and_recorder(bag, linear_model), tmp_path / "logs",
                         ros_env(domain_id, subprocess_env()))
    group.start()
    try:
        wait_for_frames(bag, group, 100)
        rec = group["recorder"]
        rec.signal(sig)
        assert rec.wait(10.0) and rec.poll() == 0, rec.tail()
    finally:
        group.shutdown()
        janitor.clean()
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:   # no recovery
        counts = {c.topic: c.msgcount for c in r.connections}
    assert counts[contract.PMU.name] >= 100 and counts[contract.CLOCK.name] >= 100
    assert not list(bag.glob("*.damaged"))
    # the plant still publishes: the drain does not end on the 'alone' rule
    assert not any("drain ended: alone" in line for line in rec.tail(5)), rec.tail()


def test_a_recorder_stopped_after_the_plant_keeps_every_frame_and_ends_alone(
        tmp_path, domain_id, linear_model):
    bag = tmp_path / "bag"
    janitor = ShmJanitor(domain_id=domain_id)
    janitor.snapshot()
    group = ProcessGroup(plant_and_recorder(bag, linear_model, end_time_s=2.0), tmp_path / "logs",
                         ros_env(domain_id, subprocess_env()))
    group.start()
    try:
        plant, rec = group["grid_sim"], group["recorder"]
        assert plant.wait(60.0) and plant.poll() == 0, plant.tail()
        rec.signal(signal.SIGINT)               # as the launcher does: the recorder last
        assert rec.wait(10.0) and rec.poll() == 0, rec.tail()
    finally:
        group.shutdown()
        janitor.clean()
    sent = [int(m.group(1)) for line in plant.tail(30)
            if (m := re.search(r"(\d+) frames in", line))]
    assert sent, plant.tail(30)
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
    assert counts[contract.PMU.name] == sent[-1]
    assert any("drain ended: alone" in line for line in rec.tail(5)), rec.tail()


def test_sigkill_loses_at_most_the_last_second(tmp_path, domain_id, linear_model):
    bag = tmp_path / "bag"
    py = sys.executable
    specs = plant_and_recorder(bag, linear_model)
    janitor = ShmJanitor(domain_id=domain_id)
    janitor.snapshot()
    group = ProcessGroup(specs, tmp_path / "logs", ros_env(domain_id, subprocess_env()))
    group.start()
    try:
        wait_for_frames(bag, group, 300)
        rec = group["recorder"]
        kill_ns = time.time_ns()
        rec.signal(signal.SIGKILL)
        assert rec.wait(5.0)
        assert rec.poll() == -signal.SIGKILL
    finally:
        group.shutdown()
        janitor.clean()

    ts = get_typestore(Stores.ROS2_JAZZY)
    with pytest.raises(Exception):            # rosbags refuses the torn bag ...
        with AnyReader([bag], default_typestore=ts) as r:
            list(r.messages())
    proc = subprocess.run([py, "-m", "evshield.cli", "bag", "recover", str(bag)],
                          env=subprocess_env(), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "recovered" in proc.stdout

    with AnyReader([bag], default_typestore=ts) as r:      # ... and reads the recovered one
        conns = [c for c in r.connections if c.topic == contract.PMU.name]
        assert conns and r.message_count > 0
        logs, seqs = [], []
        for c, t, data in r.messages(connections=conns):
            logs.append(t)
            seqs.append(contract.unpack_pmu(r.deserialize(data, c.msgtype)).seq)
        meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        assert meta["message_count"] == r.message_count
    seqs = np.array(seqs)
    assert np.all(np.diff(seqs) == 1), "frames missing in the middle of the recovered bag"
    lost_s = (kill_ns - max(logs)) / 1e9
    assert lost_s <= 1.0, f"the last {lost_s:.2f} s before the kill were lost"

    with open(bag / f"{bag.name}_0.mcap", "rb") as fh:    # the mcap reader + mcap_ros2 agree
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        decoded = [m for _, ch, _, m in reader.iter_decoded_messages(topics=[contract.PMU.name])]
    assert [int(m.header.frame_id) for m in decoded] == list(seqs)
    assert len(decoded[-1].position) == 10
