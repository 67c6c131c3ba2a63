"""The recording format at its edges: the header and index bytes as docs/recording.md lays them
out, every size and time limit on both sides, each refusal with its offset and words, when the
writer flushes and starts an index span, and index records that lie (each one a mutant the
recording tests did not notice, bench/mutation.sh)."""

from __future__ import annotations

import dataclasses
import json
import struct
import zlib

import pytest

from gazelink.errors import OutputExists, UserError
from gazelink.protocol import recording as rec
from gazelink.protocol.recording import INDEX_PAYLOAD, MAX_RECORD, RecordingError, RecordingReader, RecordingWriter

MS = 1_000_000
DAY_NS = 86_400 * 10**9


def header_bytes(meta: bytes, version: int = 2, flags: int = 0) -> bytes:
    head = rec.MAGIC + struct.pack("<HHI", version, flags, len(meta)) + meta
    return head + struct.pack("<I", zlib.crc32(head))


def record_bytes(recv_ns: int, kind: int, payload: bytes) -> bytes:
    body = struct.pack("<qB", recv_ns, kind) + payload
    return struct.pack("<II", len(body), zlib.crc32(body)) + body


HEAD = header_bytes(b"{}")  # 22 bytes: the first record starts there
FRAME = record_bytes(5 * MS, 1, b"gaze.a\x00x")


def index_record(own: int, prev: int, start: int, count: int, first_ns: int, max_ns: int, flags: int = 1,
                 recv_ns: int | None = None) -> bytes:
    payload = INDEX_PAYLOAD.pack(rec.INDEX_MARKER, own, prev, start, count, first_ns, max_ns, flags)
    return record_bytes(max_ns if recv_ns is None else recv_ns, 2, payload)


def read_error(tmp_path, content: bytes) -> RecordingError:
    path = tmp_path / "e.gzr"
    path.write_bytes(content)
    with pytest.raises(RecordingError) as err:
        RecordingReader(path)
    assert str(err.value) == f"{path}: {err.value.reason} at byte {err.value.offset}"
    assert err.value.path == str(path)
    return err.value


def stop(tmp_path, content: bytes, start: int | None = None) -> tuple[list[rec.Record], RecordingError | None]:
    """The records read from `content`, and the error that ended them (None: the end)."""
    path = tmp_path / "s.gzr"
    path.write_bytes(content)
    got: list[rec.Record] = []
    try:
        for r in RecordingReader(path).records(start):
            got.append(r)
    except RecordingError as exc:
        return got, exc
    return got, None


def test_the_format_as_documented():
    assert rec.MAGIC == b"GZREC\x00\r\n" and rec.FORMAT_VERSION == 2 and rec.READABLE_VERSIONS == (1, 2)
    assert (rec.FILE_HEADER.size, rec.RECORD_HEADER.size, rec.BODY_PREFIX.size, INDEX_PAYLOAD.size) == (16, 8, 9, 49)
    assert (rec.KIND_FRAME, rec.KIND_INDEX, rec.INDEX_FLAG_CLOSING, rec.INDEX_MARKER) == (1, 2, 1, b"GZIX")
    assert rec.KNOWN_KINDS == {1: {1}, 2: {1, 2}}
    assert (rec.MAX_META, rec.MAX_META_DEPTH, rec.MAX_META_DIGITS, MAX_RECORD) == (2**20, 32, 40, 2**16)
    assert (rec.MAX_SPAN_NS, rec.FLUSH_INTERVAL_NS) == (7 * DAY_NS, 50 * MS)
    assert (rec.INDEX_INTERVAL_NS, rec.INDEX_MAX_RECORDS, rec.SUFFIX) == (10**9, 1024, ".gzr")


