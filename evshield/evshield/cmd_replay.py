"""``evshield replay BAG``: republish a recorded run on its timeline, or ``--evaluate GAINFILE``.

Republishing sends every recorded topic (except ``/rosout``,
``/parameter_events`` and the run control) at its recorded sim time divided
by ``--rate``, ``/clock`` included, in the ROS domain given (localhost
discovery only), so nodes can run against the recording.

``--evaluate GAINFILE`` needs no ROS: it re-runs the observer and defender
cores with another controller on the recorded PMU frames and prints how its
commands differ from the recorded ones.
"""

from __future__ import annotations

import json
import sys

from .cmd_bag import bag_path


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("replay", help="republish a bag, or evaluate another controller on it",
                              description=__doc__.splitlines()[0])
    p.add_argument("bag", help="bag folder (or a run folder holding bag/)")
    p.add_argument("--rate", type=float, default=1.0, help="timeline speed factor (default 1)")
    p.add_argument("--domain-id", type=int, default=None,
                   help="ROS_DOMAIN_ID to publish in (default: $ROS_DOMAIN_ID, else 0)")
    p.add_argument("--topics", nargs="+", help="only these topics")
    p.add_argument("--exclude", nargs="+", default=None, help="topics not to republish")
    p.add_argument("--wait-subscribers", type=int, default=0, metavar="N",
                   help="before starting, wait until the PMU topic has N matched subscribers")
    p.add_argument("--wait-timeout", type=float, default=30.0, help="for --wait-subscribers, s")
    p.add_argument("--evaluate", metavar="GAINFILE", help="compare this controller's commands")
    p.add_argument("--observer-input", choices=("recorded", "new"), default="recorded",
                   help="--evaluate: u fed to the observer (default: the recorded commands)")
    p.add_argument("--json", metavar="FILE", help="--evaluate: also write the figures as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    from .live import add_live_arguments
    add_live_arguments(p)
    p.set_defaults(func=main)


def main(args) -> int:
    import os

    from evshield_base import contract
    from .replay import DEFAULT_EXCLUDE, Republisher, evaluate, timeline

    bag = bag_path(args.bag)
    if args.evaluate and args.live:
        raise ValueError("--live serves a republished replay; it does not go with --evaluate")
    if args.evaluate:
        from .scenario import gain_file_exists
        from pathlib import Path
        if not gain_file_exists(Path(args.evaluate)):
            raise FileNotFoundError(f"gain file {args.evaluate} does not exist")
        try:
            ev = evaluate(bag, args.evaluate, observer_input=args.observer_input)
        except ImportError as exc:
            raise RuntimeError(f"--evaluate needs observer_node and defender_node: {exc}") from None
        print(f"{bag}: controller {ev.controller or args.evaluate} vs the recorded commands "
              f"(observer fed the {args.observer_input} commands; open loop)")
        print(ev.format())
        if args.json:
            with open(args.json, "w", encoding="utf-8") as fh:
                json.dump(ev.to_dict(), fh, indent=2)
        return 0

    if not args.rate > 0:
        raise ValueError(f"--rate must be > 0, got {args.rate}")
    domain = args.domain_id if args.domain_id is not None else int(os.environ.get("ROS_DOMAIN_ID", "0"))
    if not 0 <= domain <= 232:
        raise ValueError(f"--domain-id must be in 0..232, got {domain}")
    exclude = tuple(args.exclude) if args.exclude is not None else DEFAULT_EXCLUDE
    entries = timeline(bag, args.topics, exclude)
    if not entries:
        raise ValueError(f"{bag}: nothing to replay with these topics")
    live = None
    if args.live:
        import tempfile
        from pathlib import Path

        from .live import check_live_arguments, start_live_process
        check_live_arguments(args)
        log_dir = Path(tempfile.mkdtemp(prefix="evshield-live-"))
        live = start_live_process(args.port, domain, log_dir)
        print(f"evshield replay: live view on ws://127.0.0.1:{args.port} (log "
              f"{log_dir / 'live.log'})", file=sys.stderr)
    try:
        rep = Republisher(domain, entries)
    except BaseException:
        if live is not None:
            live.shutdown()
        raise
    try:
        if args.wait_subscribers:
            rep.wait_subscribers(contract.PMU.name, args.wait_subscribers, args.wait_timeout)
        tty = sys.stderr.isatty()

        def progress(t, end):
            if not args.quiet:
                sys.stderr.write(("\r" if tty else "") + f"[replay] sim {t:7.2f} / {end:.2f} s"
                                 + ("" if tty else "\n"))
                sys.stderr.flush()
        progress_fn = progress if tty else (lambda t, e: None)
        n = rep.run(args.rate, progress_fn)
        if tty and not args.quiet:
            sys.stderr.write("\n")
        print(f"replayed {n} messages of {len({e.topic for e in entries})} topics from {bag} "
              f"in ROS domain {domain} at rate {args.rate:g}")
    finally:
        rep.close()
        if live is not None:
            live.shutdown()
    return 0
