"""The gaze recording file (`.gzr`): every frame, byte for byte, with its receive time.

    file    = header || record*
    header  = magic "GZREC\\0\\r\\n" | version u16 | flags u16 | meta_len u32 | meta (JSON) | crc32 u32
    record  = body_len u32 | crc32(body) u32 | body
    body    = recv_ns i64 | kind u8 | payload
    kind 1  = a PUB/SUB frame as received
    kind 2  = an index record (version 2): where the records since the previous index start,
              how many there are, their first and latest receive time, and the offset of the
              previous index record (a backward chain, so a file cut short by a crash is indexed
              up to its last index record)

Append-only and flushed at least every `FLUSH_INTERVAL_NS`, so a killed recorder loses at most
that much. A reader yields every good frame, then stops at the first bad record with a
`RecordingError` that names the file, the byte offset and the reason. `seek()` uses the index to
start at a time without reading what lies before it. Version 1 files (no index records) are read
too. See docs/recording.md.
"""

from __future__ import annotations

import bisect
import json
import re
import struct
import time
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

from gazelink.errors import OutputExists, UserError

MAGIC = b"GZREC\x00\r\n"
FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)
FILE_HEADER = struct.Struct("<8sHHI")
RECORD_HEADER = struct.Struct("<II")
BODY_PREFIX = struct.Struct("<qB")
KIND_FRAME = 1
KIND_INDEX = 2
KNOWN_KINDS = {1: frozenset({KIND_FRAME}), 2: frozenset({KIND_FRAME, KIND_INDEX})}
MAX_META = 1 << 20
#: Header metadata nested deeper than this (objects and arrays) is refused, as is an integer of
#: more digits than `MAX_META_DIGITS`: no writer makes them, and Python's parser would fail on
#: them with a RecursionError or a ValueError that names neither file nor offset.
MAX_META_DEPTH = 32
MAX_META_DIGITS = 40
#: Every record's receive time lies within this of the first record's (either way); a damaged
#: but CRC-valid time such as 2^63 − 1 would otherwise make a replay wait for centuries.
MAX_SPAN_NS = 7 * 24 * 3600 * 1_000_000_000
MAX_RECORD = 1 << 16
FLUSH_INTERVAL_NS = 50_000_000
SUFFIX = ".gzr"

#: index payload = marker | own offset | previous index offset (0: none) | span start offset |
#: span record count | span first recv_ns | span max recv_ns | flags
INDEX_MARKER = b"GZIX"
INDEX_PAYLOAD = struct.Struct("<4sQQQIqqB")
INDEX_FLAG_CLOSING = 1
#: A new index record starts once a span holds this much receive time or this many records.
INDEX_INTERVAL_NS = 1_000_000_000
INDEX_MAX_RECORDS = 1024
_INDEX_BODY_SIZE = BODY_PREFIX.size + INDEX_PAYLOAD.size
_HEADER_AND_PREFIX = RECORD_HEADER.size + BODY_PREFIX.size


class RecordingError(UserError, ValueError):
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


@dataclass(frozen=True, slots=True)
class IndexSpan:
    """The records between two index records: where they start, how many, their times."""

    start: int
    count: int
    first_ns: int
    max_ns: int


@dataclass(frozen=True, slots=True)
class Index:
    """What the index records of a file say. `tail_start` is where the unindexed records after
    the last index record begin; `closed` is true when the writer closed the file cleanly."""

    spans: tuple[IndexSpan, ...]
    tail_start: int
    closed: bool