def test_the_writer_lays_out_header_frames_and_closing_index_byte_for_byte(tmp_path):
    path = tmp_path / "w.gzr"
    w = RecordingWriter(path, {"tool": "t", "a": [1]}, clock=lambda: 0)
    w.write(b"one", 7)
    w.write(b"two", 3)  # out of order: the span's max is the later time
    w.close()
    head = header_bytes(json.dumps({"a": [1], "tool": "t"}).encode())  # keys sorted
    first = len(head)
    frames = record_bytes(7, 1, b"one") + record_bytes(3, 1, b"two")
    closing = index_record(first + len(frames), 0, first, 2, 7, 7, flags=1)
    assert path.read_bytes() == head + frames + closing
    assert w.records == 2


def test_a_writer_that_closes_at_once_writes_an_empty_closing_span(tmp_path):
    path = tmp_path / "w.gzr"
    RecordingWriter(path, {}, clock=lambda: 0).close()
    assert path.read_bytes() == HEAD + index_record(22, 0, 22, 0, 0, 0, flags=1)
    idx = RecordingReader(path).index()
    assert idx == rec.Index((rec.IndexSpan(22, 0, 0, 0),), 22 + 8 + 58, True)


def test_spans_roll_over_at_exactly_one_second_and_1024_records(tmp_path):
    path = tmp_path / "w.gzr"
    w = RecordingWriter(path, {}, clock=lambda: 0)
    for t in (100, 100 + 10**9 - 1, 100 + 10**9):
        w.write(b"t", t)
    for i in range(1024 + 1):
        w.write(b"n", 3 * 10**9 + i)
    w.close()
    r = RecordingReader(path)
    frames = list(r)
    spans = r.index().spans
    assert [(s.count, s.first_ns, s.max_ns) for s in spans] == [
        (2, 100, 100 + 10**9 - 1), (1, 100 + 10**9, 100 + 10**9), (1024, 3 * 10**9, 3 * 10**9 + 1023),
        (1, 3 * 10**9 + 1024, 3 * 10**9 + 1024)]
    assert [s.start for s in spans] == [frames[i].offset for i in (0, 2, 3, 3 + 1024)]
    kinds = [x.kind for x in r.records()]
    assert kinds.count(2) == 4 and kinds[-1] == 2 and w.records == 3 + 1025
    prevs = [INDEX_PAYLOAD.unpack(x.payload)[2] for x in r.records() if x.kind == 2]
    owns = [x.offset for x in r.records() if x.kind == 2]
    assert prevs == [0, *owns[:-1]]  # each index points back at the one before
    flags = [INDEX_PAYLOAD.unpack(x.payload)[7] for x in r.records() if x.kind == 2]
    assert flags == [0, 0, 0, 1] and r.index().closed


def test_the_writer_flushes_once_50_ms_have_passed_since_the_last_flush(tmp_path):
    path = tmp_path / "w.gzr"
    now = [1_000 * MS]
    w = RecordingWriter(path, {}, clock=lambda: now[0])
    on_disk = len(path.read_bytes())
    assert on_disk == 22  # the header at once

    def write_at(t_ms: float) -> int:
        now[0] = 1_000 * MS + int(t_ms * MS)
        w.write(b"f", 0)
        return len(path.read_bytes())
    assert write_at(49.999999) == on_disk  # buffered
    assert write_at(50) == on_disk + 2 * 18  # both frames reach the file
    assert write_at(99.999999) == on_disk + 2 * 18  # 50 ms from the last flush, not the first
    assert write_at(100) == on_disk + 4 * 18
    w.close()


def test_the_writer_refuses_what_it_cannot_write(tmp_path):
    with pytest.raises(UserError) as err:
        RecordingWriter(tmp_path / "no" / "such.gzr", {})
    assert str(err.value) == f"{tmp_path / 'no' / 'such.gzr'}: cannot write (No such file or directory)"
    RecordingWriter(tmp_path / "x.gzr", {}).close()
    with pytest.raises(OutputExists):
        RecordingWriter(tmp_path / "x.gzr", {})
    w = RecordingWriter(tmp_path / "y.gzr", {})
    with pytest.raises(ValueError) as bad_kind:
        w.write(b"x", 0, kind=3)
    assert str(bad_kind.value) == "record kind 3 is not a frame; index records are the writer's own"
    w.close()


