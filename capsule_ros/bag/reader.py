"""Reading MCAP bags without ROS: decoded messages and a summary.

Messages are decoded with mcap-ros2-support from the schemas embedded in the
file, so neither rclpy nor the message packages are needed.  The file is read
sequentially (records in file order; the recorder writes them in receive
order), so a file cut short by a crash is read as far as it is readable: the
iteration stops at the first incomplete or corrupt record and a
:class:`TruncatedBagWarning` says where.  A file that is not MCAP raises
:class:`NotMcapError` before anything is yielded.  :func:`recover` copies the readable
part of such a file into a complete one that other tools (rosbags, ``ros2 bag``) open.
"""
from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping, NamedTuple

import yaml
from mcap.records import Channel, Chunk, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import MCAP0_MAGIC

from .qos import parse_qos_profiles_yaml

__all__ = ['NotMcapError', 'TruncatedBagWarning', 'BagMessage', 'RawBagMessage', 'TopicSummary',
           'BagSummary', 'read_messages', 'read_raw_messages', 'recover', 'summary', 'MCAP_MAGIC']

MCAP_MAGIC = MCAP0_MAGIC   #: the first (and last) 8 bytes of an MCAP file


class NotMcapError(ValueError):
    """The file is not an MCAP file."""


class TruncatedBagWarning(UserWarning):
    """The file ends early or is corrupt from some point on; what came before was read."""


class BagMessage(NamedTuple):
    topic: str
    log_time_ns: int
    msg: Any


class RawBagMessage(NamedTuple):
    topic: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    type: str
    data: bytes


@dataclass
class TopicSummary:
    topic: str
    type: str
    message_count: int = 0
    message_encoding: str = 'cdr'
    schema_encoding: str = ''
    schema_text: str = ''
    offered_qos_profiles: list[dict] = field(default_factory=list)
    type_hash: str = ''
    channel_id: int = -1   #: the MCAP channel (-1: several channels of one type merged)


@dataclass
class BagSummary:
    path: Path
    complete: bool  # footer reached: the file was closed properly
    stop_reason: str | None  # why reading stopped early (None when complete)
    readable_bytes: int  # bytes read successfully from the start
    profile: str = ''
    library: str = ''
    message_count: int = 0
    start_ns: int | None = None
    end_ns: int | None = None
    chunk_count: int = 0
    #: one per topic: its channel, or its channels merged (counts summed, QoS offers joined);
    #: a topic whose channels have different types has them all in ``type``, joined by `` | ``
    topics: dict[str, TopicSummary] = field(default_factory=dict)
    #: every channel, in file order (a topic may have several, even of different types)
    channels: list[TopicSummary] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)  # MCAP Metadata records
    rosbag2: dict | None = None  # parsed "rosbag2"/"serialized_metadata" (None after a crash)

    def channels_of(self, topic: str) -> list[TopicSummary]:
        """The channels of ``topic`` in file order."""
        return [c for c in self.channels if c.topic == topic]

    def types_of(self, topic: str) -> dict[str, int]:
        """Message type -> messages, over the channels of ``topic``."""
        out: dict[str, int] = {}
        for c in self.channels_of(topic):
            out[c.type] = out.get(c.type, 0) + c.message_count
        return out

    @property
    def duration_ns(self) -> int:
        if self.start_ns is None or self.end_ns is None:
            return 0
        return self.end_ns - self.start_ns


def _check_magic(path: Path) -> None:
    try:
        with open(path, 'rb') as f:
            head = f.read(len(MCAP_MAGIC))
    except IsADirectoryError:
        raise NotMcapError(f'{path} is a directory, not an MCAP file') from None
    if head != MCAP_MAGIC:
        what = 'empty' if not head else f'starts with {head!r}'
        raise NotMcapError(f'{path} is not an MCAP file ({what}; MCAP files start with '
                           f'{MCAP_MAGIC!r})')


# Whatever the record parser raises on the bytes of a cut or damaged file means "unreadable
# from here": McapError, struct.error, EOFError, UnicodeDecodeError, IndexError, KeyError,
# MemoryError, OverflowError (a length field beyond an index), zstandard.ZstdError, lz4's
# RuntimeError ... (found by test_bag_hostile.py).  The parser is handed untrusted bytes.
_READ_ERRORS = (Exception,)


