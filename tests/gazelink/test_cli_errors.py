"""Bad input: one clear line on stderr, a non-zero exit code, never a traceback."""

import subprocess
import sys

import pytest

from gazelink.protocol import codec
from gazelink.protocol.messages import GazeState, TrackingState
from gazelink.protocol.recording import RecordingWriter


def gazelink(*args, cwd=None):
    run = subprocess.run([sys.executable, "-m", "gazelink", *args], capture_output=True, text=True,
                         timeout=60, cwd=cwd)
    assert "Traceback" not in run.stderr, run.stderr
    return run


def error_lines(run):
    return [line for line in run.stderr.splitlines() if "error:" in line]


def recording(path, n=20):
    w = RecordingWriter(path, {})
    for i in range(n):
        t = 1_000_000_000 + i * 10_000_000
        g = GazeState((0.0, 1.2, -0.35), 1.0, 1.0, 1.0, TrackingState.FIXATION, "b", 0)
        w.write(codec.encode_frame("a", g, i, t), t)
    w.close()
    return path


SEND = ["send", "--bind", "tcp://127.0.0.1:*", "--clock-bind", "tcp://127.0.0.1:*"]


def test_truncated_recording_names_file_and_offset(tmp_path):
    path = recording(tmp_path / "cut.gzr")
    data = path.read_bytes()
    path.write_bytes(data[:-7])
    run = gazelink(*SEND, "--replay", str(path))
    assert run.returncode == 2
    (line,) = error_lines(run)
    assert str(path) in line and "truncated record at byte" in line


def test_corrupt_recording_names_file_and_offset(tmp_path):
    path = recording(tmp_path / "bad.gzr")
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x55
    path.write_bytes(bytes(data))
    run = gazelink(*SEND, "--replay", str(path))
    assert run.returncode == 2
    (line,) = error_lines(run)
    assert str(path) in line and "at byte" in line


@pytest.mark.parametrize("content,reason", [(b"hello world, not a recording", "bad magic"), (b"", "too short")])
def test_not_a_recording(tmp_path, content, reason):
    path = tmp_path / "x.gzr"
    path.write_bytes(content)
    run = gazelink(*SEND, "--replay", str(path))
    assert run.returncode == 2 and reason in run.stderr and str(path) in run.stderr


def test_missing_recording(tmp_path):
    run = gazelink(*SEND, "--replay", str(tmp_path / "nope.gzr"))
    assert run.returncode == 2 and "cannot read" in run.stderr


def test_bad_layout_names_key_and_file(tmp_path):
    bad = tmp_path / "room.toml"
    bad.write_text("[room]\nwidth = 'wide'\n")
    run = gazelink(*SEND, "--layout", str(bad))
    assert run.returncode == 2 and "room.width" in run.stderr and str(bad) in run.stderr


def test_unknown_site_and_bad_endpoint():
    assert "no site 'zz'" in gazelink(*SEND, "--site", "zz").stderr
    run = gazelink("send", "--bind", "tcp://nowhere:notaport", "--clock-bind", "tcp://127.0.0.1:*")
    assert run.returncode == 2 and "--bind" in run.stderr and "port notaport" in run.stderr  # at parse time
    run = gazelink("send", "--bind", "tcp://nowhere.invalid:5551", "--clock-bind", "tcp://127.0.0.1:*", "--insecure")
    assert run.returncode == 2 and "cannot bind" in run.stderr


def test_receive_argument_errors(tmp_path):
    run = gazelink("receive", "--site", "a")
    assert run.returncode == 2 and "--peer" in run.stderr
    run = gazelink("receive", "--site", "a", "--peer", "b:tcp://x")
    assert run.returncode == 2 and "SITE=ENDPOINT" in run.stderr
    (tmp_path / "v.mp4").write_bytes(b"keep me")
    run = gazelink("receive", "--site", "a", "--peer", "b=tcp://127.0.0.1:5999", "--video", str(tmp_path / "v.mp4"))
    assert run.returncode == 2 and "--force" in run.stderr
    assert (tmp_path / "v.mp4").read_bytes() == b"keep me"
    run = gazelink("receive", "--site", "a", "--peer", "b=tcp://127.0.0.1:5999", "--on-arrival",
                   "--video", str(tmp_path / "w.mp4"))
    assert run.returncode == 2 and "--on-arrival" in run.stderr and "live window" in run.stderr
    assert not (tmp_path / "w.mp4").exists()
    run = gazelink("receive", "--site", "a", "--peer", "b=tcp://127.0.0.1:5999", "--on-arrival",
                   "--stereo", "frame-sequential", "--window", "on")
    assert run.returncode == 2 and "frame-sequential" in run.stderr


