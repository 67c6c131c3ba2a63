import pytest

from gazelink.protocol import codec
from gazelink.protocol.messages import BlinkEvent, Eyes, GazeState, TrackingState
from gazelink.protocol.recording import RecordingWriter
from gazelink.sender.sources import ReplaySource

MS = 1_000_000


def gaze(i):
    return GazeState((0.0, 1.2, 0.01 * i), 1.0, 1.0, 1.0, TrackingState.FIXATION, "", 0)


def write(path, site="a", n=10):
    w = RecordingWriter(path, {})
    for i in range(n):
        t = 5_000 * MS + i * 20 * MS
        w.write(codec.encode_frame(site, gaze(i), i, t), t + MS)
    w.write(codec.encode_frame(site, BlinkEvent(5_000 * MS + 50 * MS, 200 * MS, Eyes.BOTH, 1), 0, 5_000 * MS + 50 * MS),
            5_051 * MS)
    w.write(b"not a frame", 5_052 * MS)
    w.close()


def test_replay_keeps_original_timing_and_retimes_blinks(tmp_path):
    path = tmp_path / "r.gzr"
    write(path)
    src = ReplaySource(path, start_ns=100 * MS)
    times, bodies = [], []
    while (t := src.next_time()) is not None:
        got = src.take(t)
        times += [t] * len(got)
        bodies += got
    gazes = [b for b in bodies if isinstance(b, GazeState)]
    assert gazes == [gaze(i) for i in range(10)]
    gaze_times = [t - times[0] for t, b in zip(times, bodies, strict=True) if isinstance(b, GazeState)]
    assert gaze_times == [i * 20 * MS for i in range(10)]
    blink = next(b for b in bodies if isinstance(b, BlinkEvent))
    assert blink.start_ns == 150 * MS


def test_speed_and_site_selection(tmp_path):
    path = tmp_path / "r.gzr"
    write(path)
    src = ReplaySource(path, start_ns=0, speed=2.0, site_id="a")
    first = src.next_time()
    src.take(first)
    assert src.next_time() - first == 10 * MS
    with pytest.raises(ValueError, match="no gaze messages from site 'b'"):
        ReplaySource(path, 0, site_id="b")


def test_truncated_recording_replays_what_is_good(tmp_path):
    path = tmp_path / "r.gzr"
    write(path)
    path.write_bytes(path.read_bytes()[:-20])
    src = ReplaySource(path, 0)
    assert src.stopped_early is not None and "byte" in str(src.stopped_early)
    assert src.next_time() == 0  # the first gaze, due at the start
    bodies = []
    while (due := src.next_time()) is not None:
        bodies += src.take(due)
    # the cut fell in the last record (the junk frame): all ten gaze samples and the blink remain
    assert [round(b.fixation[2] * 100) for b in bodies if isinstance(b, GazeState)] == list(range(10))
    assert [b.blink_count for b in bodies if isinstance(b, BlinkEvent)] == [1]


def test_a_looped_replay_keeps_the_rhythm_across_the_seam_as_gazelink_replay_does(tmp_path):
    path = tmp_path / "r.gzr"
    write(path)  # 11 messages over 180 ms: the mean spacing is 18 ms
    src = ReplaySource(path, start_ns=0, loop=True)
    times = []
    while len(times) < 13:
        t = src.next_time()
        times += [t] * len(src.take(t))
    assert times[11] == 180 * MS + 18 * MS  # the second lap's first message, one spacing after the last
    assert times[12] - times[11] == 20 * MS
