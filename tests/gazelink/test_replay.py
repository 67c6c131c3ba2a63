"""`gazelink replay`: exact timing with an injected clock; byte-identical frames over real
sockets on 127.0.0.1; seek, site, loop; damaged and unknown recordings."""

from __future__ import annotations

import random
import struct
import zlib
import subprocess
import time

import pytest

from gazelink.commands.replay import Waiter, frames_from, run, schedule, site_of
from gazelink.protocol.layout import load_layout
from gazelink.protocol.recording import MAGIC, Record, RecordingError, RecordingReader, RecordingWriter
from gazelink.protocol.transport import Publisher
from gazelink.sender.encoder import Encoder
from gazelink.sender.synthetic import ScriptedParticipant
from tests.published import capture
from tests.support import live
from tests.support.ports import ANY

MS = 1_000_000
S = 1_000_000_000


def session_frames(seconds: float = 1.0, rate: float = 60.0, t0: int = 50 * S):
    """(recv_ns, frame) of two scripted sites at `rate`: gaze, head and the blinks."""
    layout = load_layout(None)
    parts = {s: ScriptedParticipant(layout, s, 7) for s in ("a", "b")}
    enc = {s: Encoder(s) for s in parts}
    out, last = [], -1
    period = round(S / rate)
    for k in range(round(seconds * rate)):
        t = k * period
        for j, site in enumerate(parts):
            cap = t0 + t + j * 2 * MS
            for body in [*parts[site].blink_events(last + 1, t + 1, t0), parts[site].gaze(t), parts[site].head(t)]:
                out.append((cap + 300_000, enc[site].encode(body, cap)))
        last = t
    return out


def write(path, frames):
    w = RecordingWriter(path, {"tool": "test"})
    for recv_ns, frame in frames:
        w.write(frame, recv_ns)
    w.close()
    return path


def recs(times):
    return [Record(0, t, 1, b"gaze.a\x00%d" % i) for i, t in enumerate(times)]


# -- the schedule and the send loop, with an injected clock ---------------------------------

def test_schedule_maps_receive_times_exactly():
    lap = recs([7 * S, 7 * S + 10 * MS, 7 * S + 10 * MS, 7 * S + 33_333_333])
    due = list(schedule(lambda: lap, 1000))
    assert [d.at_ns for d in due] == [1000, 1000 + 10 * MS, 1000 + 10 * MS, 1000 + 33_333_333]
    assert [d.record for d in due] == lap
    fast = list(schedule(lambda: lap, 1000, speed=2.0))
    assert [d.at_ns for d in fast] == [1000, 1000 + 5 * MS, 1000 + 5 * MS, 1000 + 16_666_666]  # rounded half-even
    slow = list(schedule(lambda: lap, 0, speed=0.25))
    assert [d.at_ns for d in slow] == [0, 40 * MS, 40 * MS, 133_333_332]
    with pytest.raises(ValueError):
        next(schedule(lambda: lap, 0, speed=0))


def test_loop_continues_the_rhythm_across_laps():
    lap = recs([2 * S, 2 * S + 20 * MS, 2 * S + 40 * MS])
    items = schedule(lambda: lap, 5 * S, loop=True)
    due = [next(items) for _ in range(9)]
    # the next lap starts one mean spacing (20 ms) after the last frame
    assert [d.at_ns - 5 * S for d in due] == [i * 20 * MS for i in range(9)]
    assert [d.lap for d in due] == [0, 0, 0, 1, 1, 1, 2, 2, 2]
    assert [d.record for d in due] == lap * 3
    single = schedule(lambda: recs([3]), 0, loop=True)
    assert [next(single).at_ns for _ in range(3)] == [0, S, 2 * S]
    assert list(schedule(lambda: [], 0, loop=True)) == []  # nothing to loop: ends


def test_send_loop_keeps_absolute_times_when_woken_late():
    now = [0]
    jitter = random.Random(3)
    lateness = []

    def wait_until(t):  # an oversleeping wait: up to 2 ms late, never early
        late = jitter.randrange(0, 2 * MS)
        lateness.append(late)
        now[0] = max(now[0], t) + late

    sent = []
    lap = recs([i * 5 * MS for i in range(200)])
    stats = run(schedule(lambda: lap, 10 * S), lambda b: sent.append((now[0], b)), lambda: now[0], wait_until)
    assert [b for _, b in sent] == [r.payload for r in lap]
    # each frame is exactly as late as its own wake-up: lateness never accumulates
    assert [t - (10 * S + i * 5 * MS) for i, (t, _) in enumerate(sent)] == lateness
    assert stats.sent == 200 and stats.laps == 1 and stats.late_max_ns == max(lateness)


