"""Command line: ``evcs_sim --config stations.json [--report report.json]``.

Runs every station of the configuration in one event loop until SIGINT or
SIGTERM, then closes the connections, writes the report and exits 0.  A bad
configuration is one line ``evcs_sim: error: ...`` on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import asyncio
import signal
import sys
from pathlib import Path

from cms_ocpp_bridge.csms import new_event_loop
from evcs_sim.station import EvcsConfigError, Simulator, load_config

PROG = "evcs_sim"


class _Parser(argparse.ArgumentParser):
    def error(self, message):           # one line, like a configuration error
        self.exit(2, f"{PROG}: error: {message}\n")


def _fail(message: str) -> int:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    return 2


async def _run(sim: Simulator) -> None:
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    await sim.run(stop)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    ap = _Parser(prog=PROG, description="Simulated OCPP 2.1 EV charging stations.")
    ap.add_argument("--config", required=True, help="stations JSON (see README)")
    ap.add_argument("--report", help="report JSON, rewritten every second and at exit")
    args = ap.parse_args(argv)
    try:
        cfg = load_config(args.config)
        if args.report is not None and not Path(args.report).resolve().parent.is_dir():
            raise EvcsConfigError(f"report folder does not exist: {Path(args.report).parent}")
        sim = Simulator(cfg, args.report)
    except EvcsConfigError as exc:
        return _fail(str(exc).replace("\n", " "))
    try:
        asyncio.run(_run(sim), loop_factory=new_event_loop)
    except KeyboardInterrupt:           # a second Ctrl-C while stopping
        sim.write_report()
    return 0


if __name__ == "__main__":
    sys.exit(main())
