import struct
import zlib

import pytest

from gazelink.protocol import recording
from gazelink.protocol.recording import (
    INDEX_INTERVAL_NS,
    INDEX_MARKER,
    INDEX_MAX_RECORDS,
    INDEX_PAYLOAD,
    KIND_INDEX,
    MAGIC,
    RecordingError,
    RecordingReader,
    RecordingWriter,
)

MS = 1_000_000


def make(path, n=5, step_ns=1000, **kw):
    w = RecordingWriter(path, {"tool": "test"}, **kw)
    for i in range(n):
        w.write(b"frame-%d" % i, recv_ns=step_ns * i)
    w.close()
    return path


def collect(it):
    """Records up to the first error, and the error (or None)."""
    got = []
    try:
        for rec in it:
            got.append(rec)
    except RecordingError as exc:
        return got, exc
    return got, None


def reference_seek(frames, t):
    for i, rec in enumerate(frames):
        if rec.recv_ns >= t:
            return frames[i:]
    return []


def header_bytes(meta: bytes, version: int = 2, flags: int = 0) -> bytes:
    """A file header with a good checksum around whatever `meta` holds."""
    head = MAGIC + struct.pack("<HHI", version, flags, len(meta)) + meta
    return head + struct.pack("<I", zlib.crc32(head))


def record_bytes(recv_ns: int, kind: int, payload: bytes) -> bytes:
    body = struct.pack("<qB", recv_ns, kind) + payload
    return struct.pack("<II", len(body), zlib.crc32(body)) + body


def v1_bytes(frames, meta=b"{}"):
    """A version 1 file, packed by hand as the v1 spec says (no index records)."""
    head = MAGIC + struct.pack("<HHI", 1, 0, len(meta)) + meta
    out = head + struct.pack("<I", zlib.crc32(head))
    for recv_ns, kind, payload in frames:
        body = struct.pack("<qB", recv_ns, kind) + payload
        out += struct.pack("<II", len(body), zlib.crc32(body)) + body
    return out


def test_round_trip(tmp_path):
    path = make(tmp_path / "r.gzr")
    reader = RecordingReader(path)
    assert reader.meta == {"tool": "test"} and reader.version == 2
    recs = list(reader)
    assert [r.payload for r in recs] == [b"frame-%d" % i for i in range(5)]
    assert [r.recv_ns for r in recs] == [0, 1000, 2000, 3000, 4000]
    assert {r.kind for r in recs} == {recording.KIND_FRAME}
    assert [r.kind for r in reader.records()][-1] == KIND_INDEX  # the closing index
    assert reader.first_ns() == 0


def test_never_overwrites_without_force(tmp_path):
    path = make(tmp_path / "r.gzr")
    before = path.read_bytes()
    with pytest.raises(FileExistsError, match="--force"):
        RecordingWriter(path, {})
    assert path.read_bytes() == before
    make(path, n=1, force=True)
    assert len(list(RecordingReader(path))) == 1


def test_truncated_file_yields_good_records_then_names_the_offset(tmp_path):
    path = make(tmp_path / "r.gzr")
    data = path.read_bytes()
    all_records = list(RecordingReader(path).records())
    for cut in range(all_records[0].offset, len(data)):
        path.write_bytes(data[:cut])
        good, err = collect(RecordingReader(path).records())
        whole = [r for r in all_records if r.offset + 8 + 9 + len(r.payload) <= cut]
        assert good == whole
        boundary = whole[-1].offset + 8 + 9 + len(whole[-1].payload) if whole else all_records[0].offset
        if cut == boundary:
            assert err is None  # cut on a record boundary: a shorter but good file
        else:
            assert err is not None and str(path) in str(err)
            assert err.offset == all_records[len(whole)].offset
            assert err.reason in ("truncated record", "truncated record header")


def test_flipped_byte_is_a_checksum_error(tmp_path):
    path = make(tmp_path / "r.gzr")
    data = bytearray(path.read_bytes())
    data[-2] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match="checksum"):
        list(RecordingReader(path))
    data = bytearray(make(tmp_path / "r2.gzr").read_bytes())
    second = list(RecordingReader(tmp_path / "r2.gzr"))[1]
    data[second.offset + 20] ^= 0x01
    path.write_bytes(bytes(data))
    good, err = collect(RecordingReader(path))
    assert len(good) == 1 and err.offset == second.offset and err.reason == "record checksum mismatch"


def test_header_errors(tmp_path):
    path = make(tmp_path / "r.gzr")
    data = path.read_bytes()
    cases = {
        "bad magic": b"NOTAREC!" + data[8:],
        "unknown recording format version 9 .this build reads versions 1 and 2": header_bytes(b"{}", version=9),
        "too short": data[:5],
        "header checksum": data[:18] + b"X" + data[19:],
        "truncated header": data[:22],
    }
    for reason, content in cases.items():
        path.write_bytes(content)
        with pytest.raises(RecordingError, match=reason):
            RecordingReader(path)
    with pytest.raises(RecordingError, match="cannot read"):
        RecordingReader(tmp_path / "missing.gzr")