class _Scan:
    """Sequential record scan that stops cleanly at the first unreadable record."""

    def __init__(self, path: Path):
        self.path = path
        self.complete = False
        self.stop_reason: str | None = None
        self.readable_bytes = 0
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.header: Header | None = None
        self.chunk_count = 0

    def records(self) -> Iterator[Any]:
        """Top-level records and the records inside each chunk, in file order."""
        _check_magic(self.path)
        size = os.path.getsize(self.path)
        with open(self.path, 'rb') as f:
            reader = StreamReader(f, emit_chunks=True, validate_crcs=True,
                                  record_size_limit=max(size, 1 << 16))
            stream = reader._stream  # its byte count says how far parsing got
            it = reader.records
            while True:
                try:
                    record = next(it)
                    inner = (breakup_chunk(record, validate_crc=True)
                             if type(record) is Chunk else None)
                except StopIteration:
                    self.complete = True
                    self.readable_bytes = size
                    return
                except _READ_ERRORS as exc:
                    self.stop_reason = (f'unreadable from byte {self.readable_bytes} of {size} '
                                        f'({type(exc).__name__}: {str(exc) or "end of file"})')
                    return
                self.readable_bytes = getattr(stream, 'count', self.readable_bytes)
                if inner is None:
                    self._note(record)
                    yield record
                else:
                    self.chunk_count += 1
                    for sub in inner:
                        self._note(sub)
                        yield sub

    def _note(self, record: Any) -> None:
        kind = type(record)
        if kind is Schema:
            self.schemas[record.id] = record
        elif kind is Channel:
            self.channels[record.id] = record
        elif kind is Header:
            self.header = record

    def warn_if_truncated(self, what: str) -> None:
        if self.stop_reason is not None:
            warnings.warn(f'{self.path}: {what}; {self.stop_reason}. The file was not closed '
                          'properly (crash, kill, full disk?) or is damaged', TruncatedBagWarning,
                          stacklevel=3)


def _normalize_topics(topics: Iterable[str] | str | None) -> set[str] | None:
    if topics is None:
        return None
    if isinstance(topics, str):
        topics = [topics]
    return {t if t.startswith('/') else '/' + t for t in topics}


def _normalize_types(types: Mapping[str, str] | None) -> dict[str, str]:
    return {t if t.startswith('/') else '/' + t: v for t, v in (types or {}).items()}


def read_raw_messages(path: str | os.PathLike,
                      topics: Iterable[str] | str | None = None,
                      types: Mapping[str, str] | None = None) -> Iterator[RawBagMessage]:
    """Undecoded messages (CDR bytes) of ``topics`` (None = all) in file order; ``types``
    (topic -> message type) keeps, on the topics it names, only the channels of that type."""
    scan = _Scan(Path(path))
    wanted = _normalize_topics(topics)
    only = _normalize_types(types)
    count = 0
    for record in scan.records():
        if type(record) is not Message:
            continue
        channel = scan.channels.get(record.channel_id)
        if channel is None or (wanted is not None and channel.topic not in wanted):
            continue
        schema = scan.schemas.get(channel.schema_id)
        if channel.topic in only and (schema.name if schema else '') != only[channel.topic]:
            continue
        count += 1
        yield RawBagMessage(channel.topic, record.log_time, record.publish_time, record.sequence,
                            schema.name if schema else '', record.data)
    scan.warn_if_truncated(f'read {count} messages')


def read_messages(path: str | os.PathLike,
                  topics: Iterable[str] | str | None = None,
                  types: Mapping[str, str] | None = None) -> Iterator[BagMessage]:
    """``(topic, log_time_ns, msg)`` for the messages of ``topics`` (None = all), in file order.

    ``msg`` is decoded from the embedded ``ros2msg`` schema (attribute access like
    the ROS message: ``msg.wrench.force.x``).  A message whose channel has no
    usable schema is yielded as its raw bytes (with a warning once per topic).
    Topic names may omit the leading ``/``.  ``types`` (topic -> message type): on the topics
    it names, only the channels of that type are read (a topic may have channels of several
    types).  Raises :class:`NotMcapError` for a non-MCAP file; warns :class:`TruncatedBagWarning`
    after the last readable
    message of a damaged file.
    """
    from mcap_ros2.decoder import DecoderFactory

    factory = DecoderFactory()
    scan = _Scan(Path(path))
    wanted = _normalize_topics(topics)
    only = _normalize_types(types)
    decoders: dict[int, Any] = {}
    undecodable: dict[str, int] = {}
    count = 0
    for record in scan.records():
        if type(record) is not Message:
            continue
        decoder = decoders.get(record.channel_id)
        if decoder is None:
            channel = scan.channels.get(record.channel_id)
            if channel is None or (wanted is not None and channel.topic not in wanted):
                decoders[record.channel_id] = False
                continue
            schema = scan.schemas.get(channel.schema_id)
            if channel.topic in only and (schema.name if schema else '') != only[channel.topic]:
                decoders[record.channel_id] = False
                continue
            try:
                fn = factory.decoder_for(channel.message_encoding, schema)
            except Exception as exc:  # schema text not parsable
                fn = None
                reason = f'{type(exc).__name__}: {exc}'
            else:
                reason = 'no ros2msg schema / not cdr'
            if fn is None:
                warnings.warn(f'{path}: cannot decode topic {channel.topic} ({reason}); '
                              'yielding raw bytes', stacklevel=2)
                fn = bytes
            decoder = decoders[record.channel_id] = (channel.topic, fn)
        elif decoder is False:
            continue
        topic, fn = decoder
        try:
            msg = fn(record.data)
        except Exception as exc:   # bytes that are not a message of the schema (a foreign file)
            if topic not in undecodable:
                warnings.warn(f'{path}: a message on {topic} does not decode as its schema '
                              f'({type(exc).__name__}); yielding its raw bytes', stacklevel=2)
            undecodable[topic] = undecodable.get(topic, 0) + 1
            msg = bytes(record.data)
        count += 1
        yield BagMessage(topic, record.log_time, msg)
    scan.warn_if_truncated(f'read {count} messages')


