"""MCAP writing in the rosbag2 layout (``ros2`` profile, ``cdr`` messages, ``ros2msg`` schemas).

:class:`BagWriter` writes one file with :class:`mcap.writer.Writer` (zstd chunks).
Every byte the mcap writer produces goes straight to the OS (no user-space
buffer), and the mcap writer only produces bytes when it closes a chunk, so
after a crash or SIGKILL every chunk already closed is in the file.  The caller
bounds the loss by calling :meth:`BagWriter.flush` periodically (the recorder
does it every ``flush_period`` s).  :meth:`BagWriter.close` writes the rosbag2
``Metadata`` record (name ``rosbag2``, key ``serialized_metadata``), the summary
and the footer.

:class:`SplitBagWriter` rolls over to ``<stem>_0.mcap``, ``<stem>_1.mcap`` ...
by size or duration.  Channel ids are the same in every file of a run (topics
are registered in the same order in each file).

An existing file is never overwritten: :class:`BagExistsError` is raised.
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping

import yaml
from mcap.writer import CompressionType, Writer

from .qos import parse_qos_profiles_yaml
from .schema import message_definition

__all__ = ['BagExistsError', 'TopicInfo', 'BagWriter', 'SplitBagWriter', 'split_paths',
           'LIBRARY']

try:
    from importlib.metadata import version as _version
    LIBRARY = f'capsule_ros-{_version("capsule_ros")}; mcap-python-{_version("mcap")}'
except Exception:  # pragma: no cover - not installed (PYTHONPATH run)
    LIBRARY = 'capsule_ros; mcap-python'

# opcode + length + channel id + sequence + log time + publish time of a Message record
MESSAGE_RECORD_OVERHEAD = 1 + 8 + 2 + 4 + 8 + 8


class BagExistsError(FileExistsError):
    """The output file exists; it is left untouched."""


@dataclass(frozen=True)
class TopicInfo:
    """What a channel records about a topic."""

    name: str
    type: str
    offered_qos_profiles: str = ''  # YAML as rosbag2 writes it (see capsule_ros.bag.qos)
    type_hash: str = ''  # RIHS01_... as rosbag2 writes "topic_type_hash"
    serialization_format: str = 'cdr'


class _DirectSink:
    """Write-only file object with no user-space buffer; counts bytes written."""

    def __init__(self, path: Path, on_write: Callable[[], None]):
        try:
            self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            raise BagExistsError(f'{path} exists; refusing to overwrite it') from None
        self._pos = 0
        self._on_write = on_write

    def write(self, data) -> int:
        view = memoryview(data)
        total = len(view)
        while view:
            done = os.write(self._fd, view)
            view = view[done:]
        self._pos += total
        self._on_write()
        return total

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass

    def close(self, fsync: bool = True) -> None:
        if self._fd >= 0:
            try:
                if fsync:
                    os.fsync(self._fd)
            finally:
                os.close(self._fd)
                self._fd = -1


class BagWriter:
    """One MCAP file in the rosbag2 layout.

    >>> w = BagWriter('run.mcap')                                  # doctest: +SKIP
    >>> cid = w.add_topic(TopicInfo('/x', 'std_msgs/msg/Float64'))  # doctest: +SKIP
    >>> w.write(cid, log_time_ns, cdr_bytes); w.close()             # doctest: +SKIP
    """

    def __init__(self, path: str | os.PathLike, *, chunk_size: int = 1 << 20,
                 compression: str = 'zstd', library: str = LIBRARY):
        self.path = Path(path)
        comp = {'zstd': CompressionType.ZSTD, 'none': CompressionType.NONE,
                'lz4': CompressionType.LZ4}.get(compression)
        if comp is None:
            raise ValueError(f'compression {compression!r} is not zstd, lz4 or none')
        self._added = 0  # bytes of message records given to the mcap writer
        self._added_at_last_write = 0
        self._sink = _DirectSink(self.path, self._mark_written)
        # enable_data_crcs: the DataEnd record holds the CRC of the whole data section, so a
        # reader notices damage the chunk CRCs do not cover (a record's opcode or length)
        self._mcap = Writer(self._sink, chunk_size=int(chunk_size), compression=comp,
                            enable_data_crcs=True)
        self._mcap.start(profile='ros2', library=library)
        self._schemas: dict[str, int] = {}
        self._topics: list[TopicInfo] = []
        self._channel_of: dict[str, int] = {}
        self._counts: list[int] = [0]  # index = channel id
        self.start_ns: int | None = None
        self.end_ns = 0
        self.closed = False

    def _mark_written(self) -> None:
        self._added_at_last_write = self._added

    # -- topics ----------------------------------------------------------------------------
    def add_topic(self, info: TopicInfo) -> int:
        """Register a topic (schema once per type, channel once per topic); returns its channel id.

        Raises :class:`capsule_ros.bag.schema.MessageDefinitionError` when the
        type's definition files cannot be found.
        """
        if info.name in self._channel_of:
            return self._channel_of[info.name]
        if info.type not in self._schemas:
            encoding, text = message_definition(info.type)
            return self.add_topic_with_schema(info, encoding, text.encode('utf-8'))
        return self.add_topic_with_schema(info, '', b'')

    def add_topic_with_schema(self, info: TopicInfo, encoding: str, data: bytes) -> int:
        """Like :meth:`add_topic` with the schema given (used when one is already known)."""
        if info.name in self._channel_of:
            return self._channel_of[info.name]
        schema_id = self._schemas.get(info.type)
        if schema_id is None:
            schema_id = self._mcap.register_schema(info.type, encoding, data)
            self._schemas[info.type] = schema_id
        metadata = {'offered_qos_profiles': info.offered_qos_profiles,
                    'topic_type_hash': info.type_hash}
        channel_id = self._mcap.register_channel(info.name, info.serialization_format,
                                                 schema_id, metadata)
        self._channel_of[info.name] = channel_id
        self._topics.append(info)
        self._counts.append(0)
        return channel_id

    def channel_id(self, topic: str) -> int | None:
        return self._channel_of.get(topic)

    @property
    def topics(self) -> list[TopicInfo]:
        return list(self._topics)

    # -- messages --------------------------------------------------------------------------
    def write(self, channel_id: int, log_time: int, data: bytes, publish_time: int | None = None,
              sequence: int = 0) -> None:
        """Add one serialized message (``data`` as received, CDR) to the current chunk."""
        self._mcap.add_message(channel_id, log_time, data,
                               log_time if publish_time is None else publish_time,
                               sequence & 0xFFFFFFFF)
        self._counts[channel_id] += 1
        self._added += len(data) + MESSAGE_RECORD_OVERHEAD
        if self.start_ns is None:
            self.start_ns = log_time
        if log_time > self.end_ns:
            self.end_ns = log_time

    def flush(self) -> None:
        """Close the chunk in progress (if it has messages) and hand it to the OS."""
        self._mcap.flush()

    @property
    def message_count(self) -> int:
        return sum(self._counts)

    def counts(self) -> dict[str, int]:
        """Messages written per topic."""
        return {t.name: self._counts[i + 1] for i, t in enumerate(self._topics)}

    @property
    def size_estimate(self) -> int:
        """Bytes on disk plus the uncompressed size of the chunk in progress (an upper bound)."""
        return self._sink.tell() + (self._added - self._added_at_last_write)

    # -- closing ---------------------------------------------------------------------------
    def rosbag2_metadata(self, custom_data: Mapping[str, str] | None = None) -> str:
        """``serialized_metadata`` YAML as rosbag2 (metadata version 9) writes it for this file."""
        start = self.start_ns or 0
        duration = max(0, self.end_ns - start) if self.start_ns is not None else 0
        counts = self._counts
        topics = [{
            'topic_metadata': {
                'name': t.name,
                'type': t.type,
                'serialization_format': t.serialization_format,
                'offered_qos_profiles': _qos_or_none(t.offered_qos_profiles),
                'type_description_hash': t.type_hash,
            },
            'message_count': counts[i + 1],
        } for i, t in enumerate(self._topics)]
        total = sum(counts)
        meta = {
            'version': 9,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': total,
            'topics_with_message_count': topics,
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [self.path.name],
            'files': [{'path': self.path.name,
                       'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': duration},
                       'message_count': total}],
            'custom_data': dict(custom_data) if custom_data else None,
            'ros_distro': os.environ.get('ROS_DISTRO') or 'jazzy',
        }
        return yaml.safe_dump(meta, sort_keys=False, default_flow_style=False)

    def close(self, custom_data: Mapping[str, str] | None = None, fsync: bool = True) -> None:
        """Last chunk, rosbag2 metadata record, summary, footer; closes the file. Idempotent.

        ``fsync`` also waits for the data to reach the disk (not needed to survive a
        crash of the process, only of the machine)."""
        if self.closed:
            return
        self.closed = True
        try:
            self._mcap.flush()
            self._mcap.add_metadata('rosbag2', {
                'serialized_metadata': self.rosbag2_metadata(custom_data)})
            self._mcap.finish()
        finally:
            self._sink.close(fsync)


def _qos_or_none(text: str) -> list:
    """The offered QoS profiles of a channel, or [] when its text is not one (a foreign file)."""
    try:
        return parse_qos_profiles_yaml(text)
    except ValueError:
        return []


_SPLIT_RE = r'_(\d+)\.mcap$'


def split_paths(output: str | os.PathLike) -> list[Path]:
    """Existing split files ``<stem>_<n>.mcap`` of ``output`` (sorted by n)."""
    out = Path(output)
    stem = out.name[:-5] if out.name.endswith('.mcap') else out.name
    pattern = re.compile('^' + re.escape(stem) + _SPLIT_RE)
    found = []
    if out.parent.is_dir():
        for p in out.parent.iterdir():
            m = pattern.match(p.name)
            if m:
                found.append((int(m.group(1)), p))
    return [p for _, p in sorted(found)]


class SplitBagWriter:
    """Writes a run to one file, or to ``<stem>_0.mcap``, ``<stem>_1.mcap`` ... when splitting.

    ``max_bytes`` (0 = off): a file is closed as soon as its size estimate
    (bytes on disk + uncompressed chunk in progress) reaches it, so a file exceeds
    it by at most one message plus the summary.  ``max_duration_ns`` (0 = off): a
    message whose log time is that much after the file's first message starts a
    new file.  Without splitting the file is exactly ``output``.
    ``on_split(closed_path, new_path)`` is called after each roll-over.
    """

    def __init__(self, output: str | os.PathLike, *, max_bytes: int = 0, max_duration_ns: int = 0,
                 chunk_size: int = 1 << 20, compression: str = 'zstd',
                 on_split: Callable[[Path, Path], None] | None = None,
                 custom_data: Callable[[], Mapping[str, str]] | None = None):
        self.output = Path(output)
        self.max_bytes = int(max_bytes)
        self.max_duration_ns = int(max_duration_ns)
        self._split_mode = bool(self.max_bytes or self.max_duration_ns)
        self._chunk_size = chunk_size
        self._compression = compression
        self._on_split = on_split
        self._custom_data = custom_data
        self._topics: list[TopicInfo] = []
        self._index = 0
        self.paths: list[Path] = []
        if self._split_mode:
            existing = split_paths(self.output)
            if existing:
                raise BagExistsError(f'split files of {self.output} exist '
                                     f'({existing[0].name} ...); '
                                     'refusing to overwrite them')
        self._writer = self._open(self._next_path())
        self.closed = False

    def _next_path(self) -> Path:
        if not self._split_mode:
            return self.output
        name = self.output.name
        stem = name[:-5] if name.endswith('.mcap') else name
        path = self.output.with_name(f'{stem}_{self._index}.mcap')
        self._index += 1
        return path

    def _open(self, path: Path) -> BagWriter:
        writer = BagWriter(path, chunk_size=self._chunk_size, compression=self._compression)
        for info in self._topics:
            writer.add_topic(info)
        self.paths.append(path)
        return writer

    @property
    def split_mode(self) -> bool:
        """Whether files are named ``<stem>_<n>.mcap`` (fixed at start-up)."""
        return self._split_mode

    @property
    def current(self) -> BagWriter:
        return self._writer

    @property
    def path(self) -> Path:
        return self._writer.path

    def set_limits(self, max_bytes: int | None = None, max_duration_ns: int | None = None) -> None:
        """Change the split limits (takes effect from the next message).

        Splitting can only be switched on at start-up (the file names depend on it)."""
        if not self._split_mode and (max_bytes or max_duration_ns):
            raise ValueError('splitting was off at start-up (output is one file); '
                             'restart the recorder with max_bag_size/max_bag_duration set')
        if max_bytes is not None:
            self.max_bytes = int(max_bytes)
        if max_duration_ns is not None:
            self.max_duration_ns = int(max_duration_ns)

    def add_topic(self, info: TopicInfo) -> int:
        """Register a topic in the current file (and all later ones); returns its channel id."""
        existing = self._writer.channel_id(info.name)
        if existing is not None:
            return existing
        channel_id = self._writer.add_topic(info)
        self._topics.append(info)
        return channel_id

    def write(self, channel_id: int, log_time: int, data: bytes, publish_time: int | None = None,
              sequence: int = 0) -> None:
        w = self._writer
        if (self.max_duration_ns and w.start_ns is not None
                and log_time - w.start_ns >= self.max_duration_ns):
            self.split()
            w = self._writer
        w.write(channel_id, log_time, data, publish_time, sequence)
        if self.max_bytes and w.size_estimate >= self.max_bytes:
            self.split()

    def flush(self) -> None:
        self._writer.flush()

    def split(self) -> Path:
        """Close the current file and go on in the next one; returns the new path."""
        if not self._split_mode:
            raise ValueError('splitting is off (output is one file)')
        old = self._writer
        old.close(self._custom_data() if self._custom_data else None, fsync=False)
        while True:
            path = self._next_path()
            try:
                self._writer = self._open(path)
                break
            except BagExistsError:
                continue  # a stray file appeared: never overwrite, take the next number
        if self._on_split:
            self._on_split(old.path, self._writer.path)
        return self._writer.path

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._writer.close(self._custom_data() if self._custom_data else None)
