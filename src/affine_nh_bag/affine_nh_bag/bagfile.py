"""Bags in the layout Jazzy's rosbag2 writes with its mcap storage plugin: write, read, inspect, repair.

A bag is a directory ``<name>/`` holding ``metadata.yaml`` (rosbag2_bagfile_information, version 9)
and ``<name>_0.mcap`` (profile ``ros2``, ``ros2msg`` schemas with the complete definition text,
``cdr`` channels carrying ``offered_qos_profiles``, zstd chunks, summary and index). The same
library serves the recorder node, the offline ``simulate.sh --bag`` path (no rclpy here), the
replay node, ``bag.sh info|repair`` and the analysis. Every failure is a :class:`BagError` whose
message names the file and the problem.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator

import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from affine_nh_bag import definitions

MCAP_MAGIC = b'\x89MCAP0\r\n'
METADATA_FILE = 'metadata.yaml'
METADATA_VERSION = 9          # rosbag2_storage BagMetadata::version in Jazzy
ROS_DISTRO = 'jazzy'
LIBRARY = 'affine_nh_bag 0.1.0 (python mcap)'

# RMW_DURATION_INFINITE as Jazzy serialises it.
INFINITE_TIME = {'sec': 9223372036, 'nsec': 854775807}


class BagError(Exception):
    """A bag that cannot be written or read; the message names the file and the problem."""


# ---------------------------------------------------------------------------------------- QoS

def qos_profile(history: str = 'keep_last', depth: int = 10, reliability: str = 'reliable',
                durability: str = 'volatile', deadline_ns: int | None = None,
                lifespan_ns: int | None = None, liveliness: str = 'automatic',
                liveliness_lease_duration_ns: int | None = None,
                avoid_ros_namespace_conventions: bool = False) -> dict:
    """One offered QoS profile as rosbag2 (metadata version 9) serialises it."""
    def duration(ns: int | None) -> dict:
        if ns is None or ns >= 0x7FFFFFFFFFFFFFFF or ns < 0:
            return dict(INFINITE_TIME)
        return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}
    return {
        'history': history, 'depth': int(depth), 'reliability': reliability,
        'durability': durability, 'deadline': duration(deadline_ns),
        'lifespan': duration(lifespan_ns), 'liveliness': liveliness,
        'liveliness_lease_duration': duration(liveliness_lease_duration_ns),
        'avoid_ros_namespace_conventions': bool(avoid_ros_namespace_conventions),
    }


def qos_to_yaml(profiles: list[dict]) -> str:
    """The ``offered_qos_profiles`` channel metadata string (YAML list, like YAML::Dump)."""
    return yaml.safe_dump(list(profiles), sort_keys=False, default_flow_style=False)


def qos_from_yaml(text: str) -> list[dict]:
    """Parse ``offered_qos_profiles`` (string or already-parsed list); [] when absent or invalid."""
    if isinstance(text, list):
        return text
    if not text:
        return []
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        return []
    return value if isinstance(value, list) else []


# -------------------------------------------------------------------------------------- writing

@dataclass
class TopicInfo:
    """A topic of a bag: what rosbag2 keeps per topic in metadata.yaml."""
    name: str
    type: str
    qos_profiles: list[dict] = field(default_factory=list)
    type_hash: str = ''
    message_count: int = 0
    schema_encoding: str = 'ros2msg'


class _UnbufferedFile:
    """A write-only file whose every write goes straight to the OS.

    The mcap Writer writes each finished chunk (and its message index) with a few write() calls,
    so after a SIGKILL the file holds every chunk completed before it.
    """

    def __init__(self, path: Path):
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self._pos = 0

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            written = os.write(self._fd, view)
            view = view[written:]
        self._pos += len(data)
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass

    def close(self) -> None:
        os.close(self._fd)


def _mcap_name(bag_dir: Path) -> str:
    return f'{bag_dir.name}_0.mcap'


class BagWriter:
    """Writes one bag directory. Never overwrites: an existing path is an error.

    ``write`` is cheap (the message goes into the current chunk); a chunk is compressed and written
    when it exceeds ``chunk_size`` bytes or when ``max_chunk_interval_s`` passed since the last one.
    """

    def __init__(self, path: str | os.PathLike, chunk_size: int = 512 * 1024,
                 compression: str = 'zstd', max_chunk_interval_s: float | None = 1.0):
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f'{self.path}: already exists; a recording never overwrites a bag '
                           '(choose another name or remove it)')
        if not self.path.parent.is_dir():
            raise BagError(f'{self.path}: parent directory {self.path.parent} does not exist')
        try:
            self.path.mkdir()
        except OSError as exc:
            raise BagError(f'{self.path}: cannot create the bag directory: {exc}') from exc
        self.mcap_path = self.path / _mcap_name(self.path)
        self._file = _UnbufferedFile(self.mcap_path)
        compression_type = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                            'none': CompressionType.NONE, '': CompressionType.NONE}[compression]
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=compression_type)
        self._writer.start(profile='ros2', library=LIBRARY)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.topics: dict[str, TopicInfo] = {}
        self._counts: dict[int, int] = {}
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        self.bytes_written = 0
        self._max_interval_ns = None if max_chunk_interval_s is None else int(max_chunk_interval_s * 1e9)
        self._last_flush = time.monotonic_ns()
        self._pending = 0
        self.closed = False

    def add_topic(self, name: str, type_name: str, qos_profiles: list[dict] | None = None,
                  type_hash: str | None = None, definition: str | None = None) -> int:
        """Register a topic (schema + channel); returns its channel id. Unknown .msg -> empty schema."""
        if name in self._channels:
            return self._channels[name]
        type_name = definitions.normalize_type(type_name)
        encoding = 'ros2msg'
        if definition is None:
            try:
                definition = definitions.full_definition(type_name)
            except definitions.DefinitionNotFoundError:
                definition, encoding = '', ''   # as rosbag2 does for types it cannot resolve
        if type_hash is None:
            type_hash = definitions.type_hash(type_name)
        if type_name not in self._schemas:
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding=encoding, data=definition.encode())
        profiles = list(qos_profiles) if qos_profiles is not None else [qos_profile()]
        channel_id = self._writer.register_channel(
            topic=name, message_encoding='cdr', schema_id=self._schemas[type_name],
            metadata={'offered_qos_profiles': qos_to_yaml(profiles), 'topic_type_hash': type_hash})
        self._channels[name] = channel_id
        self._counts[channel_id] = 0
        self.topics[name] = TopicInfo(name, type_name, profiles, type_hash, 0, encoding)
        return channel_id

    def channel_id(self, topic: str) -> int:
        return self._channels[topic]

    def write(self, channel_id: int, data: bytes, log_time: int, publish_time: int | None = None,
              sequence: int = 0) -> None:
        """Append one serialized (CDR) message; times in ns."""
        self._writer.add_message(channel_id=channel_id, log_time=log_time, data=data,
                                 publish_time=log_time if publish_time is None else publish_time,
                                 sequence=sequence)
        self._counts[channel_id] += 1
        self.bytes_written += len(data)
        if self.start_ns is None or log_time < self.start_ns:
            self.start_ns = log_time
        if self.end_ns is None or log_time > self.end_ns:
            self.end_ns = log_time
        self._pending += 1
        if self._max_interval_ns is not None and (self._pending & 63) == 0:
            self.maybe_flush()

    def maybe_flush(self) -> None:
        """Finish the current chunk if it is older than max_chunk_interval_s (bounds loss on SIGKILL)."""
        if self._pending and self._max_interval_ns is not None:
            now = time.monotonic_ns()
            if now - self._last_flush >= self._max_interval_ns:
                self._writer.flush()
                self._last_flush = now
                self._pending = 0

    def metadata(self, custom_data: dict[str, str] | None = None) -> dict:
        """The rosbag2_bagfile_information dict for what was written so far."""
        by_id = {cid: name for name, cid in self._channels.items()}
        for cid, count in self._counts.items():
            self.topics[by_id[cid]].message_count = count
        return build_metadata(self.mcap_path.name, list(self.topics.values()),
                              self.start_ns or 0, (self.end_ns or 0) - (self.start_ns or 0),
                              custom_data)

    def close(self, custom_data: dict[str, str] | None = None) -> dict:
        """Finalise: last chunk, rosbag2 metadata record, summary, index, footer; then metadata.yaml."""
        if self.closed:
            return self.metadata(custom_data)
        info = self.metadata(custom_data)
        self._writer.add_metadata('rosbag2', {'serialized_metadata': yaml.safe_dump(
            info['rosbag2_bagfile_information'], sort_keys=False)})
        self._writer.finish()
        self._file.close()
        write_metadata_file(self.path, info)
        self.closed = True
        return info


def build_metadata(mcap_name: str, topics: list[TopicInfo], start_ns: int, duration_ns: int,
                   custom_data: dict[str, str] | None = None) -> dict:
    total = sum(t.message_count for t in topics)
    return {'rosbag2_bagfile_information': {
        'version': METADATA_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': int(duration_ns)},
        'starting_time': {'nanoseconds_since_epoch': int(start_ns)},
        'message_count': total,
        'topics_with_message_count': [
            {'topic_metadata': {'name': t.name, 'type': t.type, 'serialization_format': 'cdr',
                                'offered_qos_profiles': t.qos_profiles,
                                'type_description_hash': t.type_hash},
             'message_count': t.message_count} for t in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [mcap_name],
        'files': [{'path': mcap_name, 'starting_time': {'nanoseconds_since_epoch': int(start_ns)},
                   'duration': {'nanoseconds': int(duration_ns)}, 'message_count': total}],
        'custom_data': {str(k): str(v) for k, v in (custom_data or {}).items()},
        'ros_distro': ROS_DISTRO,
    }}


def write_metadata_file(bag_dir: Path, info: dict) -> None:
    tmp = bag_dir / (METADATA_FILE + '.tmp')
    tmp.write_text(yaml.safe_dump(info, sort_keys=False, default_flow_style=False))
    os.replace(tmp, bag_dir / METADATA_FILE)


#: custom_data key: why the run was stopped for mixed data (run_sim.sh after GraphGuard tripped); analysis refuses it
MIXED_KEY = 'affine_nh.mixed'


def mark_mixed(bag_dir: str | os.PathLike, reason: str) -> None:
    """Write into a finalised bag's metadata.yaml that its run was stopped for mixed data, and why."""
    meta = yaml.safe_load((Path(bag_dir) / METADATA_FILE).read_text())
    info = meta['rosbag2_bagfile_information']
    info['custom_data'] = dict(info.get('custom_data') or {}, **{MIXED_KEY: reason})
    write_metadata_file(Path(bag_dir), meta)


