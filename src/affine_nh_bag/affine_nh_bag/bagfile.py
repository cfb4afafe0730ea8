"""Bags in the layout Jazzy's rosbag2 writes with its mcap storage plugin: write, read, inspect.

A bag is a directory ``<name>/`` holding ``metadata.yaml`` (rosbag2_bagfile_information, version 9)
and ``<name>_0.mcap`` (profile ``ros2``, ``ros2msg`` schemas with the complete definition text,
``cdr`` channels carrying ``offered_qos_profiles``, zstd chunks, summary and index). The same
library serves the recorder node, the offline ``simulate.sh --bag`` path (no rclpy here), the
replay node, ``bag.sh info`` and the analysis (repair.py rewrites a damaged bag). Every failure is a
:class:`BagError` whose message names the file and the problem.
"""

from __future__ import annotations

import fcntl
import json
import os
import stat
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator

import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Schema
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
    so after a SIGKILL the file holds every chunk completed before it. While open, the file holds an
    exclusive flock (see writer_pid): readers and repair know it is being written.
    """

    def __init__(self, path: Path):
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self._pos = 0
        _lock_for_writing(self._fd)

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


def _lock_for_writing(fd: int) -> None:
    """Hold an exclusive flock on the file being written; the kernel drops it when the fd closes or the
    process dies (SIGKILL included). A reader's test (writer_pid) holds a shared lock for microseconds."""
    for _ in range(200):
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return
        except BlockingIOError:
            time.sleep(0.005)
        except OSError:   # a file system without flock: written unlocked, as before
            return


def writer_pid(mcap: Path) -> int | None:
    """The pid of the live process that writes this .mcap (holds the writer's lock), 0 when its pid is
    unknown, None when no process writes it."""
    try:
        fd = os.open(mcap, os.O_RDONLY | os.O_NONBLOCK)   # (non-blocking: a FIFO given as a bag never hangs)
    except OSError:
        return None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            return None
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return _flock_holder(fd)
    except OSError:
        return None
    finally:
        os.close(fd)   # (drops the shared lock taken above)
    return None


def _flock_holder(fd: int) -> int:
    """The pid /proc/locks gives for the exclusive flock on fd's file (0 when not found)."""
    st = os.fstat(fd)
    key = f'{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}'
    try:
        with open('/proc/locks') as f:
            for line in f:    # '1: FLOCK  ADVISORY  WRITE 9404 fe:00:2187649 0 EOF' ('->' marks a waiter)
                parts = line.split()
                if len(parts) > 5 and parts[1] == 'FLOCK' and parts[3] == 'WRITE' and parts[5] == key:
                    return int(parts[4])
    except (OSError, ValueError):
        pass
    return 0


def refuse_if_live(path: Path, mcaps: Iterable[Path]) -> None:
    """BagError when one of these files is being written right now (a recording in progress)."""
    for mcap in mcaps:
        pid = writer_pid(mcap)
        if pid is None:
            continue
        name = ''
        try:
            name = ', ' + Path(f'/proc/{pid}/comm').read_text().strip() if pid else ''
        except OSError:
            pass
        raise BagError(f'{path}: being recorded now (recorder pid {pid or "unknown"}{name}): {mcap.name} is '
                       'still being written, so it is neither complete nor damaged; wait until the recording '
                       'ends (stopping its recorder with Ctrl-C or SIGTERM finalises the bag), then run this again')


def _bag_mcaps(path: Path) -> list[Path]:
    """The .mcap files a bag path stands for: itself, or those in the directory."""
    return sorted(path.glob('*.mcap')) if path.is_dir() else [path]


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
        try:
            self._writer.finish()
            write_metadata_file(self.path, info)   # before the fd (and its lock) goes: never seen half-done
        finally:
            self._file.close()
            self.closed = True
        return info

    def abort(self) -> None:
        """Close the file without finishing it (after a write failed, e.g. a full disk)."""
        if not self.closed:
            self.closed = True
            try:
                self._file.close()
            except OSError:
                pass


    def discard(self) -> None:
        """Close without finalising and remove the bag directory (an offline bag that cannot be finished)."""
        import shutil
        try:
            self._file.close()
        except OSError:
            pass
        shutil.rmtree(self.path, ignore_errors=True)
        self.closed = True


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

def _check_regular_file(path: Path) -> None:
    """BagError unless path is a readable regular file (the shared check: a FIFO is never opened)."""
    from affine_nh_core.errors import ConfigError
    from affine_nh_core.inputs import check_input_file, reason
    try:
        check_input_file(path, 'bag', max_bytes=None)
    except ConfigError as exc:
        raise BagError(f'bag {reason(exc)}') from None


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


