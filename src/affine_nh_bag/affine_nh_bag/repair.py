"""Damaged recordings: scan an MCAP file record by record (every chunk's CRC checked), report what does
not read (require_intact, damage_message), and repair: rewrite every intact chunk into a complete bag.
"""

from __future__ import annotations

import errno
import os
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata, Schema

from affine_nh_bag.bagfile import (METADATA_FILE, REPAIRING, BagError, BagReader, BagWriter, _bag_mcaps,
                                   MIXED_KEY, build_metadata,
                                   _check_magic, _has_footer, _inner_bag_hint, _mcap_name, qos_from_yaml,
                                   recording_mcap, refuse_if_live, write_metadata_file, writer_pid)


class RepairWriteError(BagError):
    """The repaired bag could not be written (a full disk, ...): a failure (exit 1), the input untouched."""
    exit_code = 1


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
    leftover: Path | None = None     # an earlier repair's unfinished output, removed first
    metadata_from: str = ''          # the complete .mcap metadata.yaml alone was rewritten from ('': a full repair)


def _source_mcap(path: Path) -> Path:
    if path.exists():
        refuse_if_live(path, _bag_mcaps(path))   # a recording in progress is not damaged: never move it aside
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
    elif out is None and path.is_dir():
        only_metadata = _rewrite_metadata_only(path, source)
        if only_metadata is not None:
            return only_metadata
    if out is None and path.is_file() and recording_mcap(path.parent) != path:
        out = path.with_name(f'{path.stem}_repaired')   # a lone .mcap among other files: a new bag beside it
    if out is not None and Path(out).exists():
        raise BagError(f'{out}: already exists; repair writes a new bag (choose another --out)')
    if out is None:
        bag_dir = source.parent if path.is_file() else path
        target = bag_dir / f'{bag_dir.name}{REPAIRING}'
        final_dir, original = bag_dir, source.with_name(source.name + '.damaged')
        for kept in (original, bag_dir / (METADATA_FILE + '.damaged')):
            if kept.exists():
                raise BagError(f'{kept}: exists from an earlier repair; move it away first')
        leftover = _remove_leftover(target)
    else:
        target = Path(out)
        final_dir, original, leftover = target, None, None
    writer: BagWriter | None = None
    ids: dict[int, int] = {}
    counts: dict[str, int] = {}
    start = [None]

    def on_message(channel, schema, message) -> None:
        if channel is None:   # its channel record was in a lost chunk
            return
        try:
            if message.channel_id not in ids:
                ids[message.channel_id] = writer.add_topic(
                    channel.topic, schema.name if schema else 'unknown/msg/Unknown',
                    qos_from_yaml(channel.metadata.get('offered_qos_profiles', '')) or None,
                    channel.metadata.get('topic_type_hash', ''), definition=schema.data.decode() if schema else '')
            writer.write(ids[message.channel_id], message.data, message.log_time, message.publish_time,
                         message.sequence)
        except OSError as exc:   # (reading errors of the source are not raised here)
            raise _write_failure(target, exc) from None
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
        if start[0] is None or message.log_time < start[0]:
            start[0] = message.log_time

    try:
        writer = BagWriter(target, max_chunk_interval_s=None)
    except OSError as exc:   # (BagWriter made the directory, then could not create its .mcap)
        _remove_bag(target)
        raise _write_failure(target, exc) from None
    try:
        found = scan_mcap(source, on_message=on_message)
    except BaseException:
        writer.abort()
        _remove_bag(target)
        raise
    if not counts:
        writer.abort()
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
    try:
        writer.close(saved_custom)
        if out is None:   # every byte is written inside target before the original is touched: then renames only
            info = yaml.safe_load((target / METADATA_FILE).read_text())
            info['rosbag2_bagfile_information']['relative_file_paths'] = [source.name]
            info['rosbag2_bagfile_information']['files'][0]['path'] = source.name
            write_metadata_file(target, info)
    except OSError as exc:
        writer.abort()
        _remove_bag(target)
        raise _write_failure(target, exc) from None
    kept = []
    if out is None:
        os.replace(source, original)
        kept.append(original)
        if (final_dir / METADATA_FILE).is_file():
            os.replace(final_dir / METADATA_FILE, final_dir / (METADATA_FILE + '.damaged'))
            kept.append(final_dir / (METADATA_FILE + '.damaged'))
        os.replace(target / _mcap_name(target), final_dir / source.name)
        os.replace(target / METADATA_FILE, final_dir / METADATA_FILE)
        target.rmdir()
    return RepairResult(final_dir, sum(counts.values()), found.chunks, counts, original, found.stopped,
                        found.dropped, start[0], kept, found.index_damage, leftover)


