"""Writing and reading run logs as rosbag2-compatible MCAP.

Layout written (the one rosbag2's MCAP storage plugin writes):

- header profile ``ros2``, library ``puma_force_ros <version>``;
- one schema per message type, named ``pkg/msg/Type``, encoding ``ros2msg``, holding the
  complete ``.msg`` definition (see `puma_force_ros.io.msgdefs`);
- one channel per topic, message encoding ``cdr``, metadata ``offered_qos_profiles`` (the
  YAML string of `puma_force_ros.io.qos.qos_yaml`) and ``topic_type_hash`` (RIHS01);
- messages with log time = receive time [ns] and publish time = the source's stamp [ns];
- chunked (zstd, lz4 or none), with message indexes, a summary and statistics;
- a metadata record ``rosbag2`` whose ``serialized_metadata`` is the bag information YAML
  (metadata version 9), plus any metadata records the caller adds.

A path that does not end in ``.mcap`` is written as a rosbag2 bag directory:
``<dir>/metadata.yaml`` and ``<dir>/<dir name>_0.mcap``, which ``ros2 bag`` and the
``rosbags`` library open directly.

`McapLogReader` reads such files and directories back as raw CDR messages, reads files cut
short by a crash up to their last complete chunk, and reads rosbag2 directories written by
other tools (``.mcap`` storage directly; ``.db3`` or compressed bags through ``rosbags``, the
'rosbag2' extra).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping, Sequence
import glob
import heapq
import importlib.metadata
import inspect
import os
import re
from types import TracebackType
from typing import Any, BinaryIO, NamedTuple
import warnings

from mcap.reader import McapReader, make_reader
from mcap.records import Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, IndexType, Writer
import yaml

from puma_force_ros.errors import LogFileError
from puma_force_ros.io.msgdefs import message_definition, normalize_type_name, type_hash
from puma_force_ros.io.qos import qos_yaml as default_qos_yaml

#: Bytes at the start and the end of every MCAP file.
MCAP_MAGIC = b'\x89MCAP0\r\n'
#: rosbag2 bag metadata version written (Jazzy and Kilted write 9).
ROSBAG2_METADATA_VERSION = 9

_HAS_STARTING_AT = 'starting_at' in inspect.signature(McapReader.iter_messages).parameters

_COMPRESSION = {
    'zstd': CompressionType.ZSTD,
    'lz4': CompressionType.LZ4,
    'none': CompressionType.NONE,
}


def library_version() -> str:
    """Return this package's version, for the MCAP header's library field."""
    try:
        return importlib.metadata.version('puma_force_ros')
    except importlib.metadata.PackageNotFoundError:
        return '0.1.0'


class RawMessage(NamedTuple):
    """One logged message, still CDR-serialized.

    Attributes
    ----------
    topic : str
        Topic name, e.g. ``'/joint_states'``.
    type_name : str
        Message type, e.g. ``'sensor_msgs/msg/JointState'``.
    data : bytes
        CDR bytes, as ``rclpy.serialization.serialize_message`` gives them.
    log_time_ns : int
        Time the recorder received the message [ns].
    publish_time_ns : int
        The message's source stamp [ns].
    """

    topic: str
    type_name: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int


class _TopicStats:
    __slots__ = ('count', 'first_ns', 'last_ns')

    def __init__(self) -> None:
        self.count = 0
        self.first_ns: int | None = None
        self.last_ns: int | None = None


class McapLogWriter:
    """Write a rosbag2-compatible MCAP file (or bag directory).

    Parameters
    ----------
    path : str or os.PathLike
        ``*.mcap`` for a single file; anything else is a bag directory to create (it may exist
        if empty).
    compression : {'zstd', 'lz4', 'none'}
        Chunk compression.
    chunk_size : int
        Uncompressed chunk size [bytes] at which a chunk is closed and written.
    metadata : dict of str to dict of str to str, optional
        Metadata records to write at once (name -> key/value pairs), e.g. the scenario and the
        parameters of a run.
    custom_data : dict of str to str, optional
        The bag's ``custom_data`` (rosbag2's BagMetadata field, which rosbag2 tools keep when
        they drop MCAP metadata records): written in the ``rosbag2`` record and in a bag
        directory's ``metadata.yaml``.
    overwrite : bool
        Replace an existing file of the same name instead of refusing to.

    Raises
    ------
    ValueError
        If `compression` or `chunk_size` is invalid.
    LogFileError
        If the target exists (and `overwrite` is false) or cannot be created.

    Examples
    --------
    >>> with McapLogWriter('run.mcap') as log:  # doctest: +SKIP
    ...     log.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
    ...     log.write('/joint_states', serialize_message(msg), t_recv_ns, t_stamp_ns)
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        compression: str = 'zstd',
        chunk_size: int = 1024 * 1024,
        metadata: Mapping[str, Mapping[str, str]] | None = None,
        custom_data: Mapping[str, str] | None = None,
        overwrite: bool = False,
    ) -> None:
        if compression not in _COMPRESSION:
            raise ValueError(
                f'compression must be one of {", ".join(_COMPRESSION)}; got {compression!r}.'
            )
        if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
            raise ValueError(f'chunk_size must be a positive integer; got {chunk_size!r}.')
        target = os.fspath(path)
        self._compression = compression
        self._custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self._bag_dir: str | None = None
        if target.endswith('.mcap'):
            file_path = target
        else:
            bag_dir = target.rstrip(os.sep) or target
            if os.path.exists(bag_dir) and (not os.path.isdir(bag_dir) or os.listdir(bag_dir)):
                raise LogFileError(
                    f'Cannot write a bag directory at {bag_dir}: it exists and is not an empty '
                    'directory.'
                )
            try:
                os.makedirs(bag_dir, exist_ok=True)
            except OSError as exc:
                raise LogFileError(f'Cannot create bag directory {bag_dir}: {exc}.') from exc
            self._bag_dir = bag_dir
            file_path = os.path.join(bag_dir, f'{os.path.basename(bag_dir)}_0.mcap')
        self._path = file_path
        try:
            self._stream: BinaryIO = open(file_path, 'wb' if overwrite else 'xb')  # noqa: SIM115
        except FileExistsError:
            raise LogFileError(
                f'Cannot write {file_path}: the file exists (pass overwrite=True to replace it).'
            ) from None
        except OSError as exc:
            raise LogFileError(f'Cannot create {file_path}: {exc}.') from exc
        self._writer = Writer(
            self._stream,
            chunk_size=chunk_size,
            compression=_COMPRESSION[compression],
            # No attachments are written, and an empty attachment-index group would still get
            # a summary offset, which MCAP checkers report as an error.
            index_types=IndexType.CHUNK | IndexType.MESSAGE | IndexType.METADATA,
        )
        self._writer.start(profile='ros2', library=f'puma_force_ros {library_version()}')
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._definitions: dict[str, str] = {}
        self._topics: dict[str, tuple[str, str, str]] = {}  # topic -> (type, qos, hash)
        self._stats: dict[str, _TopicStats] = {}
        self._closed = False
        for name, values in (metadata or {}).items():
            self.add_metadata(name, values)

    @property
    def path(self) -> str:
        """Path of the ``.mcap`` file being written."""
        return self._path

    @property
    def bag_directory(self) -> str | None:
        """The bag directory, or None when writing a single file."""
        return self._bag_dir

    @property
    def closed(self) -> bool:
        """Whether `close` has run."""
        return self._closed

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f'The log {self._path} is closed.')

    def add_topic(self, topic: str, type_name: str, qos_yaml: str | None = None) -> None:
        """Register a topic; adding the same topic with the same type again is a no-op.

        Parameters
        ----------
        topic : str
            Topic name, e.g. ``'/joint_states'``.
        type_name : str
            Message type, e.g. ``'sensor_msgs/msg/JointState'``.
        qos_yaml : str, optional
            The ``offered_qos_profiles`` text (see `puma_force_ros.io.qos.qos_yaml`); by
            default one profile with rclpy's defaults (keep last 10, reliable, volatile).

        Raises
        ------
        ValueError
            If the topic is already registered with another type, or the log is closed.
        MessageDefinitionError
            If the type's definition is not installed.

        Notes
        -----
        The topic's MCAP schema and channel records are written with its first message: a
        chunk without messages is never written (mcap's writer drops it), so a channel
        registered after the last message would be in the summary but not in the data, which
        MCAP checkers refuse. A topic that never gets a message is in the rosbag2 metadata
        only (``topics_with_message_count``, 0 messages).
        """
        self._check_open()
        if not isinstance(topic, str) or not topic:
            raise ValueError(f'A topic name must be a non-empty string; got {topic!r}.')
        name = normalize_type_name(type_name)
        if topic in self._topics:
            if self._topics[topic][0] != name:
                raise ValueError(
                    f'Topic {topic!r} is already registered with type '
                    f'{self._topics[topic][0]!r}, not {name!r}.'
                )
            return
        definition = message_definition(name)  # refused now, not at the first message
        qos = default_qos_yaml() if qos_yaml is None else qos_yaml
        self._topics[topic] = (name, qos, type_hash(name))
        self._definitions[name] = definition
        self._stats[topic] = _TopicStats()

    def _channel(self, topic: str) -> int:
        """The MCAP channel of a registered topic, its records written now if not yet."""
        name, qos, digest = self._topics[topic]
        if name not in self._schemas:
            self._schemas[name] = self._writer.register_schema(
                name=name, encoding='ros2msg', data=self._definitions[name].encode('utf-8'))
        channel_id = self._writer.register_channel(
            topic=topic,
            message_encoding='cdr',
            schema_id=self._schemas[name],
            metadata={'offered_qos_profiles': qos, 'topic_type_hash': digest},
        )
        self._channels[topic] = channel_id
        return channel_id

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        """Append one serialized message.

        Parameters
        ----------
        topic : str
            A topic registered with `add_topic`.
        data : bytes
            CDR-serialized message.
        log_time_ns : int
            Receive time [ns].
        publish_time_ns : int
            Source stamp [ns].

        Raises
        ------
        ValueError
            If the topic is unknown, a time is not a non-negative integer, or the log is
            closed.
        """
        self._check_open()
        if topic not in self._topics:
            raise ValueError(f'Topic {topic!r} was not registered with add_topic.')
        for label, value in (('log_time_ns', log_time_ns), ('publish_time_ns', publish_time_ns)):
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < 2**64:
                raise ValueError(f'{label} must be a non-negative integer [ns]; got {value!r}.')
        channel_id = self._channels.get(topic)
        if channel_id is None:
            channel_id = self._channel(topic)
        self._writer.add_message(
            channel_id=channel_id,
            log_time=log_time_ns,
            data=bytes(data),
            publish_time=publish_time_ns,
            sequence=self._stats[topic].count,
        )
        stats = self._stats[topic]
        stats.count += 1
        if stats.first_ns is None or log_time_ns < stats.first_ns:
            stats.first_ns = log_time_ns
        if stats.last_ns is None or log_time_ns > stats.last_ns:
            stats.last_ns = log_time_ns

    def add_metadata(self, name: str, values: Mapping[str, str]) -> None:
        """Write a metadata record (a name and string key/value pairs).

        Raises
        ------
        ValueError
            If a key or value is not a string, or the log is closed.
        """
        self._check_open()
        if not isinstance(name, str) or not name:
            raise ValueError(f'A metadata name must be a non-empty string; got {name!r}.')
        bad = {k: v for k, v in values.items() if not isinstance(k, str) or not isinstance(v, str)}
        if bad:
            raise ValueError(f'Metadata {name!r} must map strings to strings; offending: {bad!r}.')
        self._writer.add_metadata(name, dict(values))

    def flush(self) -> None:
        """Close the current chunk and hand everything written so far to the OS.

        A crash after this call loses nothing written before it: `McapLogReader` reads the
        file up to the last complete chunk.
        """
        self._check_open()
        self._writer.flush()
        self._stream.flush()

    def bag_info(self) -> dict[str, Any]:
        """Return the ``rosbag2_bagfile_information`` mapping for what was written so far."""
        firsts = [s.first_ns for s in self._stats.values() if s.first_ns is not None]
        lasts = [s.last_ns for s in self._stats.values() if s.last_ns is not None]
        start = min(firsts) if firsts else 0
        duration = (max(lasts) - start) if lasts else 0
        count = sum(s.count for s in self._stats.values())
        file_name = os.path.basename(self._path)
        return {
            'version': ROSBAG2_METADATA_VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': count,
            'topics_with_message_count': [
                {
                    'topic_metadata': {
                        'name': topic,
                        'type': type_name,
                        'serialization_format': 'cdr',
                        'offered_qos_profiles': qos,
                        'type_description_hash': digest,
                    },
                    'message_count': self._stats[topic].count,
                }
                for topic, (type_name, qos, digest) in self._topics.items()
            ],
            # Chunk compression is internal to the MCAP file: rosbag2 records no bag-level
            # compression for it.
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [file_name],
            'files': [
                {
                    'path': file_name,
                    'starting_time': {'nanoseconds_since_epoch': start},
                    'duration': {'nanoseconds': duration},
                    'message_count': count,
                }
            ],
            'custom_data': dict(self._custom_data),
            'ros_distro': os.environ.get('ROS_DISTRO', 'kilted'),
        }

    def close(self) -> None:
        """Write the bag information, summary and indexes and close the file; idempotent."""
        if self._closed:
            return
        self._closed = True
        info = self.bag_info()
        try:
            self._writer.add_metadata(
                'rosbag2', {'serialized_metadata': yaml.safe_dump(info, sort_keys=False)}
            )
            self._writer.finish()
        finally:
            self._stream.close()
        if self._bag_dir is not None:
            metadata_path = os.path.join(self._bag_dir, 'metadata.yaml')
            with open(metadata_path, 'w', encoding='utf-8') as stream:
                yaml.safe_dump(
                    {'rosbag2_bagfile_information': info}, stream, sort_keys=False
                )

    def abandon(self) -> None:
        """Close the file without writing its summary (after a write failed, e.g. on a full
        disk); idempotent. Readers see its complete chunks, as of a crash."""
        if self._closed:
            return
        self._closed = True
        try:
            self._stream.close()
        except OSError:
            pass  # buffered bytes that cannot be written either

    def __enter__(self) -> McapLogWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()