def test_golden_file_pins_the_format(tmp_path, golden_bytes):
    w = RecordingWriter(tmp_path / "g.gzr", {"tool": "golden"}, clock=lambda: 0)
    w.write(b"gaze.a\x00one", 5 * MS)
    w.write(b"head.a\x00two", 5 * MS + INDEX_INTERVAL_NS)  # opens a second span
    w.close()
    golden_bytes("recording/small_v2.gzr", (tmp_path / "g.gzr").read_bytes())
    golden_bytes("recording/small_v1.gzr", v1_bytes([(5 * MS, 1, b"gaze.a\x00one"), (6 * MS, 1, b"head.a\x00two")]))


def test_version_1_files_are_read_and_seek_without_an_index(tmp_path):
    path = tmp_path / "v1.gzr"
    path.write_bytes(v1_bytes([(i * 10 * MS, 1, b"f%d" % i) for i in range(50)]))
    reader = RecordingReader(path)
    assert reader.version == 1 and reader.index().spans == ()
    assert [r.payload for r in reader.seek(245 * MS)] == [b"f%d" % i for i in range(25, 50)]
    path.write_bytes(v1_bytes([(0, 1, b"f"), (1, KIND_INDEX, b"x" * INDEX_PAYLOAD.size)]))
    good, err = collect(RecordingReader(path))
    assert len(good) == 1 and err.reason == "unknown record kind 2"


def test_index_records_every_second_and_every_n_records(tmp_path):
    path = tmp_path / "r.gzr"
    w = RecordingWriter(path, {})
    times = [i * 10 * MS for i in range(350)]  # 3.5 s at 100 Hz
    times += [times[-1] + 1 + i for i in range(INDEX_MAX_RECORDS + 5)]  # a dense burst
    for i, t in enumerate(times):
        w.write(b"x%d" % i, t)
    w.close()
    reader = RecordingReader(path)
    idx = reader.index()
    assert idx.closed
    counts = [s.count for s in idx.spans]
    assert sum(counts) == len(times)
    assert counts[:3] == [100, 100, 100]  # one span per second of receive time
    assert INDEX_MAX_RECORDS in counts  # and never more records than that in one span
    assert max(counts) == INDEX_MAX_RECORDS
    frames = list(reader)
    pos = 0
    for span in idx.spans:
        assert frames[pos].offset == span.start
        assert span.first_ns == frames[pos].recv_ns
        assert span.max_ns == max(f.recv_ns for f in frames[pos:pos + span.count])
        pos += span.count


def seek_cases(frames):
    ts = {frames[0].recv_ns - 1, frames[-1].recv_ns + 1}
    for f in frames[::7]:
        ts |= {f.recv_ns - 1, f.recv_ns, f.recv_ns + 1}
    return sorted(ts)


