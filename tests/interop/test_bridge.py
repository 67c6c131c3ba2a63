"""The bridge loop and command: bad frames dropped and counted, bad options one line, exit 2."""

from __future__ import annotations

from gazelink.protocol import codec
from gazelink.protocol.messages import GazeState

from gazelink.commands import bridge as command
from tests.interop.helpers import SITE, OscPeer, gaze_at, make_bridge, pump


class Recorder:
    name = "recorder"

    def __init__(self) -> None:
        self.gazes: list[GazeState] = []
        self.ticks_live: list[bool] = []

    def gaze(self, gaze, head, capture_local_ns):
        self.gazes.append(gaze)

    def blink(self, event, start_local_ns):
        pass

    def tick(self, now_ns, live):
        self.ticks_live.append(live)

    def close(self):
        pass


def test_malformed_frames_are_dropped_and_counted_and_good_ones_still_flow(sender):
    rec = Recorder()
    bridge = make_bridge(sender, [rec])
    good = codec.encode_frame(SITE, gaze_at(0, 0, 1.0), 1, 0)
    topic_end = good.index(b"\x00") + 1
    bad_magic = good[:topic_end] + b"XXXX" + good[topic_end + 4:]
    truncated = good[:-3]
    nan_body = bytearray(good)  # a NaN where a fixation coordinate goes
    pos = bytes(nan_body).index(b"\xcb", topic_end)  # the first msgpack float64
    nan_body[pos + 1:pos + 9] = b"\x7f\xf8\x00\x00\x00\x00\x00\x00"

    cycle = [bad_magic, good, truncated, good, bytes(nan_body), good]
    sent = [0]

    def send() -> None:  # one frame per step: gaze sockets are conflated (the newest wins)
        sender.raw(cycle[sent[0] % len(cycle)])
        sent[0] += 1

    pump(sender, bridge, lambda: len(rec.gazes) >= 3 and {"bad_magic", "truncated", "invalid_field"}
         <= set(bridge.dropped), send=send)
    assert all(g.fixation == gaze_at(0, 0, 1.0).fixation for g in rec.gazes)
    bridge.close()


def test_a_silent_sender_makes_the_stream_not_live(sender):
    rec = Recorder()
    bridge = make_bridge(sender, [rec], stale_after_ns=200_000_000)
    pump(sender, bridge, lambda: bool(rec.gazes), send=lambda: sender.send(gaze_at(0, 0, 1.0)))
    assert rec.ticks_live[-1]
    pump(sender, bridge, lambda: not rec.ticks_live[-1])  # nothing sent: it goes stale
    bridge.close()


def test_bad_options_give_one_line_and_exit_2(capsys):
    for argv in (["--out", "lsl,smoke"], ["--out", "vmc", "--peer", "tcp://127.0.0.1:5999", "--vmc", "nohost"],
                 ["--out", "vrchat"], ["--out", "lsl", "--site", "nosuchsite", "--peer", "tcp://127.0.0.1:5999"]):
        assert command.main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert err.startswith("gazelink: error:") and "\n" not in err, err


def test_the_bridge_command_feeds_every_output_from_a_live_sender(sender, unique_name, tmp_path):
    import json
    import subprocess

    import pylsl

    from tests.support.live import listening
    from tests.support.ports import ANY

    vmc, vrchat = OscPeer(), OscPeer()
    stats = tmp_path / "stats.json"
    proc, bound = listening(
        "bridge", "--site", SITE, "--peer", sender.pub.endpoint, "--clock", sender.clock_server.endpoint,
        "--out", "lsl,pupil,vmc,vrchat", "--lsl-name", unique_name, "--pupil-remote", ANY,
        "--vmc", f"127.0.0.1:{vmc.port}", "--vrchat", f"127.0.0.1:{vrchat.port}", "--stats", str(stats),
        ready_file=tmp_path / "ready.json", stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        found = pylsl.resolve_byprop("name", unique_name, 1, 60.0)
        assert found, "the bridge's LSL outlet never appeared"
        for _ in range(20000):
            sender.clock_server.serve(timeout_ms=0)
            sender.send(gaze_at(5, 5, 1.0))
            vmc.drain()
            vrchat.drain()
            if vmc.of("/VMC/Ext/Bone/Pos") and vrchat.of("/tracking/eye/LeftRightPitchYaw"):
                break
        else:
            raise AssertionError("VMC and VRChat never heard from the bridge")
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=60)
        vmc.close()
        vrchat.close()
    assert proc.returncode == 0, err.decode()
    summary = json.loads(stats.read_text())
    assert summary["gaze_in"] > 0 and summary["dropped"] == {}
    assert summary["outputs"] == ["lsl", "pupil", "vmc", "vrchat"]
