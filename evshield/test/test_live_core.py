"""The live view's pure part: channels, decimation, JSON from contract messages, routing, ports.

Raw messages are real CDR bytes (rosbags' serializer, no rclpy); the router
runs against fake channels that record what they are given.
"""

import json
import math
import socket
from pathlib import Path

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from evshield import live_core as lc
from evshield_base import contract as ct

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
JS = "sensor_msgs/msg/JointState"
DS = "diagnostic_msgs/msg/DiagnosticStatus"
GENS = ("G30", "G31", "G32")
EV_NAMES = ct.ev_channel_names()
ATT_NAMES = ct.attack_channel_names()
MS = 1_000_000          # ns


def _stamp(t_ns):
    return T["builtin_interfaces/msg/Time"](sec=t_ns // ct.NS_PER_S, nanosec=t_ns % ct.NS_PER_S)


def joint_state_cdr(t_ns, frame_id, names, position, velocity=(), effort=()) -> bytes:
    msg = T[JS](header=T["std_msgs/msg/Header"](stamp=_stamp(t_ns), frame_id=frame_id),
                name=list(names), position=np.array(position, dtype=float),
                velocity=np.array(velocity, dtype=float), effort=np.array(effort, dtype=float))
    return bytes(TS.serialize_cdr(msg, JS))


def pmu_cdr(seq, dev_hz, names=GENS) -> bytes:
    f = 60.0 + np.asarray(dev_hz, dtype=float)
    return joint_state_cdr(seq * 10 * MS, str(seq), names, f, f - 60.0, np.zeros(len(names)))


def command_cdr(seq, u, flags) -> bytes:
    u = np.asarray(u, dtype=float)
    return joint_state_cdr(seq * 10 * MS, str(seq), EV_NAMES, u, (),
                           np.broadcast_to(np.asarray(flags, dtype=float), u.shape))


def plant_input_cdr(seq, names, values, delay_ns=0) -> bytes:
    frame_ns = seq * 10 * MS
    return joint_state_cdr(frame_ns + delay_ns, f"{seq}:{frame_ns}", names, values,
                           np.zeros(len(names)))


def status_cdr(state, level=0, **counters) -> bytes:
    msg = T[DS](level=level, name="grid_sim", message=state, hardware_id="evshield",
                values=[T["diagnostic_msgs/msg/KeyValue"](key=k, value=str(v))
                        for k, v in counters.items()])
    return bytes(TS.serialize_cdr(msg, DS))


def decode(topic, data):
    return TS.deserialize_cdr(data, next(t.msg_type for t in lc.RAW_TOPICS if t.name == topic))


# --------------------------------------------------------------------------- decimation

def test_decimator_passes_at_most_the_rate_per_key():
    d = lc.Decimator(30.0)
    now = [k * MS for k in range(0, 1000, 2)]            # 500 calls over one wall second
    passed = [t for t in now if d.allow("a", t)]
    assert len(passed) == 30
    assert np.diff(passed).mean() >= 33 * MS and np.diff(passed).min() >= 30 * MS
    assert d.allow("b", 2 * MS)                            # keys are independent
    assert d.passed == 31 and d.dropped == len(now) - 30


def test_decimator_keeps_up_with_a_jittery_poll_at_its_own_rate():
    d = lc.Decimator(30.0)
    rng = np.random.default_rng(1)
    polls = (np.arange(300) * 1e9 / 30 + rng.uniform(-3e6, 3e6, 300)).astype(np.int64)
    polls -= polls.min()
    passed = sum(d.allow("a", int(t)) for t in polls)
    assert passed >= 299                                # nothing lost to jitter
    many = lc.Decimator(30.0)                          # and never above the rate long-run
    assert sum(many.allow("a", k * MS) for k in range(10_000)) <= 30 * 10 + 2


def test_decimator_force_passes_and_restarts_the_interval():
    d = lc.Decimator(10.0)
    assert d.allow("a", 0)
    assert not d.allow("a", 50 * MS)
    assert d.allow("a", 60 * MS, force=True)
    assert not d.due("a", 150 * MS) and d.due("a", 160 * MS)


def test_decimator_rate_zero_passes_everything():
    d = lc.Decimator(0)
    assert all(d.allow("a", 0) for _ in range(5))


@pytest.mark.parametrize("rate", [-1.0, float("nan"), float("inf")], ids=["negative", "nan", "inf"])
def test_decimator_rejects_a_bad_rate(rate):
    with pytest.raises(lc.LiveError, match="max rate"):
        lc.Decimator(rate)


# --------------------------------------------------------------------------- raw stamps

def test_cdr_stamps_of_a_frame_and_of_a_plant_input():
    pmu = pmu_cdr(123, [0.01, -0.02, 0.0])
    assert lc.cdr_stamp_ns(pmu) == 1_230 * MS
    assert lc.cdr_frame_id(pmu) == "123"
    assert lc.frame_stamp_ns(ct.PMU.name, pmu) == 1_230 * MS
    att = plant_input_cdr(7, ATT_NAMES, [200.0] * 4, delay_ns=5 * MS)
    assert lc.cdr_stamp_ns(att) == 75 * MS                 # effect time
    assert lc.frame_stamp_ns(ct.ATTACK.name, att) == 70 * MS   # the frame's
    assert lc.frame_stamp_ns(ct.EV_APPLIED.name, plant_input_cdr(7, EV_NAMES, np.zeros(38))) \
        == 70 * MS


@pytest.mark.parametrize("data,match", [
    (b"\x00\x01\x00\x00\x01", "no stamp"),
    (b"\x00\x00\x00\x00" + bytes(12), "little-endian"),
], ids=["short", "big-endian"])
def test_cdr_stamp_of_bad_bytes_is_one_clear_error(data, match):
    with pytest.raises(lc.LiveError, match=match):
        lc.cdr_stamp_ns(data)


def test_plant_input_with_a_bad_frame_id_is_one_clear_error():
    data = joint_state_cdr(0, "12", ATT_NAMES, np.zeros(4))
    with pytest.raises(lc.LiveError, match="seq:frame_stamp_ns"):
        lc.frame_stamp_ns(ct.ATTACK.name, data)


# --------------------------------------------------------------------------- JSON builders

def test_frequency_json_has_one_field_per_generator():
    frame = ct.unpack_pmu(decode(ct.PMU.name, pmu_cdr(250, [0.012, -0.034, 0.0])))
    out = lc.frequency_json(frame)
    assert out["t_s"] == pytest.approx(2.5) and out["seq"] == 250
    assert [out[g] for g in GENS] == pytest.approx([0.012, -0.034, 0.0], abs=1e-12)
    assert out["max_abs_dev_hz"] == pytest.approx(0.034)
    json.dumps(out, allow_nan=False)


def test_frequency_json_of_a_nan_frame_sends_null():
    frame = ct.PmuFrame(seq=1, stamp_ns=10 * MS, f_hz=np.array([np.nan, 60.01]),
                        stat=np.zeros(2, dtype=np.int64), names=("G1", "G2"))
    out = lc.frequency_json(frame)
    assert out["G1"] is None and out["max_abs_dev_hz"] == pytest.approx(0.01)
    json.dumps(out, allow_nan=False)
    unnamed = lc.frequency_json(ct.PmuFrame(1, 0, np.array([60.0]), np.zeros(1)))
    assert "g0" in unnamed


def test_ev_power_and_command_json_give_totals_and_buses():
    u = np.zeros(38)
    u[0::2] = np.arange(19) + 1.0          # P3 = 1, P4 = 2, ...
    u[1::2] = -0.5                          # every Q
    applied = ct.unpack_plant_input(decode(ct.EV_APPLIED.name,
                                           plant_input_cdr(500, EV_NAMES, u, delay_ns=5 * MS)))
    out = lc.ev_power_json(applied)
    assert out["t_s"] == pytest.approx(5.0) and out["effect_t_s"] == pytest.approx(5.005)
    assert out["total_p_mw"] == pytest.approx(190.0)
    assert out["total_q_mvar"] == pytest.approx(-9.5)
    assert out["p_mw"]["bus3"] == 1.0 and out["p_mw"]["bus39"] == 19.0
    assert set(out["q_mvar"]) == {f"bus{b}" for b in ct.EV_BUSES}
    cmd = ct.unpack_ev_command(decode(ct.EV_COMMAND.name, command_cdr(500, u, ct.CMD_ENGAGED)))
    out = lc.ev_command_json(cmd)
    assert out["total_p_mw"] == pytest.approx(190.0) and out["p_mw"]["bus4"] == 2.0


def test_ev_json_needs_channel_names():
    cmd = ct.StampedVector(seq=1, stamp_ns=0, values=np.zeros(38), flags=np.zeros(38))
    with pytest.raises(lc.LiveError, match="names=True"):
        lc.ev_command_json(cmd)


def test_attack_json():
    att = ct.unpack_plant_input(decode(ct.ATTACK.name,
                                       plant_input_cdr(600, ATT_NAMES, [200.0] * 4)))
    out = lc.attack_json(att)
    assert out == {"t_s": pytest.approx(6.0), "seq": 600, "effect_t_s": pytest.approx(6.0),
                   "total_mw": pytest.approx(800.0),
                   "p_mw": {"bus3": 200.0, "bus4": 200.0, "bus24": 200.0, "bus29": 200.0}}


def test_engagement_json_reads_the_flag_words():
    flags = np.full(38, ct.CMD_ENGAGED)
    flags[[0, 4]] |= ct.CMD_SATURATED
    cmd = ct.unpack_ev_command(decode(ct.EV_COMMAND.name, command_cdr(9, np.zeros(38), flags)))
    out = lc.engagement_json(cmd)
    assert out["engaged"] == 1 and out["hold"] == 0 and out["ramp"] == 0
    assert out["saturated_channels"] == 2
    assert out["flags"] == ct.CMD_ENGAGED | ct.CMD_SATURATED
    assert lc.engagement_state(cmd) == (1, 0, 0)
    idle = ct.unpack_ev_command(decode(ct.EV_COMMAND.name,
                                       command_cdr(9, np.zeros(38), ct.CMD_HOLD | ct.CMD_RAMP)))
    assert lc.engagement_state(idle) == (0, 1, 1)


def test_run_status_json_parses_numbers():
    status = ct.unpack_status(decode(ct.RUN_STATUS.name,
                                     status_cdr("running", 1, t_s="2.75", missed_deadlines="3",
                                                note="slow")))
    _, message, level, counters = status
    out = lc.run_status_json(message, level, counters, t_ns=0)
    assert out == {"t_s": 2.75, "state": "running", "level": 1,
                   "counters": {"t_s": 2.75, "missed_deadlines": 3.0, "note": "slow"}}
    assert lc.run_status_json("waiting", 0, {}, t_ns=500 * MS)["t_s"] == 0.5
    assert lc.status_sim_ns({"t_s": "1.5"}) == 1500 * MS and lc.status_sim_ns({}) is None


@pytest.mark.parametrize("channel", lc.JSON_CHANNELS, ids=lambda c: c.name.rsplit("/", 1)[-1])
def test_every_json_channel_has_a_titled_object_schema(channel):
    names = {ct.PMU.name: GENS, ct.EV_APPLIED.name: EV_NAMES, ct.EV_COMMAND.name: EV_NAMES,
             ct.ATTACK.name: ATT_NAMES, ct.RUN_STATUS.name: ()}[channel.source]
    schema = lc.json_schema(channel, names)
    assert schema["type"] == "object" and schema["title"] == channel.title
    assert "t_s" in schema["properties"]
    assert channel.name.startswith(lc.LIVE_PREFIX + "/")
    spec = lc.json_channel_spec(channel, names)
    assert spec.message_encoding == "json" and json.loads(spec.schema) == schema
    if channel is lc.FREQUENCY:
        assert set(GENS) <= set(schema["properties"])
    if channel is lc.EV_POWER:
        assert set(schema["properties"]["p_mw"]["properties"]) == {f"bus{b}" for b in ct.EV_BUSES}


def test_json_channels_come_from_served_topics():
    served = {t.name for t in lc.RAW_TOPICS}
    assert all(c.source in served for c in lc.JSON_CHANNELS)
    assert lc.json_channels_of(ct.EV_COMMAND.name) == (lc.EV_COMMAND, lc.ENGAGEMENT)
    assert len({c.name for c in lc.JSON_CHANNELS}) == len(lc.JSON_CHANNELS)


# --------------------------------------------------------------------------- router

class FakeChannel:
    def __init__(self, spec, watched):
        self.spec = spec
        self.watched = watched
        self.logged: list[tuple[bytes, int]] = []

    def has_sinks(self):
        return self.watched(self.spec.topic)

    def log(self, msg, *, log_time=None):
        assert isinstance(msg, bytes)
        self.logged.append((msg, log_time))

    def json(self):
        return [json.loads(m) for m, _ in self.logged]


class Harness:
    """A router on fake channels; ``watch`` = topics a client subscribes to."""

    def __init__(self, watch=("*",), rate=30.0):
        self.watch = set(watch)
        self.channels: dict[str, FakeChannel] = {}
        self.decoded = 0
        self.times: list[int] = []

        def open_channel(spec):
            assert spec.topic not in self.channels
            self.channels[spec.topic] = FakeChannel(
                spec, lambda t: "*" in self.watch or t in self.watch)
            return self.channels[spec.topic]

        def counting_decode(topic, data):
            self.decoded += 1
            return decode(topic, data)

        defs = {t.msg_type: f"# schema of {t.msg_type}\n" for t in lc.RAW_TOPICS}
        self.router = lc.LiveRouter(open_channel, counting_decode, defs, rate,
                                    broadcast_time=self.times.append)

    def __getitem__(self, topic):
        return self.channels[topic]


def test_router_opens_every_channel_at_once():
    h = Harness()
    assert set(h.channels) == ({t.name for t in lc.RAW_TOPICS} |
                               {c.name for c in lc.JSON_CHANNELS})
    raw = h[ct.PMU.name].spec
    assert (raw.message_encoding, raw.schema_name, raw.schema_encoding) == (
        "cdr", "sensor_msgs/msg/JointState", "ros2msg")
    freq = json.loads(h[lc.FREQUENCY.name].spec.schema)
    assert {f"G{n}" for n in range(30, 40)} <= set(freq["properties"])
    h.router.handle(ct.PMU.name, pmu_cdr(0, [0.01, 0.0, 0.0]), 0)   # other names: sent anyway
    assert h[lc.FREQUENCY.name].json()[0]["G30"] == pytest.approx(0.01)


def test_router_forwards_raw_bytes_with_the_frame_stamp():
    h = Harness()
    data = plant_input_cdr(42, ATT_NAMES, [200.0] * 4, delay_ns=3 * MS)
    h.router.handle(ct.ATTACK.name, data, 0)
    assert h[ct.ATTACK.name].logged == [(data, 420 * MS)]
    assert h[lc.ATTACK.name].json()[0]["total_mw"] == pytest.approx(800.0)
    assert h[lc.ATTACK.name].logged[0][1] == 420 * MS


def test_router_decimates_json_but_forwards_every_raw_frame():
    h = Harness(rate=30.0)
    n = 400                                             # 4 s of frames in one wall second
    for k in range(n):
        h.router.handle(ct.PMU.name, pmu_cdr(k, [1e-3 * k, 0.0, 0.0]), k * 2_500_000)
    assert len(h[ct.PMU.name].logged) == n
    sent = h[lc.FREQUENCY.name].json()
    assert 29 <= len(sent) <= 31
    assert h.decoded == len(sent)                       # decoded only what is sent
    assert [m["seq"] for m in sent] == sorted(m["seq"] for m in sent)
    stamps = [t for _, t in h[lc.FREQUENCY.name].logged]
    assert stamps == [m["seq"] * 10 * MS for m in sent]   # log time = the frame's sim time
    assert 29 <= len(h.times) <= 31 and h.times[-1] <= (n - 1) * 10 * MS


def test_router_without_a_client_decodes_nothing():
    h = Harness(watch=())
    for k in range(50):
        h.router.handle(ct.PMU.name, pmu_cdr(k, [0.0, 0.0, 0.0]), k * 100 * MS)
        h.router.handle(ct.EV_COMMAND.name, command_cdr(k, np.zeros(38), 0), k * 100 * MS)
    assert h.decoded == 0
    assert all(not c.logged for c in h.channels.values())
    assert h.router.stats.received == 100 and h.router.stats.forwarded == 0


def test_router_sends_an_engagement_change_at_once():
    h = Harness(rate=1.0)
    flags = [0] * 10 + [ct.CMD_ENGAGED] * 5 + [ct.CMD_ENGAGED | ct.CMD_RAMP] * 5
    for k, f in enumerate(flags):
        h.router.handle(ct.EV_COMMAND.name, command_cdr(k, np.zeros(38), f), k * MS)
    sent = h[lc.ENGAGEMENT.name].json()
    assert [(m["seq"], m["engaged"], m["ramp"]) for m in sent] == [(0, 0, 0), (10, 1, 0),
                                                                   (15, 1, 1)]
    assert len(h[lc.EV_COMMAND.name].json()) == 1       # the power channel stays decimated


def test_router_run_status_uses_its_t_s_and_passes_state_changes():
    h = Harness(rate=1.0)
    h.router.handle(ct.PMU.name, pmu_cdr(100, [0.0, 0.0, 0.0]), 0)
    h.router.handle(ct.RUN_STATUS.name, status_cdr("running", t_s="1.0"), 1 * MS)
    h.router.handle(ct.RUN_STATUS.name, status_cdr("running", t_s="1.25"), 2 * MS)
    h.router.handle(ct.RUN_STATUS.name, status_cdr("finished", t_s="1.5"), 3 * MS)
    sent = h[lc.RUN_STATUS.name].json()
    assert [(m["state"], m["t_s"]) for m in sent] == [("running", 1.0), ("finished", 1.5)]
    assert [t for _, t in h[lc.RUN_STATUS.name].logged] == [1000 * MS, 1500 * MS]
    assert [t for _, t in h[ct.RUN_STATUS.name].logged] == [1000 * MS, 1250 * MS, 1500 * MS]
    assert h.router.sim_ns == 1500 * MS                 # the server time follows it too


def test_router_counts_a_bad_message_and_goes_on():
    h = Harness()
    h.router.handle(ct.PMU.name, b"\x00\x01", 0)
    h.router.handle(ct.ATTACK.name, joint_state_cdr(0, "5", ATT_NAMES, np.zeros(4)), 0)
    h.router.handle("/evshield/state_estimate", pmu_cdr(1, [0.0] * 3), 0)
    h.router.handle(ct.PMU.name, pmu_cdr(1, [0.0, 0.0, 0.0]), 0)
    st = h.router.stats
    assert st.errors == 3 and st.received == 4 and st.json_sent == 1
    assert "state_estimate" in st.last_error


def test_router_refuses_a_topic_it_does_not_serve_or_a_missing_schema():
    with pytest.raises(lc.LiveError, match="not served"):
        lc.LiveRouter(lambda s: None, decode, {}, topics=[ct.STATE_ESTIMATE])
    with pytest.raises(lc.LiveError, match="no ros2msg schema"):
        lc.LiveRouter(lambda s: None, decode, {})


def test_router_decodes_the_shared_command_once_for_both_of_its_channels():
    h = Harness(rate=0)
    h.router.handle(ct.EV_COMMAND.name, command_cdr(3, np.ones(38), ct.CMD_ENGAGED), 0)
    assert h.decoded == 1
    assert h[lc.EV_COMMAND.name].json()[0]["total_p_mw"] == pytest.approx(19.0)
    assert h[lc.ENGAGEMENT.name].json()[0]["engaged"] == 1


def test_watchers_give_the_contract_topics_to_subscribe_to():
    w = lc.Watchers()
    assert w.sources() == frozenset()
    w.subscribe(1, lc.FREQUENCY.name)
    w.subscribe(1, lc.ENGAGEMENT.name)
    w.subscribe(2, ct.ATTACK.name)
    w.subscribe(2, "/not/served")
    assert w.sources() == {ct.PMU.name, ct.EV_COMMAND.name, ct.ATTACK.name}
    v = w.version
    w.unsubscribe(1, lc.ENGAGEMENT.name)
    w.unsubscribe(2, ct.ATTACK.name)
    assert w.sources() == {ct.PMU.name} and w.version == v + 2
    w.subscribe(2, lc.FREQUENCY.name)
    w.unsubscribe(1, lc.FREQUENCY.name)                 # client 2 still watches it
    assert w.sources() == {ct.PMU.name}
    assert lc.source_of(ct.RUN_STATUS.name) == ct.RUN_STATUS.name
    assert lc.source_of(lc.EV_POWER.name) == ct.EV_APPLIED.name


# --------------------------------------------------------------------------- ports

@pytest.mark.parametrize("port,match", [(0, "1..65535"), (70000, "1..65535"), ("8765", "integer"),
                                        (True, "integer")], ids=["zero", "big", "str", "bool"])
def test_validate_port_rejects_bad_ports(port, match):
    with pytest.raises(lc.LiveError, match=match):
        lc.validate_port(port)


def test_validate_port_allows_zero_when_asked():
    assert lc.validate_port(0, allow_ephemeral=True) == 0


def test_check_port_free_sees_a_listening_socket():
    s = socket.socket()
    try:
        s.bind((lc.HOST, 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(lc.LiveError, match=f"port {port} on 127.0.0.1 is in use"):
            lc.check_port_free(port)
    finally:
        s.close()
    lc.check_port_free(port)                             # free again


def test_describe_bind_error_is_one_line():
    exc = RuntimeError("FoxgloveError: Failed to bind port: Address already in use (os error 98)")
    assert lc.describe_bind_error(exc, 8765) == \
        "port 8765 on 127.0.0.1 is in use; choose another --port"
    other = lc.describe_bind_error(RuntimeError("FoxgloveError: boom\nmore"), 1)
    assert other == "cannot serve on 127.0.0.1:1: boom"
    assert "\n" not in other and not math.isnan(len(other))


# --------------------------------------------------------------------------- layout

LAYOUT = Path(__file__).resolve().parents[1] / "layouts" / "evshield.foxglove.json"


def _layout_panels(node):
    if isinstance(node, str):
        yield node
    else:
        yield from _layout_panels(node["first"])
        yield from _layout_panels(node["second"])


def test_layout_plots_fields_the_live_channels_have():
    layout = json.loads(LAYOUT.read_text(encoding="utf-8"))
    assert set(_layout_panels(layout["layout"])) == set(layout["configById"])
    channels = {c.name: c for c in lc.JSON_CHANNELS}
    paths = [s["value"] for cfg in layout["configById"].values() for s in cfg.get("paths", [])]
    paths += [cfg["topicPath"] for cfg in layout["configById"].values() if "topicPath" in cfg]
    assert any(p.startswith(lc.FREQUENCY.name + ".G") for p in paths)
    for path in paths:
        topic, _, field = path.partition(".")
        assert topic in channels, f"layout plots {path}: no channel {topic}"
        props = lc.json_schema(channels[topic], lc.DEFAULT_NAMES[channels[topic].source])
        for part in filter(None, field.split(".")):
            assert part in props["properties"], f"layout plots {path}: no field {part}"
            props = props["properties"][part]


# --------------------------------------------------------------------------- the node's options

def test_live_module_constants_equal_the_core_and_importing_it_is_cheap():
    import os
    import subprocess
    import sys

    from evshield import live

    assert (live.HOST, live.DEFAULT_PORT, live.DEFAULT_MAX_RATE_HZ, live.NODE_NAME) == (
        lc.HOST, lc.DEFAULT_PORT, lc.DEFAULT_MAX_RATE_HZ, lc.NODE_NAME)
    out = subprocess.run([sys.executable, "-c", "import sys, evshield.live; print(sorted("
                          "m for m in ('rclpy', 'foxglove', 'evshield_base.contract') "
                          "if m in sys.modules))"], capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, sys.path))})
    assert out.stdout.strip() == "[]"