def test_unknown_command():
    run = gazelink("fly")
    assert run.returncode == 2 and "unknown command" in run.stderr


def test_record_refuses_to_overwrite(tmp_path):
    path = recording(tmp_path / "keep.gzr")
    before = path.read_bytes()
    run = gazelink("record", str(path), "--connect", "tcp://127.0.0.1:5999", "--duration", "0.2")
    assert run.returncode == 2 and "--force" in run.stderr
    assert path.read_bytes() == before


def test_receive_refuses_an_impossible_display(tmp_path):
    from gazelink.protocol.layout import default_layout_text

    bad = tmp_path / "layout.toml"
    bad.write_text(default_layout_text().replace("distance = 0.65", "distance = -0.2", 1))
    run = gazelink("receive", "--site", "a", "--peer", "b=tcp://127.0.0.1:5999", "--layout", str(bad),
                   "--video", str(tmp_path / "x.mp4"))
    assert run.returncode == 2 and "site[0].display.distance" in run.stderr and str(bad) in run.stderr
    run = gazelink("receive", "--site", "a", "--peer", "b=tcp://127.0.0.1:5999", "--ipd", "0.5",
                   "--video", str(tmp_path / "y.mp4"))
    assert run.returncode == 2 and "--ipd" in run.stderr and "at most 0.08" in run.stderr


def test_a_bad_iris_thread_count_is_one_line(tmp_path):
    run = gazelink("bench", "latency", "--duration", "1", "--iris-threads", "none", "--out", str(tmp_path))
    assert run.returncode == 2 and error_lines(run) == [
        "gazelink: error: --iris-threads: expected a positive number of threads, got 'none'"]
    assert not any(tmp_path.iterdir())


# ---------------------------------------------------------------- the error contract

def test_a_user_error_is_one_line_and_exit_2(capsys):
    from gazelink.commands.common import run_command
    from gazelink.errors import UserError

    def body(argv):
        raise UserError("room.toml: room.widht: unknown key")

    assert run_command(body, []) == 2
    assert capsys.readouterr().err == "gazelink: error: room.toml: room.widht: unknown key\n"


@pytest.mark.parametrize("bug", [ValueError("math domain error"), OSError(9, "Bad file descriptor"),
                                 KeyError("seat"), ZeroDivisionError("division by zero")])
def test_any_other_error_is_a_bug_with_its_traceback_and_exit_1(capsys, bug):
    """ValueError and OSError included: a bug must not pass for bad input."""
    from gazelink.commands.common import REPORT_LINE, run_command

    def body(argv):
        raise bug

    assert run_command(body, []) == 1
    err = capsys.readouterr().err
    assert err.startswith("Traceback (most recent call last):")
    assert f"{type(bug).__name__}: " in err and "in body" in err
    assert err.splitlines()[-1] == REPORT_LINE


def test_an_internal_error_inside_a_command_shows_its_traceback(monkeypatch, capsys):
    """Through the real dispatcher and a real command: a library function that breaks is a bug."""
    from gazelink import cli
    from gazelink.study import options

    def broken(*args, **kwargs):
        raise IndexError("injected")

    monkeypatch.setattr(options, "trial_list", broken)
    assert cli.main(["study", "trials"]) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err and "IndexError: injected" in err and "please report it" in err


def _helps():
    from gazelink.cli import COMMANDS

    yield from ([name, "--help"] for name in COMMANDS)
    yield ["bench", "latency", "--help"]
    yield from (["study", sub, "--help"] for sub in ("run", "observe", "analyse", "trials"))


@pytest.mark.parametrize("args", list(_helps()), ids=" ".join)
def test_every_help_exits_0(args):
    run = gazelink(*args)
    assert run.returncode == 0, run.stderr
    assert run.stdout.startswith("usage: gazelink"), run.stdout[:200]


@pytest.mark.parametrize("args", [["--help"], ["send", "--help"], ["study", "--help"], ["bench", "--help"],
                                  ["study", "trials", "--repetitions", "20"]],
                         ids=" ".join)