# -------------------------------------------------------------------------------------- reading

def _check_magic(path: Path) -> None:
    try:
        with open(path, 'rb') as f:
            head = f.read(8)
    except OSError as exc:
        raise BagError(f'{path}: cannot open: {exc.strerror}') from exc
    if len(head) < 8:
        raise BagError(f'{path}: file is empty or truncated ({len(head)} bytes; an MCAP file starts '
                       'with an 8-byte magic)')
    if head != MCAP_MAGIC:
        raise BagError(f'{path}: not an MCAP file (it does not start with the MCAP magic)')


def recording_mcap(bag_dir: Path) -> Path | None:
    """The .mcap of a directory that looks like a bag (one .mcap, besides only metadata.yaml and what a
    recorder or repair leaves), else None: /tmp with a stray .mcap in it is not a bag."""
    try:
        entries = list(bag_dir.iterdir())
    except OSError:
        return None
    mcaps = [p for p in entries if p.suffix == '.mcap' and p.is_file()]
    others = [p for p in entries if p not in mcaps and not p.name.startswith(METADATA_FILE)
              and not p.name.endswith('.damaged')]
    return mcaps[0] if len(mcaps) == 1 and not others else None


def _not_finished_hint(bag_dir: Path) -> str:
    mcap = recording_mcap(bag_dir)
    if mcap is not None:
        return f'; the recording did not finish (killed?): run `scripts/bag.sh repair {bag_dir}`'
    mcaps = sorted(p.name for p in bag_dir.glob('*.mcap'))
    if mcaps:
        return (f': not a bag directory (it holds other files besides {", ".join(mcaps[:3])}'
                f'{"..." if len(mcaps) > 3 else ""}); give the bag directory or the .mcap file itself')
    return '; and it holds no .mcap file either: this is not a bag' + _inner_bag_hint(bag_dir)