class RecordingWriter:
    """Writes a new recording; refuses to replace an existing file unless `force`."""

    def __init__(self, path: str | Path, meta: dict[str, Any], *, force: bool = False,
                 clock: Callable[[], int] = time.monotonic_ns) -> None:
        self.path = Path(path)
        self._clock = clock
        meta_bytes = json.dumps(meta, sort_keys=True).encode("utf-8")
        if len(meta_bytes) > MAX_META:
            raise ValueError("recording metadata too large")
        try:
            self._file: BinaryIO = open(self.path, "wb" if force else "xb")  # noqa: SIM115
        except FileExistsError:
            raise OutputExists(self.path) from None
        except OSError as exc:
            raise UserError(f"{self.path}: cannot write ({exc.strerror})") from None
        head = FILE_HEADER.pack(MAGIC, FORMAT_VERSION, 0, len(meta_bytes)) + meta_bytes
        self._file.write(head + struct.pack("<I", zlib.crc32(head)))
        self._file.flush()
        self._pos = len(head) + 4
        self._last_flush = clock()
        self._prev_index = 0
        self._span_start = self._pos
        self._span_count = 0
        self._span_first = 0
        self._span_max = 0
        #: frames written (index records not counted)
        self.records = 0

    def write(self, payload: bytes, recv_ns: int, kind: int = KIND_FRAME) -> None:
        if kind != KIND_FRAME:
            raise ValueError(f"record kind {kind} is not a frame; index records are the writer's own")
        body = _body(recv_ns, kind, payload)  # checked before anything changes
        if self._span_count and (self._span_count >= INDEX_MAX_RECORDS
                                 or recv_ns - self._span_first >= INDEX_INTERVAL_NS):
            self._write_index(0)
        if not self._span_count:
            self._span_first = self._span_max = recv_ns
        self._append(body)
        self._span_count += 1
        self._span_max = max(self._span_max, recv_ns)
        self.records += 1
        now = self._clock()
        if now - self._last_flush >= FLUSH_INTERVAL_NS:
            self.flush()

    def _append(self, body: bytes) -> None:
        self._file.write(RECORD_HEADER.pack(len(body), zlib.crc32(body)) + body)
        self._pos += RECORD_HEADER.size + len(body)

    def _write_index(self, flags: int) -> None:
        at = self._pos
        if not self._span_count:  # only the closing index can be empty
            self._span_first = self._span_max
        payload = INDEX_PAYLOAD.pack(INDEX_MARKER, at, self._prev_index, self._span_start,
                                     self._span_count, self._span_first, self._span_max, flags)
        self._append(_body(self._span_max, KIND_INDEX, payload))
        self._prev_index = at
        self._span_start = self._pos
        self._span_count = 0

    def flush(self) -> None:
        # Reaching the kernel is enough to survive kill -9; fsync would only guard power loss.
        self._file.flush()
        self._last_flush = self._clock()

    def close(self) -> None:
        """Writes the closing index record (so readers know the file is complete) and closes."""
        if not self._file.closed:
            self._write_index(INDEX_FLAG_CLOSING)
            self._file.flush()
            self._file.close()