def test_metadata_of_exactly_1_mib_is_written_and_read_and_one_byte_more_is_refused(tmp_path):
    meta = {"x": "y" * (rec.MAX_META - len('{"x": ""}'))}
    RecordingWriter(tmp_path / "m.gzr", meta).close()
    assert RecordingReader(tmp_path / "m.gzr").meta == meta
    with pytest.raises(ValueError, match="^recording metadata too large$"):
        RecordingWriter(tmp_path / "big.gzr", {"x": meta["x"] + "y"})
    big = header_bytes(b" " * (rec.MAX_META + 1))
    err = read_error(tmp_path, big)
    assert (err.offset, err.reason) == (12, "header metadata of 1048577 bytes exceeds 1048576")


@pytest.mark.parametrize("recv_ns", [-2**63, 2**63 - 1, 0])
def test_any_64_bit_receive_time_is_written(tmp_path, recv_ns):
    path = tmp_path / "t.gzr"
    w = RecordingWriter(path, {})
    w.write(b"f", recv_ns)
    w.close()
    assert [f.recv_ns for f in RecordingReader(path)] == [recv_ns]


@pytest.mark.parametrize("recv_ns", [2**63, -2**63 - 1, 1.0, "5"])
def test_a_receive_time_that_is_not_a_64_bit_integer_is_refused(tmp_path, recv_ns):
    w = RecordingWriter(tmp_path / "t.gzr", {})
    with pytest.raises(ValueError) as err:
        w.write(b"f", recv_ns)
    assert str(err.value) == f"recv_ns must be a 64-bit integer of nanoseconds, not {recv_ns!r}"
    w.close()
    assert list(RecordingReader(tmp_path / "t.gzr")) == []


def test_a_record_of_exactly_64_kib_is_written_and_read_and_one_byte_more_is_refused(tmp_path):
    path = tmp_path / "r.gzr"
    w = RecordingWriter(path, {})
    w.write(b"p" * (MAX_RECORD - 9), 1)
    with pytest.raises(ValueError) as err:
        w.write(b"p" * (MAX_RECORD - 8), 2)
    assert str(err.value) == "record of 65537 bytes exceeds 65536"
    w.close()
    assert [len(f.payload) for f in RecordingReader(path)] == [MAX_RECORD - 9]
    _, err2 = stop(tmp_path, HEAD + struct.pack("<II", MAX_RECORD + 1, 0) + b"\x00" * (MAX_RECORD + 1))
    assert err2 is not None and (err2.offset, err2.reason) == (22, "corrupt record (length 65537)")


def test_a_record_body_is_at_least_its_time_and_kind(tmp_path):
    empty = record_bytes(3, 1, b"")
    got, err = stop(tmp_path, HEAD + empty)
    assert err is None and [(r.offset, r.recv_ns, r.kind, r.payload) for r in got] == [(22, 3, 1, b"")]
    short = struct.pack("<II", 8, zlib.crc32(b"\x00" * 8)) + b"\x00" * 8
    got, err = stop(tmp_path, HEAD + FRAME + short)
    assert len(got) == 1 and err is not None
    assert (err.offset, err.reason) == (22 + len(FRAME), "corrupt record (length 8)")


