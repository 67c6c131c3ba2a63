"""CSV export and import: the round trip, what each row holds, and one clear line per bad input."""

from __future__ import annotations

import csv
import io
import subprocess
import sys

import msgspec
import pytest

from gazelink.csv_io import COLUMNS, IMPORT_EPOCH_NS, CsvError, ExportCounts, frames_from_rows, rows_from_records
from gazelink.protocol import codec
from gazelink.protocol.layout import load_layout
from gazelink.protocol.messages import BlinkEvent, GazeState, HeadPose, Hello
from gazelink.protocol.recording import RecordingReader, RecordingWriter
from gazelink.sender.encoder import Encoder
from gazelink.sender.sources import ReplaySource
from gazelink.sender.synthetic import ScriptedParticipant

MS = 1_000_000
S = 1_000_000_000


def session(path, seconds=6.0, rate=30.0):
    """A recording as the demo makes one: two scripted sites, hello every second, blinks."""
    layout = load_layout(None)
    parts = {s: ScriptedParticipant(layout, s, 11) for s in ("a", "b")}
    enc = {s: Encoder(s) for s in parts}
    w = RecordingWriter(path, {"tool": "test"})
    t0, last, period = 40 * S, -1, round(S / rate)
    for k in range(round(seconds * rate)):
        t = k * period
        for j, site in enumerate(parts):
            cap = t0 + t + j * MS
            bodies = [*parts[site].blink_events(last + 1, t + 1, t0), parts[site].gaze(t), parts[site].head(t)]
            if k % round(rate) == 0:
                bodies.insert(0, Hello(site, site.upper(), 1, "north" if site == "a" else "south"))
            for body in bodies:
                w.write(enc[site].encode(body, cap), cap + 700_000 + j * 13_000)
        last = t
    w.write(b"garbage on the wire", t0 + round(seconds * S))
    w.close()
    return path


def gazelink(*args):
    run = subprocess.run([sys.executable, "-m", "gazelink", *args], capture_output=True, text=True, timeout=60)
    assert "Traceback" not in run.stderr, run.stderr
    return run


def error_lines(run):
    return [line for line in run.stderr.splitlines() if line.startswith("gazelink: error:")]


def samples(path):
    """Every gaze, blink and head frame of a recording as (site, seq, body), a blink's start
    taken relative to its message's capture time (the CSV keeps that, not the sender's clock)."""
    out = []
    for rec in RecordingReader(path):
        try:
            frame = codec.decode_frame(rec.payload)
        except codec.DecodeError:
            continue
        body = frame.packet.body
        if isinstance(body, BlinkEvent):
            body = msgspec.structs.replace(body, start_ns=body.start_ns - frame.packet.capture_ns + 100 * S)
        if isinstance(body, GazeState | BlinkEvent | HeadPose):
            out.append((frame.site_id, frame.packet.seq, body))
    return out


def test_export_import_round_trip(tmp_path):
    rec = session(tmp_path / "s.gzr")
    out1, back, out2 = tmp_path / "s.csv", tmp_path / "back.gzr", tmp_path / "again.csv"
    assert gazelink("export", str(rec), str(out1)).returncode == 0
    run = gazelink("import", str(out1), str(back))
    assert run.returncode == 0, run.stderr
    assert gazelink("export", str(back), str(out2)).returncode == 0
    assert out2.read_bytes() == out1.read_bytes()
    assert samples(back) == samples(rec)  # same messages, same sequence numbers, same floats
    rows = list(csv.DictReader(out1.open()))
    assert list(rows[0]) == list(COLUMNS)
    assert {r["kind"] for r in rows} == {"gaze", "blink", "head"}
    assert rows[0]["time_s"] == "0.000000000"
    # the imported recording replays as a participant (hello regenerated, blinks retimed)
    hellos = [r for r in RecordingReader(back) if r.payload.startswith(b"hello.")]
    assert len(hellos) == 2 * 6
    src = ReplaySource(back, start_ns=0, site_id="b")
    assert src.next_time() == 0