def test_send_loop_stops_at_duration_and_at_a_bad_record():
    now = [0]

    def wait_until(t):
        now[0] = max(now[0], t)

    lap = recs([i * 10 * MS for i in range(100)])
    sent = []
    stats = run(schedule(lambda: lap, 0, loop=True), sent.append, lambda: now[0], wait_until, end_ns=2500 * MS)
    assert len(sent) == 250 and stats.laps == 3  # 2.5 laps of 1 s each

    def damaged():
        yield from lap[:7]
        raise RecordingError("x.gzr", 1234, "truncated record")

    sent.clear()
    stats = run(schedule(damaged, 0), sent.append, lambda: now[0], wait_until)
    assert sent == [r.payload for r in lap[:7]]
    assert stats.stopped_by is not None and stats.stopped_by.offset == 1234


def test_waiter_idles_far_away_and_spins_near():
    now = [0]
    idles = []

    def clock():
        now[0] += 1_000  # every look at the clock costs 1 µs
        return now[0]

    def idle(ns):
        idles.append(ns)
        now[0] += ns + 150_000  # a sleep that overshoots by 150 µs

    wait = Waiter(clock, idle, spin_ns=300_000)
    wait(50 * MS)
    assert 50 * MS <= now[0] <= 50 * MS + 2_000
    assert idles and max(idles) <= 20 * MS and all(ns > 0 for ns in idles)
    idles.clear()
    wait(now[0] + 200_000)  # closer than the spin threshold: no idling at all
    assert idles == []


def test_site_of_and_frame_selection(tmp_path):
    assert site_of(b"gaze.site-7\x00...") == "site-7"
    assert site_of(b"garbage") is None and site_of(b"gaze\x00x") is None
    frames = session_frames(3.0)
    path = write(tmp_path / "s.gzr", frames + [(frames[-1][0] + 1, b"not a frame")])
    reader = RecordingReader(path)
    seen = set()
    only_b = list(frames_from(reader, None, "b", seen))
    assert [r.payload for r in only_b] == [f for _, f in frames if f.startswith((b"gaze.b", b"head.b", b"blink.b"))]
    assert seen == {"a", "b"}
    t = reader.first_ns() + 1_500 * MS
    got = list(frames_from(reader, t, None, set()))
    want = [f for recv, f in frames if recv >= t] + [b"not a frame"]
    assert [r.payload for r in got] == want and got[0].recv_ns >= t


# -- over real sockets ---------------------------------------------------------------------