def test_the_file_header_refusals_with_their_offsets(tmp_path):
    cases = [
        (rec.MAGIC + b"\x02\x00\x00\x00\x00\x00\x00", 0, "too short to be a gazelink recording"),  # 15 bytes
        (rec.MAGIC + struct.pack("<HHI", 2, 0, 0), 16, "truncated header"),  # 16 bytes: no checksum
        (HEAD[:-1], 16, "truncated header"),
        (b"GZREC\x00\r\x0b" + HEAD[8:], 0, "not a gazelink recording (bad magic)"),
        (HEAD[:-1] + bytes([HEAD[-1] ^ 1]), 18, "header checksum mismatch"),
        (header_bytes(b"{}", version=3), 8, "unknown recording format version 3 (this build reads versions 1 and 2)"),
        (header_bytes(b"{}", version=0), 8, "unknown recording format version 0 (this build reads versions 1 and 2)"),
        (header_bytes(b"{}", flags=1), 10, "unknown header flags 0x0001 (version 2 defines none)"),
        (header_bytes(b"{}", version=1, flags=0x100), 10, "unknown header flags 0x0100 (version 1 defines none)"),
    ]
    for content, offset, reason in cases:
        err = read_error(tmp_path, content)
        assert (err.offset, err.reason) == (offset, reason), content
    err = read_error(tmp_path, b"")
    assert err.reason == "too short to be a gazelink recording"
    with pytest.raises(RecordingError) as unreadable:
        RecordingReader(tmp_path)
    assert (unreadable.value.offset, unreadable.value.reason) == (0, "cannot read (Is a directory)")


def test_a_header_alone_is_an_empty_recording(tmp_path):
    path = tmp_path / "h.gzr"
    path.write_bytes(HEAD)
    r = RecordingReader(path)
    assert (r.meta, r.version, r.first_record_offset, r.size) == ({}, 2, 22, 22)
    assert list(r.records()) == [] and r.first_ns() is None and list(r.seek(0)) == []
    assert r.index() == rec.Index((), 22, False)


def test_version_1_headers_read_frames_only(tmp_path):
    path = tmp_path / "v1.gzr"
    path.write_bytes(header_bytes(b'{"v": 1}', version=1) + FRAME + FRAME)
    r = RecordingReader(path)
    assert r.version == 1 and r.meta == {"v": 1} and r.size == len(path.read_bytes())
    assert [f.recv_ns for f in r] == [5 * MS, 5 * MS] and r.first_ns() == 5 * MS


def test_record_truncation_header_then_body(tmp_path):
    for cut, reason in ((1, "truncated record header"), (7, "truncated record header"),
                        (8, "truncated record"), (len(FRAME) - 1, "truncated record")):
        got, err = stop(tmp_path, HEAD + FRAME + FRAME[:cut])
        assert len(got) == 1 and err is not None and (err.offset, err.reason) == (22 + len(FRAME), reason)
    got, err = stop(tmp_path, HEAD + FRAME + FRAME)
    assert len(got) == 2 and err is None


def test_an_unknown_kind_is_named(tmp_path):
    got, err = stop(tmp_path, HEAD + FRAME + record_bytes(6 * MS, 3, b"?"))
    assert len(got) == 1 and err is not None and (err.offset, err.reason) == (22 + len(FRAME), "unknown record kind 3")
    got, err = stop(tmp_path, HEAD + record_bytes(6 * MS, 0, b"?"))
    assert got == [] and err is not None and err.reason == "unknown record kind 0"


@pytest.mark.parametrize("sign", [1, -1])
def test_a_recording_spans_seven_days_either_way_of_its_first_record(tmp_path, sign):
    t0 = 30 * DAY_NS
    inside = record_bytes(t0 + sign * 7 * DAY_NS, 1, b"f")
    outside = record_bytes(t0 + sign * (7 * DAY_NS + 1), 1, b"f")
    got, err = stop(tmp_path, HEAD + record_bytes(t0, 1, b"f") + inside + outside)
    assert [r.recv_ns - t0 for r in got] == [0, sign * 7 * DAY_NS]
    assert err is not None and err.offset == 22 + 2 * len(inside)
    seconds = sign * (7 * 86_400 + 1e-9)
    assert err.reason == (f"receive time {t0 + sign * (7 * DAY_NS + 1)} ns is {seconds:.9g} s from the first "
                          f"record's (a recording spans at most 7 days)")


