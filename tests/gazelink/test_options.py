"""The validated option types (gazelink/commands/options.py): every refusal at parse time."""

from __future__ import annotations

import argparse

import pytest

from gazelink.commands.common import Fatal
from gazelink.commands.options import (
    check_output,
    check_output_folder,
    check_outputs,
    endpoint,
    env,
    number,
    seconds,
    site_endpoint,
    speed,
    whole,
)


@pytest.mark.parametrize("conv,text", [
    (seconds, "nan"), (seconds, "-1"), (seconds, "inf"), (seconds, "1e300"), (seconds, "soon"),
    (speed, "nan"), (speed, "0"), (speed, "-2"), (speed, "1e9"),
    (whole(0, 8), "-3"), (whole(0, 8), "64"), (whole(0, 8), "2.5"), (whole(choices=(0, 2, 4)), "3"),
    (endpoint, "tcp://127.0.0.1:99999"), (endpoint, "tcp://host"),
    (endpoint, "tcp://host:port"), (endpoint, "udp://x:1"), (endpoint, "tcp://127.0.0.1:5551\n"),
    (site_endpoint, "a=tcp://127.0.0.1:99999"), (site_endpoint, "a"), (site_endpoint, "=tcp://x:1"),
])
def test_bad_values_are_refused_by_name(conv, text):
    with pytest.raises(argparse.ArgumentTypeError):
        conv(text)


@pytest.mark.parametrize("conv,text,value", [
    (seconds, "0", 0.0), (seconds, "2.5", 2.5), (speed, "0.5", 0.5), (whole(0, 8), "8", 8),
    (endpoint, "tcp://127.0.0.1:*", "tcp://127.0.0.1:*"), (endpoint, "tcp://[::1]:5551", "tcp://[::1]:5551"),
    (endpoint, "ipc:///tmp/x", "ipc:///tmp/x"), (number(above=0.0), "1e-9", 1e-9),
    (site_endpoint, "a=tcp://h:1,b=tcp://h:2", "a=tcp://h:1,b=tcp://h:2"),
])
def test_good_values_pass(conv, text, value):
    assert conv(text) == value


def test_environment_values_are_converted_and_named(monkeypatch):
    monkeypatch.setenv("GAZELINK_FPS", "abc")
    with pytest.raises(Fatal, match="GAZELINK_FPS='abc'"):
        env("FPS", number(1, 240), 30.0)
    monkeypatch.setenv("GAZELINK_FPS", "24")
    assert env("FPS", number(1, 240), 30.0) == 24.0
    monkeypatch.delenv("GAZELINK_FPS")
    assert env("FPS", number(1, 240), 30.0) == 30.0


def test_outputs_are_checked_before_anything_starts(tmp_path):
    kept = tmp_path / "stats.json"
    kept.write_text("keep")
    with pytest.raises(Fatal, match="--force"):
        check_output(str(kept), False, "--stats")
    check_output(str(kept), True, "--stats")
    (tmp_path / "plain").write_text("")
    with pytest.raises(Fatal, match="is not a folder"):
        check_output(str(tmp_path / "plain" / "s.json"), False, "--stats")
    with pytest.raises(Fatal, match="is a folder"):
        check_output(str(tmp_path), False, "--stats")
    check_output(str(tmp_path / "new" / "deeper" / "s.json"), False, "--timeline")  # folders made later
    with pytest.raises(Fatal, match="name the same file"):
        check_outputs({"--stats": str(tmp_path / "x"), "--timeline": str(tmp_path / "x")}, True)
    frames = tmp_path / "frames"
    frames.mkdir()
    check_output_folder(str(frames), False, "--frames", "frame-*.png")
    (frames / "frame-000000.png").write_bytes(b"png")
    with pytest.raises(Fatal, match="already holds"):
        check_output_folder(str(frames), False, "--frames", "frame-*.png")
    assert kept.read_text() == "keep" and (frames / "frame-000000.png").read_bytes() == b"png"