def summary(path: str | os.PathLike) -> BagSummary:
    """What is in the file: topics, types, counts, times, QoS, rosbag2 metadata.

    Counts come from reading the whole file (so they are right for a crashed
    file too); ``complete`` says whether the file was closed properly.
    """
    p = Path(path)
    scan = _Scan(p)
    topics: dict[int, TopicSummary] = {}
    out = BagSummary(path=p, complete=False, stop_reason=None, readable_bytes=0)
    for record in scan.records():
        kind = type(record)
        if kind is Message:
            ts = topics.get(record.channel_id)
            if ts is None:
                continue
            ts.message_count += 1
            out.message_count += 1
            t = record.log_time
            if out.start_ns is None or t < out.start_ns:
                out.start_ns = t
            if out.end_ns is None or t > out.end_ns:
                out.end_ns = t
        elif kind is Channel and record.id not in topics:
            schema = scan.schemas.get(record.schema_id)
            meta = record.metadata
            try:
                qos = parse_qos_profiles_yaml(meta.get('offered_qos_profiles', ''))
            except ValueError:
                qos = []
            topics[record.id] = TopicSummary(
                topic=record.topic, type=schema.name if schema else '',
                message_encoding=record.message_encoding,
                schema_encoding=schema.encoding if schema else '',
                schema_text=schema.data.decode('utf-8', 'replace') if schema else '',
                offered_qos_profiles=qos, type_hash=meta.get('topic_type_hash', ''),
                channel_id=record.id)
        elif kind is Header:
            out.profile, out.library = record.profile, record.library
        elif kind is Metadata:
            out.metadata[record.name] = dict(record.metadata)
    out.complete = scan.complete
    out.stop_reason = scan.stop_reason
    out.readable_bytes = scan.readable_bytes
    out.channels = list(topics.values())
    out.topics = _per_topic(out.channels)
    text = out.metadata.get('rosbag2', {}).get('serialized_metadata')
    if text:
        try:
            out.rosbag2 = yaml.safe_load(text)
        except (yaml.YAMLError, RecursionError):
            out.rosbag2 = None
    out.chunk_count = scan.chunk_count
    return out


def _per_topic(channels: list[TopicSummary]) -> dict[str, TopicSummary]:
    """One summary per topic: a single channel as it is, several merged."""
    import copy
    out: dict[str, TopicSummary] = {}
    for c in channels:
        have = out.get(c.topic)
        if have is None:
            out[c.topic] = c
            continue
        if have.channel_id != -1:
            have = out[c.topic] = copy.deepcopy(have)
            have.channel_id = -1
        have.message_count += c.message_count
        have.offered_qos_profiles = have.offered_qos_profiles + c.offered_qos_profiles
        kinds = have.type.split(' | ')
        if c.type not in kinds:
            have.type = ' | '.join(sorted(kinds + [c.type]))
    return out


def recover(src: str | os.PathLike, dst: str | os.PathLike) -> int:
    """Copy the readable part of a crashed (unfinished) MCAP into a complete new file ``dst``.

    Schemas, channels (with their metadata) and messages are copied as they
    are (a channel's QoS text that is not QoS profiles is left out); the result has a
    summary, footer and rosbag2 metadata record, so tools that need them (rosbags,
    ``ros2 bag``) can open it.  Returns the number of messages copied; ``dst`` is
    never overwritten.
    """
    from .writer import BagWriter, TopicInfo

    scan = _Scan(Path(src))
    writer = BagWriter(dst)
    channel_map: dict[int, int] = {}
    count = 0
    try:
        for record in scan.records():
            if type(record) is not Message:
                continue
            cid = channel_map.get(record.channel_id)
            if cid is None:
                channel = scan.channels.get(record.channel_id)
                if channel is None:   # a message before its channel (a damaged file): unreadable
                    continue
                schema = scan.schemas.get(channel.schema_id)
                qos = channel.metadata.get('offered_qos_profiles', '')
                try:
                    parse_qos_profiles_yaml(qos)
                except ValueError:   # not QoS profiles (a foreign file): rosbags would refuse it
                    qos = ''
                cid = writer.add_topic_with_schema(
                    TopicInfo(channel.topic, schema.name if schema else '', qos,
                              channel.metadata.get('topic_type_hash', ''),
                              channel.message_encoding),
                    schema.encoding if schema else '', schema.data if schema else b'')
                channel_map[record.channel_id] = cid
            writer.write(cid, record.log_time, record.data, record.publish_time, record.sequence)
            count += 1
    finally:
        writer.close({'recovered_from': str(src), 'recovery_note': scan.stop_reason or 'complete'})
    return count
