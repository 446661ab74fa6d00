"""``evshield bag info|recover PATH``: inspect a run's bag, or make a killed run's bag readable.

``recover`` reads the MCAP file sequentially, keeps every complete chunk,
rewrites the file with its summary (the damaged original is kept as
``*.mcap.damaged`` unless ``--no-backup``) and regenerates
``metadata.yaml`` with the true per-topic counts.  On a healthy bag it only
rewrites ``metadata.yaml``.
"""

from __future__ import annotations

import sys
from pathlib import Path


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("bag", help="inspect or recover a recorded bag",
                              description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="bag_command", required=True)
    r = sub.add_parser("recover", help="make a killed run's bag readable again")
    r.add_argument("path", help="bag folder (or a run folder holding bag/)")
    r.add_argument("--no-backup", action="store_true", help="do not keep the damaged file")
    i = sub.add_parser("info", help="topics, counts and time range of a bag")
    i.add_argument("path", help="bag folder (or a run folder holding bag/)")
    p.set_defaults(func=main)


def bag_path(path: str) -> Path:
    """A bag folder, or the ``bag/`` of a run folder."""
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p} does not exist")
    if p.is_dir() and not list(p.glob("*.mcap")) and (p / "bag").is_dir():
        p = p / "bag"
    if p.is_dir() and not list(p.glob("*.mcap")) and not (p / "metadata.yaml").exists():
        raise ValueError(f"{path} is not a bag (no metadata.yaml or .mcap file in it, "
                         "nor in a bag/ folder)")
    if p.is_file() and p.suffix != ".mcap":
        raise ValueError(f"{path} is not a bag (a bag is a folder, or an .mcap file)")
    return p


def main(args) -> int:
    from .recorder_core import BagError, recover_bag

    path = bag_path(args.path)
    if args.bag_command == "recover":
        try:
            res = recover_bag(path, keep_backup=not args.no_backup,
                              progress=lambda s: print(f"evshield bag recover: {s}",
                                                       file=sys.stderr))
        except BagError as exc:
            raise ValueError(str(exc)) from None
        state = "was complete; metadata.yaml regenerated" if res.was_complete else \
            f"recovered ({res.dropped_bytes} bytes after the last complete record dropped)"
        print(f"{res.bag_dir}: {state}; {res.messages} messages")
        for topic, n in sorted(res.topics.items()):
            print(f"  {topic:<32} {n:>8}")
        if res.backup:
            print(f"damaged original kept as {res.backup}")
        return 0
    return info(path)


def info(path: Path) -> int:
    from rosbags.highlevel import AnyReader

    from .recorder_core import BagError, storage_info
    from rosbags.typesys import Stores, get_typestore

    try:
        with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
            dur = (reader.end_time - reader.start_time) / 1e9 if reader.message_count else 0.0
            print(f"{path}: {reader.message_count} messages over {dur:.3f} s (wall clock)")
            for c in sorted(reader.connections, key=lambda c: c.topic):
                print(f"  {c.topic:<32} {c.msgtype:<40} {c.msgcount:>8}")
    except Exception as exc:  # noqa: BLE001 - rosbags raises several types for a torn bag
        raise ValueError(f"{path}: cannot read the bag ({exc}); if its recorder was killed, "
                         f"run: evshield bag recover {path}") from None
    try:
        st = storage_info(path)
    except BagError as exc:
        raise ValueError(str(exc)) from None
    ratio = st.uncompressed_bytes / st.compressed_bytes if st.compressed_bytes else 1.0
    print(f"storage: mcap, profile {st.profile or '-'}, {st.chunks} chunks, compression "
          f"{'/'.join(c or 'none' for c in st.compression) or 'none'} "
          f"({st.compressed_bytes / 1e6:.2f} MB stored for {st.uncompressed_bytes / 1e6:.2f} MB, "
          f"{ratio:.1f}x); schemas {'/'.join(sorted(set(st.schema_encodings.values())))}, "
          f"messages {'/'.join(sorted(set(st.message_encodings.values())))}")
    return 0
