"""A sweep of bad command lines (issue 14): each gives one clear line and exit code 2 at once,
never a traceback, never a run that goes on forever, never a file overwritten or lost.

A command that would run forever on bad input is prevented by validation at parse time, so each
case asserts exit 2 *before* any session starts; the pytest-timeout mark is only a safety net."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import pygltflib
import pytest

from gazelink.csv_io import COLUMNS
from gazelink.models.gltf import default_avatar_path
from gazelink.protocol import codec
from gazelink.protocol.messages import GazeState, TrackingState
from gazelink.protocol.recording import MAGIC, RecordingWriter

pytestmark = pytest.mark.timeout(300)

RECEIVE = ["receive", "--site", "a", "--peer", "b=tcp://127.0.0.1:5999", "--window", "off"]
SEND = ["send", "--bind", "tcp://127.0.0.1:*", "--clock-bind", "tcp://127.0.0.1:*"]


def gazelink(*args: str, env: dict[str, str] | None = None, cwd: Path | None = None) -> subprocess.CompletedProcess:
    run = subprocess.run([sys.executable, "-m", "gazelink", *args], capture_output=True, text=True, cwd=cwd,
                         env={**os.environ, **(env or {})}, stdin=subprocess.DEVNULL)
    assert "Traceback" not in run.stderr, run.stderr
    return run


def refused(run: subprocess.CompletedProcess, *words: str) -> None:
    """Exit 2, one error line, naming what was wrong, and no session started."""
    errors = [line for line in run.stderr.splitlines() if "error:" in line]
    assert run.returncode == 2, run.stderr
    assert len(errors) == 1, run.stderr
    for word in words:
        assert word in errors[0], (word, errors[0])
    assert " INFO send: " not in run.stderr and " INFO receive: " not in run.stderr  # refused before starting


@pytest.mark.parametrize("args,words", [
    (SEND + ["--duration", "nan"], ["--duration", "finite"]),
    (SEND + ["--duration", "-1"], ["--duration", "at least 0"]),
    (RECEIVE + ["--duration", "nan"], ["--duration", "finite"]),
    (RECEIVE + ["--duration", "-1"], ["--duration", "at least 0"]),
    (RECEIVE + ["--samples", "-3"], ["--samples"]),
    (RECEIVE + ["--samples", "64"], ["--samples"]),
    (SEND + ["--speed", "nan"], ["--speed", "finite"]),
    (SEND + ["--rate", "0"], ["--rate"]),
    (["receive", "--site", "a", "--peer", "a=tcp://127.0.0.1:99999"], ["--peer", "99999"]),
    (["send", "--bind", "tcp://127.0.0.1:70000"], ["--bind", "70000"]),
    (["replay", "x.gzr", "--speed", "nan"], ["--speed", "finite"]),
    (["replay", "x.gzr", "--seek", "-5"], ["--seek"]),
    (["record", "x.gzr", "--connect", "tcp://127.0.0.1:5551", "--duration", "inf"], ["--duration", "finite"]),
    (["proxy", "--duration", "nan"], ["--duration"]),
    (["demo", "--duration", "0"], ["--duration"]),
    (SEND + ["--profile", "p.json"], ["--profile", "--camera"]),
    (SEND + ["--synthetic", "--profile", "p.json"], ["--profile"]),
])
def test_bad_numbers_and_endpoints_are_refused_at_the_door(tmp_path, args, words):
    refused(gazelink(*args, cwd=tmp_path), *words)


@pytest.mark.parametrize("command,var,value", [
    (RECEIVE, "GAZELINK_FPS", "abc"), (RECEIVE, "GAZELINK_DURATION", "nan"), (RECEIVE, "GAZELINK_WIDTH", "wide"),
    (RECEIVE, "GAZELINK_STEREO", "3d"), (SEND, "GAZELINK_RATE", "abc"), (SEND, "GAZELINK_SEED", "-1"),
    (["send"], "GAZELINK_BIND", "tcp://127.0.0.1:99999"), (["receive", "--site", "a"], "GAZELINK_PEERS", "b"),
])
def test_bad_environment_values_are_named(tmp_path, command, var, value):
    refused(gazelink(*command, env={var: value}, cwd=tmp_path), var)


def test_outputs_are_checked_before_the_session_and_nothing_is_overwritten(tmp_path):
    frames = tmp_path / "frames"
    frames.mkdir()
    (frames / "frame-000000.png").write_bytes(b"earlier frame")
    refused(gazelink(*RECEIVE, "--frames", str(frames), "--duration", "1"), "--frames", "--force")
    assert (frames / "frame-000000.png").read_bytes() == b"earlier frame"
    (tmp_path / "plain").write_text("")
    video = tmp_path / "v.mp4"
    refused(gazelink(*RECEIVE, "--video", str(video), "--stats", str(tmp_path / "plain" / "s.json"), "--duration", "1"),
            "--stats", "not a folder")
    refused(gazelink(*RECEIVE, "--video", str(video), "--timeline", str(tmp_path / "plain" / "t.jsonl"),
                     "--duration", "1"), "--timeline")
    assert not video.exists()  # nothing half-written blocks the rerun
    stats = tmp_path / "stats.json"
    stats.write_text("earlier stats")
    refused(gazelink(*SEND, "--stats", str(stats), "--duration", "1"), "--force")
    refused(gazelink(*RECEIVE, "--video", str(video), "--stats", str(stats), "--duration", "1"), "--force")
    assert stats.read_text() == "earlier stats"


def test_a_bundled_layout_by_name_works_with_a_video(tmp_path):
    run = gazelink(*SEND, "--layout", "three-sites", "--video", str(tmp_path / "missing.mkv"), "--duration", "1")
    assert run.returncode == 2 and "cannot read layout" not in run.stderr and "missing.mkv" in run.stderr


@pytest.mark.parametrize("top", ['seat = ["x", "y"]', 'site = "a"'])
def test_a_layout_with_a_top_level_seat_or_site_value_is_named(tmp_path, top):
    layout = tmp_path / "l.toml"
    layout.write_text(top + "\n[room]\nwidth = 4.0\ndepth = 4.0\nheight = 2.5\ntable_height = 0.75\n")
    refused(gazelink(*SEND, "--layout", str(layout), "--duration", "1"), str(layout), top.split()[0], "expected")


def _csv(tmp_path: Path, **over: str) -> Path:
    row = dict.fromkeys(COLUMNS, "")
    row.update(time_s="0", site="a", kind="gaze", fixation_x="0", fixation_y="1.2", fixation_z="-0.35",
               openness_left="1", openness_right="1", confidence="0.9", tracking="tracking", blink_count="0")
    row.update(over)
    path = tmp_path / "in.csv"
    path.write_text(",".join(COLUMNS) + "\n" + ",".join(row[c] for c in COLUMNS) + "\n")
    return path


@pytest.mark.parametrize("over,words", [
    ({"time_s": "1e15"}, ["time_s 1e15"]), ({"target": '"b\n"'}, ["target"]), ({"site": '"a\n"'}, ["site"]),
])
def test_import_refuses_rows_that_do_not_fit(tmp_path, over, words):
    out = tmp_path / "out.gzr"
    refused(gazelink("import", str(_csv(tmp_path, **over)), str(out)), *words)
    assert not out.exists()


@pytest.mark.parametrize("field", ["mesh", "child", "material"])
def test_receive_refuses_an_avatar_with_an_index_out_of_range(tmp_path, field):
    g = pygltflib.GLTF2().load(str(default_avatar_path()))
    if field == "mesh":
        g.nodes[1].mesh = 99
    elif field == "child":
        g.nodes[0].children = [1, 99]
    else:
        g.meshes[0].primitives[0].material = 7
    path = tmp_path / "bad.glb"
    g.save(str(path))
    run = gazelink(*RECEIVE, "--avatar", str(path), "--video", str(tmp_path / "v.mp4"), "--duration", "1")
    errors = [line for line in run.stderr.splitlines() if "error:" in line]
    assert run.returncode == 2 and len(errors) == 1 and "out of range" in errors[0]


def _damaged_recording(tmp_path: Path, meta: bytes | None = None, bad_ns: int | None = None) -> Path:
    path = tmp_path / "d.gzr"
    w = RecordingWriter(path, {"tool": "test"})
    for i in range(5):
        t = 10**9 + i * 10**7
        w.write(codec.encode_frame("a", GazeState((0.0, 1.2, -0.35), 1, 1, 1, TrackingState.FIXATION, "", 0), i, t), t)
    w.close()
    data = path.read_bytes()
    if meta is not None:
        (old_len,) = struct.unpack_from("<I", data, 12)
        head = MAGIC + struct.pack("<HHI", 2, 0, len(meta)) + meta
        data = head + struct.pack("<I", zlib.crc32(head)) + data[16 + old_len + 4:]
    if bad_ns is not None:
        body = struct.pack("<qB", bad_ns, 1) + codec.encode_frame(
            "a", GazeState((0.0, 1.2, -0.35), 1, 1, 1, TrackingState.FIXATION, "", 0), 9, 10**9)
        data += struct.pack("<II", len(body), zlib.crc32(body)) + body
    path.write_bytes(data)
    return path


@pytest.mark.parametrize("damage", [
    {"meta": b"[" * 1000 + b"]" * 1000}, {"meta": b'{"n": ' + b"9" * 100_000 + b"}"}, {"meta": b"[]"},
    {"bad_ns": 2**63 - 1}, {"bad_ns": -2**63},
])
def test_damaged_recordings_are_named_by_every_reader(tmp_path, damage):
    path = _damaged_recording(tmp_path, **damage)
    for args in (["export", str(path), str(tmp_path / "o.csv"), "--force"],
                 ["replay", str(path), "--bind", "tcp://127.0.0.1:*", "--no-clock", "--wait", "0"],
                 ["replay", str(path), "--bind", "tcp://127.0.0.1:*", "--no-clock", "--wait", "0", "--seek", "0.02"]):
        run = gazelink(*args)
        errors = [line for line in run.stderr.splitlines() if "error:" in line]
        assert run.returncode == 2 and len(errors) == 1 and str(path) in errors[0], run.stderr