class _FileSource:
    """One MCAP file: indexed reading when its summary is intact, a linear scan otherwise."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.truncated = False
        self.problem: str | None = None
        self.header: Header | None = None
        if not os.path.exists(path):
            raise LogFileError(f'Log file {path} does not exist.')
        if not os.path.isfile(path):
            raise LogFileError(f'Log file {path} is not a regular file.')
        size = os.path.getsize(path)
        if size == 0:
            raise LogFileError(f'Log file {path} is empty (0 bytes), so it holds no MCAP data.')
        try:
            self._stream: BinaryIO = open(path, 'rb')  # noqa: SIM115
        except OSError as exc:
            raise LogFileError(f'Log file {path} cannot be opened: {exc}.') from exc
        try:
            self._open(size)
        except BaseException:
            self._stream.close()
            raise

    def _open(self, size: int) -> None:
        head = self._stream.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            raise LogFileError(
                f'Log file {self.path} is not an MCAP file: it does not start with the MCAP '
                f'magic bytes (found {head[:8]!r}).'
            )
        self._scanned: list[RawMessage] | None = None
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._metadata: dict[str, dict[str, str]] = {}
        self._counts: dict[int, int] | None = None
        self._reader = None
        if size >= 2 * len(MCAP_MAGIC):
            self._stream.seek(size - len(MCAP_MAGIC))
            tail_ok = self._stream.read(len(MCAP_MAGIC)) == MCAP_MAGIC
        else:
            tail_ok = False
        if tail_ok:
            try:
                self._stream.seek(0)
                # Chunk CRCs checked: a flipped bit that still decompresses is a damaged
                # chunk too, not messages to trust.
                reader = make_reader(self._stream, validate_crcs=True)
                self.header = reader.get_header()
                summary = reader.get_summary()
                if summary is not None and summary.statistics is not None:
                    self._reader = reader
                    self._schemas = dict(summary.schemas)
                    self._channels = dict(summary.channels)
                    self._counts = dict(summary.statistics.channel_message_counts)
                    for record in reader.iter_metadata():
                        self._metadata[record.name] = dict(record.metadata)
                    return
            except Exception as exc:  # noqa: BLE001 - zstd, struct, OSError ...: scan instead
                self.problem = f'its summary is unreadable ({type(exc).__name__}: {exc})'
        self._scan()

    def _scan(self) -> None:
        """Read every record from the start, stopping at the first damaged one."""
        self._stream.seek(0)
        scanned: list[RawMessage] = []
        complete = False
        error: Exception | None = None
        try:
            for record in StreamReader(self._stream, record_size_limit=None).records:
                if isinstance(record, Header):
                    self.header = record
                elif isinstance(record, Schema):
                    self._schemas[record.id] = record
                elif isinstance(record, Channel):
                    self._channels[record.id] = record
                elif isinstance(record, Metadata):
                    self._metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Message):
                    channel = self._channels.get(record.channel_id)
                    if channel is None:
                        continue
                    scanned.append(self._raw(channel, record))
                elif isinstance(record, Footer):
                    complete = True
        except Exception as exc:  # noqa: BLE001 - any decoding failure ends the readable part
            error = exc
        if self.header is None:
            raise LogFileError(
                f'Log file {self.path} is corrupt: no valid MCAP header record follows the '
                f'magic bytes ({error}).'
            )
        if not complete:
            self.truncated = True
            where = f'after {len(scanned)} readable messages'
            self.problem = (
                f'it ends early or is damaged {where} ({type(error).__name__}: {error})'
                if error is not None
                else f'it ends early {where}'
            )
            warnings.warn(
                f'Log file {self.path} is truncated: {self.problem}; reading the messages of '
                'its complete chunks only.',
                RuntimeWarning,
                stacklevel=4,
            )
        scanned.sort(key=lambda m: m.log_time_ns)  # stable: file order among equal times
        self._scanned = scanned
        counts: dict[int, int] = dict.fromkeys(self._channels, 0)
        by_topic = {c.topic: cid for cid, c in self._channels.items()}
        for message in scanned:
            counts[by_topic[message.topic]] += 1
        self._counts = counts

    def _type_name(self, channel: Channel) -> str:
        schema = self._schemas.get(channel.schema_id)
        return schema.name if schema is not None else ''

    def _raw(self, channel: Channel, message: Message) -> RawMessage:
        return RawMessage(
            channel.topic,
            self._type_name(channel),
            bytes(message.data),
            message.log_time,
            message.publish_time,
        )

    def topics(self) -> dict[str, str]:
        return {c.topic: self._type_name(c) for c in self._channels.values()}

    def channel_metadata(self) -> dict[str, dict[str, str]]:
        return {c.topic: dict(c.metadata) for c in self._channels.values()}

    def metadata(self) -> dict[str, dict[str, str]]:
        return dict(self._metadata)

    def message_counts(self) -> dict[str, int]:
        counts = self._counts or {}
        return {c.topic: counts.get(cid, 0) for cid, c in self._channels.items()}

    def messages(self, topics: set[str] | None, start_ns: int | None) -> Iterator[RawMessage]:
        if self._scanned is not None:
            for message in self._scanned:
                if topics is not None and message.topic not in topics:
                    continue
                if start_ns is not None and message.log_time_ns < start_ns:
                    continue
                yield message
            return
        assert self._reader is not None
        # mcap >= 1.6 names the inclusive lower bound starting_at; older releases start_time.
        bound = 'starting_at' if _HAS_STARTING_AT else 'start_time'
        try:
            for _schema, channel, message in self._reader.iter_messages(
                topics=sorted(topics) if topics is not None else None,
                log_time_order=True,
                **{bound: start_ns},
            ):
                yield self._raw(channel, message)
        except Exception as exc:  # noqa: BLE001 - zstd errors, OSError, struct errors ...
            detail = ' '.join(str(exc).split())
            raise LogFileError(
                f'Log file {self.path} is corrupt: reading its messages failed '
                f'({type(exc).__name__}: {detail}).'
            ) from exc

    def close(self) -> None:
        self._stream.close()


_PART = re.compile(r'^(?P<stem>.+?)(?:\.part(?P<n>[0-9]+))?\.mcap$')


def run_parts(path: str | os.PathLike[str]) -> list[str]:
    """The files of one recorded run, in order: ``<stem>.mcap`` then ``<stem>.part2.mcap``,
    ``<stem>.part3.mcap`` ... (a restarted recorder writes the numbered parts).

    Parameters
    ----------
    path : str or os.PathLike
        The first part (the others are found beside it), any part, or a glob pattern
        matching the parts (``'runs/x*.mcap'``). A directory or another file is returned alone.

    Raises
    ------
    LogFileError
        If a glob pattern matches no file.
    """
    text = os.fspath(path)
    if not os.path.exists(text) and glob.has_magic(text):
        found = glob.glob(text)
        if not found:
            raise LogFileError(f'No log file matches {text!r}.')
        candidates = found
    else:
        match = _PART.match(os.path.basename(text))
        if os.path.isdir(text) or match is None:
            return [text]
        stem = os.path.join(os.path.dirname(text), match['stem'])
        candidates = [f'{stem}.mcap', *glob.glob(f'{glob.escape(stem)}.part*.mcap')]

    def order(name: str) -> tuple[str, int]:
        m = _PART.match(os.path.basename(name))
        if m is None:
            return (name, 0)
        return (os.path.join(os.path.dirname(name), m['stem']), int(m['n'] or 1))

    parts = sorted({c for c in candidates if os.path.isfile(c) and order(c)[1] >= 1},
                   key=order)
    return parts or [text]



def _merged(sources: Sequence[Any], method: str) -> dict[str, Any]:
    """The union of ``source.<method>()`` over the files of a run, later files winning."""
    merged: dict[str, Any] = {}
    for source in sources:
        merged.update(getattr(source, method)())
    return merged


def _open_all(source: Any, paths: Sequence[str]) -> None:
    """Open every file of ``paths`` into ``source._files``; on any failure close what was
    opened (``source.close()``) and re-raise."""
    try:
        for file_path in paths:
            source._files.append(_FileSource(file_path))
    except BaseException:
        source.close()
        raise

class _PartsSource:
    """The part files of one run (`run_parts`), read as one log in log-time order."""

    def __init__(self, paths: list[str]) -> None:
        self.path = paths[0]
        self._files: list[_FileSource] = []
        _open_all(self, paths)
        self.header = self._files[0].header
        self.truncated = any(f.truncated for f in self._files)

    def topics(self) -> dict[str, str]:
        return _merged(self._files, 'topics')

    def channel_metadata(self) -> dict[str, dict[str, str]]:
        return _merged(self._files, 'channel_metadata')

    def metadata(self) -> dict[str, dict[str, str]]:
        return _merged(self._files, 'metadata')

    def message_counts(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for source in self._files:
            for topic, count in source.message_counts().items():
                counts[topic] = counts.get(topic, 0) + count
        return counts

    def messages(self, topics: set[str] | None, start_ns: int | None) -> Iterator[RawMessage]:
        yield from heapq.merge(
            *(source.messages(topics, start_ns) for source in self._files),
            key=lambda m: m.log_time_ns,
        )

    def close(self) -> None:
        for source in self._files:
            source.close()


class _BagDirSource:
    """A rosbag2 directory: its MCAP files directly, other storage through ``rosbags``."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.header: Header | None = None
        metadata_path = os.path.join(path, 'metadata.yaml')
        if not os.path.isfile(metadata_path):
            raise LogFileError(
                f'Directory {path} is not a rosbag2 bag: it has no metadata.yaml.'
            )
        self._bag: Any = None
        self._files: list[_FileSource] = []
        compressed = self._compression_mode(metadata_path)  # also checks the file
        paths = self._storage_paths(metadata_path)
        if not compressed and paths and all(p.endswith('.mcap') for p in paths):
            # MCAP storage is read directly (no rosbags needed), which also keeps the
            # publish times rosbags drops.
            _open_all(self, paths)
            self.header = self._files[0].header
        else:
            try:
                from pathlib import Path

                from rosbags.rosbag2 import Reader

                self._bag = Reader(Path(path))
                self._bag.open()
            except ImportError as exc:
                raise LogFileError(
                    f'Reading the rosbag2 directory {path} (storage other than MCAP, or '
                    f'compressed) needs the rosbags library ({exc}): '
                    "pip install 'puma_force_ros[rosbag2]'."
                ) from exc
            except Exception as exc:  # noqa: BLE001 - rosbags raises several error types
                raise LogFileError(f'Bag directory {path} is unreadable: {exc}') from exc
        self.truncated = any(f.truncated for f in self._files)

    @staticmethod
    def _storage_paths(metadata_path: str) -> list[str]:
        with open(metadata_path, encoding='utf-8') as stream:
            info = yaml.safe_load(stream)['rosbag2_bagfile_information']
        directory = os.path.dirname(metadata_path)
        return [
            os.path.join(directory, os.path.basename(name))
            for name in info.get('relative_file_paths', [])
        ]

    @staticmethod
    def _compression_mode(metadata_path: str) -> str:
        try:
            with open(metadata_path, encoding='utf-8') as stream:
                info = yaml.safe_load(stream)['rosbag2_bagfile_information']
            return str(info.get('compression_mode') or '')
        except (OSError, yaml.YAMLError, KeyError, TypeError, AttributeError) as exc:
            raise LogFileError(f'Bag directory {os.path.dirname(metadata_path)} has an '
                               f'unreadable metadata.yaml: {exc}') from exc

    def topics(self) -> dict[str, str]:
        if self._bag is None:
            merged: dict[str, str] = {}
            for source in self._files:
                merged.update(source.topics())
            return merged
        return {c.topic: c.msgtype for c in self._bag.connections}

    def channel_metadata(self) -> dict[str, dict[str, str]]:
        return _merged(self._files, 'channel_metadata')

    def metadata(self) -> dict[str, dict[str, str]]:
        merged: dict[str, dict[str, str]] = _merged(self._files, 'metadata')
        # The bag's custom_data (rosbag2's BagMetadata), from its metadata.yaml.
        try:
            with open(os.path.join(self.path, 'metadata.yaml'), encoding='utf-8') as stream:
                info = yaml.safe_load(stream)['rosbag2_bagfile_information']
            custom = info.get('custom_data') or {}
        except (OSError, yaml.YAMLError, KeyError, TypeError, AttributeError):
            custom = {}
        if isinstance(custom, dict) and custom:
            merged['custom_data'] = {str(k): str(v) for k, v in custom.items()}
        return merged

    def message_counts(self) -> dict[str, int]:
        if self._files:
            counts: dict[str, int] = {}
            for source in self._files:
                for topic, count in source.message_counts().items():
                    counts[topic] = counts.get(topic, 0) + count
            return counts
        return {c.topic: c.msgcount for c in self._bag.connections}

    def messages(self, topics: set[str] | None, start_ns: int | None) -> Iterator[RawMessage]:
        if self._files:
            yield from heapq.merge(
                *(source.messages(topics, start_ns) for source in self._files),
                key=lambda m: m.log_time_ns,
            )
            return
        connections = [
            c for c in self._bag.connections if topics is None or c.topic in topics
        ]
        if not connections:
            return
        try:
            for connection, timestamp, data in self._bag.messages(
                connections=connections, start=start_ns
            ):
                # Non-MCAP storage keeps only the receive time: it stands in for both.
                yield RawMessage(
                    connection.topic, connection.msgtype, bytes(data), timestamp, timestamp
                )
        except Exception as exc:  # noqa: BLE001
            raise LogFileError(f'Bag directory {self.path} is corrupt: {exc}') from exc

    def close(self) -> None:
        for source in self._files:
            source.close()
        if self._bag is not None:
            self._bag.close()


