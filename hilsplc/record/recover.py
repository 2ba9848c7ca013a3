"""Recovering ``scan.mcap`` after its writer process was killed: ``hilsplc recover RUN_DIR``.

A SIGKILL of the run together with its MCAP writer process (systemd stopping a unit kills its
whole cgroup; the OOM killer; a power cut) leaves ``scan.mcap`` without its summary section and
footer, and maybe with a cut-off record at its end: mcap's ``make_reader`` refuses such a file
(it reads the footer first) and its ``StreamReader`` raises at the cut. The writer flushes a
complete chunk at least once a second (:mod:`hilsplc.record.mcap_file`), so every row up to about
a second before the kill is in the file, in whole chunks.

:func:`recover_mcap` reads the file sequentially up to the first record that is cut off or damaged,
and writes a complete MCAP with what it read (the header, schemas, channels, every message of
every complete chunk, in order, and the metadata and attachments found), plus the metadata record
``hilsplc.recovered`` (the bytes kept, the bytes dropped, the messages), then replaces
``scan.mcap`` with it (through a temporary file, fsynced, renamed: a kill during the recovery
leaves the original file). The original's unreadable tail is kept as ``scan.mcap.tail`` when it
is not empty. A file that already has its footer is left alone. ``hilsplc status`` says when a
run's ``scan.mcap`` needs it.
"""
from __future__ import annotations

import io
import os
import struct
from dataclasses import dataclass
from pathlib import Path

from hilsplc.errors import RecordError
from hilsplc.record.mcap_file import MCAP_FILE

MAGIC = b"\x89MCAP0\r\n"
TMP = ".scan.mcap.recovering"
TAIL = "scan.mcap.tail"


@dataclass(frozen=True)
class Recovered:
    path: Path
    complete: bool
    """The file had its footer already: nothing was done."""
    messages: int
    kept: int
    """Bytes of the original file read as whole records."""
    dropped: int
    """Bytes after them (a cut-off record), kept in ``scan.mcap.tail``."""


def has_footer(path: Path) -> bool:
    """Whether ``path`` ends with an MCAP footer and the closing magic (a finished file)."""
    try:
        with open(path, "rb") as f:
            f.seek(0, io.SEEK_END)
            size = f.tell()
            if size < 2 * len(MAGIC) + 1 + 8 + 20:
                return False
            f.seek(size - len(MAGIC) - 20 - 9)
            tail = f.read()
    except OSError:
        return False
    return tail[-len(MAGIC):] == MAGIC and tail[0] == 0x02 and struct.unpack("<Q", tail[1:9])[0] == 20


def recover_mcap(run_dir: str | Path) -> Recovered:
    """Make ``RUN_DIR/scan.mcap`` a complete MCAP again (module docstring). Raises RecordError naming the file."""
    from mcap.exceptions import McapError
    from mcap.records import Attachment, Channel, Chunk, Header, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader, breakup_chunk
    from mcap.writer import CompressionType, Writer

    d = Path(run_dir)
    path = d / MCAP_FILE
    if not path.is_file():
        raise RecordError(f"{path}: {'no such file' if not path.exists() else 'not a file'} (nothing to recover)")
    if has_footer(path):
        return Recovered(path, True, 0, path.stat().st_size, 0)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise RecordError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    header: Header | None = None
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[Message] = []
    extras: list[Attachment | Metadata] = []
    kept = len(MAGIC) if data.startswith(MAGIC) else 0
    if kept:
        stream = io.BytesIO(data)
        records = StreamReader(stream, emit_chunks=True, validate_crcs=True).records
        while True:  # every whole top-level record; a chunk's messages only when the whole chunk is sound
            try:
                record = next(records)
                found = breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else [record]
            except StopIteration:
                break
            except (McapError, EOFError, ValueError, struct.error, UnicodeDecodeError, KeyError, IndexError):
                break  # the cut (or damaged) record: everything before it was read whole
            for r in found:
                if isinstance(r, Header):
                    header = r
                elif isinstance(r, Schema):
                    schemas[r.id] = r
                elif isinstance(r, Channel):
                    channels[r.id] = r
                elif isinstance(r, Message):
                    messages.append(r)
                elif isinstance(r, (Attachment, Metadata)):
                    extras.append(r)
            kept = stream.tell()
    dropped = len(data) - kept
    tmp = d / TMP
    try:
        with open(tmp, "wb") as f:
            writer = Writer(f, compression=CompressionType.NONE)
            writer.start(profile=header.profile if header else "", library=header.library if header else "hilsplc")
            ids: dict[int, int] = {}
            for sid, schema in schemas.items():
                ids[sid] = writer.register_schema(schema.name, schema.encoding, schema.data)
            cids: dict[int, int] = {}
            for cid, channel in channels.items():
                cids[cid] = writer.register_channel(channel.topic, channel.message_encoding,
                                                    ids.get(channel.schema_id, 0), dict(channel.metadata))
            count = 0
            for m in messages:
                if m.channel_id in cids:
                    writer.add_message(cids[m.channel_id], log_time=m.log_time, data=m.data,
                                       publish_time=m.publish_time, sequence=m.sequence)
                    count += 1
            for extra in extras:
                if isinstance(extra, Attachment):
                    writer.add_attachment(extra.create_time, extra.log_time, extra.name, extra.media_type, extra.data)
                else:
                    writer.add_metadata(extra.name, dict(extra.metadata))
            writer.add_metadata("hilsplc.recovered", {"kept_bytes": str(kept), "dropped_bytes": str(dropped),
                                                      "messages": str(count),
                                                      "why": "the writer process was killed before it finished"})
            writer.finish()
            f.flush()
            os.fsync(f.fileno())
        if dropped:
            (d / TAIL).write_bytes(data[kept:])
        os.replace(tmp, path)
        fd = os.open(d, os.O_RDONLY | os.O_DIRECTORY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError as exc:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass
        raise RecordError(f"{path}: cannot write the recovered file ({exc.strerror or exc})") from None
    return Recovered(path, False, count, kept, dropped)

