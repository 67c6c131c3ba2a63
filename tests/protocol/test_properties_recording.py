"""Property tests of the recording reader: any damage to a real recording gives the good frames
and then one RecordingError naming file and offset — through plain reading, seeking and the
index — never another exception, never a receive time outside the file's span."""

from __future__ import annotations

import tempfile
from pathlib import Path

from hypothesis import given
from hypothesis import strategies as st

from gazelink.protocol import codec
from gazelink.protocol.messages import GazeState, TrackingState
from gazelink.protocol.recording import MAX_SPAN_NS, RecordingError, RecordingReader, RecordingWriter
from tests.support.fuzz import PROPERTY_SETTINGS, mutations

GOLDEN = Path(__file__).parents[1] / "golden" / "recording"


def _session_bytes() -> bytes:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "s.gzr"
        w = RecordingWriter(path, {"tool": "test", "layout_toml": "[room]\nwidth = 4.0\n"})
        for i in range(60):
            t = 10**9 + i * 40_000_000  # 2.4 s: three index spans
            g = GazeState((0.0, 1.2, -0.35 + i / 1000), 1.0, 1.0, 0.9, TrackingState.FIXATION, "b", i // 20)
            w.write(codec.encode_frame("a", g, i, t), t)
        w.close()
        return path.read_bytes()


FILES = [_session_bytes(), (GOLDEN / "small_v1.gzr").read_bytes(), (GOLDEN / "small_v2.gzr").read_bytes()]


def read_everything(path: Path) -> None:
    try:
        reader = RecordingReader(path)
    except RecordingError as exc:
        assert exc.path == str(path) and exc.offset >= 0
        return
    assert isinstance(reader.meta, dict)
    first = None
    for it in (reader.frames(), reader.seek(0), reader.seek(10**9 + 500_000_000), reader.seek(2**62)):
        try:
            for rec in it:
                first = rec.recv_ns if first is None else first
                assert abs(rec.recv_ns - first) <= 2 * MAX_SPAN_NS
                assert 0 <= rec.offset < reader.size
        except RecordingError as exc:
            assert exc.path == str(path) and 0 <= exc.offset <= reader.size
    reader.index()


@PROPERTY_SETTINGS
@given(st.sampled_from(FILES).flatmap(mutations))
def test_any_damage_is_one_named_error(data):
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "damaged.gzr"
        path.write_bytes(data)
        read_everything(path)


@PROPERTY_SETTINGS
@given(st.binary(max_size=300))
def test_any_bytes_are_one_named_error(data):
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "noise.gzr"
        path.write_bytes(b"GZREC\x00\r\n" + data)
        read_everything(path)


json_text = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
                         lambda inner: (st.lists(inner, max_size=4)
                                        | st.dictionaries(st.text(max_size=4), inner, max_size=4)),
                         max_leaves=20).map(lambda v: __import__("json").dumps(v).encode())


@PROPERTY_SETTINGS
@given(json_text | st.binary(max_size=200) | st.integers(0, 60).map(lambda n: b"[" * n + b"]" * n))
def test_any_metadata_behind_a_good_checksum(meta):
    import struct
    import zlib

    head = b"GZREC\x00\r\n" + struct.pack("<HHI", 2, 0, len(meta)) + meta
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "meta.gzr"
        path.write_bytes(head + struct.pack("<I", zlib.crc32(head)) + FILES[0][FILES[0].index(b"}") + 5:])
        read_everything(path)