class RecordingReader:
    """Opens a recording and checks its header; iterate it for the frames (kind 1 records)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self._data = self.path.read_bytes()
        except OSError as exc:
            raise RecordingError(self.path, 0, f"cannot read ({exc.strerror})") from None
        data = self._data
        if len(data) < FILE_HEADER.size:
            raise RecordingError(self.path, 0, "too short to be a gazelink recording")
        magic, version, flags, meta_len = FILE_HEADER.unpack_from(data)
        if magic != MAGIC:
            raise RecordingError(self.path, 0, "not a gazelink recording (bad magic)")
        # The checksum first: a damaged version or flags field is damage, not a newer format.
        end = FILE_HEADER.size + meta_len
        if meta_len > MAX_META:
            raise RecordingError(self.path, 12, f"header metadata of {meta_len} bytes exceeds {MAX_META}")
        if end + 4 > len(data):
            raise RecordingError(self.path, FILE_HEADER.size, "truncated header")
        (crc,) = struct.unpack_from("<I", data, end)
        if crc != zlib.crc32(data[:end]):
            raise RecordingError(self.path, end, "header checksum mismatch")
        if version not in READABLE_VERSIONS:
            readable = " and ".join(str(v) for v in READABLE_VERSIONS)
            raise RecordingError(self.path, 8, f"unknown recording format version {version} "
                                               f"(this build reads versions {readable})")
        if flags != 0:
            raise RecordingError(self.path, 10, f"unknown header flags 0x{flags:04x} (version {version} defines none)")
        self.meta: dict[str, Any] = _parse_meta(self.path, data[FILE_HEADER.size:end])
        self.version: int = version
        self.first_record_offset = end + 4
        self._kinds = KNOWN_KINDS[version]
        self._index: Index | None = None

    @property
    def size(self) -> int:
        return len(self._data)

    def __iter__(self) -> Iterator[Record]:
        return self.frames()

    def frames(self, start: int | None = None) -> Iterator[Record]:
        """The frames from byte `start` (a record boundary) on; index records are checked, not
        yielded."""
        return (rec for rec in self.records(start) if rec.kind == KIND_FRAME)

    def records(self, start: int | None = None) -> Iterator[Record]:
        """Every record (frames and index records) from byte `start` on, each checked."""
        data = self._data
        pos = self.first_record_offset if start is None else start
        anchor = self._anchor_ns()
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
            if kind not in self._kinds:
                raise RecordingError(self.path, pos, f"unknown record kind {kind}")
            if anchor is not None and abs(recv_ns - anchor) > MAX_SPAN_NS:
                raise RecordingError(self.path, pos, f"receive time {recv_ns} ns is {(recv_ns - anchor) / 1e9:.9g} s "
                                                     f"from the first record's (a recording spans at most "
                                                     f"{MAX_SPAN_NS // 86_400_000_000_000} days)")
            payload = body[BODY_PREFIX.size:]
            if kind == KIND_INDEX and _parse_index(payload, pos) is None:
                raise RecordingError(self.path, pos, "corrupt index record")
            yield Record(pos, recv_ns, kind, payload)
            pos = body_at + length

    def _anchor_ns(self) -> int | None:
        """The first record's receive time (header only; its checksum is checked when read)."""
        at = self.first_record_offset + RECORD_HEADER.size
        if at + BODY_PREFIX.size > len(self._data):
            return None
        return int(BODY_PREFIX.unpack_from(self._data, at)[0])

    # -- seeking ---------------------------------------------------------------------------

    def index(self) -> Index:
        """The file's index, found from its end: the last good index record and the chain of
        earlier ones it points back to. A file without one (version 1, or cut before its first
        index record) has no spans, and everything is tail."""
        if self._index is None:
            self._index = self._find_index()
        return self._index

    def first_ns(self) -> int | None:
        """Receive time of the first frame (None for an empty recording)."""
        for rec in self.frames():
            return rec.recv_ns
        return None

    def seek(self, recv_ns: int) -> Iterator[Record]:
        """The frames in file order from the first one received at or after `recv_ns`.

        Records before the chosen index span are neither read nor checked (that is the point);
        from there on every record is checked as in plain iteration."""
        idx = self.index()
        # a running maximum keeps the search right even if receive times ever went backwards
        reach: list[int] = []
        for span in idx.spans:
            reach.append(max(reach[-1], span.max_ns) if reach else span.max_ns)
        i = bisect.bisect_left(reach, recv_ns)
        start = idx.spans[i].start if i < len(idx.spans) else idx.tail_start
        return self._from_time(self._skip_headers(start, recv_ns), recv_ns)

    def _from_time(self, start: int, recv_ns: int) -> Iterator[Record]:
        frames = self.frames(start)
        for rec in frames:
            if rec.recv_ns >= recv_ns:
                yield rec
                break
        yield from frames

    def _skip_headers(self, pos: int, recv_ns: int) -> int:
        """Hops over records received before `recv_ns` reading only their headers (no checksum,
        no payload). Stops early at anything odd, leaving it to the checked scan to report."""
        data = self._data
        while pos + _HEADER_AND_PREFIX <= len(data):
            (length,) = struct.unpack_from("<I", data, pos)
            if length < BODY_PREFIX.size or length > MAX_RECORD or pos + RECORD_HEADER.size + length > len(data):
                return pos
            at, kind = BODY_PREFIX.unpack_from(data, pos + RECORD_HEADER.size)
            if kind not in self._kinds or (kind == KIND_FRAME and at >= recv_ns):
                return pos
            pos += RECORD_HEADER.size + length
        return pos

    def _index_at(self, pos: int) -> tuple[int, IndexSpan, int] | None:
        """(previous index offset, span, flags) of a good index record at `pos`, else None."""
        data = self._data
        if pos < self.first_record_offset or pos + RECORD_HEADER.size + _INDEX_BODY_SIZE > len(data):
            return None
        length, crc = RECORD_HEADER.unpack_from(data, pos)
        if length != _INDEX_BODY_SIZE:
            return None
        body = data[pos + RECORD_HEADER.size:pos + RECORD_HEADER.size + length]
        if zlib.crc32(body) != crc or body[BODY_PREFIX.size - 1] != KIND_INDEX:
            return None
        return _parse_index(body[BODY_PREFIX.size:], pos)

    def _find_index(self) -> Index:
        empty = Index((), self.first_record_offset, False)
        if self.version < 2:
            return empty
        data = self._data
        # The last index record lies within the last second or so of data; its marker sits at
        # a fixed distance into its record. A marker inside some frame's payload fails the checks.
        hi = len(data)
        last = None
        while last is None:
            at = data.rfind(INDEX_MARKER, self.first_record_offset, hi)
            if at < 0:
                return empty
            pos = at - _HEADER_AND_PREFIX
            found = self._index_at(pos)
            if found is not None:
                last = (pos, found)
            hi = at + len(INDEX_MARKER) - 1
        pos, (prev, span, flags) = last
        tail_start = pos + RECORD_HEADER.size + _INDEX_BODY_SIZE
        spans = [span]
        while prev:
            found = self._index_at(prev)
            # each span starts right after the index record before it; anything else is a
            # broken chain, and reading from the start is always right
            if found is None or spans[-1].start != prev + RECORD_HEADER.size + _INDEX_BODY_SIZE:
                return empty
            prev, span, _ = found
            spans.append(span)
        spans.reverse()
        if spans[0].start != self.first_record_offset:
            return empty
        return Index(tuple(spans), tail_start, bool(flags & INDEX_FLAG_CLOSING))