def test_a_closed_pipe_is_no_traceback(args):
    """`gazelink --help | head -1`, made certain: the reader has gone before gazelink writes."""
    import os

    read, write = os.pipe()
    os.close(read)
    try:
        run = subprocess.run([sys.executable, "-m", "gazelink", *args], stdout=write, stderr=subprocess.PIPE,
                             text=True, timeout=60)
    finally:
        os.close(write)
    assert run.stderr == ""
    assert run.returncode in (0, 141)


def test_the_top_level_help_tells_what_send_reads():
    usage = gazelink("--help").stdout
    send = usage[usage.index("  send"):usage.index("  receive")]
    for source in ("webcam", "video", "HID", "scripted", "recording"):
        assert source in send, send


def test_a_layout_typo_is_one_line_naming_file_and_key(tmp_path):
    from gazelink.protocol.layout import default_layout_text

    bad = tmp_path / "room.toml"
    bad.write_text(default_layout_text().replace("width = 4.0", "widht = 4.0", 1))
    run = gazelink(*SEND, "--layout", str(bad))
    assert run.returncode == 2
    assert error_lines(run) == [f"gazelink: error: {bad}: room.widht: unknown key "
                                "(room takes width, depth, height, table_height)"]


@pytest.mark.parametrize("args,message", [
    ([*SEND, "--rate", "0"], "gazelink send: error: argument --rate: 0 must be at least 1"),
    ([*SEND, "--rate", "nan"], "gazelink send: error: argument --rate: 'nan' is not a finite number"),
    ([*SEND, "--seed", "-1"], "gazelink send: error: argument --seed: -1 must be at least 0"),
    ([*SEND, "--speed", "0"], "gazelink send: error: argument --speed: 0 must be more than 0"),
    ([*SEND, "--gaze-error-deg", "-1"], "gazelink send: error: argument --gaze-error-deg: -1 must be at least 0"),
    ([*SEND, "--camera-fov", "nan"], "gazelink send: error: argument --camera-fov: 'nan' is not a finite number"),
    (["receive", "--site", "a", "--peer", "b=tcp://127.0.0.1:5999", "--samples", "999", "--video", "{tmp}/x.mp4"],
     "gazelink receive: error: argument --samples: 999 is not one of 0, 2, 4, 8"),
    (["join", "--synthetic", "--samples", "3", "--video", "{tmp}/x.mp4"],
     "gazelink join: error: argument --samples: 3 is not one of 0, 2, 4, 8"),
], ids=["rate-0", "rate-nan", "seed", "speed", "gaze-error", "fov", "samples", "join-samples"])
def test_a_bad_number_is_one_line_not_a_bug(tmp_path, args, message):
    """Values that reached a library's own checks (a ValueError, a GL error) are checked at the door."""
    run = gazelink(*(a.format(tmp=tmp_path) for a in args), "--duration", "0.2")
    assert run.returncode == 2
    (line,) = error_lines(run)
    assert line.startswith(message)
    assert not any(tmp_path.iterdir())


def test_a_bad_bench_size_is_one_line_not_a_failed_child(tmp_path):
    run = gazelink("bench", "latency", "--duration", "1", "--width", "0", "--out", str(tmp_path))
    assert run.returncode == 2 and error_lines(run) == [
        "gazelink bench latency: error: argument --width: 0 must be at least 16"]
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("args", [
    ["receive", "--site", "a", "--peer", "b=tcp://127.0.0.1:5999", "--duration", "0.2", "--video", "{bad}/v.mp4"],
    ["receive", "--site", "a", "--peer", "b=tcp://127.0.0.1:5999", "--duration", "0.2", "--frames", "{bad}/frames"],
    [*SEND, "--duration", "0.2", "--stats", "{bad}/stats.json"],
    ["record", "{bad}/r.gzr", "--connect", "tcp://127.0.0.1:5999", "--duration", "0.2"],
    ["export", "{rec}", "{bad}/x.csv"],
    ["calibrate", "--write-targets", "{bad}/targets.toml", "--out", "{tmp}/p.toml"],
    ["demo", "--out", "{bad}/demo", "--duration", "2"],
    ["study", "observe", "--out", "{bad}/observer", "--participants", "1"],
    ["study", "analyse", "{ratings}", "--out", "{bad}/analysis"],
], ids=["video", "frames", "stats", "record", "export", "targets", "demo", "observe", "analyse"])
def test_an_output_that_cannot_be_written_is_one_line(tmp_path, args):
    """An output under a plain file (a folder that cannot be made): one line naming it, exit 2."""
    from gazelink.study.ratings import Rating, write_ratings

    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    ratings = tmp_path / "ratings.csv"
    write_ratings(ratings, [Rating("p1", "70cm", 0.0, 1, 5, 1.0)])
    values = {"bad": blocker, "tmp": tmp_path, "rec": recording(tmp_path / "in.gzr"), "ratings": ratings}
    run = gazelink(*(a.format(**values) for a in args))
    assert run.returncode == 2, run.stderr
    (line,) = error_lines(run)
    assert str(blocker) in line