def test_live_argv_and_node_spec():
    from evshield import live

    spec = live.live_node_spec(9000, python="py")
    assert (spec.name, spec.ros_node) == ("live", "evshield_live")
    assert spec.argv == ["py", "-m", "evshield.noderun", "evshield.live", "--port", "9000",
                         "--max-rate-hz", "30.0", "--priority", "idle"]
    with pytest.raises(lc.LiveError, match="1..65535"):
        live.live_argv(0)


@pytest.mark.parametrize("argv,match", [
    (["--port", "-1"], "0..65535"), (["--max-rate-hz", "500"], "1..200"),
    (["--priority", "rt"], "invalid choice"), (["--bogus"], "unrecognized"),
], ids=["port", "rate", "priority", "unknown"])
def test_live_options_refuse_bad_values_in_one_line(argv, match):
    from evshield import live

    with pytest.raises(lc.LiveError, match=match):
        live.parse_args(argv)
    assert live.parse_args(["--port", "0"]).port == 0


def test_check_live_arguments_only_with_live():
    import argparse

    from evshield import live

    with socket.socket() as s:
        s.bind((lc.HOST, 0))
        s.listen()
        port = s.getsockname()[1]
        live.check_live_arguments(argparse.Namespace(live=False, port=port))
        with pytest.raises(lc.LiveError, match="in use"):
            live.check_live_arguments(argparse.Namespace(live=True, port=port))


def test_subscription_plan_drains_only_topics_whose_raw_channel_is_watched():
    assert lc.subscription_plan([]) == {}
    plan = lc.subscription_plan([lc.FREQUENCY.name, lc.ENGAGEMENT.name, ct.EV_COMMAND.name,
                                 "/elsewhere"])
    assert plan == {ct.PMU.name: lc.LATEST_DEPTH, ct.EV_COMMAND.name: lc.DRAIN_DEPTH}


def test_router_sends_one_json_message_per_polled_burst():
    h = Harness(rate=30.0)
    for poll in range(30):                              # one wall second of polls
        now = poll * 1_000_000_000 // 30
        for k in range(13):                             # 13 frames since the last poll
            h.router.handle(ct.PMU.name, pmu_cdr(13 * poll + k, [0.0] * 3), now)
    sent = h[lc.FREQUENCY.name].json()
    assert len(sent) == 30 and len(h[ct.PMU.name].logged) == 390
    assert [m["seq"] for m in sent] == [13 * p for p in range(30)]
