"""Run a node's ``main()`` by module name: ``python -m evshield.noderun grid_sim_node.node --ros-args ...``.

The launcher starts every node this way so that it needs neither the console
scripts on ``PATH`` nor an installed workspace: the module only has to be
importable (installed, or on ``PYTHONPATH`` during development).

When ``main()`` has returned (the node has shut rclpy down and closed what it wrote), the
process ends at once with its exit status, without the interpreter's teardown of every
module: with ANDES loaded that teardown took 0.4 s, and the launcher waits for each node
to end before it stops the recorder.
"""

import importlib
import os
import sys


def main() -> int:
    if len(sys.argv) < 2:
        print("usage: python -m evshield.noderun MODULE [--ros-args ...]", file=sys.stderr)
        return 2
    module = sys.argv[1]
    sys.argv = [module] + sys.argv[2:]
    rc = importlib.import_module(module).main()
    return int(rc or 0)


def _exit_now(rc: int) -> None:
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(rc)


if __name__ == "__main__":
    _exit_now(main())
