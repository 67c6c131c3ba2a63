"""The gaze recording file (`.gzr`): every frame, byte for byte, with its receive time.

    file    = header || record*
    header  = magic "GZREC\\0\\r\\n" | version u16 | flags u16 | meta_len u32 | meta (JSON) | crc32 u32
    record  = body_len u32 | crc32(body) u32 | body
    body    = recv_ns i64 | kind u8 | payload           kind 1: a PUB/SUB frame as received

Append-only and flushed at least every `FLUSH_INTERVAL_NS`, so a killed recorder loses at
most that much. A reader yields every good record, then stops at the first bad one with a
`RecordingError` that names the file, the byte offset and the reason. See docs/recording.md.
"""

from __future__ import annotations

import json
import struct
import time
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

MAGIC = b"GZREC\x00\r\n"
FORMAT_VERSION = 1
FILE_HEADER = struct.Struct("<8sHHI")
RECORD_HEADER = struct.Struct("<II")
BODY_PREFIX = struct.Struct("<qB")
KIND_FRAME = 1
KNOWN_KINDS = frozenset({KIND_FRAME})
MAX_META = 1 << 20
MAX_RECORD = 1 << 16
FLUSH_INTERVAL_NS = 50_000_000
SUFFIX = ".gzr"


class RecordingError(ValueError):
    """A recording that cannot be read (further). `offset` is the byte where reading stopped."""

    def __init__(self, path: str | Path, offset: int, reason: str) -> None:
        super().__init__(f"{path}: {reason} at byte {offset}")
        self.path = str(path)
        self.offset = offset
        self.reason = reason


@dataclass(frozen=True, slots=True)
class Record:
    offset: int
    recv_ns: int
    kind: int
    payload: bytes


class RecordingWriter:
    """Writes a new recording; refuses to replace an existing file unless `force`."""

    def __init__(self, path: str | Path, meta: dict[str, Any], *, force: bool = False,
                 clock: Callable[[], int] = time.monotonic_ns) -> None:
        self.path = Path(path)
        self._clock = clock
        try:
            self._file: BinaryIO = open(self.path, "wb" if force else "xb")  # noqa: SIM115
        except FileExistsError:
            raise FileExistsError(f"{self.path} exists; pass --force to overwrite it") from None
        meta_bytes = json.dumps(meta, sort_keys=True).encode("utf-8")
        if len(meta_bytes) > MAX_META:
            raise ValueError("recording metadata too large")
        head = FILE_HEADER.pack(MAGIC, FORMAT_VERSION, 0, len(meta_bytes)) + meta_bytes
        self._file.write(head + struct.pack("<I", zlib.crc32(head)))
        self._file.flush()
        self._last_flush = clock()
        self.records = 0

    def write(self, payload: bytes, recv_ns: int, kind: int = KIND_FRAME) -> None:
        body = BODY_PREFIX.pack(recv_ns, kind) + payload
        if len(body) > MAX_RECORD:
            raise ValueError(f"record of {len(body)} bytes exceeds {MAX_RECORD}")
        self._file.write(RECORD_HEADER.pack(len(body), zlib.crc32(body)) + body)
        self.records += 1
        now = self._clock()
        if now - self._last_flush >= FLUSH_INTERVAL_NS:
            self.flush()

    def flush(self) -> None:
        # Reaching the kernel is enough to survive kill -9; fsync would only guard power loss.
        self._file.flush()
        self._last_flush = self._clock()

    def close(self) -> None:
        if not self._file.closed:
            self._file.flush()
            self._file.close()


class RecordingReader:
    """Opens a recording and checks its header; iterate it for the records."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self._data = self.path.read_bytes()
        except OSError as exc:
            raise RecordingError(self.path, 0, f"cannot read ({exc.strerror})") from None
        data = self._data
        if len(data) < FILE_HEADER.size:
            raise RecordingError(self.path, 0, "too short to be a gazelink recording")
        magic, version, _flags, meta_len = FILE_HEADER.unpack_from(data)
        if magic != MAGIC:
            raise RecordingError(self.path, 0, "not a gazelink recording (bad magic)")
        if version != FORMAT_VERSION:
            raise RecordingError(self.path, 8, f"unknown recording format version {version} "
                                               f"(this build reads {FORMAT_VERSION})")
        end = FILE_HEADER.size + meta_len
        if meta_len > MAX_META or end + 4 > len(data):
            raise RecordingError(self.path, FILE_HEADER.size, "truncated header")
        (crc,) = struct.unpack_from("<I", data, end)
        if crc != zlib.crc32(data[:end]):
            raise RecordingError(self.path, end, "header checksum mismatch")
        try:
            self.meta: dict[str, Any] = json.loads(data[FILE_HEADER.size:end])
        except (UnicodeDecodeError, json.JSONDecodeError):
            raise RecordingError(self.path, FILE_HEADER.size, "header metadata is not JSON") from None
        self.first_record_offset = end + 4

    def __iter__(self) -> Iterator[Record]:
        return self.records()

    def records(self, start: int | None = None) -> Iterator[Record]:
        data = self._data
        pos = self.first_record_offset if start is None else start
        while pos < len(data):
            if pos + RECORD_HEADER.size > len(data):
                raise RecordingError(self.path, pos, "truncated record header")
            length, crc = RECORD_HEADER.unpack_from(data, pos)
            if length < BODY_PREFIX.size or length > MAX_RECORD:
                raise RecordingError(self.path, pos, f"corrupt record (length {length})")
            body_at = pos + RECORD_HEADER.size
            if body_at + length > len(data):
                raise RecordingError(self.path, pos, "truncated record")
            body = data[body_at:body_at + length]
            if zlib.crc32(body) != crc:
                raise RecordingError(self.path, pos, "record checksum mismatch")
            recv_ns, kind = BODY_PREFIX.unpack_from(body)
            if kind not in KNOWN_KINDS:
                raise RecordingError(self.path, pos, f"unknown record kind {kind}")
            yield Record(pos, recv_ns, kind, body[BODY_PREFIX.size:])
            pos = body_at + length
