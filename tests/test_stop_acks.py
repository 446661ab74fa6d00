"""A node asked to stop while a subscriber is behind leaves only once that subscriber has
acknowledged everything it published (``evshield_base.rosnode.run`` -> ``wait_for_acks``).

Seen in ``study --jobs 2`` on 2 cores: two graphs at SCHED_FIFO starved both recorders; one
took the run's 501 PMU frames at the end, but of the CMS bridge's EV answers only 0-82. A
sample its queue had no room for comes again only from its writer, at the writer's next
heartbeat, and every later sample of the topic waits behind it; the launcher stopped the
bridge before that, and the row's report showed no EV energy at all.

Here a real recorder process records a 1 kHz counter published by a node built on
``rosnode.run``; the recorder is stopped (SIGSTOP) for 0.8 s, far more than its queue holds,
the publisher gets SIGINT while it is stopped, and the recorder is resumed 0.5 s later.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time

from itest_support import Bag, subprocess_env

from evshield.launcher import ros_env

TOPIC = "/ack_check"

PUBLISHER = f"""
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from evshield_base import rosnode as ru


class Counter(Node):
    def __init__(self):
        super().__init__("ack_counter")
        self.pub = self.create_publisher(String, "{TOPIC}", QoSProfile(
            depth=5000, reliability=ReliabilityPolicy.RELIABLE))
        self.n = 0
        self.create_timer(0.001, self.tick)

    def tick(self):
        if self.pub.get_subscription_count():
            self.pub.publish(String(data=str(self.n)))
            self.n += 1

    def destroy_node(self):
        print(self.n, flush=True)
        super().destroy_node()


raise SystemExit(ru.run(Counter, "ack_counter"))
"""


def wait_for(predicate, timeout_s: float, what: str) -> None:
    t0 = time.monotonic()
    while not predicate():
        assert time.monotonic() - t0 < timeout_s, what
        time.sleep(0.05)


def test_a_stopped_node_waits_until_the_lagging_recorder_has_everything(tmp_path, domain_id):
    env = ros_env(domain_id, subprocess_env())
    bag = tmp_path / "bag"
    rec_log = tmp_path / "recorder.log"
    with open(rec_log, "w") as log:
        rec = subprocess.Popen([sys.executable, "-m", "evshield.recorder", "--ros-args",
                                "-p", f"output:={bag}", "-p", f"topics:=['{TOPIC}']"],
                               env=env, stdout=log, stderr=subprocess.STDOUT, cwd=tmp_path)
    pub = subprocess.Popen([sys.executable, "-c", PUBLISHER], env=env, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        wait_for(lambda: f"recording {TOPIC}" in rec_log.read_text(), 60.0,
                 f"the recorder never subscribed: {rec_log.read_text()}")
        time.sleep(0.5)
        rec.send_signal(signal.SIGSTOP)
        time.sleep(0.8)                                  # ~800 samples: its queue overflows
        pub.send_signal(signal.SIGINT)
        time.sleep(0.5)
        waited = pub.poll() is None                      # still waiting for the recorder
        rec.send_signal(signal.SIGCONT)
        out, err = pub.communicate(timeout=30)
        assert pub.returncode == 0, err
        assert waited, "the publisher left while the recorder was stopped"
        published = int(out.split()[-1])
        rec.send_signal(signal.SIGINT)
        assert rec.wait(timeout=30) == 0, rec_log.read_text()
    finally:
        for p in (pub, rec):
            if p.poll() is None:
                p.send_signal(signal.SIGCONT)
                p.kill()
                p.wait()
    got = [int(m.data) for m in Bag(bag).messages.get(TOPIC, [])]
    assert published > 1000
    assert got == list(range(published)), (len(got), published)
