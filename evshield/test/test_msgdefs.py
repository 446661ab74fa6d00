"""Message definitions from the installed .msg files, checked against rosbags' own generator."""

import pytest
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.msg import get_types_from_msg

from evshield_base import contract
from evshield.msgdefs import (MessageDefinitionError, dependencies, field_types,
                              message_definition, normalize_type)

TYPES = sorted({t.msg_type for t in contract.TOPICS} | {"rcl_interfaces/msg/Log",
                                                        "std_msgs/msg/Float64MultiArray"})


@pytest.mark.parametrize("msgtype", TYPES, ids=TYPES)
def test_definition_parses_to_the_same_types_as_rosbags(msgtype):
    ours = get_types_from_msg(message_definition(msgtype), msgtype)
    store = get_typestore(Stores.ROS2_JAZZY)
    ref_text, _ = store.generate_msgdef(msgtype, ros_version=2)
    ref = get_types_from_msg(ref_text, msgtype)
    assert set(ours) == set(ref)
    for name in ref:
        assert [f[0] for f in ours[name][1]] == [f[0] for f in ref[name][1]], name


@pytest.mark.parametrize("msgtype", TYPES, ids=TYPES)
def test_mcap_ros2_accepts_the_definition(msgtype):
    from mcap_ros2._dynamic import serialize_dynamic
    encoders = serialize_dynamic(msgtype, message_definition(msgtype))
    assert msgtype in encoders


def test_dependencies_of_joint_state():
    assert dependencies("sensor_msgs/msg/JointState") == [("std_msgs", "Header"),
                                                          ("builtin_interfaces", "Time")]


def test_separator_layout():
    text = message_definition("rosgraph_msgs/msg/Clock")
    assert "\n" + "=" * 80 + "\nMSG: builtin_interfaces/Time\n" in text


@pytest.mark.parametrize("line,expected", [
    ("int32 x", []), ("pkg/Thing[] things  # c", ["pkg/Thing"]), ("string<=5 s", []),
    ("Other[<=3] o", ["Other"]), ("int32 CONST=3", []), ("# Header header", []),
    ("uint8[16] uuid", [])], ids=["prim", "array", "bounded-str", "bounded-arr", "const",
                                  "comment", "fixed-arr"])
def test_field_types(line, expected):
    assert field_types(line) == expected


def test_unknown_type():
    with pytest.raises(MessageDefinitionError, match="no .msg file"):
        message_definition("no_such_pkg/msg/Nothing")
    with pytest.raises(MessageDefinitionError, match="no package"):
        normalize_type("Thing")