def _inner_bag_hint(path: Path) -> str:
    """'; did you mean RUN/bag?' for the output directory of a run (which holds the bag as bag/)."""
    inner = sorted(p.parent for p in path.glob(f'*/{METADATA_FILE}'))
    return f'; did you mean {inner[0]}?' if inner else ''


def _has_footer(path: Path) -> bool:
    size = path.stat().st_size
    if size < 8 + 8 + 29:
        return False
    with open(path, 'rb') as f:
        f.seek(size - 8)
        return f.read(8) == MCAP_MAGIC


class BagReader:
    """Reads a bag directory (or a bare .mcap file) of ours or any rosbag2 mcap bag."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f'{self.path}: no such bag (neither a bag directory nor an .mcap file)')
        self.metadata: dict | None = None
        if self.path.is_dir():
            meta_path = self.path / METADATA_FILE
            if not meta_path.is_file():
                raise BagError(f'{self.path}: missing {METADATA_FILE}{_not_finished_hint(self.path)}')
            try:
                meta = yaml.safe_load(meta_path.read_text())
                self.metadata = meta['rosbag2_bagfile_information']
                files = self.metadata['relative_file_paths']
            except (yaml.YAMLError, KeyError, TypeError) as exc:
                raise BagError(f'{meta_path}: not a rosbag2 metadata file ({type(exc).__name__}: '
                               f'{str(exc).splitlines()[0] if str(exc) else exc}); `scripts/bag.sh repair {self.path}` '
                               'rewrites it from the .mcap (keeping this one as metadata.yaml.damaged)') from exc
            if self.metadata.get('storage_identifier') != 'mcap':
                raise BagError(f'{meta_path}: storage_identifier is '
                               f'{self.metadata.get("storage_identifier")!r}; only mcap bags are supported')
            if len(files) != 1:
                raise BagError(f'{meta_path}: {len(files)} storage files; only single-file bags are supported')
            self.mcap_path = self.path / files[0]
            if not self.mcap_path.is_file():
                raise BagError(f'{meta_path}: names {files[0]}, which is missing from {self.path}')
        else:
            self.mcap_path = self.path
        _check_magic(self.mcap_path)
        if not _has_footer(self.mcap_path):
            raise BagError(f'{self.mcap_path}: truncated: no MCAP footer (the writer was killed or the '
                           f'file was cut); run `scripts/bag.sh repair {self.path}` to recover its complete chunks')
        try:
            with open(self.mcap_path, 'rb') as f:
                reader = make_reader(f, validate_crcs=True)
                self.header = reader.get_header()
                self.summary = reader.get_summary()
                self._metadata_records = {m.name: m.metadata for m in reader.iter_metadata()}
        except (McapError, ValueError, EOFError, KeyError, OSError) as exc:
            raise BagError(f'{self.mcap_path}: corrupt MCAP ({type(exc).__name__}: {exc}); '
                           f'`scripts/bag.sh repair {self.path}` may recover the complete chunks') from exc
        if self.summary is None:
            raise BagError(f'{self.mcap_path}: no summary section (not finalised); run '
                           f'`scripts/bag.sh repair {self.path}`')
        if self.header.profile != 'ros2':
            raise BagError(f'{self.mcap_path}: foreign MCAP: profile {self.header.profile!r}, '
                           "expected 'ros2' (a ROS 2 bag)")
        self.topics: dict[str, TopicInfo] = {}
        stats = self.summary.statistics
        for channel in self.summary.channels.values():
            schema = self.summary.schemas.get(channel.schema_id)
            self.topics[channel.topic] = TopicInfo(
                name=channel.topic, type=schema.name if schema else '',
                qos_profiles=qos_from_yaml(channel.metadata.get('offered_qos_profiles', '')),
                type_hash=channel.metadata.get('topic_type_hash', ''),
                message_count=stats.channel_message_counts.get(channel.id, 0) if stats else 0,
                schema_encoding=schema.encoding if schema else '')
        self._decoders: dict[int, Any] = {}

    @property
    def custom_data(self) -> dict[str, str]:
        if self.metadata and isinstance(self.metadata.get('custom_data'), dict):
            return self.metadata['custom_data']
        return {}

    @property
    def start_ns(self) -> int:
        stats = self.summary.statistics
        return stats.message_start_time if stats else 0

    @property
    def end_ns(self) -> int:
        stats = self.summary.statistics
        return stats.message_end_time if stats else 0

    def _decoder(self, channel: Channel, schema: Schema | None):
        decoder = self._decoders.get(channel.id)
        if decoder is None:
            from mcap_ros2._dynamic import generate_dynamic
            if schema is None or schema.encoding != 'ros2msg' or not schema.data:
                raise BagError(f'{self.mcap_path}: topic {channel.topic}: unknown schema '
                               f'({"none" if schema is None else repr(schema.name)} with encoding '
                               f'{"-" if schema is None else repr(schema.encoding)}; need ros2msg text)')
            if channel.message_encoding != 'cdr':
                raise BagError(f'{self.mcap_path}: topic {channel.topic}: message encoding '
                               f'{channel.message_encoding!r}, expected cdr')
            try:
                decoders = generate_dynamic(schema.name, schema.data.decode())
                decoder = decoders[schema.name]
            except Exception as exc:  # mcap_ros2 raises bare exceptions on unparsable text
                raise BagError(f'{self.mcap_path}: topic {channel.topic}: cannot parse schema '
                               f'{schema.name!r} ({type(exc).__name__}: {exc})') from exc
            self._decoders[channel.id] = decoder
        return decoder

    def messages(self, topics: Iterable[str] | None = None, decode: bool = False
                 ) -> Iterator[tuple[str, int, int, Any]]:
        """Yield (topic, log_time ns, publish_time ns, CDR bytes or decoded message) in log-time order."""
        wanted = None if topics is None else set(topics)
        try:
            with open(self.mcap_path, 'rb') as f:
                reader = make_reader(f, validate_crcs=True)
                for schema, channel, message in reader.iter_messages(
                        topics=None if wanted is None else list(wanted), log_time_order=True):
                    if decode:
                        try:
                            payload = self._decoder(channel, schema)(message.data)
                        except BagError:
                            raise
                        except Exception as exc:
                            raise BagError(f'{self.mcap_path}: topic {channel.topic}: message at log '
                                           f'time {message.log_time} does not decode as {schema.name} '
                                           f'({type(exc).__name__}: {exc})') from exc
                    else:
                        payload = message.data
                    yield channel.topic, message.log_time, message.publish_time, payload
        except BagError:
            raise
        except (McapError, ValueError, EOFError, KeyError, OSError) as exc:
            raise BagError(f'{self.mcap_path}: corrupt MCAP data ({type(exc).__name__}: {exc}); '
                           f'`scripts/bag.sh repair {self.path}` may recover the complete chunks') from exc

    def info(self) -> dict:
        """Topics, types, counts, rates, duration and lost-message counts (from custom_data)."""
        duration = (self.end_ns - self.start_ns) * 1e-9
        lost = {}
        try:
            lost = json.loads(self.custom_data.get('affine_nh.lost', '{}'))
        except ValueError:
            pass
        topics = []
        for t in sorted(self.topics.values(), key=lambda t: t.name):
            rate = (t.message_count - 1) / duration if duration > 0 and t.message_count > 1 else 0.0
            topics.append({'name': t.name, 'type': t.type, 'count': t.message_count,
                           'rate_hz': rate, 'lost': int(lost.get(t.name, 0)),
                           'schema': t.schema_encoding or 'unknown',
                           'qos': t.qos_profiles[0] if t.qos_profiles else None})
        return {'path': str(self.path), 'file': str(self.mcap_path),
                'size_bytes': self.mcap_path.stat().st_size, 'start_ns': self.start_ns,
                'duration_s': duration, 'message_count': sum(t['count'] for t in topics),
                'chunks': self.summary.statistics.chunk_count if self.summary.statistics else 0,
                'compression': sorted({c.compression or 'none' for c in self.summary.chunk_indexes}),
                'topics': topics, 'lost_total': sum(t['lost'] for t in topics),
                'custom_data': self.custom_data, 'has_metadata_yaml': self.metadata is not None,
                'mixed': self.custom_data.get(MIXED_KEY) or None}


def format_info(info: dict) -> str:
    """Human-readable `bag.sh info` text."""
    lines = [f'Bag:          {info["path"]}',
             *([f'MIXED:        the run was stopped for mixed data ({info["mixed"]}); scripts/analyze.sh '
                'refuses this bag'] if info.get('mixed') else []),
             f'File:         {info["file"]} ({info["size_bytes"] / 1024:.1f} KiB, '
             f'{info["chunks"]} chunks, compression {",".join(info["compression"]) or "none"})',
             f'Duration:     {info["duration_s"]:.3f} s (wall clock, log time)',
             *([f'Simulated:    {info["simulated_s"]:.3f} s (from {info["simulated_from"]}; '
                f'{info["simulated_s"] / info["duration_s"]:.3g} simulated s per wall s)']
               if info.get('simulated_s') is not None and info['duration_s'] > 0 else []),
             f'Messages:     {info["message_count"]}',
             f'Lost:         {info["lost_total"]}',
             'Topics:']
    width = max([len(t['name']) for t in info['topics']] + [5])
    twidth = max([len(t['type']) for t in info['topics']] + [4])
    for t in info['topics']:
        qos = t['qos']
        qtxt = f'{qos["reliability"]}/{qos["durability"]}' if qos else '-'
        schema = '' if t['schema'] == 'ros2msg' else f'  schema: {t["schema"]}'
        sim_rate = t.get('rate_per_simulated_s')
        sim = f' {sim_rate:>9.2f}/sim s' if sim_rate is not None else ''
        lines.append(f'  {t["name"]:<{width}}  {t["type"]:<{twidth}}  {t["count"]:>8} msgs  '
                     f'{t["rate_hz"]:>9.2f} Hz{sim}  lost {t["lost"]}  qos {qtxt}{schema}')
    for key, value in sorted(info['custom_data'].items()):
        if key not in ('affine_nh.lost', MIXED_KEY):
            text = str(value).replace('\n', ' ')
            lines.append(f'custom_data {key}: {text[:150]}{"..." if len(text) > 150 else ""}')
    return '\n'.join(lines)


# --------------------------------------------------------------------------------------- repair

@dataclass
class DroppedChunk:
    """A chunk that repair could not read: where it was, its log-time span and, when the chunk's message
    index could be read, how many messages per topic it held."""
    index: int                        # position among the file's chunks, from 0
    offset: int                       # byte offset of the chunk record
    start_ns: int | None
    end_ns: int | None
    counts: dict[str, int] | None     # per topic, from the message index; None: unknown
    error: str

    def describe(self, bag_start_ns: int | None = None) -> str:
        span = 'log time unknown'
        if self.start_ns is not None and self.end_ns is not None:
            span = f'log time {self.start_ns} .. {self.end_ns} ns'
            if bag_start_ns is not None:
                span += f' ({(self.start_ns - bag_start_ns) * 1e-9:.3f} .. {(self.end_ns - bag_start_ns) * 1e-9:.3f} s)'
        counts = ('messages per topic unknown (no readable message index)' if self.counts is None else
                  ', '.join(f'{topic}: {n}' for topic, n in sorted(self.counts.items())) or 'no messages')
        return f'chunk {self.index} at byte {self.offset}, {span}: {self.error}; {counts}'


@dataclass
class Scan:
    """What a record-by-record reading of an MCAP file found (see scan_mcap)."""
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: dict[str, dict] = field(default_factory=dict)
    chunks: int = 0                   # chunks read intact
    dropped: list[DroppedChunk] = field(default_factory=list)
    stopped: str = ''                 # why reading ended before the data section did ('' = it did not)
    summary_readable: bool = False
    index_damage: list[str] = field(default_factory=list)   # message indexes that do not match their chunk

    @property
    def damaged(self) -> bool:
        return bool(self.dropped or self.stopped or self.index_damage)

    def describe(self, bag_start_ns: int | None = None) -> str:
        return '; '.join([d.describe(bag_start_ns) for d in self.dropped] + self.index_damage
                         + ([self.stopped] if self.stopped else []))


_RECORD_HEAD = 9                      # opcode (1 byte) + record length (8 bytes)


def _read_record(f, offset: int, size: int):
    """(opcode, content bytes) of the record at `offset`, or raise ValueError when its framing is cut."""
    f.seek(offset)
    head = f.read(_RECORD_HEAD)
    if len(head) < _RECORD_HEAD:
        raise ValueError(f'file ends inside a record header at byte {offset}')
    length = int.from_bytes(head[1:], 'little')
    if offset + _RECORD_HEAD + length > size:
        raise ValueError(f'record at byte {offset} (opcode 0x{head[0]:02x}) claims {length} bytes, past the end '
                         f'of the file ({size} bytes): truncated or damaged')
    return head[0], f.read(length)


def _parse(record_type, content: bytes):
    from io import BytesIO
    from mcap.data_stream import ReadDataStream
    stream = ReadDataStream(BytesIO(content))
    return record_type.read(stream, len(content)) if record_type is Message else record_type.read(stream)


def _index_counts(f, size: int, offsets: dict[int, int], channels: dict[int, Channel]) -> dict[str, int] | None:
    """Messages per topic of one chunk, from its MessageIndex records (None when one is unreadable)."""
    from mcap.opcode import Opcode
    from mcap.records import MessageIndex
    counts: dict[str, int] = {}
    try:
        for channel_id, offset in offsets.items():
            opcode, content = _read_record(f, offset, size)
            if opcode != Opcode.MESSAGE_INDEX:
                return None
            index = _parse(MessageIndex, content)
            topic = channels[channel_id].topic if channel_id in channels else f'channel {channel_id}'
            counts[topic] = counts.get(topic, 0) + len(index.records)
    except Exception:  # noqa: BLE001 - a damaged index: the counts are unknown, nothing else is lost
        return None
    return counts


def _check_message_index(scan: Scan, chunk: dict, offset: int, content: bytes) -> None:
    """A MessageIndex after a chunk must list exactly that chunk's messages of its channel (no CRC guards
    it: a damaged one misleads readers that seek by it)."""
    from mcap.records import MessageIndex
    try:
        index = _parse(MessageIndex, content)
        ok = sorted(t for t, _ in index.records) == sorted(chunk.get(index.channel_id, [None]))
    except Exception:  # noqa: BLE001
        ok = False
    if not ok:
        scan.index_damage.append(f'the message index at byte {offset} does not match chunk {chunk["number"]} '
                                 '(its messages are intact; repair rewrites the index)')


def scan_mcap(path: Path, on_message=None) -> Scan:
    """Read every record of an MCAP file in file order, each framed by its own length, and validate every
    chunk's CRC.  A chunk that does not read is listed in ``dropped`` and skipped: reading goes on with
    the records after it.  Where the framing itself is broken, the chunks the summary's index lists
    beyond that point are read from their offsets.  ``on_message(channel, schema, message)`` gets each message
    of the intact chunks (and top-level messages), in file order."""
    from mcap.opcode import Opcode
    from mcap.records import Chunk
    from mcap.stream_reader import breakup_chunk
    scan = Scan()
    size = path.stat().st_size
    with open(path, 'rb') as f:
        summary = None
        try:
            summary = make_reader(f, validate_crcs=True).get_summary()
        except Exception:  # noqa: BLE001 - damaged or missing summary: the records alone are read
            summary = None
        scan.summary_readable = summary is not None
        if summary is not None:     # definitions of every channel, even when their first chunk is lost
            scan.schemas.update(summary.schemas)
            scan.channels.update(summary.channels)
        index_by_offset = {} if summary is None else {c.chunk_start_offset: c for c in summary.chunk_indexes}
        done_offsets = set()

        def emit(record):
            if isinstance(record, Schema):
                scan.schemas.setdefault(record.id, record)
            elif isinstance(record, Channel):
                scan.channels.setdefault(record.id, record)
            elif isinstance(record, Message) and on_message is not None:
                channel = scan.channels.get(record.channel_id)
                on_message(channel, None if channel is None else scan.schemas.get(channel.schema_id), record)

        def read_chunk(number: int, offset: int, content: bytes | None, error: str = '') -> None:
            done_offsets.add(offset)
            chunk, index = None, index_by_offset.get(offset)
            if not error:
                try:
                    chunk = _parse(Chunk, content)
                    records = breakup_chunk(chunk, validate_crc=True)
                except Exception as exc:  # noqa: BLE001 - CRC, zstd, struct errors: the chunk is lost
                    error = f'{type(exc).__name__}: {exc}'
            if error:
                start = index.message_start_time if index else (chunk.message_start_time if chunk else None)
                end = index.message_end_time if index else (chunk.message_end_time if chunk else None)
                counts = _index_counts(f, size, index.message_index_offsets, scan.channels) if index else None
                scan.dropped.append(DroppedChunk(number, offset, start, end, counts, error))
                last_chunk.clear()   # its message indexes describe a lost chunk
                return
            scan.chunks += 1
            last_chunk.clear()
            last_chunk['number'] = number
            for record in records:
                emit(record)
                if isinstance(record, Message):
                    last_chunk.setdefault(record.channel_id, []).append(record.log_time)

        last_chunk: dict = {}    # the last intact chunk: its number and {channel id: log times}
        offset, number = 8, 0
        while True:
            try:
                opcode, content = _read_record(f, offset, size)
            except ValueError as exc:
                scan.stopped = str(exc)
                break
            if opcode == Opcode.CHUNK:
                read_chunk(number, offset, content)
                number += 1
            elif opcode in (Opcode.DATA_END, Opcode.FOOTER):
                break
            elif opcode == Opcode.MESSAGE_INDEX and last_chunk:
                _check_message_index(scan, last_chunk, offset, content)
            elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE, Opcode.METADATA):
                record_type = {Opcode.SCHEMA: Schema, Opcode.CHANNEL: Channel, Opcode.MESSAGE: Message,
                               Opcode.METADATA: Metadata}[opcode]
                try:
                    record = _parse(record_type, content)
                except Exception as exc:  # noqa: BLE001
                    scan.stopped = f'unreadable {record_type.__name__} record at byte {offset}: {exc}'
                    break
                if isinstance(record, Metadata):
                    scan.metadata[record.name] = record.metadata
                else:
                    emit(record)
            elif opcode not in set(Opcode):
                scan.stopped = f'no MCAP record at byte {offset} (opcode 0x{opcode:02x}): damaged framing'
                break
            offset += _RECORD_HEAD + len(content)
        if scan.stopped and index_by_offset:   # the index knows where the remaining chunks are
            for chunk_offset, index in sorted(index_by_offset.items()):
                if chunk_offset <= offset or chunk_offset in done_offsets:
                    continue
                number = sum(1 for o in index_by_offset if o < chunk_offset)
                try:
                    opcode, content = _read_record(f, chunk_offset, size)
                    problem = '' if opcode == Opcode.CHUNK else f'no chunk record at byte {chunk_offset}'
                except ValueError as exc:
                    content, problem = None, str(exc)
                read_chunk(number, chunk_offset, content, problem)
            if summary is not None:
                scan.stopped = ''           # every chunk the index lists was tried
    return scan


def damage_message(reader: 'BagReader', bag, scan: Scan) -> str:
    """What `bag.sh info` (and every reader of a damaged bag: analyze.sh, replay.sh) says of a damaged bag."""
    return (f'{reader.mcap_path}: damaged: {scan.describe(reader.start_ns)}. `scripts/bag.sh repair {bag}` drops what is '
            f'damaged, keeps every intact chunk and keeps the original beside the repaired bag')


def require_intact(reader: 'BagReader', bag) -> Scan:
    """The Scan of the reader's MCAP file; BagError (damage_message) when a chunk or an index is damaged."""
    scan = scan_mcap(reader.mcap_path)
    if scan.damaged:
        raise BagError(damage_message(reader, bag, scan))
    return scan


