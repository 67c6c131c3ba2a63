"""gazelink reads a pylsl outlet (liblsl) playing a gaze trace laid out as Tobii Pro's LSL
streams are: per-eye normalised display coordinates (origin top left) and validity flags."""

from __future__ import annotations

import math

import numpy as np
import pylsl
import pytest

from gazelink.commands import send
from gazelink.interop.lsl import lsl_minus_monotonic_s
from gazelink.interop.lsl_source import ChannelMap, LslGazeCapture, LslSourceError, resolve

SIZE = (0.52, 0.32)
EYE = np.array([0.0, 0.05, 0.6])
LABELS = ["left_gaze_x", "left_gaze_y", "left_valid", "right_gaze_x", "right_gaze_y", "right_valid"]
TOBII_MAP = ChannelMap(x=None, y=None, left_x="left_gaze_x", left_y="left_gaze_y", right_x="right_gaze_x",
                       right_y="right_gaze_y", left_valid="left_valid", right_valid="right_valid")
RATE = 120.0


def trace(n: int) -> list[list[float]]:
    """Fixations at three points with saccades between, a 150 ms blink (both eyes invalid,
    NaN coordinates, as Tobii sends them) and a short left-eye dropout."""
    points = [(0.3, 0.4), (0.7, 0.35), (0.5, 0.7)]
    out = []
    for i in range(n):
        x, y = points[(i // 60) % 3]
        x += 0.004 * math.sin(i * 0.7)  # fixational jitter
        row = [x - 0.01, y, 1.0, x + 0.01, y, 1.0]
        if 100 <= i < 118:  # 18 samples at 120 Hz: a 150 ms blink
            row = [math.nan, math.nan, 0.0, math.nan, math.nan, 0.0]
        if 150 <= i < 153:
            row[:3] = [math.nan, math.nan, 0.0]
        out.append(row)
    return out


def outlet(name: str, labels=LABELS, fmt=pylsl.cf_float32) -> pylsl.StreamOutlet:
    info = pylsl.StreamInfo(name, "Gaze", len(labels), RATE, fmt, f"{name}-uid")
    chans = info.desc().append_child("channels")
    for label in labels:
        chans.append_child("channel").append_child_value("label", label)
    return pylsl.StreamOutlet(info)


def _wait_consumer(out: pylsl.StreamOutlet) -> None:
    assert out.wait_for_consumers(30.0), "the inlet never connected"


def test_a_recorded_trace_arrives_on_the_display_with_its_timestamps_and_blink(unique_name):
    out = outlet(unique_name)
    capture = LslGazeCapture(resolve(unique_name), TOBII_MAP, SIZE, EYE)
    _wait_consumer(out)
    rows = trace(200)
    t0 = pylsl.local_clock() - 2.0  # the trace was captured over the last two seconds
    stamps = [t0 + i / RATE for i in range(len(rows))]
    for row, ts in zip(rows, stamps, strict=True):
        out.push_sample(row, ts)
    got = [capture.read() for _ in range(len(rows))]
    assert all(s is not None for s in got)
    first = got[0]
    x, y = rows[0][0] + 0.01, rows[0][1]
    assert first.gaze == pytest.approx(((x - 0.5) * SIZE[0], (0.5 - y) * SIZE[1]), abs=1e-6)
    offset = lsl_minus_monotonic_s()
    for s, ts in zip(got, stamps, strict=True):
        assert abs(s.t_ns / 1e9 + offset - ts) < 1e-3
    blink = [b for s in got for b in s.blinks]
    assert len(blink) == 1 and blink[0][2] == pytest.approx(18 / RATE * 1e9, rel=0.01)
    assert got[150].left_eye is None and got[150].right_eye is not None
    assert got[150].gaze == pytest.approx(((rows[150][3] - 0.5) * SIZE[0], (0.5 - rows[150][4]) * SIZE[1]), abs=1e-6)
    assert capture.invalid == 18
    capture.close()


def test_a_stream_the_map_does_not_fit_is_refused_in_one_clear_line(unique_name, capsys, tmp_path):
    out = outlet(unique_name, labels=["x", "y", "valid"])
    with pytest.raises(LslSourceError, match="has 3 channels"):
        LslGazeCapture(resolve(unique_name), ChannelMap(x=0, y=7), SIZE, EYE)
    with pytest.raises(LslSourceError, match="its labels: x, y, valid"):
        LslGazeCapture(resolve(unique_name), TOBII_MAP, SIZE, EYE)
    bad = tmp_path / "map.toml"
    bad.write_text('[lsl]\nx = "x"\ny = "y"\nvalidity = "valid"\n')
    assert send.main(["--lsl", unique_name, "--lsl-map", str(bad), "--duration", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("gazelink: error:") and "unknown key(s) validity" in err
    bad.write_text('[lsl]\nx = "x"\ny = 9\n')
    assert send.main(["--lsl", unique_name, "--lsl-map", str(bad), "--duration", "1"]) == 2
    assert "has 3 channels" in capsys.readouterr().err.strip().splitlines()[-1]
    del out


def test_nan_samples_are_missing_eyes_and_a_vanished_outlet_reads_as_lost(unique_name):
    out = outlet(unique_name, labels=["x", "y"])
    capture = LslGazeCapture(resolve(unique_name), ChannelMap(), SIZE, EYE, timeout_s=0.05)
    _wait_consumer(out)
    out.push_sample([math.nan, 0.5])
    out.push_sample([math.inf, math.nan])
    out.push_sample([0.5, 0.5])
    got = [capture.read() for _ in range(3)]
    assert [s.gaze is None for s in got] == [True, True, False] and capture.invalid == 2
    assert got[2].gaze == pytest.approx((0.0, 0.0))
    del out  # the outlet's program ends
    for _ in range(200):
        if capture.read() is None:
            break
    else:
        raise AssertionError("samples kept coming from a closed outlet")
    capture.close()


def test_the_channel_map_file_is_checked(tmp_path):
    p = tmp_path / "tobii.toml"
    p.write_text('[lsl]\nleft_x = "lx"\nleft_y = "ly"\nright_x = "rx"\nright_y = "ry"\nunits = "pixels"\n'
                 'screen_px = [1920, 1080]\norigin = "top-left"\n')
    m = ChannelMap.load(p)
    assert m.per_eye and m.screen_px == (1920, 1080) and m.x is None
    p.write_text('[lsl]\nunits = "furlongs"\n')
    with pytest.raises(LslSourceError, match="units 'furlongs'"):
        ChannelMap.load(p)
    p.write_text('[lsl]\nunits = "pixels"\n')
    with pytest.raises(LslSourceError, match="screen_px"):
        ChannelMap.load(p)