def test_seek_lands_on_the_first_record_at_or_after_the_time(tmp_path):
    path = tmp_path / "r.gzr"
    w = RecordingWriter(path, {})
    for i in range(600):  # 6 s, four messages per 40 ms tick, some at the same instant
        w.write(b"m%d" % i, 1_000 * MS + (i // 4) * 40 * MS + (i % 4 == 3) * 3 * MS)
    w.close()
    reader = RecordingReader(path)
    assert len(reader.index().spans) == 6  # the closing index ends the last one
    frames = list(reader)
    for t in seek_cases(frames):
        assert list(reader.seek(t)) == reference_seek(frames, t), t


def test_seek_does_not_read_the_records_before_its_span(tmp_path):
    path = make(tmp_path / "r.gzr", n=500, step_ns=10 * MS)
    data = bytearray(path.read_bytes())
    frames = list(RecordingReader(path))
    data[frames[3].offset + 20] ^= 0x40  # damage the first second
    path.write_bytes(bytes(data))
    reader = RecordingReader(path)
    good, err = collect(reader)
    assert len(good) == 3 and err.reason == "record checksum mismatch"
    assert list(reader.seek(frames[250].recv_ns)) == frames[250:]


def test_seek_in_a_file_cut_short_by_a_crash(tmp_path):
    path = make(tmp_path / "r.gzr", n=500, step_ns=10 * MS)
    data = path.read_bytes()
    frames = list(RecordingReader(path))
    cut = frames[437].offset + 11  # mid-record, and no closing index
    path.write_bytes(data[:cut])
    reader = RecordingReader(path)
    idx = reader.index()
    assert not idx.closed and sum(s.count for s in idx.spans) == 400
    for t in seek_cases(frames[:437]):
        got, err = collect(reader.seek(t))
        assert got == reference_seek(frames[:437], t), t
        assert err is not None and err.offset == frames[437].offset and err.reason == "truncated record"


def test_index_markers_inside_payloads_do_not_fool_the_reader(tmp_path):
    path = tmp_path / "r.gzr"
    w = RecordingWriter(path, {})
    fake = INDEX_PAYLOAD.pack(INDEX_MARKER, 0, 0, 0, 1, 0, 0, 1)
    for i in range(300):
        w.write((INDEX_MARKER, fake, fake + b"%d" % i)[i % 3], i * 10 * MS)
    w.close()
    reader = RecordingReader(path)
    idx = reader.index()
    assert idx.closed and sum(s.count for s in idx.spans) == 300
    frames = list(reader)
    for t in seek_cases(frames):
        assert list(reader.seek(t)) == reference_seek(frames, t)


def test_seek_with_receive_times_out_of_order(tmp_path):
    path = tmp_path / "r.gzr"
    w = RecordingWriter(path, {})
    times = [(i * 37 % 101) * 30 * MS for i in range(400)]
    for i, t in enumerate(times):
        w.write(b"%d" % i, t)
    w.close()
    reader = RecordingReader(path)
    frames = list(reader)
    for t in sorted(set(times))[::5] + [max(times) + 1]:
        assert list(reader.seek(t)) == reference_seek(frames, t)


def test_writer_owns_the_index_kind_and_checks_sizes(tmp_path):
    w = RecordingWriter(tmp_path / "r.gzr", {})
    with pytest.raises(ValueError, match="index records are the writer's own"):
        w.write(b"x", 0, kind=KIND_INDEX)
    with pytest.raises(ValueError, match="exceeds"):
        w.write(b"x" * recording.MAX_RECORD, 0)
    with pytest.raises(ValueError, match="64-bit integer"):
        w.write(b"x", 1.5)
    w.close()
    w.close()  # closing twice is harmless
    reader = RecordingReader(tmp_path / "r.gzr")
    assert list(reader) == [] and reader.index().closed and reader.first_ns() is None
    with pytest.raises(ValueError, match="metadata too large"):
        RecordingWriter(tmp_path / "big.gzr", {"x": "y" * recording.MAX_META})
    assert not (tmp_path / "big.gzr").exists()


def test_a_corrupt_index_record_is_reported(tmp_path):
    path = make(tmp_path / "r.gzr", n=3)
    reader = RecordingReader(path)
    closing = list(reader.records())[-1]
    data = bytearray(path.read_bytes())
    at = closing.offset + 8 + 9 + 4  # the index's own-offset field: wrong, with a good checksum
    data[at:at + 8] = struct.pack("<Q", 7)
    body = bytes(data[closing.offset + 8:])
    data[closing.offset + 4:closing.offset + 8] = struct.pack("<I", zlib.crc32(body))
    path.write_bytes(bytes(data))
    good, err = collect(RecordingReader(path))
    assert len(good) == 3 and err.reason == "corrupt index record"
    assert RecordingReader(path).index().spans == ()  # unusable index: seeking reads from the start


# -- damaged headers and times (issue 14): one named error, never another exception ----------

@pytest.mark.parametrize("meta,reason", [
    (b"[" * 1000 + b"]" * 1000, "nested deeper than 32 levels"),
    (b'{"a": ' + b"[" * 40 + b"]" * 40 + b"}", "nested deeper than 32 levels"),
    (b'{"n": ' + b"7" * 100_000 + b"}", "an integer of 100000 digits"),
    (b"[1, 2]", "is a JSON list, not an object"),
    (b'"just text"', "is a JSON str, not an object"),
    (b'{"x": NaN}', "holds NaN, which is not JSON"),
])
def test_bad_header_metadata_is_named_with_file_and_offset(tmp_path, meta, reason):
    path = tmp_path / "m.gzr"
    path.write_bytes(header_bytes(meta) + record_bytes(0, 1, b"gaze.a\x00x"))
    with pytest.raises(RecordingError, match=reason) as err:
        RecordingReader(path)
    assert str(path) in str(err.value) and err.value.offset == 16


def test_header_flags_must_be_zero(tmp_path):
    path = tmp_path / "f.gzr"
    path.write_bytes(header_bytes(b"{}", flags=4))
    with pytest.raises(RecordingError, match="unknown header flags 0x0004"):
        RecordingReader(path)


def test_the_header_checksum_is_checked_before_the_version(tmp_path):
    path = make(tmp_path / "r.gzr")
    data = bytearray(path.read_bytes())
    data[8] = 9  # damage, not a newer format: the checksum says so
    path.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match="header checksum mismatch"):
        RecordingReader(path)


@pytest.mark.parametrize("bad_ns", [2**63 - 1, -2**63, 8 * 24 * 3600 * 10**9])
def test_a_receive_time_outside_the_files_span_ends_the_readable_part(tmp_path, bad_ns):
    path = tmp_path / "t.gzr"
    good = [record_bytes(t * MS, 1, b"gaze.a\x00x") for t in (0, 10, 20)]
    path.write_bytes(header_bytes(b"{}") + b"".join(good) + record_bytes(bad_ns, 1, b"gaze.a\x00y"))
    frames, err = collect(RecordingReader(path))
    assert len(frames) == 3 and err is not None and "from the first record's" in err.reason
    assert err.offset == len(header_bytes(b"{}")) + sum(map(len, good))
    frames, err = collect(RecordingReader(path).seek(15 * MS))
    assert len(frames) == 1 and err is not None
