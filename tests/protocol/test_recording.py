import struct

import pytest

from protocol.recording import MAGIC, RecordingError, RecordingReader, RecordingWriter


def make(path, n=5, **kw):
    w = RecordingWriter(path, {"tool": "test"}, **kw)
    for i in range(n):
        w.write(b"frame-%d" % i, recv_ns=1000 * i)
    w.close()
    return path


def test_round_trip(tmp_path):
    path = make(tmp_path / "r.gzr")
    reader = RecordingReader(path)
    assert reader.meta == {"tool": "test"}
    recs = list(reader)
    assert [r.payload for r in recs] == [b"frame-%d" % i for i in range(5)]
    assert [r.recv_ns for r in recs] == [0, 1000, 2000, 3000, 4000]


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
    path.write_bytes(data[:-3])
    reader = RecordingReader(path)
    good = []
    with pytest.raises(RecordingError) as err:
        for rec in reader:
            good.append(rec)
    assert len(good) == 4
    assert err.value.offset == good[-1].offset + 8 + 9 + len(good[-1].payload)
    assert "truncated record" in str(err.value) and str(path) in str(err.value)


def test_flipped_byte_is_a_checksum_error(tmp_path):
    path = make(tmp_path / "r.gzr")
    data = bytearray(path.read_bytes())
    data[-2] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match="checksum"):
        list(RecordingReader(path))


def test_header_errors(tmp_path):
    path = make(tmp_path / "r.gzr")
    data = path.read_bytes()
    cases = {
        "bad magic": b"NOTAREC!" + data[8:],
        "unknown recording format version 9": MAGIC + struct.pack("<H", 9) + data[10:],
        "too short": data[:5],
        "header checksum": data[:18] + b"X" + data[19:],
    }
    for reason, content in cases.items():
        path.write_bytes(content)
        with pytest.raises(RecordingError, match=reason):
            RecordingReader(path)
    with pytest.raises(RecordingError, match="cannot read"):
        RecordingReader(tmp_path / "missing.gzr")
