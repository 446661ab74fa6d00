"""Run a node's ``main()`` by module name: ``python -m evshield.noderun grid_sim_node.node --ros-args ...``.

The launcher starts every node this way so that it needs neither the console
scripts on ``PATH`` nor an installed workspace: the module only has to be
importable (installed, or on ``PYTHONPATH`` during development).
"""

import importlib
import sys


def main() -> int:
    if len(sys.argv) < 2:
        print("usage: python -m evshield.noderun MODULE [--ros-args ...]", file=sys.stderr)
        return 2
    module = sys.argv[1]
    sys.argv = [module] + sys.argv[2:]
    rc = importlib.import_module(module).main()
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