@pytest.mark.parametrize("variable,value,args,kind", [
    ("GAZELINK_RATE", "abc", SEND, "a number"),
    ("GAZELINK_SEED", "1.5", SEND, "a whole number"),
    ("GAZELINK_FPS", "abc", ["receive", "--site", "a", "--peer", "b=tcp://127.0.0.1:5999"], "a number"),
])
def test_an_environment_value_that_does_not_convert_names_the_variable(variable, value, args, kind):
    import os

    run = subprocess.run([sys.executable, "-m", "gazelink", *args], capture_output=True, text=True, timeout=60,
                         env=os.environ | {variable: value})
    assert run.returncode == 2 and "Traceback" not in run.stderr
    assert error_lines(run) == [f"gazelink: error: environment variable {variable}={value!r}: {value!r} is not {kind}"]


def test_an_unknown_precision_in_the_environment_is_one_line():
    import os

    run = subprocess.run([sys.executable, "-m", "gazelink", *SEND], capture_output=True, text=True, timeout=60,
                         env=os.environ | {"GAZELINK_PRECISION": "int4"})
    assert run.returncode == 2 and "Traceback" not in run.stderr
    assert error_lines(run) == ["gazelink: error: GAZELINK_PRECISION='int4': expected one of int8, f32, bf16"]


def test_an_unknown_landmarks_network_is_one_line_from_the_environment_or_the_command_line():
    import os

    run = subprocess.run([sys.executable, "-m", "gazelink", *SEND], capture_output=True, text=True,
                         env=os.environ | {"GAZELINK_LANDMARKS": "yunet"})
    assert run.returncode == 2 and "Traceback" not in run.stderr
    assert error_lines(run) == ["gazelink: error: GAZELINK_LANDMARKS='yunet': expected mesh or attention"]
    run = subprocess.run([sys.executable, "-m", "gazelink", *SEND, "--landmarks", "yunet"], capture_output=True,
                         text=True)
    assert run.returncode == 2 and "Traceback" not in run.stderr
    assert "--landmarks: invalid choice: 'yunet'" in run.stderr


def test_a_recording_with_nothing_to_replay_as_asked_is_one_line(tmp_path):
    path = tmp_path / "two.gzr"
    w = RecordingWriter(path, {})
    for i in range(10):
        t = 1_000_000_000 + i * 10_000_000
        for site, other in (("a", "b"), ("b", "a")):
            g = GazeState((0.0, 1.2, -0.35), 1.0, 1.0, 1.0, TrackingState.FIXATION, other, 0)
            w.write(codec.encode_frame(site, g, i, t), t)
    w.close()
    run = gazelink(*SEND, "--replay", str(path))
    assert run.returncode == 2
    assert error_lines(run) == [f"gazelink: error: {path}: holds sites a, b; choose one with --replay-site"]
    run = gazelink(*SEND, "--replay", str(path), "--replay-site", "c")
    assert run.returncode == 2
    assert error_lines(run) == [f"gazelink: error: {path}: no gaze messages from site 'c'"]


def test_calibrate_names_dwell_and_settle_not_the_poses(tmp_path):
    run = gazelink("calibrate", "--write-targets", str(tmp_path / "t.toml"), "--out", str(tmp_path / "p.toml"),
                   "--dwell", "0")
    assert run.returncode == 2
    assert error_lines(run) == ["gazelink: error: --dwell 0 / --settle 0.6: expected 0 <= settle < dwell <= 60 seconds"]
    assert not any(tmp_path.iterdir())


def test_msaa_samples_default_to_auto_and_take_auto_or_a_count():
    from gazelink.commands import join, receive

    for command in (join, receive):
        assert command.build_parser().get_default("samples") is None  # auto: receiver.render.auto_samples
    assert receive.SAMPLES("auto") is None and receive.SAMPLES(" AUTO ") is None and receive.SAMPLES("8") == 8