@dataclass
class RepairResult:
    bag: Path
    messages: int
    chunks: int
    topics: dict[str, int]
    original: Path | None
    error: str                        # why reading ended early ('' when the whole file was read)
    dropped: list[DroppedChunk] = field(default_factory=list)
    start_ns: int | None = None
    kept: list[Path] = field(default_factory=list)   # the damaged originals, kept beside the repaired bag
    index_damage: list[str] = field(default_factory=list)


def _source_mcap(path: Path) -> Path:
    if path.is_dir():
        mcap = recording_mcap(path)
        if mcap is None:
            raise BagError(f'{path}: not a bag directory (a bag directory holds one .mcap file and its '
                           f'metadata.yaml); nothing to repair'
                           + ('; to repair a lone .mcap file, give its path' if any(path.glob('*.mcap')) else '')
                           + _inner_bag_hint(path))
        return mcap
    if path.is_file():
        return path
    raise BagError(f'{path}: no such bag')


def damage(path: str | os.PathLike) -> list[DroppedChunk]:
    """The chunks of a bag whose data does not read (CRC, compression), found by reading every chunk."""
    return scan_mcap(_source_mcap(Path(path))).dropped


def repair(path: str | os.PathLike, out: str | os.PathLike | None = None) -> RepairResult:
    """Rewrite a killed, truncated or damaged recording into a complete bag (summary, index, metadata.yaml).

    Every intact chunk is kept; a chunk that does not read is dropped and reported (``dropped``). In
    place (default): the damaged file is kept as ``<file>.damaged`` (and its metadata.yaml as
    ``metadata.yaml.damaged``) and a complete ``<name>_0.mcap`` plus ``metadata.yaml`` are written in the
    bag directory. With ``out`` (default for a lone .mcap file that is not in a bag directory:
    ``<stem>_repaired/``), a new bag directory is written instead and the input is left untouched.
    """
    path = Path(path)
    source = _source_mcap(path)
    _check_magic(source)
    complete = _has_footer(source) and (not path.is_dir() or (path / METADATA_FILE).is_file())
    if complete:
        try:
            BagReader(path)
        except BagError:
            complete = False
    if complete:   # a finalised bag: repair only if a chunk is damaged
        found = scan_mcap(source)
        if not found.damaged:
            raise BagError(f'{path}: already complete (metadata.yaml, summary, index and every chunk read); '
                           'nothing to repair')
    if out is None and path.is_file() and recording_mcap(path.parent) != path:
        out = path.with_name(f'{path.stem}_repaired')   # a lone .mcap among other files: a new bag beside it
    if out is not None and Path(out).exists():
        raise BagError(f'{out}: already exists; repair writes a new bag (choose another --out)')
    if out is None:
        bag_dir = source.parent if path.is_file() else path
        target = bag_dir / f'{bag_dir.name}.repairing'
        final_dir, original = bag_dir, source.with_name(source.name + '.damaged')
        for kept in (original, bag_dir / (METADATA_FILE + '.damaged'), target):
            if kept.exists():
                raise BagError(f'{kept}: exists from an earlier repair; move it away first')
    else:
        target = Path(out)
        final_dir, original = target, None
    writer: BagWriter | None = None
    ids: dict[int, int] = {}
    counts: dict[str, int] = {}
    start = [None]

    def on_message(channel, schema, message) -> None:
        if channel is None:   # its channel record was in a lost chunk
            return
        if message.channel_id not in ids:
            ids[message.channel_id] = writer.add_topic(
                channel.topic, schema.name if schema else 'unknown/msg/Unknown',
                qos_from_yaml(channel.metadata.get('offered_qos_profiles', '')) or None,
                channel.metadata.get('topic_type_hash', ''), definition=schema.data.decode() if schema else '')
        writer.write(ids[message.channel_id], message.data, message.log_time, message.publish_time,
                     message.sequence)
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
        if start[0] is None or message.log_time < start[0]:
            start[0] = message.log_time

    writer = BagWriter(target, max_chunk_interval_s=None)
    try:
        found = scan_mcap(source, on_message=on_message)
    except BaseException:
        writer.close()
        _remove_bag(target)
        raise
    if not counts:
        writer.close()
        _remove_bag(target)
        why = '; '.join([d.describe() for d in found.dropped] + ([found.stopped] if found.stopped else []))
        raise BagError(f'{source}: no message could be recovered ({why or "the file holds no message"})')
    saved_custom = _saved_custom_data(path, found)
    chunks_text = f'{sum(counts.values())} messages from {found.chunks} intact chunks'
    if found.dropped:
        chunks_text += f'; dropped {len(found.dropped)} damaged chunk(s): ' + ' | '.join(
            d.describe(start[0]) for d in found.dropped)
    if found.index_damage:
        chunks_text += '; rewrote damaged message indexes: ' + ' | '.join(found.index_damage)
    saved_custom['affine_nh.repaired'] = chunks_text + (f'; stopped at: {found.stopped}' if found.stopped else '')
    writer.close(saved_custom)
    kept = []
    if out is None:
        os.replace(source, original)
        kept.append(original)
        if (final_dir / METADATA_FILE).is_file():
            os.replace(final_dir / METADATA_FILE, final_dir / (METADATA_FILE + '.damaged'))
            kept.append(final_dir / (METADATA_FILE + '.damaged'))
        new_mcap = target / _mcap_name(target)
        os.replace(new_mcap, final_dir / source.name)
        info = yaml.safe_load((target / METADATA_FILE).read_text())
        info['rosbag2_bagfile_information']['relative_file_paths'] = [source.name]
        info['rosbag2_bagfile_information']['files'][0]['path'] = source.name
        write_metadata_file(final_dir, info)
        (target / METADATA_FILE).unlink()
        target.rmdir()
    return RepairResult(final_dir, sum(counts.values()), found.chunks, counts, original, found.stopped,
                        found.dropped, start[0], kept, found.index_damage)


def _remove_bag(bag_dir: Path) -> None:
    for child in bag_dir.iterdir():
        child.unlink()
    bag_dir.rmdir()


def _saved_custom_data(path: Path, scan: Scan) -> dict:
    """custom_data of the recording: from its rosbag2 metadata record, else from its metadata.yaml."""
    texts = [scan.metadata.get('rosbag2', {}).get('serialized_metadata', '')]
    meta_path = path / METADATA_FILE if path.is_dir() else None
    if meta_path is not None and meta_path.is_file():
        try:
            texts.append(yaml.safe_dump((yaml.safe_load(meta_path.read_text()) or {})
                                        .get('rosbag2_bagfile_information') or {}))
        except (yaml.YAMLError, AttributeError, OSError):
            pass
    for text in texts:
        try:
            saved = yaml.safe_load(text) or {}
            if isinstance(saved, dict) and isinstance(saved.get('custom_data'), dict):
                return {str(k): str(v) for k, v in saved['custom_data'].items()}
        except yaml.YAMLError:
            continue
    return {}