class McapLogReader:
    """Read a log written by `McapLogWriter`, by rosbag2, or by any ROS 2 MCAP writer.

    Parameters
    ----------
    path : str or os.PathLike
        An ``.mcap`` file or a rosbag2 bag directory (with ``metadata.yaml``).
    parts : bool
        Read the file with the numbered parts beside it (``<stem>.part2.mcap`` ..., written
        by a restarted recorder) as one log; ``path`` may then also be a glob pattern (see
        `run_parts`). The paths read are in ``parts``.

    Raises
    ------
    LogFileError
        If the path is missing, empty, not MCAP, or corrupt before its first complete record.

    Warns
    -----
    RuntimeWarning
        If the file was cut short (e.g. by a crash); its complete chunks are still read and
        `truncated` is True.
    """

    def __init__(self, path: str | os.PathLike[str], *, parts: bool = False) -> None:
        self._path = os.fspath(path)
        self._source: _FileSource | _BagDirSource | _PartsSource
        paths = run_parts(self._path) if parts else [self._path]
        if len(paths) > 1:
            self._source = _PartsSource(paths)
        elif os.path.isdir(paths[0]):
            self._source = _BagDirSource(paths[0])
        else:
            self._source = _FileSource(paths[0])
        self.parts = paths
        self._closed = False

    @property
    def path(self) -> str:
        """The path given."""
        return self._path

    @property
    def truncated(self) -> bool:
        """Whether the file ended before its summary (only complete chunks were read)."""
        return self._source.truncated

    @property
    def library(self) -> str:
        """The MCAP header's library field ('' if unknown)."""
        header = self._source.header
        return header.library if header is not None else ''

    @property
    def profile(self) -> str:
        """The MCAP header's profile field (``'ros2'`` for ROS 2 logs; '' if unknown)."""
        header = self._source.header
        return header.profile if header is not None else ''

    def topics(self) -> dict[str, str]:
        """Return topic -> message type (``'pkg/msg/Type'``) for every channel."""
        return self._source.topics()

    def channel_metadata(self) -> dict[str, dict[str, str]]:
        """Return topic -> channel metadata (``offered_qos_profiles``, ``topic_type_hash``)."""
        return self._source.channel_metadata()

    def metadata(self) -> dict[str, dict[str, str]]:
        """Return the metadata records, name -> key/value pairs (the last of a name wins)."""
        return self._source.metadata()

    def message_counts(self) -> dict[str, int]:
        """Return topic -> number of messages (readable ones, for a truncated file)."""
        return self._source.message_counts()

    def messages(
        self, topics: Iterable[str] | str | None = None, start_ns: int | None = None
    ) -> Iterator[RawMessage]:
        """Iterate over messages in log-time order.

        Parameters
        ----------
        topics : str or iterable of str, optional
            Only these topics (default: all).
        start_ns : int, optional
            Only messages logged at or after this time [ns].

        Yields
        ------
        RawMessage
            Topic, type, CDR bytes, log time and publish time.

        Raises
        ------
        LogFileError
            If the data turn out to be corrupt while reading.
        """
        if self._closed:
            raise ValueError(f'The log {self._path} is closed.')
        wanted = {topics} if isinstance(topics, str) else (
            set(topics) if topics is not None else None
        )
        return self._source.messages(wanted, start_ns)

    def close(self) -> None:
        """Close the underlying files; idempotent."""
        if not self._closed:
            self._closed = True
            self._source.close()

    def __enter__(self) -> McapLogReader:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()