def gazelink(*args):
    return live.gazelink(*args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def replaying(path, tmp_path, *args) -> tuple[subprocess.Popen, dict[str, str]]:
    """`gazelink replay PATH --bind` port 0 `ARGS`, bound: the process and where it bound."""
    return live.listening("replay", str(path), "--bind", ANY, *args, ready_file=tmp_path / "replay-ready.json",
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def error_lines(stderr):
    assert "Traceback" not in stderr, stderr
    return [line for line in stderr.splitlines() if line.startswith("gazelink: error:")]


def recorded_so_far(path) -> list[bytes]:
    """The payloads a recording being written holds now ([] while its header or a record is
    still half-written)."""
    try:
        return [r.payload for r in RecordingReader(path)] if path.exists() else []
    except RecordingError:
        return []


def test_record_then_replay_is_byte_identical(tmp_path):
    """A live publisher → `gazelink record` → `gazelink replay` → a subscriber: the same bytes."""
    path = tmp_path / "live.gzr"
    pub = Publisher("tcp://127.0.0.1:*")
    recorder = gazelink("record", str(path), "--connect", pub.endpoint, "--duration", "30")
    try:
        warm = 0
        deadline = time.monotonic() + 30
        while not recorded_so_far(path):  # until the recorder hears us
            assert time.monotonic() < deadline and recorder.poll() is None
            pub.send(b"hello.a\x00warm-up %d" % warm)
            warm += 1
            time.sleep(0.02)
        sent = [f for _, f in session_frames(1.0)]
        for frame in sent:
            pub.send(frame)
            time.sleep(0.004)
        deadline = time.monotonic() + 120
        while sent[-1] not in recorded_so_far(path):  # until the last frame is on disk
            assert time.monotonic() < deadline and recorder.poll() is None, "the recorder never wrote the last frame"
            time.sleep(0.02)
    finally:
        pub.close()
        recorder.terminate()
        recorder.wait(timeout=10)
    assert recorder.returncode == 0
    recorded = [r.payload for r in RecordingReader(path)]
    assert recorded[-len(sent):] == sent and all(p.startswith(b"hello.a\x00warm-up") for p in recorded[:-len(sent)])
    assert RecordingReader(path).index().closed

    replay, bound = replaying(path, tmp_path, "--no-clock", "--wait", "1.0")
    got, err, rc = capture(bound["publish"], replay)
    assert rc == 0, err
    assert [r.data for r in got] == recorded


def test_seek_site_and_loop_over_a_socket(tmp_path):
    frames = session_frames(0.5)
    path = write(tmp_path / "s.gzr", frames)
    first = frames[0][0]
    want = [f for recv, f in frames if recv >= first + 200 * MS and f.startswith((b"gaze.a", b"head.a", b"blink.a"))]
    replay, bound = replaying(path, tmp_path, "--no-clock", "--wait", "1.0", "--seek", "0.2",
                              "--site", "a", "--loop", "--duration", "1.0", "--speed", "2")
    got, err, rc = capture(bound["publish"], replay)
    assert rc == 0, err
    data = [r.data for r in got]
    assert len(data) > 2 * len(want)  # 1 s at double speed of a 0.3 s stretch: several laps
    assert data == (want * 10)[:len(data)]


@pytest.mark.parametrize("damage", ["truncate", "flip"])
def test_damaged_recording_replays_the_good_part_then_says_where(tmp_path, damage):
    frames = session_frames(0.5)
    path = write(tmp_path / "d.gzr", frames)
    records = list(RecordingReader(path))
    bad = records[len(records) // 2]
    data = bytearray(path.read_bytes())
    if damage == "truncate":
        data = data[:bad.offset + 12]
    else:
        data[bad.offset + 20] ^= 0x10
    path.write_bytes(bytes(data))
    replay, bound = replaying(path, tmp_path, "--no-clock", "--wait", "1.0")
    got, err, rc = capture(bound["publish"], replay)
    assert rc == 2
    assert [r.data for r in got] == [r.payload for r in records[:len(records) // 2]]
    (line,) = error_lines(err)
    reason = "truncated record" if damage == "truncate" else "record checksum mismatch"
    assert line == (f"gazelink: error: replayed {len(records) // 2} frames up to the last good record, "
                    f"then stopped: {path}: {reason} at byte {bad.offset}")


def run_cli(*args):
    run = live.run("replay", *args)
    return run.returncode, error_lines(run.stderr)


def test_refusals(tmp_path):
    path = write(tmp_path / "s.gzr", session_frames(0.3))
    bind = ["--bind", ANY, "--no-clock", "--wait", "0"]
    future = tmp_path / "v9.gzr"
    data = path.read_bytes()
    (meta_len,) = struct.unpack_from("<I", data, 12)
    head = MAGIC + struct.pack("<H", 9) + data[10:16 + meta_len]  # a newer format: its checksum is good
    future.write_bytes(head + struct.pack("<I", zlib.crc32(head)) + data[16 + meta_len + 4:])
    rc, lines = run_cli(str(future), *bind)
    assert rc == 2 and len(lines) == 1
    assert str(future) in lines[0] and "unknown recording format version 9" in lines[0]
    rc, lines = run_cli(str(path), *bind, "--site", "zz")
    assert rc == 2 and lines == [f"gazelink: error: no frames from site 'zz' in {path} (it holds a, b)"]
    rc, lines = run_cli(str(path), *bind, "--seek", "5")
    assert rc == 2 and len(lines) == 1 and "past the end" in lines[0] and "0.285 s long" in lines[0]
    run = live.run("replay", str(path), *bind, "--speed", "0")
    assert run.returncode == 2 and "argument --speed: 0 must be more than 0" in run.stderr  # at parse time
    rc, lines = run_cli(str(tmp_path / "missing.gzr"), *bind)
    assert rc == 2 and len(lines) == 1 and "cannot read" in lines[0]
    empty = tmp_path / "empty.gzr"
    RecordingWriter(empty, {}).close()
    rc, lines = run_cli(str(empty), *bind)
    assert rc == 2 and lines == [f"gazelink: error: {empty} holds no frames"]


def test_replayed_recording_answers_clock_probes_in_recording_time(tmp_path):
    """A receiver probing the replay's clock sees the recording's clock, so it can place the
    replayed capture and blink times on its own."""
    from gazelink.protocol.transport import ClockClient

    frames = session_frames(3.0)
    path = write(tmp_path / "s.gzr", frames)
    replay, bound = replaying(path, tmp_path, "--wait", "0.5")
    assert bound["clock"].rpartition(":")[2] == str(int(bound["publish"].rpartition(":")[2]) + 1)
    client = ClockClient(bound["clock"], "tester")
    samples = []
    try:
        deadline = time.monotonic() + 30
        while len(samples) < 5 and time.monotonic() < deadline and replay.poll() is None:
            samples += client.exchange(timeout_ms=200)
            time.sleep(0.05)
    finally:
        client.close()
        replay.terminate()
        replay.communicate(timeout=10)
    assert len(samples) >= 5
    first = frames[0][0]
    for smp in samples:  # the server's clock lies within the recording's stretch of time
        assert first - S <= smp.t2_ns <= frames[-1][0] + S
