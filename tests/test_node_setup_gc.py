"""A node's set-up is out of the garbage collector's reach before it spins: a full collection
during the run scans only what the run makes (one took 40-90 ms in the ANDES plant about 1 s
into a realtime run before this)."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

from itest_support import subprocess_env

NODE = textwrap.dedent("""
    import gc, json, sys
    from rclpy.node import Node
    from evshield_base import rosnode as ru

    seen = {}

    class SetUp(Node):
        def __init__(self):
            super().__init__("setup_gc_probe")
            self.case = [{"bus": k, "v": [0.0] * 8} for k in range(20000)]   # the set-up's objects
            seen["frozen_in_setup"] = gc.get_freeze_count()

    def keep_going(node):
        seen["frozen_spinning"] = gc.get_freeze_count()
        seen["case_tracked"] = gc.is_tracked(node.case[0])
        seen["case_in_a_generation"] = any(node.case[0] is o for o in gc.get_objects())
        return False

    rc = ru.run(SetUp, "setup_gc_probe", keep_going=keep_going)
    print(json.dumps(seen))
    sys.exit(rc)
""")


def test_a_node_spins_with_its_set_up_frozen(domain_id):
    proc = subprocess.run([sys.executable, "-c", NODE], env=subprocess_env(domain_id),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    seen = json.loads(proc.stdout.strip().splitlines()[-1])
    assert seen["frozen_spinning"] >= seen["frozen_in_setup"] + 20000, seen
    assert seen["case_tracked"] and not seen["case_in_a_generation"], seen
