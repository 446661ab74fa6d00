"""Crash-safe rosbag2 bag writer and recovery (the recorder's core; no rclpy import).

Bag layout (rosbag2, storage ``mcap``, metadata version 9)::

    <bag>/metadata.yaml        rosbag2_bagfile_information (topics, counts, times)
    <bag>/<bag>_0.mcap         MCAP, profile ``ros2``, ``ros2msg`` schemas, ``cdr`` channels

Crash safety
------------
* Messages go into small MCAP chunks that are closed and written to the file
  at least every ``flush_period_ns`` (default 0.5 s) and whenever a chunk
  exceeds ``chunk_size`` bytes; so a SIGKILL loses at most the chunk in
  progress (the last half second).
* ``metadata.yaml`` is written when the bag is opened and rewritten (atomic
  replace) after every flush, so even a killed bag lists its topics.
* :meth:`BagWriter.close` writes the MCAP summary (statistics, chunk indexes)
  and the final ``metadata.yaml``.  Without it the MCAP has no footer, which
  rosbags' reader refuses; :func:`recover_bag` reads every complete chunk
  sequentially and rewrites the file with a summary, then regenerates
  ``metadata.yaml`` from what it found.

All times are integer nanoseconds.  ``log_time`` is the recorder's receive
time (wall clock, like ``ros2 bag record`` without ``--use-sim-time``).
"""

from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path
from typing import Callable, Iterator

import yaml
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from .msgdefs import message_definition

METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
_SAFE_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
"""libyaml's emitter when PyYAML has it (the same text, 3.4 against 15.9 ms for a run's
``metadata.yaml``, which is rewritten at every flush)."""


class BagError(RuntimeError):
    """A bag cannot be written, read or recovered."""


@dataclasses.dataclass
class TopicRecord:
    """One recorded topic.

    Attributes
    ----------
    name : str            topic name, e.g. ``/pmu/frames``
    msgtype : str         ``pkg/msg/Type``
    qos : list of dict    offered QoS profiles in rosbag2 v9 form
    count : int           messages written so far
    channel_id : int      MCAP channel id
    """

    name: str
    msgtype: str
    qos: list[dict]
    count: int = 0
    channel_id: int = 0