#: suffix of the directory where repair writes the repaired bag (<bag>/<bag>.repairing/), renamed into place after
REPAIRING = '.repairing'


def recording_mcap(bag_dir: Path) -> Path | None:
    """The .mcap of a directory that looks like a bag (one .mcap, besides only metadata.yaml and what a
    recorder or repair leaves), else None: /tmp with a stray .mcap in it is not a bag."""
    try:
        entries = list(bag_dir.iterdir())
    except OSError:
        return None
    mcaps = [p for p in entries if p.suffix == '.mcap' and p.is_file()]
    others = [p for p in entries if p not in mcaps and not p.name.startswith(METADATA_FILE)
              and not p.name.endswith('.damaged') and p.name != f'{bag_dir.name}{REPAIRING}']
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


def _metadata_mismatch(meta: dict, stats, topics: dict) -> str | None:
    """How metadata.yaml's counts or time range differ from the .mcap's statistics (None: they agree)."""
    if stats is None:
        return None
    try:
        total = int(meta.get('message_count', stats.message_count))
        listed = {t['topic_metadata']['name']: int(t['message_count'])
                  for t in meta.get('topics_with_message_count') or []}
        start = int((meta.get('starting_time') or {}).get('nanoseconds_since_epoch', stats.message_start_time))
        duration = int((meta.get('duration') or {}).get('nanoseconds', stats.message_end_time - stats.message_start_time))
    except (KeyError, TypeError, ValueError, AttributeError):
        return None   # what does not read is left to the fields' own checks
    if total != stats.message_count:
        return f'{total} messages listed, the .mcap holds {stats.message_count}'
    for name, count in listed.items():
        actual = topics[name].message_count if name in topics else 0
        if count != actual:
            return f'{name}: {count} messages listed, the .mcap holds {actual}'
    if stats.message_count and (abs(start - stats.message_start_time) > 1e9
                                or abs(duration - (stats.message_end_time - stats.message_start_time)) > 1e9):
        return (f'time range listed {start * 1e-9:.3f} s + {duration * 1e-9:.3f} s, the .mcap\'s '
                f'{stats.message_start_time * 1e-9:.3f} s + {(stats.message_end_time - stats.message_start_time) * 1e-9:.3f} s')
    return None


def _repair_advice(mcap_path: Path, bag) -> str:
    """What repair can do for a truncated file: recover its complete chunks, or nothing when it was cut before
    the first one (bag.sh info once advised repair there, and repair then recovered nothing)."""
    from affine_nh_bag.repair import scan_mcap   # (repair imports this module)
    try:
        chunks = scan_mcap(mcap_path).chunks
    except Exception:  # noqa: BLE001 - an unreadable file: let repair say why
        chunks = 1
    if chunks == 0:
        return (f'it was cut before its first complete chunk ({mcap_path.stat().st_size} bytes): no message '
                'can be recovered from it, `scripts/bag.sh repair` included')
    return f'run `scripts/bag.sh repair {bag}` to recover its complete chunks'


class BagReader:
    """Reads a bag directory (or a bare .mcap file) of ours or any rosbag2 mcap bag."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f'{self.path}: no such bag (neither a bag directory nor an .mcap file)')
        refuse_if_live(self.path, _bag_mcaps(self.path))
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
            others = sorted(p.name for p in self.path.glob('*.mcap') if p.name != Path(files[0]).name)
            if others:   # which recording is meant? (two runs into one --out, or a copy): never pick one silently
                raise BagError(f'{self.path}: holds {", ".join(others)} besides {files[0]}, the file '
                               f'{METADATA_FILE} names: a bag directory holds one recording; move the other '
                               f'out (or give its path to read it alone)')
        else:
            self.mcap_path = self.path
        _check_regular_file(self.mcap_path)
        _check_magic(self.mcap_path)
        if not _has_footer(self.mcap_path):
            raise BagError(f'{self.mcap_path}: truncated: no MCAP footer (the writer was killed or the '
                           f'file was cut); {_repair_advice(self.mcap_path, self.path)}')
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
        problem = _metadata_mismatch(self.metadata, stats, self.topics) if self.metadata is not None else None
        if problem:
            kept = sorted(p.name for p in self.path.glob('*.damaged')) if self.path.is_dir() else []
            raise BagError(f'{self.path / METADATA_FILE}: does not describe {self.mcap_path.name} ({problem}; another '
                           f'run\'s, or the file was replaced while it was being recorded?); `scripts/bag.sh repair '
                           f'{self.path}` rewrites it from the .mcap (keeping this one as metadata.yaml.damaged)'
                           + (f'; the recording it describes may be in {", ".join(kept)}' if kept else ''))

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
