"""`--ready-file`: each command that listens binds port 0 where the OS chooses and says where,
once bound; what it says is where it is (real sockets answer there); the file goes at exit; one
left behind is refused before anything binds."""

from __future__ import annotations

import json
import subprocess

import zmq

from gazelink.protocol.transport import ClockClient, Publisher, Subscriber
from tests.gazelink.test_replay import session_frames, write
from tests.support.live import listening, run, stop, wait_for_state, wait_until
from tests.support.ports import ANY


def port_of(endpoint: str) -> int:
    return int(endpoint.rpartition(":")[2])


def clock_answers(endpoint: str, alive) -> None:
    client = ClockClient(endpoint, "tester")
    try:
        wait_until(f"a clock reply from {endpoint}", lambda: client.exchange(timeout_ms=50) or None, alive)
    finally:
        client.close()


def publishes_with_its_clock_beside(proc: subprocess.Popen, bound: dict, site: str = "a") -> None:
    """It publishes `site`'s state where it says, and answers the clock on the next port; then
    it stops cleanly."""
    try:
        assert port_of(bound["clock"]) == port_of(bound["publish"]) + 1
        wait_for_state(bound["publish"], site, [proc])
        clock_answers(bound["clock"], [proc])
    finally:
        assert stop(proc) == 0


def test_send_on_port_zero_reports_its_publisher_and_the_clock_on_the_next_port(tmp_path):
    ready = tmp_path / "send.json"
    proc, bound = listening("send", "--site", "a", "--bind", ANY, ready_file=ready, stderr=subprocess.PIPE)
    try:
        assert set(bound) == {"command", "pid", "publish", "clock"}
        assert bound["command"] == "send" and bound["pid"] == proc.pid
        assert port_of(bound["publish"]) > 0 and port_of(bound["clock"]) == port_of(bound["publish"]) + 1
        wait_for_state(bound["publish"], "a", [proc])  # publishing where it says
        clock_answers(bound["clock"], [proc])
    finally:
        assert stop(proc) == 0
    said = proc.stderr.read().decode()
    assert f"listening: publish={bound['publish']} clock={bound['clock']}" in said, said
    assert not ready.exists()  # gone with the command: it listens no more


def test_replay_reports_where_it_replays_and_answers_the_clock_there(tmp_path):
    path = write(tmp_path / "s.gzr", session_frames(3.0))
    proc, bound = listening("replay", str(path), "--bind", ANY, "--wait", "0", "--loop",
                            ready_file=tmp_path / "replay.json")
    publishes_with_its_clock_beside(proc, bound)


def test_a_hub_on_port_zero_reports_its_three_endpoints_and_forwards_between_them(tmp_path):
    proc, bound = listening("hub", "--xsub", ANY, "--xpub", ANY, "--clock-bind", ANY,
                            ready_file=tmp_path / "hub.json")
    pub = Publisher(bound["xsub"], bind=False)
    sub = Subscriber([bound["xpub"]])
    sub.follow("a")
    try:
        assert len({port_of(bound[k]) for k in ("xsub", "xpub", "clock")}) == 3
        frame = session_frames(0.1)[1][1]  # a gaze frame of site a

        def forwarded() -> bool:
            pub.send(frame)  # again until the subscription has reached the hub and come back
            return any(r.data == frame for r in sub.poll(50))

        wait_until("a frame through the hub", forwarded, [proc])
        clock_answers(bound["clock"], [proc])
    finally:
        pub.close()
        sub.close()
        assert stop(proc) == 0


def test_join_reports_its_listening_endpoint_with_the_clock_beside_it(tmp_path, vacant):
    proc, bound = listening("join", "--site", "a", "--listen", ANY, "--peer", f"b={vacant.endpoint()}",
                            "--synthetic", "--width", "160", "--height", "90", "--samples", "0",
                            "--out-video", str(tmp_path / "a.mp4"), ready_file=tmp_path / "join.json", cwd=tmp_path)
    publishes_with_its_clock_beside(proc, bound)


def test_a_bridge_reports_its_pupil_remote(tmp_path, vacant):
    proc, bound = listening("bridge", "--site", "a", "--peer", vacant.endpoint(), "--out", "pupil",
                            "--pupil-remote", ANY, ready_file=tmp_path / "bridge.json")
    remote = zmq.Context.instance().socket(zmq.REQ)
    remote.setsockopt(zmq.LINGER, 0)
    try:
        remote.connect(bound["pupil_remote"])
        remote.send(b"v")  # Pupil Remote's version request
        wait_until("Pupil Remote's answer", lambda: remote.poll(50) or None, [proc])
        assert remote.recv()
    finally:
        remote.close()
        assert stop(proc) == 0


def test_a_ready_file_left_behind_is_refused_before_anything_binds(tmp_path):
    stale = tmp_path / "ready.json"
    stale.write_text(json.dumps({"command": "send", "pid": 1, "publish": "tcp://127.0.0.1:1"}))
    for argv in (["send", "--bind", ANY, "--duration", "0.1"], ["hub", "--xsub", ANY, "--xpub", ANY]):
        got = run(*argv, "--ready-file", str(stale))
        errors = [line for line in got.stderr.splitlines() if line.startswith("gazelink: error:")]
        assert got.returncode == 2 and "Traceback" not in got.stderr, got.stderr
        assert errors == [f"gazelink: error: --ready-file {stale} exists (a run that did not end cleanly "
                          "leaves it); remove it first"], got.stderr
        assert "listening:" not in got.stderr  # refused before binding
    assert json.loads(stale.read_text())["pid"] == 1  # left as it was
