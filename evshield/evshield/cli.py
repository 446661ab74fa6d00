"""The ``evshield`` command: one sub-command per module ``evshield.cmd_<name>``.

Each ``cmd_<name>`` module defines ``add_parser(subparsers)`` (which sets
``func`` on its parser) and a ``main(args) -> int``.  Errors derived from
``offline_synthesis.errors.EVShieldError`` (or ``ValueError``/``OSError`` from
bad input) are printed as one line, never as a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS = ("model", "synthesize", "run", "replay", "bag", "study")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="evshield", description="EV-Shield: EV-based robust mitigation of load-altering attacks "
        "on the New England 39-bus grid (offline synthesis, ROS 2 control room, studies)")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"evshield.cmd_{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"evshield.cmd_{name}":
                raise
            continue
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("evshield: interrupted", file=sys.stderr)
        return 130
    except (ValueError, OSError, RuntimeError) as exc:
        print(f"evshield {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