def test_reading_may_start_at_any_record_boundary(tmp_path):
    content = HEAD + FRAME + record_bytes(6 * MS, 1, b"b") + record_bytes(7 * MS, 1, b"c")
    got, err = stop(tmp_path, content, start=22 + len(FRAME))
    assert err is None and [r.payload for r in got] == [b"b", b"c"]
    got, err = stop(tmp_path, content, start=len(content))
    assert got == [] and err is None


@pytest.mark.parametrize("meta", [
    b'{"a": ' + b"[" * 31 + b"]" * 31 + b"}",  # 32 levels with the object
    b'{"a": "' + b"[" * 40 + b'"}',  # brackets in a string are text
    b'{"a": "\\"' + b"{" * 40 + b'"}',  # even after an escaped quote
    b'{"n": ' + b"9" * 40 + b', "m": -' + b"9" * 40 + b"}",
])
def test_metadata_at_its_limits_is_read(tmp_path, meta):
    path = tmp_path / "m.gzr"
    path.write_bytes(header_bytes(meta))
    assert RecordingReader(path).meta == json.loads(meta)


@pytest.mark.parametrize("meta,reason", [
    (b'{"a": ' + b"[" * 32 + b"]" * 32 + b"}", "header metadata nested deeper than 32 levels"),
    # a closed sibling first: the depth goes on from where it closed (one level, the object)
    (b'{"s": [], "a": ' + b"[" * 32 + b"]" * 32 + b"}", "header metadata nested deeper than 32 levels"),
    (b'{"n": ' + b"9" * 41 + b"}", "header metadata holds an integer of 41 digits (at most 40)"),
    (b'{"n": -' + b"9" * 41 + b"}", "header metadata holds an integer of 42 digits (at most 40)"),
    (b'{"x": Infinity}', "header metadata holds Infinity, which is not JSON"),
    (b'{"x": -Infinity}', "header metadata holds -Infinity, which is not JSON"),
    (b'{"x": ', "header metadata is not JSON"),
    (b'{"x": "\xff"}', "header metadata is not JSON"),
    (b"7", "header metadata is a JSON int, not an object"),
])
def test_metadata_beyond_its_limits_is_refused_at_byte_16(tmp_path, meta, reason):
    err = read_error(tmp_path, header_bytes(meta))
    assert (err.offset, err.reason) == (16, reason)


def with_index(tmp_path, **fields: int) -> tuple[list[rec.Record], RecordingError | None]:
    """HEAD, one frame, then an index record of the given fields (a good one by default)."""
    good = dict(own=22 + len(FRAME), prev=0, start=22, count=1, first_ns=5 * MS, max_ns=5 * MS)
    return stop(tmp_path, HEAD + FRAME + index_record(**(good | fields)))


def test_a_good_index_record_is_read_at_its_limits(tmp_path):
    for fields in ({}, {"start": 22 + len(FRAME), "count": 0}, {"max_ns": 5 * MS, "first_ns": 5 * MS},
                   {"prev": 22 + len(FRAME) - 1}):
        got, err = with_index(tmp_path, **fields)
        assert err is None and [r.kind for r in got] == [1, 2], fields


@pytest.mark.parametrize("fields", [
    {"own": 22}, {"own": 22 + len(FRAME) + 1},  # not where it is
    {"prev": 22 + len(FRAME)},  # points at itself
    {"start": 22 + len(FRAME) + 1},  # a span starting after its index
    {"first_ns": 5 * MS + 1},  # first after max
])
def test_an_index_record_that_lies_is_corrupt(tmp_path, fields):
    got, err = with_index(tmp_path, **fields)
    assert len(got) == 1 and err is not None
    assert (err.offset, err.reason) == (22 + len(FRAME), "corrupt index record")