def _rewrite_metadata_only(bag_dir: Path, source: Path) -> RepairResult | None:
    """When the .mcap is complete and every chunk and index reads, and only metadata.yaml is wrong or
    missing: rewrite metadata.yaml from the .mcap (the wrong one kept as metadata.yaml.damaged) and leave the
    .mcap and the bag's completeness as they are (nothing was dropped). None: the .mcap needs the full repair."""
    if not _has_footer(source):
        return None
    found = scan_mcap(source)
    if found.damaged or not found.summary_readable:
        return None
    try:
        reader = BagReader(source)   # the bare .mcap: its summary, without metadata.yaml
    except BagError:
        return None
    kept_meta = bag_dir / (METADATA_FILE + '.damaged')
    old_meta = bag_dir / METADATA_FILE
    if old_meta.is_file() and kept_meta.exists():
        raise BagError(f'{kept_meta}: exists from an earlier repair; move it away first')
    topics = list(reader.topics.values())
    custom = _saved_custom_data(bag_dir, found)
    mixed = _yaml_custom_data(old_meta).get(MIXED_KEY)   # written into metadata.yaml alone, after the recording
    if mixed:
        custom[MIXED_KEY] = mixed
    info = build_metadata(source.name, topics, reader.start_ns, reader.end_ns - reader.start_ns, custom)
    kept = []
    try:
        if old_meta.is_file():
            os.replace(old_meta, kept_meta)
            kept.append(kept_meta)
        write_metadata_file(bag_dir, info)
    except OSError as exc:
        raise _write_failure(bag_dir, exc) from None
    counts = {t.name: t.message_count for t in topics}
    return RepairResult(bag_dir, sum(counts.values()), found.chunks, counts, None, '', [], reader.start_ns, kept,
                        metadata_from=source.name)


def _write_failure(target: Path, exc: OSError) -> RepairWriteError:
    return RepairWriteError(f'cannot write the repaired bag {target}: {exc.strerror or exc}; the original is '
                            'untouched' + (' (free some space and run the repair again)'
                                           if exc.errno in (errno.ENOSPC, errno.EDQUOT) else ''))


def _remove_leftover(target: Path) -> Path | None:
    """Remove what an earlier repair that did not finish (killed, a full disk) left in target; returns
    target when it did. Anything else there, or a repair writing it now, is an error."""
    if not target.exists() and not target.is_symlink():
        return None
    ours = {_mcap_name(target), METADATA_FILE, METADATA_FILE + '.tmp'}
    entries = list(target.iterdir()) if target.is_dir() and not target.is_symlink() else None
    if entries is None or any(p.name not in ours or not p.is_file() or p.is_symlink() for p in entries):
        raise BagError(f'{target}: exists and is not what an earlier repair leaves; move it away first')
    pid = writer_pid(target / _mcap_name(target))
    if pid is not None:
        raise BagError(f'{target}: another repair (pid {pid or "unknown"}) is writing it now; wait for it to end')
    _remove_bag(target)
    return target


def _remove_bag(bag_dir: Path) -> None:
    if not bag_dir.is_dir():
        return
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


def _yaml_custom_data(meta_path: Path) -> dict:
    """custom_data of a metadata.yaml ({} when it is missing or does not read)."""
    try:
        custom = (yaml.safe_load(meta_path.read_text()) or {})['rosbag2_bagfile_information']['custom_data']
    except (yaml.YAMLError, OSError, KeyError, TypeError):
        return {}
    return {str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict) else {}
