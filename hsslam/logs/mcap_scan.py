"""Sequential, truncation-aware reading of MCAP records.

mcap's own readers either need the footer (``SeekingReader``) or hand back short data at a
cut (``StreamReader`` reads a partial message body without complaint), so a cut log would
look like a corrupt one. This scanner frames every record by its declared length against the
file size first: a record that does not fit is where the file was cut, and everything before
it is complete. Record bodies are parsed with mcap's record classes.
"""

from __future__ import annotations

import io
import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from typing import BinaryIO

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Schema, Statistics
from mcap.stream_reader import breakup_chunk

from hsslam.errors import LogError

MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEAD = struct.Struct("<BQ")
_MESSAGE_HEAD = 22  # channel id, sequence, log time, publish time
#: The largest chunk decompressed (bytes). Writers chunk by a few MiB at most (mcap's default
#: is 1 MiB, hsslam's one record per chunk); a 1 kB zstd frame can declare terabytes.
MAX_CHUNK_BYTES = 256 << 20


@dataclass(frozen=True)
class ScanEnd:
    """How the file ended: ``clean`` (footer and closing magic) or cut at ``offset`` (the
    start of the first incomplete record; every record before it is complete)."""

    clean: bool
    offset: int
    size: int
    detail: str


@dataclass(frozen=True)
class ScanItem:
    """A schema, channel, message or statistics record in bytes ``[offset, end)`` of the
    file (for records inside a chunk, the chunk's bytes)."""

    offset: int
    end: int
    record: Schema | Channel | Message | Statistics


def _opname(opcode: int) -> str:
    try:
        return Opcode(opcode).name
    except ValueError:
        return f"unknown (opcode {opcode:#x})"


def _parse(opcode: int, body: bytes, offset: int, end: int, name: str) -> list[ScanItem]:
    stream = ReadDataStream(io.BytesIO(body))
    try:
        if opcode == Opcode.MESSAGE:
            if len(body) < _MESSAGE_HEAD:
                raise LogError(f"{name}: message record at byte {offset} is too short")
            return [ScanItem(offset, end, Message.read(stream, len(body)))]
        if opcode == Opcode.SCHEMA:
            return [ScanItem(offset, end, Schema.read(stream))]
        if opcode == Opcode.CHANNEL:
            return [ScanItem(offset, end, Channel.read(stream))]
        if opcode == Opcode.STATISTICS:
            return [ScanItem(offset, end, Statistics.read(stream))]
        if opcode == Opcode.CHUNK:
            chunk = Chunk.read(stream)
            if chunk.uncompressed_size > MAX_CHUNK_BYTES:
                raise LogError(
                    f"{name}: Chunk record at byte {offset}: uncompressed_size "
                    f"{chunk.uncompressed_size}: exceeds {MAX_CHUNK_BYTES} bytes; refused "
                    "before decompressing"
                )
            inner = breakup_chunk(chunk, validate_crc=True)
            return [
                ScanItem(offset, end, r) for r in inner if isinstance(r, Schema | Channel | Message)
            ]
    except LogError:
        raise
    except Exception as exc:  # mcap, struct, utf-8, zlib, zstd and lz4 each have their own
        raise LogError(
            f"{name}: corrupt {_opname(opcode)} record at byte {offset}: {exc}"
        ) from None
    return []  # indexes, summary offsets, attachments...: not needed to rebuild the run


def scan(f: BinaryIO, name: str) -> Iterator[ScanItem | ScanEnd]:
    """Yield the records of the MCAP stream ``f`` in file order, then one :class:`ScanEnd`.

    Parameters
    ----------
    f
        A seekable binary file positioned at the start of the MCAP data.
    name
        The file name used in messages.

    Raises
    ------
    LogError
        If the file is not MCAP or a complete record is corrupt.
    """
    base = f.tell()
    size = f.seek(0, os.SEEK_END) - base
    f.seek(base)
    magic = f.read(len(MAGIC))
    if magic != MAGIC:
        if len(magic) < len(MAGIC) and MAGIC.startswith(magic):
            yield ScanEnd(False, 0, size, "the file ends inside the MCAP magic")
            return
        raise LogError(f"{name}: not an MCAP file (bad magic {magic[:8]!r})")
    offset = len(MAGIC)
    while True:
        head = f.read(_RECORD_HEAD.size)
        if len(head) == 0:
            yield ScanEnd(False, offset, size, "the file ends without a footer")
            return
        if len(head) < _RECORD_HEAD.size:
            yield ScanEnd(False, offset, size, "the file ends inside a record header")
            return
        opcode, length = _RECORD_HEAD.unpack(head)
        end = offset + _RECORD_HEAD.size + length
        if end > size:
            yield ScanEnd(False, offset, size, f"the file ends inside a {_opname(opcode)} record")
            return
        body = f.read(length)
        if opcode == Opcode.FOOTER:
            tail = f.read(len(MAGIC) + 1)
            if tail == MAGIC:
                yield ScanEnd(True, size, size, "complete")
            elif MAGIC.startswith(tail):
                yield ScanEnd(False, end, size, "the file ends inside the closing magic")
            else:
                raise LogError(f"{name}: bytes after the footer at byte {end}")
            return
        yield from _parse(opcode, body, offset, end, name)
        offset = end