def qos_profile_dict(*, reliability: str = "reliable", durability: str = "volatile",
                     history: str = "keep_last", depth: int = 10,
                     deadline_ns: int = 0, lifespan_ns: int = 0,
                     liveliness: str = "automatic", lease_ns: int = 0) -> dict:
    """A QoS profile in the rosbag2 version-9 ``offered_qos_profiles`` form.

    Durations of 0 mean "infinite / default", written as rosbag2 writes them.
    """
    def dur(ns: int) -> dict:
        if ns <= 0 or ns >= 2**63 - 1:
            return {"sec": 2147483647, "nsec": 4294967295}
        return {"sec": int(ns // 1_000_000_000), "nsec": int(ns % 1_000_000_000)}

    return {
        "history": history, "depth": int(depth), "reliability": reliability,
        "durability": durability, "deadline": dur(deadline_ns), "lifespan": dur(lifespan_ns),
        "liveliness": liveliness, "liveliness_lease_duration": dur(lease_ns),
        "avoid_ros_namespace_conventions": False,
    }


def mcap_name(bag_dir: Path) -> str:
    """File name of the (single) MCAP storage file of ``bag_dir``."""
    return f"{bag_dir.name}_0.mcap"


def metadata_dict(files: list[str], topics: list[TopicRecord], start_ns: int,
                  end_ns: int, custom: dict | None = None) -> dict:
    """``metadata.yaml`` content (rosbag2 version 9)."""
    count = sum(t.count for t in topics)
    if count == 0:
        start_ns, end_ns = 0, 0
    duration = max(0, end_ns - start_ns)
    return {"rosbag2_bagfile_information": {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "relative_file_paths": list(files),
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start_ns},
        "message_count": count,
        "topics_with_message_count": [
            {"topic_metadata": {"name": t.name, "type": t.msgtype,
                                "serialization_format": "cdr",
                                "offered_qos_profiles": t.qos,
                                "type_description_hash": ""},
             "message_count": t.count}
            for t in topics],
        "compression_format": "",
        "compression_mode": "",
        "files": [{"path": f, "starting_time": {"nanoseconds_since_epoch": start_ns},
                   "duration": {"nanoseconds": duration}, "message_count": count}
                  for f in files],
        "custom_data": {str(k): str(v) for k, v in (custom or {}).items()} or None,
        "ros_distro": ROS_DISTRO,
    }}


def write_metadata(bag_dir: Path, meta: dict) -> None:
    """Write ``metadata.yaml`` atomically (temporary file, then replace)."""
    tmp = bag_dir / "metadata.yaml.tmp"
    tmp.write_text(yaml.dump(meta, Dumper=_SAFE_DUMPER, sort_keys=False), encoding="utf-8")
    os.replace(tmp, bag_dir / "metadata.yaml")


def bag_custom_data(bag_dir: str | Path) -> dict:
    """The ``custom_data`` of a bag's ``metadata.yaml`` (``{}`` without one, or without it)."""
    path = Path(bag_dir) / "metadata.yaml"
    try:
        meta = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except (OSError, yaml.YAMLError):
        return {}
    info = meta.get("rosbag2_bagfile_information") if isinstance(meta, dict) else None
    custom = info.get("custom_data") if isinstance(info, dict) else None
    return dict(custom) if isinstance(custom, dict) else {}


class BagWriter:
    """Write raw CDR messages to a rosbag2/MCAP bag that survives being killed.

    Parameters
    ----------
    bag_dir : path
        Bag folder; created, must not already hold a ``metadata.yaml``.
    chunk_size : int
        Bytes after which a chunk is closed even before the flush period.
    flush_period_ns : int
        Longest time (nanoseconds, by ``clock``) a message stays in memory.
    compression : {"zstd", "lz4", "none"}
    clock : callable returning int nanoseconds
        Monotonic clock for the flush period (injectable for tests).
    custom : dict, optional
        ``custom_data`` for ``metadata.yaml`` (e.g. the scenario name).

    Examples
    --------
    >>> w = BagWriter(tmp / "bag")                                      # doctest: +SKIP
    >>> w.add_topic("/clock", "rosgraph_msgs/msg/Clock")                # doctest: +SKIP
    >>> w.write("/clock", cdr_bytes, log_time_ns=time.time_ns())        # doctest: +SKIP
    >>> w.close()                                                       # doctest: +SKIP
    """

    def __init__(self, bag_dir: str | Path, *, chunk_size: int = 256 * 1024,
                 flush_period_ns: int = 500_000_000, compression: str = "zstd",
                 clock: Callable[[], int] = time.monotonic_ns, custom: dict | None = None):
        self.bag_dir = Path(bag_dir)
        if (self.bag_dir / "metadata.yaml").exists():
            raise BagError(f"{self.bag_dir} already holds a bag")
        self.bag_dir.mkdir(parents=True, exist_ok=True)
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}.get(compression)
        if comp is None:
            raise BagError(f"unknown compression {compression!r} (zstd, lz4, none)")
        self.file_name = mcap_name(self.bag_dir)
        self._stream = open(self.bag_dir / self.file_name, "wb")
        self._writer = Writer(self._stream, chunk_size=chunk_size, compression=comp)
        self._writer.start(profile="ros2", library="evshield-recorder")
        self._clock = clock
        self.flush_period_ns = int(flush_period_ns)
        self._last_flush = clock()
        self._pending = 0
        self._schemas: dict[str, int] = {}
        self.topics: dict[str, TopicRecord] = {}
        self.start_ns: int | None = None
        self.end_ns = 0
        self.custom = dict(custom or {})
        self.closed = False
        self._write_metadata()

    # -- topics and messages -------------------------------------------------
    def add_topic(self, name: str, msgtype: str, qos: list[dict] | None = None,
                  msgdef: str | None = None) -> TopicRecord:
        """Register a topic (idempotent); ``msgdef`` defaults to the installed ``.msg`` text."""
        if name in self.topics:
            return self.topics[name]
        if msgtype not in self._schemas:
            text = msgdef if msgdef is not None else message_definition(msgtype)
            self._schemas[msgtype] = self._writer.register_schema(
                msgtype, "ros2msg", text.encode())
        qos = list(qos) if qos else [qos_profile_dict()]
        channel_id = self._writer.register_channel(
            topic=name, message_encoding="cdr", schema_id=self._schemas[msgtype],
            metadata={"offered_qos_profiles": yaml.safe_dump(qos, sort_keys=False)})
        rec = TopicRecord(name, msgtype, qos, 0, channel_id)
        self.topics[name] = rec
        self._write_metadata()
        return rec

    def write(self, topic: str, data: bytes, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        """Append one serialized (CDR) message of a registered topic."""
        rec = self.topics.get(topic)
        if rec is None:
            raise BagError(f"topic {topic} was not added to the bag")
        if self.closed:
            raise BagError("bag is closed")
        log_time_ns = int(log_time_ns)
        self._writer.add_message(channel_id=rec.channel_id, log_time=log_time_ns,
                                 publish_time=int(publish_time_ns or log_time_ns),
                                 sequence=rec.count, data=bytes(data))
        rec.count += 1
        self._pending += 1
        self.start_ns = log_time_ns if self.start_ns is None else min(self.start_ns, log_time_ns)
        self.end_ns = max(self.end_ns, log_time_ns)
        self.maybe_flush()

    # -- durability ----------------------------------------------------------
    def maybe_flush(self) -> bool:
        """Flush if the flush period has elapsed since the last flush."""
        if self._clock() - self._last_flush >= self.flush_period_ns:
            self.flush()
            return True
        return False

    @property
    def message_count(self) -> int:
        """Messages written so far, over every topic."""
        return sum(t.count for t in self.topics.values())

    def flush(self) -> None:
        """Close the current chunk, write it to the file and rewrite ``metadata.yaml``."""
        if self.closed:
            return
        self._last_flush = self._clock()
        if self._pending:
            self._writer.flush()
            self._pending = 0
            self._write_metadata()

    def close(self) -> None:
        """Write the MCAP summary and the final ``metadata.yaml`` (idempotent)."""
        if self.closed:
            return
        self._writer.finish()
        self._stream.close()
        self.closed = True
        self._write_metadata()

    def _write_metadata(self) -> None:
        write_metadata(self.bag_dir, metadata_dict(
            [self.file_name], list(self.topics.values()), self.start_ns or 0, self.end_ns,
            self.custom))

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# -- reading and recovery --------------------------------------------------------------

@dataclasses.dataclass
class RecoverResult:
    """What :func:`recover_bag` found.

    Attributes
    ----------
    bag_dir : Path
    messages : int          messages kept
    topics : dict           topic -> message count
    was_complete : bool     the MCAP already had its summary (nothing rewritten)
    dropped_bytes : int     bytes after the last complete record (lost)
    backup : Path or None   the damaged original, kept beside the bag
    """

    bag_dir: Path
    messages: int
    topics: dict[str, int]
    was_complete: bool
    dropped_bytes: int
    backup: Path | None


def scan_mcap(path: Path) -> tuple[dict[int, Schema], dict[int, Channel], list[Message], bool, int]:
    """Read every complete record of an MCAP file, sequentially, stopping at damage.

    Returns
    -------
    schemas, channels, messages, complete, good_bytes
        ``complete`` is True when the footer was reached; ``good_bytes`` is the
        offset up to which records were whole.
    """
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[Message] = []
    complete = False
    with open(path, "rb") as fh:
        reader = StreamReader(fh, validate_crcs=True)
        good = 0
        try:
            for rec in reader.records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    messages.append(rec)
                good = fh.tell()
            complete = True
        except Exception:  # noqa: BLE001 - McapError, EOF, struct, zstd/lz4 errors on a torn file
            pass           # damage: keep every record read before it
    return schemas, channels, messages, complete, good


def _topics_from(schemas: dict[int, Schema], channels: dict[int, Channel],
                 messages: list[Message]) -> tuple[list[TopicRecord], dict[int, int]]:
    counts: dict[int, int] = {}
    for m in messages:
        counts[m.channel_id] = counts.get(m.channel_id, 0) + 1
    topics = []
    for cid, ch in channels.items():
        schema = schemas.get(ch.schema_id)
        qos_text = ch.metadata.get("offered_qos_profiles", "")
        try:
            qos = yaml.safe_load(qos_text) if qos_text else []
        except yaml.YAMLError:
            qos = []
        topics.append(TopicRecord(ch.topic, schema.name if schema else "", qos or [],
                                  counts.get(cid, 0), cid))
    return topics, counts


def recover_bag(bag_dir: str | Path, *, keep_backup: bool = True,
                progress: Callable[[str], None] | None = None) -> RecoverResult:
    """Make a bag readable again after its recorder was killed.

    Every MCAP file listed in the folder is read sequentially; whole chunks are
    kept, a torn last chunk is dropped.  A file without its summary is
    rewritten (to a temporary file, then renamed over the original, the
    damaged original kept as ``*.mcap.damaged`` unless ``keep_backup`` is
    false), and ``metadata.yaml`` is regenerated with the true counts.
    Running it on a healthy bag only rewrites ``metadata.yaml``.

    Raises
    ------
    BagError
        If the folder holds no MCAP file or the file has no readable header.
    """
    bag_dir = Path(bag_dir)
    if not bag_dir.is_dir():
        raise BagError(f"{bag_dir}: not a bag folder")
    files = sorted(p for p in bag_dir.glob("*.mcap"))
    if not files:
        raise BagError(f"{bag_dir}: no .mcap file in the bag folder")
    all_topics: dict[str, TopicRecord] = {}
    total, dropped, complete_all, backup = 0, 0, True, None
    start_ns, end_ns = None, 0
    custom = {}
    old = bag_dir / "metadata.yaml"
    if old.exists():
        try:
            custom = (yaml.safe_load(old.read_text()) or {}).get(
                "rosbag2_bagfile_information", {}).get("custom_data") or {}
        except yaml.YAMLError:
            custom = {}
    for path in files:
        if progress:
            progress(f"reading {path.name}")
        size = path.stat().st_size
        schemas, channels, messages, complete, good = scan_mcap(path)
        if not complete and good == 0 and not messages:
            raise BagError(f"{path}: not an MCAP file, or its header is damaged")
        topics, _ = _topics_from(schemas, channels, messages)
        if not complete:
            complete_all = False
            dropped += size - good
            tmp = path.with_suffix(".mcap.tmp")
            with open(tmp, "wb") as fh:
                w = Writer(fh, chunk_size=1024 * 1024, compression=CompressionType.ZSTD)
                w.start(profile="ros2", library="evshield-recover")
                sid_map = {sid: w.register_schema(s.name, s.encoding, s.data)
                           for sid, s in schemas.items()}
                cid_map = {cid: w.register_channel(c.topic, c.message_encoding,
                                                   sid_map.get(c.schema_id, 0), c.metadata)
                           for cid, c in channels.items()}
                for m in messages:
                    if m.channel_id in cid_map:
                        w.add_message(cid_map[m.channel_id], m.log_time, m.data,
                                      m.publish_time, m.sequence)
                w.finish()
            if keep_backup:
                backup = path.with_suffix(".mcap.damaged")
                os.replace(path, backup)
            os.replace(tmp, path)
            if progress:
                progress(f"rewrote {path.name}: {len(messages)} messages kept, "
                         f"{size - good} bytes dropped")
        for m in messages:
            start_ns = m.log_time if start_ns is None else min(start_ns, m.log_time)
            end_ns = max(end_ns, m.log_time)
        for t in topics:
            if t.name in all_topics:
                all_topics[t.name].count += t.count
            else:
                all_topics[t.name] = t
        total += len(messages)
    write_metadata(bag_dir, metadata_dict([p.name for p in files], list(all_topics.values()),
                                          start_ns or 0, end_ns, custom))
    return RecoverResult(bag_dir, total, {t.name: t.count for t in all_topics.values()},
                         complete_all, dropped, backup)


def iter_raw(bag_dir: str | Path, topics: set[str] | None = None
             ) -> Iterator[tuple[str, str, int, bytes]]:
    """Yield ``(topic, msgtype, log_time_ns, cdr_bytes)`` of a bag in log-time order.

    Uses the ``mcap`` reader (indexed when the summary exists, else sequential,
    so a killed bag can be read up to its damage without recovery).
    """
    from mcap.reader import make_reader

    bag_dir = Path(bag_dir)
    files = sorted(bag_dir.glob("*.mcap")) if bag_dir.is_dir() else [bag_dir]
    if not files:
        raise BagError(f"{bag_dir}: no .mcap file")
    for path in files:
        summary = None
        with open(path, "rb") as fh:
            try:
                reader = make_reader(fh)
                summary = reader.get_summary()
            except Exception:  # noqa: BLE001 - a torn file has no footer to seek to
                summary = None
            if summary is not None:
                for schema, channel, msg in reader.iter_messages(
                        topics=list(topics) if topics else None, log_time_order=True):
                    yield channel.topic, schema.name if schema else "", msg.log_time, msg.data
                continue
        schemas, channels, messages, _, _ = scan_mcap(path)
        for m in sorted(messages, key=lambda m: m.log_time):
            ch = channels.get(m.channel_id)
            if ch is None or (topics and ch.topic not in topics):
                continue
            sc = schemas.get(ch.schema_id)
            yield ch.topic, sc.name if sc else "", m.log_time, m.data


@dataclasses.dataclass
class StorageInfo:
    """How a bag's MCAP file is stored (what Foxglove and rosbag2 see).

    Attributes
    ----------
    profile : str               MCAP header profile ("ros2")
    library : str               writer library
    compression : list of str   chunk compressions found ("zstd", "lz4", "" = none)
    chunks : int
    compressed_bytes, uncompressed_bytes : int   sum over the chunks
    schema_encodings : dict     schema name -> encoding ("ros2msg")
    message_encodings : dict    topic -> message encoding ("cdr")
    """

    profile: str
    library: str
    compression: list[str]
    chunks: int
    compressed_bytes: int
    uncompressed_bytes: int
    schema_encodings: dict[str, str]
    message_encodings: dict[str, str]


def storage_info(bag_dir: str | Path) -> StorageInfo:
    """Profile, chunk compression and schema encodings of a bag's (first) MCAP file.

    Raises
    ------
    BagError
        No MCAP file, or one without a summary (run ``evshield bag recover``).
    """
    from mcap.reader import make_reader

    bag_dir = Path(bag_dir)
    files = sorted(bag_dir.glob("*.mcap")) if bag_dir.is_dir() else [bag_dir]
    if not files:
        raise BagError(f"{bag_dir}: no .mcap file (not a bag)")
    with open(files[0], "rb") as fh:
        try:
            reader = make_reader(fh)
            header = reader.get_header()
            summary = reader.get_summary()
        except Exception as exc:  # noqa: BLE001 - mcap raises several types for a bad file
            raise BagError(f"{files[0]}: not a readable MCAP file ({exc})") from None
    if summary is None:
        raise BagError(f"{files[0]}: no MCAP summary (a killed recorder?): "
                       f"run evshield bag recover {bag_dir}")
    idx = summary.chunk_indexes
    return StorageInfo(
        profile=header.profile, library=header.library,
        compression=sorted({c.compression for c in idx}), chunks=len(idx),
        compressed_bytes=sum(c.compressed_size for c in idx),
        uncompressed_bytes=sum(c.uncompressed_size for c in idx),
        schema_encodings={s.name: s.encoding for s in summary.schemas.values()},
        message_encodings={c.topic: c.message_encoding for c in summary.channels.values()})
