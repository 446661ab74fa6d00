"""The Fast DDS profile every process of a run gets (evshield.launcher.FASTDDS_PROFILE)."""

from __future__ import annotations

import subprocess
import sys

from evshield.launcher import FASTDDS_PROFILE, ros_env


def test_the_fastdds_profile_sets_timing_only_and_fast_dds_takes_it(tmp_path, domain_id):
    import xml.etree.ElementTree as ET

    ns = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    root = ET.parse(FASTDDS_PROFILE).getroot()
    (participant,) = root.findall("f:profiles/f:participant", ns)
    assert participant.get("is_default_profile") == "true"
    # nothing about transports or locators: rmw_fastrtps's LOCALHOST range stays in force
    leaves = {el.tag.split("}")[1] for el in participant.iter() if len(el) == 0}
    assert leaves == {"sec", "nanosec"}
    period = participant.find("f:rtps/f:builtin/f:discovery_config/f:leaseAnnouncement", ns)
    assert 0 < int(period.find("f:sec", ns).text) + int(period.find("f:nanosec", ns).text) / 1e9 < 1
    # the writers' default: a heartbeat period below a second, nothing else (the ROS QoS of each
    # endpoint is rmw_fastrtps's to set)
    (writer,) = root.findall("f:profiles/f:data_writer", ns)
    assert writer.get("is_default_profile") == "true"
    assert {el.tag.split("}")[1] for el in writer.iter() if len(el) == 0} == {"sec", "nanosec"}
    beat = writer.find("f:times/f:heartbeatPeriod", ns)
    assert 0 < int(beat.find("f:sec", ns).text) + int(beat.find("f:nanosec", ns).text) / 1e9 < 1
    # Fast DDS parses it (it logs a bad profile's errors, on stdout) and a participant comes up
    code = ("import rclpy; rclpy.init(); n = rclpy.create_node('profile_check'); "
            "print('up'); n.destroy_node(); rclpy.shutdown()")
    p = subprocess.run([sys.executable, "-c", code], env=ros_env(domain_id), capture_output=True,
                       text=True, timeout=60, cwd=tmp_path)
    assert p.returncode == 0 and p.stdout.strip() == "up", p.stderr
    assert "XMLPARSER" not in p.stdout + p.stderr, p.stdout + p.stderr