def test_an_index_payload_of_the_wrong_size_or_marker_is_corrupt(tmp_path):
    good = INDEX_PAYLOAD.pack(rec.INDEX_MARKER, 22 + len(FRAME), 0, 22, 1, 5 * MS, 5 * MS, 1)
    for payload in (good + b"\x00", good[:-1], b"GZIY" + good[4:]):
        got, err = stop(tmp_path, HEAD + FRAME + record_bytes(5 * MS, 2, payload))
        assert len(got) == 1 and err is not None and err.reason == "corrupt index record"


def indexed(tmp_path, n: int = 30, step_ns: int = 100 * MS) -> tuple[bytes, list[rec.Record]]:
    path = tmp_path / "i.gzr"
    w = RecordingWriter(path, {})
    for i in range(n):
        w.write(b"f%d" % i, i * step_ns)
    w.close()
    return path.read_bytes(), list(RecordingReader(path).records())


def index_of(tmp_path, content: bytes) -> rec.Index:
    path = tmp_path / "x.gzr"
    path.write_bytes(content)
    return RecordingReader(path).index()


def test_the_index_is_found_from_the_end_through_its_chain(tmp_path):
    data, records = indexed(tmp_path)
    idx = index_of(tmp_path, data)
    owns = [r.offset for r in records if r.kind == 2]
    assert [s.count for s in idx.spans] == [10, 10, 10] and idx.closed  # rolled at 1 s and 2 s, then closed
    assert idx.tail_start == len(data)
    # cut just after the second index record: two spans, the rest is tail, not closed
    cut = owns[1] + 8 + 58
    idx = index_of(tmp_path, data[:cut] + b"\x00" * 3)
    assert [s.count for s in idx.spans] == [10, 10] and idx.tail_start == cut and not idx.closed
    # cut one byte short of it: only the first span is indexed
    idx = index_of(tmp_path, data[:cut - 1])
    assert [s.count for s in idx.spans] == [10] and idx.tail_start == owns[0] + 8 + 58


def test_a_damaged_index_chain_means_reading_from_the_start(tmp_path):
    data, records = indexed(tmp_path)
    owns = [r.offset for r in records if r.kind == 2]
    empty = rec.Index((), 22, False)
    broken = bytearray(data)
    broken[owns[0] + 8 + 9 + 30] ^= 1  # inside the first index: its checksum fails
    assert index_of(tmp_path, bytes(broken)) == empty
    # a closing index whose chain is fine but whose first span does not start the file
    first = records[0].offset
    fake_start = index_record(owns[0], 0, first + 1, 10, 0, 900 * MS, flags=0)
    spliced = data[:owns[0]] + fake_start + data[owns[0] + len(fake_start):]
    assert index_of(tmp_path, spliced) == empty
    # a version 1 file is never indexed, whatever its bytes say
    v1 = header_bytes(b"{}", version=1) + data[22:]
    assert index_of(tmp_path, v1) == empty


def test_an_index_record_of_another_length_or_kind_is_passed_over(tmp_path):
    data, records = indexed(tmp_path)
    closing = records[-1]
    # the closing index's body re-typed as a frame (good checksum): the index before it counts
    body = bytearray(data[closing.offset + 8:])
    body[8] = 1
    retyped = data[:closing.offset] + struct.pack("<II", len(body), zlib.crc32(bytes(body))) + bytes(body)
    idx = index_of(tmp_path, retyped)
    assert [s.count for s in idx.spans] == [10, 10] and not idx.closed
    longer = data[:closing.offset] + record_bytes(closing.recv_ns, 2, closing.payload + b"\x00")
    assert [s.count for s in index_of(tmp_path, longer).spans] == [10, 10]