def test_rows_hold_what_the_messages_say(tmp_path):
    path = tmp_path / "one.gzr"
    w = RecordingWriter(path, {})
    enc = Encoder("a")
    w.write(enc.encode(Hello("a", "A", 1, "north"), 5 * S), 5 * S)
    w.write(enc.encode(GazeState((0.1, 1.25, -0.35), 0.5, 0.25, 0.875, 2, "b", 3), 5 * S), 5 * S + 2 * MS)
    w.write(enc.encode(BlinkEvent(5 * S + 60 * MS, 180 * MS, 1, 4), 5 * S + 100 * MS), 5 * S + 102 * MS)
    w.write(enc.encode(HeadPose((0.0, 1.2, 0.35), (0.0, 0.0, 1.0, 0.0)), 5 * S + 100 * MS), 5 * S + 103 * MS)
    w.close()
    counts = ExportCounts()
    rows = list(rows_from_records(RecordingReader(path), counts))
    assert counts.hellos == 1 and counts.rows == {"gaze": 1, "blink": 1, "head": 1}
    gaze, blink, head = rows
    assert {k: v for k, v in gaze.items() if v} == {
        "time_s": "0.000000000", "site": "a", "kind": "gaze", "seq": "0", "fixation_x": "0.1",
        "fixation_y": "1.25", "fixation_z": "-0.35", "openness_left": "0.5", "openness_right": "0.25",
        "confidence": "0.875", "tracking": "fixation", "target": "b", "blink_count": "3"}
    # received 100 ms after the gaze; began 40 ms before its own message's capture
    assert {k: v for k, v in blink.items() if v} == {
        "time_s": "0.100000000", "site": "a", "kind": "blink", "seq": "0", "blink_count": "4",
        "blink_start_s": "0.060000000", "blink_duration_s": "0.180000000", "blink_eyes": "left"}
    assert [head[c] for c in ("time_s", "head_x", "head_y", "head_z", "head_qw", "head_qx", "head_qy", "head_qz")] \
        == ["0.101000000", "0.0", "1.2", "0.35", "0.0", "0.0", "1.0", "0.0"]


HEADER = ",".join(COLUMNS)


def gaze_row(t="0.0", site="a", **over):
    values = dict.fromkeys(COLUMNS, "")
    values.update(time_s=t, site=site, kind="gaze", fixation_x="0", fixation_y="1.2", fixation_z="-0.35",
                  openness_left="1", openness_right="1", confidence="0.9", tracking="tracking", blink_count="0")
    values.update(over)
    return ",".join(values[c] for c in COLUMNS)


def convert(text):
    reader = csv.reader(io.StringIO(text))
    header = next(reader)
    return list(frames_from_rows("in.csv", header, ((reader.line_num, v) for v in reader), load_layout(None)))


def test_import_from_another_tracker():
    blink = dict.fromkeys(COLUMNS, "")
    blink.update(time_s="0.5", site="b", kind="blink", blink_count="1", blink_start_s="0.45",
                 blink_duration_s="0.15", blink_eyes="both")
    text = "\n".join([HEADER, gaze_row("0"), gaze_row("0.0166666667", site="b"), "",
                      ",".join(blink[c] for c in COLUMNS), gaze_row("1.2", target="b")]) + "\n"
    frames = convert(text)
    decoded = [(recv, codec.decode_frame(f)) for recv, f in frames]
    kinds = [(f.site_id, type(f.packet.body).__name__) for _, f in decoded]
    assert kinds == [("a", "Hello"), ("a", "GazeState"), ("b", "Hello"), ("b", "GazeState"), ("b", "BlinkEvent"),
                     ("a", "Hello"), ("a", "GazeState")]  # a hello a second per site
    assert [recv - IMPORT_EPOCH_NS for recv, _ in decoded] == [0, 0, 16_666_667, 16_666_667, 500 * MS,
                                                               1200 * MS, 1200 * MS]
    blink_frame = decoded[4][1]
    assert blink_frame.packet.body.start_ns == IMPORT_EPOCH_NS + 450 * MS
    assert blink_frame.packet.capture_ns == IMPORT_EPOCH_NS + 500 * MS
    assert [f.packet.seq for _, f in decoded if isinstance(f.packet.body, GazeState) and f.site_id == "a"] == [0, 1]


