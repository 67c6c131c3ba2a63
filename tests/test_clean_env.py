"""The subprocesses tests start through tests/support get a clean environment: a GAZELINK_*
setting in the test process (a user's, or one a test sets) never reaches them unless passed."""

from __future__ import annotations

import json

from tests.support import live
from tests.support.ports import ANY


def test_clean_env_drops_every_gazelink_setting_but_the_ones_given(monkeypatch):
    monkeypatch.setenv("GAZELINK_SITE", "zz")
    monkeypatch.setenv("GAZELINK_BIND", "tcp://127.0.0.1:5999")
    env = live.clean_env(GAZELINK_FPS="12")
    assert {k: v for k, v in env.items() if k.startswith("GAZELINK_")} == {"GAZELINK_FPS": "12"}


def test_a_gazelink_setting_in_the_test_process_does_not_reach_the_command(monkeypatch, tmp_path):
    # each would change what the command does: another site (unknown to the layout), a fixed port
    monkeypatch.setenv("GAZELINK_SITE", "zz")
    monkeypatch.setenv("GAZELINK_CLOCK_BIND", "tcp://127.0.0.1:1")
    stats = tmp_path / "stats.json"
    got = live.run("send", "--bind", ANY, "--duration", "0.2", "--stats", str(stats))
    assert got.returncode == 0, got.stderr
    assert json.loads(stats.read_text())["site"] == "a"  # the default, not GAZELINK_SITE's
    proc, bound = live.listening("send", "--bind", ANY, ready_file=tmp_path / "ready.json")
    try:
        assert bound["clock"] != "tcp://127.0.0.1:1"  # the next port, not GAZELINK_CLOCK_BIND's
    finally:
        assert live.stop(proc) == 0