def test_seek_uses_the_spans_and_then_the_tail(tmp_path):
    data, records = indexed(tmp_path)
    frames = [r for r in records if r.kind == 1]
    path = tmp_path / "k.gzr"
    path.write_bytes(data)
    r = RecordingReader(path)
    assert list(r.seek(-1)) == frames and list(r.seek(0)) == frames
    assert list(r.seek(1_000 * MS)) == frames[10:] and list(r.seek(1_000 * MS + 1)) == frames[11:]
    assert list(r.seek(2_900 * MS)) == frames[29:] and list(r.seek(2_900 * MS + 1)) == []
    # the unindexed tail of a file cut short: seek still reaches it
    owns = [x.offset for x in records if x.kind == 2]
    path.write_bytes(data[:owns[2]])  # two spans indexed, the third span is tail
    r = RecordingReader(path)
    assert r.index().tail_start == owns[1] + 8 + 58
    assert list(r.seek(2_500 * MS)) == frames[25:]
    assert list(r.seek(1_950 * MS)) == frames[20:]


def test_seek_stops_skipping_at_anything_odd_and_lets_the_checked_scan_name_it(tmp_path):
    frames = [record_bytes(t * MS, 1, b"f") for t in range(5)]
    odd = record_bytes(10 * MS, 7, b"?")
    content = HEAD + b"".join(frames[:3]) + odd + frames[3] + frames[4]
    path = tmp_path / "o.gzr"
    path.write_bytes(content)
    with pytest.raises(RecordingError, match="unknown record kind 7"):
        list(RecordingReader(path).seek(4 * MS))
    short = HEAD + b"".join(frames[:2]) + struct.pack("<II", 3, 0) + b"abc"
    path.write_bytes(short)
    with pytest.raises(RecordingError, match=r"corrupt record \(length 3\)"):
        list(RecordingReader(path).seek(4 * MS))
    path.write_bytes(HEAD + frames[0] + frames[1][:-1])
    with pytest.raises(RecordingError, match="truncated record"):
        list(RecordingReader(path).seek(4 * MS))
    damaged = bytearray(HEAD + b"".join(frames))
    damaged[22 + 2 * len(frames[0]) + 4] ^= 1  # the third frame's checksum, not read while skipping
    path.write_bytes(bytes(damaged))
    assert [f.recv_ns for f in RecordingReader(path).seek(3 * MS)] == [3 * MS, 4 * MS]


def test_a_span_that_does_not_start_right_after_the_index_before_it_breaks_the_chain(tmp_path):
    data, records = indexed(tmp_path)
    owns = [r.offset for r in records if r.kind == 2]
    second = records[[r.offset for r in records].index(owns[1])]
    _, own, prev, start, count, first_ns, max_ns, flags = INDEX_PAYLOAD.unpack(second.payload)
    moved = index_record(own, prev, start + 18, count - 1, first_ns, max_ns, flags, recv_ns=second.recv_ns)
    spliced = data[:owns[1]] + moved + data[owns[1] + len(moved):]
    assert index_of(tmp_path, spliced) == rec.Index((), 22, False)


def test_records_spans_and_indexes_are_frozen_and_slotted():
    values = {rec.Record: (22, 0, 1, b""), rec.IndexSpan: (22, 0, 0, 0), rec.Index: ((), 22, False)}
    for cls, args in values.items():
        obj = cls(*args)
        field = next(iter(dataclasses.fields(obj))).name
        # frozen: a field cannot be set (3.11 raises TypeError for a frozen class with slots)
        with pytest.raises((dataclasses.FrozenInstanceError, TypeError)):
            setattr(obj, field, args[0])
        assert not hasattr(obj, "__dict__"), cls  # slotted


def test_seek_names_a_record_whose_length_is_damaged_short_not_a_byte_inside_it(tmp_path):
    frames = [record_bytes(t * MS, 1, b"gaze.a\x00payload") for t in range(5)]
    damaged = struct.pack("<I", 3) + frames[2][4:]  # the third frame's length field says 3
    at = len(HEAD) + len(frames[0]) + len(frames[1])
    path = tmp_path / "d.gzr"
    path.write_bytes(HEAD + frames[0] + frames[1] + damaged + frames[3] + frames[4])
    with pytest.raises(RecordingError, match=r"corrupt record \(length 3\)") as err:
        list(RecordingReader(path).seek(4 * MS))
    assert err.value.offset == at
