"""The crash-safe bag writer and recovery, against rosbags' AnyReader and mcap + mcap_ros2."""

import shutil
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from evshield_base import contract
from evshield.recorder_core import (BagError, BagWriter, iter_raw, qos_profile_dict,
                                    recover_bag)

TS = get_typestore(Stores.ROS2_JAZZY)
JS = "sensor_msgs/msg/JointState"
CLOCK = "rosgraph_msgs/msg/Clock"


def pmu_cdr(seq: int) -> bytes:
    T = TS.types
    msg = T[JS](header=T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=seq // 100, nanosec=(seq % 100) * 10_000_000),
        frame_id=str(seq)), name=["G1", "G2"], position=np.array([60.0, 60.0 + seq * 1e-4]),
        velocity=np.array([0.0, seq * 1e-4]), effort=np.zeros(2))
    return bytes(TS.serialize_cdr(msg, JS))


def clock_cdr(seq: int) -> bytes:
    T = TS.types
    return bytes(TS.serialize_cdr(T[CLOCK](clock=T["builtin_interfaces/msg/Time"](
        sec=seq // 100, nanosec=(seq % 100) * 10_000_000)), CLOCK))


class FakeClock:
    def __init__(self):
        self.ns = 0

    def __call__(self):
        return self.ns


def write_frames(w: BagWriter, clock: FakeClock, n: int, step_ns: int = 10_000_000):
    w.add_topic("/clock", CLOCK)
    w.add_topic(contract.PMU.name, JS, [qos_profile_dict(depth=10)])
    for seq in range(n):
        clock.ns = seq * step_ns
        w.write("/clock", clock_cdr(seq), 1_000_000_000 + seq * step_ns)
        w.write(contract.PMU.name, pmu_cdr(seq), 1_000_000_000 + seq * step_ns)


def anyreader_count(bag: Path) -> dict:
    with AnyReader([bag], default_typestore=TS) as r:
        out = {c.topic: 0 for c in r.connections}
        for c, _, raw in r.messages():
            r.deserialize(raw, c.msgtype)
            out[c.topic] += 1
        return out


def test_closed_bag_reads_with_both_readers(tmp_path):
    clock = FakeClock()
    with BagWriter(tmp_path / "bag", clock=clock) as w:
        write_frames(w, clock, 250)
    assert anyreader_count(tmp_path / "bag") == {"/clock": 250, contract.PMU.name: 250}
    mcap = tmp_path / "bag" / "bag_0.mcap"
    with open(mcap, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        decoded = [(ch.topic, m) for _, ch, _, m in reader.iter_decoded_messages()]
        assert reader.get_summary().statistics.message_count == 500
    frames = [m for t, m in decoded if t == contract.PMU.name]
    assert [int(m.header.frame_id) for m in frames] == list(range(250))
    assert frames[-1].velocity[1] == pytest.approx(249e-4)
    # the topic contract's unpack works on rosbags' messages too
    with AnyReader([tmp_path / "bag"], default_typestore=TS) as r:
        conn = [c for c in r.connections if c.topic == contract.PMU.name]
        _, _, raw = list(r.messages(connections=conn))[7]
        fr = contract.unpack_pmu(r.deserialize(raw, JS))
        assert fr.seq == 7 and fr.stamp_ns == 70_000_000


def test_metadata_is_written_at_open_and_lists_topics_after_a_flush(tmp_path):
    clock = FakeClock()
    w = BagWriter(tmp_path / "bag", clock=clock, flush_period_ns=100_000_000)
    assert (tmp_path / "bag" / "metadata.yaml").exists()
    write_frames(w, clock, 50)
    text = (tmp_path / "bag" / "metadata.yaml").read_text()
    assert contract.PMU.name in text and "storage_identifier: mcap" in text
    w.close()


def test_kill_loses_at_most_one_flush_period_and_recover_restores(tmp_path):
    clock = FakeClock()
    w = BagWriter(tmp_path / "bag", clock=clock, flush_period_ns=500_000_000)
    write_frames(w, clock, 1000)  # 10 s at 100 frames/s; flush every 0.5 s
    # a SIGKILL keeps exactly what reached the file: copy it without closing the writer
    killed = tmp_path / "killed"
    shutil.copytree(tmp_path / "bag", killed)
    w.close()
    with pytest.raises(Exception):
        anyreader_count(killed)
    # readable without recovery through the sequential fallback
    seqs = [int(TS.deserialize_cdr(d, JS).header.frame_id)
            for t, _, _, d in iter_raw(killed) if t == contract.PMU.name]
    assert seqs == list(range(len(seqs))) and len(seqs) >= 1000 - 51
    res = recover_bag(killed)
    assert not res.was_complete and res.backup is not None and res.backup.exists()
    counts = anyreader_count(killed)
    assert counts[contract.PMU.name] == len(seqs)
    assert 1000 - counts[contract.PMU.name] <= 51     # at most 0.5 s of frames (+1) lost
    again = recover_bag(killed)                        # idempotent on a healthy bag
    assert again.was_complete and again.messages == res.messages


@pytest.mark.parametrize("cut", [1, 100, 1000, 5000], ids=lambda c: f"minus{c}B")
def test_torn_file_recovers_up_to_the_damage(tmp_path, cut):
    clock = FakeClock()
    w = BagWriter(tmp_path / "bag", clock=clock, flush_period_ns=200_000_000, chunk_size=4096)
    write_frames(w, clock, 500)
    w.flush()
    torn = tmp_path / "torn"
    shutil.copytree(tmp_path / "bag", torn)
    w.close()
    path = torn / "torn_0.mcap" if (torn / "torn_0.mcap").exists() else torn / "bag_0.mcap"
    data = path.read_bytes()
    path.write_bytes(data[:-cut])
    res = recover_bag(torn, keep_backup=False)
    counts = anyreader_count(torn)
    assert counts.get(contract.PMU.name, 0) == res.topics[contract.PMU.name] > 300
    assert res.backup is None and not list(torn.glob("*.damaged"))


def test_recover_errors(tmp_path):
    with pytest.raises(BagError, match="not a bag folder"):
        recover_bag(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="no .mcap file"):
        recover_bag(tmp_path / "empty")
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "x.mcap").write_bytes(b"not an mcap at all")
    with pytest.raises(BagError, match="header is damaged"):
        recover_bag(tmp_path / "junk")


def test_writer_refuses_an_existing_bag_and_unknown_topics(tmp_path):
    BagWriter(tmp_path / "bag").close()
    with pytest.raises(BagError, match="already holds a bag"):
        BagWriter(tmp_path / "bag")
    w = BagWriter(tmp_path / "b2")
    with pytest.raises(BagError, match="was not added"):
        w.write("/nope", b"", 0)
    with pytest.raises(BagError, match="unknown compression"):
        BagWriter(tmp_path / "b3", compression="bz2")
    w.close()