_JSON_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"')
_JSON_BRACKET = re.compile(rb"[\[\]{}]")


def _meta_depth(text: bytes) -> int:
    """The deepest nesting of objects and arrays in JSON text (strings skipped)."""
    depth = deepest = 0
    for m in _JSON_BRACKET.finditer(_JSON_STRING.sub(b'""', text)):
        depth += 1 if m.group() in (b"[", b"{") else -1
        deepest = max(deepest, depth)
    return deepest


def _parse_meta(path: Path, text: bytes) -> dict[str, Any]:
    at = FILE_HEADER.size

    def bounded_int(digits: str) -> int:
        if len(digits.lstrip("-")) > MAX_META_DIGITS:
            raise RecordingError(path, at, f"header metadata holds an integer of {len(digits)} digits "
                                           f"(at most {MAX_META_DIGITS})")
        return int(digits)

    def no_constant(name: str) -> float:
        raise RecordingError(path, at, f"header metadata holds {name}, which is not JSON")

    if _meta_depth(text) > MAX_META_DEPTH:
        raise RecordingError(path, at, f"header metadata nested deeper than {MAX_META_DEPTH} levels")
    try:
        meta = json.loads(text, parse_int=bounded_int, parse_constant=no_constant)
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise RecordingError(path, at, "header metadata is not JSON") from None
    if not isinstance(meta, dict):
        raise RecordingError(path, at, f"header metadata is a JSON {type(meta).__name__}, not an object")
    return meta


def _body(recv_ns: int, kind: int, payload: bytes) -> bytes:
    if not isinstance(recv_ns, int) or not -2**63 <= recv_ns < 2**63:
        raise ValueError(f"recv_ns must be a 64-bit integer of nanoseconds, not {recv_ns!r}")
    body = BODY_PREFIX.pack(recv_ns, kind) + payload
    if len(body) > MAX_RECORD:
        raise ValueError(f"record of {len(body)} bytes exceeds {MAX_RECORD}")
    return body


def _parse_index(payload: bytes, pos: int) -> tuple[int, IndexSpan, int] | None:
    if len(payload) != INDEX_PAYLOAD.size:
        return None
    marker, own, prev, start, count, first_ns, max_ns, flags = INDEX_PAYLOAD.unpack(payload)
    if marker != INDEX_MARKER or own != pos or prev >= pos or start > pos or max_ns < first_ns:
        return None
    return prev, IndexSpan(start, count, first_ns, max_ns), flags