@pytest.mark.parametrize("text,line,reason", [
    (HEADER.replace(",head_qz", "") + "\n", 1, "missing column(s) head_qz"),
    (HEADER + ",pupil_mm\n", 1, "unknown column(s) pupil_mm"),
    (HEADER + "\n" + gaze_row() + ",extra\n", 2, "24 values, the header has 23 columns"),
    (HEADER + "\n" + gaze_row(openness_left="1.5") + "\n", 2, "openness_left: Expected `float` <= 1.0"),
    (HEADER + "\n" + gaze_row(fixation_y="high") + "\n", 2, "fixation_y 'high' is not a number"),
    (HEADER + "\n" + gaze_row(fixation_z="nan") + "\n", 2, "fixation_z 'nan' is not a finite number"),
    (HEADER + "\n" + gaze_row(fixation_z="250") + "\n", 2, "fixation_z: Expected `float` <= 100.0"),
    (HEADER + "\n" + gaze_row(tracking="blinking") + "\n", 2, "tracking 'blinking' is not one of lost, tracking"),
    (HEADER + "\n" + gaze_row(target="Bob!") + "\n", 2, "target: Expected `str` matching regex"),
    (HEADER + "\n" + gaze_row(blink_count="-1") + "\n", 2, "blink_count '-1' is not a whole number"),
    (HEADER + "\n" + gaze_row(confidence="") + "\n", 2, "confidence is empty; a gaze row needs"),
    (HEADER + "\n" + gaze_row(head_x="0.1") + "\n", 2, "head_x must be empty in a gaze row"),
    (HEADER + "\n" + gaze_row(kind="pupil") + "\n", 2, "kind 'pupil' is not one of gaze, blink, head"),
    (HEADER + "\n" + gaze_row(site="zz") + "\n", 2, "site 'zz' is not in the session layout"),
    (HEADER + "\n" + gaze_row("1.0") + "\n" + gaze_row("0.5") + "\n", 3, "time_s 0.5 is before the previous row's"),
    (HEADER + "\n" + gaze_row("soon") + "\n", 2, "time_s 'soon' is not a number of seconds"),
    (HEADER + "\n" + gaze_row(seq="4294967296") + "\n", 2, "seq 4294967296 does not fit in 32 bits"),
    (HEADER + "\n" + gaze_row(target='"b\n"') + "\n", 3, "target: Expected `str` matching regex"),
    (HEADER + "\n" + gaze_row(target='"\n"') + "\n", 3, "target: Expected `str` matching regex"),
    (HEADER + "\n" + gaze_row(site='"a\n"') + "\n", 3, "is not in the session layout"),
    (HEADER + "\n" + gaze_row("1e15") + "\n", 2, "time_s 1e15 is beyond a recording's clock"),
    (HEADER + "\n" + gaze_row("99999999999999999999999") + "\n", 2, "is beyond a recording's clock"),
])
def test_bad_rows_are_named(text, line, reason):
    with pytest.raises(CsvError) as err:
        convert(text)
    assert err.value.line == line and reason in err.value.reason, err.value.reason


def test_bad_blink_and_head_rows():
    blink = dict.fromkeys(COLUMNS, "")
    blink.update(time_s="0", site="a", kind="blink", blink_count="1", blink_start_s="0", blink_duration_s="6",
                 blink_eyes="both")
    with pytest.raises(CsvError, match="blink_duration_s 6 is not in 0..5 s"):
        convert(HEADER + "\n" + ",".join(blink[c] for c in COLUMNS))
    head = dict.fromkeys(COLUMNS, "")
    head.update(time_s="0", site="a", kind="head", head_x="0", head_y="1", head_z="0", head_qw="1", head_qx="0.5",
                head_qy="0", head_qz="0")
    with pytest.raises(CsvError, match="line 2: orientation is not a unit quaternion"):
        convert(HEADER + "\n" + ",".join(head[c] for c in COLUMNS))


def test_import_command_errors_and_never_overwrites(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text(HEADER + "\n" + gaze_row() + "\n" + gaze_row("0.1", confidence="2") + "\n")
    out = tmp_path / "out.gzr"
    run = gazelink("import", str(bad), str(out))
    assert run.returncode == 2
    assert error_lines(run) == [f"gazelink: error: {bad} line 3: confidence: Expected `float` <= 1.0"]
    assert not out.exists()  # checked in full before anything is written
    for content, reason in [(b"", "empty file"), (b"\xff\xfe\x00garbage", "not UTF-8")]:
        bad.write_bytes(content)
        run = gazelink("import", str(bad), str(out))
        assert run.returncode == 2 and len(error_lines(run)) == 1 and reason in run.stderr
    good = tmp_path / "good.csv"
    good.write_text(HEADER + "\n" + gaze_row() + "\n")
    out.write_bytes(b"keep me")
    run = gazelink("import", str(good), str(out))
    assert run.returncode == 2 and "--force" in run.stderr and out.read_bytes() == b"keep me"
    assert gazelink("import", str(good), str(out), "--force").returncode == 0
    assert len(samples(out)) == 1


def test_export_command_errors_and_never_overwrites(tmp_path):
    rec = session(tmp_path / "s.gzr", seconds=2.0)
    out = tmp_path / "s.csv"
    out.write_text("keep me")
    run = gazelink("export", str(rec), str(out))
    assert run.returncode == 2 and "--force" in run.stderr and out.read_text() == "keep me"
    records = list(RecordingReader(rec))
    cut = records[100]
    rec.write_bytes(rec.read_bytes()[:cut.offset + 5])
    run = gazelink("export", str(rec), str(out), "--force")
    assert run.returncode == 2
    (line,) = error_lines(run)
    assert f"{rec}: truncated record header at byte {cut.offset}" in line and "up to the last good record" in line
    written = list(csv.DictReader(out.open()))
    hellos = sum(r.payload.startswith(b"hello.") for r in records[:100])
    assert len(written) == 100 - hellos
    run = gazelink("export", str(tmp_path / "missing.gzr"), str(tmp_path / "x.csv"))
    assert run.returncode == 2 and "cannot read" in run.stderr and not (tmp_path / "x.csv").exists()
