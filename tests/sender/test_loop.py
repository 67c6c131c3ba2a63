"""The send loop as a library object: real ZeroMQ sockets; a fake clock where the schedule is checked."""

from __future__ import annotations

import threading
import time

import pytest

from gazelink.protocol import codec
from gazelink.protocol.layout import load_layout
from gazelink.protocol.messages import GazeState, Hello, HeadPose, MessageType, TrackingState
from gazelink.protocol.transport import ClockClient, Publisher, Tap
from gazelink.sender.loop import SenderLoop, SenderLoopConfig, SentBatch, idle_after
from gazelink.sender.sources import Stamped, SyntheticSource
from gazelink.sender.synthetic import ScriptedParticipant

MS = 1_000_000
S = 1_000_000_000


class FakeClock:
    """Monotonic ns that move only when the loop waits."""

    def __init__(self, start: int = 10 * S) -> None:
        self.now = start
        self.waits: list[int] = []

    def __call__(self) -> int:
        return self.now

    def wait(self, timeout_ms: int) -> None:
        self.waits.append(timeout_ms)
        self.now += max(timeout_ms, 0) * MS or 100_000  # a zero-timeout poll still takes a moment


class Appointments:
    """A source with fixed due times (a camera's frames, 30 ms apart, warm-up lead included by
    the source itself), recording when the loop took and idled."""

    def __init__(self, start: int, count: int, period: int = 30 * MS) -> None:
        self.due = [start + i * period for i in range(count)]
        self.taken: list[int] = []
        self.idles = 0
        self.closed = False
        self.gaze = GazeState((0.0, 1.2, -1.0), 1.0, 1.0, 0.9, TrackingState.FIXATION, "", 0)

    def next_time(self) -> int | None:
        return self.due[len(self.taken)] if len(self.taken) < len(self.due) else None

    def take(self, now_ns: int) -> list:
        self.taken.append(now_ns)
        return [Stamped(self.gaze, self.due[len(self.taken) - 1] - 2 * MS)]

    def idle(self) -> None:
        self.idles += 1

    def close(self) -> None:
        self.closed = True


def _config(**settings) -> SenderLoopConfig:
    return SenderLoopConfig.for_site(load_layout(), "a", publish="tcp://127.0.0.1:*", **settings)


def test_the_loop_keeps_each_appointment_idles_after_it_and_sends_hellos_on_their_period():
    clock = FakeClock()
    source = Appointments(clock.now, 50)
    batches: list[SentBatch] = []
    loop = SenderLoop(_config(), source, Publisher("tcp://127.0.0.1:*"), clock=clock, wait=clock.wait,
                      on_batch=batches.append)
    with loop:
        stats = loop.run()
    assert stats.finished and source.closed
    assert len(source.taken) == 50 and source.idles == 50
    # each frame is taken at its due time or within one short poll after it, never before
    assert all(0 <= t - d <= MS for t, d in zip(source.taken, source.due, strict=True))
    assert max(clock.waits) <= 20  # waits in slices, so a stop is seen quickly
    assert [b.messages[0][1] for b in batches] == [d - 2 * MS for d in source.due]  # the capture stamps
    assert [b.seqs for b in batches] == [(i,) for i in range(50)]
    span_s = (source.due[-1] - source.due[0]) / S
    assert stats.sent["gaze"] == 50 and stats.sent["hello"] == int(span_s) + 1


def test_the_work_ahead_runs_part_way_to_the_next_message_or_at_once_when_that_is_due():
    assert idle_after(100 * MS, 130 * MS, 0.5) == 115 * MS
    assert idle_after(100 * MS, 130 * MS, 0.0) == 100 * MS  # at once, as before the tenth session
    assert idle_after(100 * MS, 100 * MS, 0.5) == 100 * MS  # a camera whose read blocks: due now
    assert idle_after(100 * MS, 90 * MS, 0.5) == 100 * MS  # already late: at once, never before the publish
    # its own time kept before the next message: a 30 Hz camera's ~22 ms gap still half-way, a 60 Hz
    # one's ~6 ms at once (half-way would run it into the warm-up and the frame)
    assert idle_after(100 * MS, 122 * MS, 0.5, 8 * MS) == 111 * MS
    assert idle_after(100 * MS, 112 * MS, 0.5, 8 * MS) == 104 * MS
    assert idle_after(100 * MS, 106 * MS, 0.5, 8 * MS) == 100 * MS


def test_the_loop_idles_half_way_to_the_next_appointment_so_a_renderer_beside_it_has_the_cores():
    clock = FakeClock()

    class Timed(Appointments):
        def __init__(self) -> None:
            super().__init__(clock.now, 20)
            self.idled_at: list[int] = []

        def idle(self) -> None:
            super().idle()
            self.idled_at.append(clock.now)

    source = Timed()
    with SenderLoop(_config(), source, Publisher("tcp://127.0.0.1:*"), clock=clock, wait=clock.wait) as loop:
        loop.run()
    assert source.idles == 20
    # each frame's work ahead 15 ms after it was taken (30 ms apart), give or take a poll's step
    gaps = [i - t for i, t in zip(source.idled_at, source.taken, strict=True)]
    assert all(14 * MS <= g <= 16 * MS for g in gaps[:-1]), gaps
    assert all(0 <= t - d <= MS for t, d in zip(source.taken, source.due, strict=True))  # appointments kept


def test_an_idle_split_out_of_range_is_refused():
    for split in (-0.1, 1.0):
        with pytest.raises(ValueError, match="idle_split"):
            _config(idle_split=split)
    with pytest.raises(ValueError, match="idle_reserve_ns"):
        _config(idle_reserve_ns=-1)


def test_a_duration_ends_the_loop_at_its_time_even_with_messages_still_due():
    clock = FakeClock()
    source = Appointments(clock.now, 1000)
    with SenderLoop(_config(duration_s=0.5), source, Publisher("tcp://127.0.0.1:*"), clock=clock,
                    wait=clock.wait) as loop:
        stats = loop.run()
    assert not stats.finished
    assert len(source.taken) == 17  # 0, 30, ..., 480 ms
    assert stats.seconds >= 0.48


def test_a_stop_request_ends_the_loop_between_waits():
    clock = FakeClock()
    source = Appointments(clock.now, 1000)
    with SenderLoop(_config(), source, Publisher("tcp://127.0.0.1:*"), clock=clock, wait=clock.wait) as loop:
        stats = loop.run(stop=lambda: len(source.taken) >= 7)
    assert len(source.taken) == 7 and not stats.finished


def test_a_stop_that_comes_while_waiting_sends_nothing_more():
    """The stop comes during the wait for the next message (a SIGTERM while idle): that message
    is not sent, so what the stats count as sent went out before the stop (join's restart test
    counts a stopped site's blinks against them)."""
    clock = FakeClock()
    source = Appointments(clock.now, 1000)
    with SenderLoop(_config(), source, Publisher("tcp://127.0.0.1:*"), clock=clock, wait=clock.wait) as loop:
        stats = loop.run(stop=lambda: clock.now >= source.due[3])
    assert len(source.taken) == 3 and stats.sent["gaze"] == 3


def test_a_subscriber_receives_the_scripted_participant_and_the_clock_server_answers():
    layout = load_layout()
    config = SenderLoopConfig.for_site(layout, "a", publish="tcp://127.0.0.1:*", clock_bind="tcp://127.0.0.1:*")
    source = SyntheticSource(ScriptedParticipant(layout, "a", 3), time.monotonic_ns(), 100.0)
    heads: list[tuple[HeadPose, int]] = []
    loop = SenderLoop.open(config, source, on_sent=lambda body, t: heads.append((body, t))
                           if isinstance(body, HeadPose) else None)
    tap = Tap([loop.publisher.endpoint])  # type: ignore[attr-defined]
    clock_client = ClockClient(loop.server.endpoint, "b")  # type: ignore[union-attr]
    got: list[codec.Frame] = []
    samples = []
    done = threading.Event()
    runner = threading.Thread(target=lambda: loop.run(stop=done.is_set))
    runner.start()
    try:
        while not (sum(isinstance(f.packet.body, GazeState) for f in got) >= 20 and samples
                   and any(isinstance(f.packet.body, Hello) for f in got)):
            got += [codec.decode_frame(r.data) for r in tap.poll(timeout_ms=50)]
            if not samples:
                samples = clock_client.exchange(timeout_ms=50)
    finally:
        done.set()
        runner.join()
        loop.close()
        tap.close()
        clock_client.close()
    assert {f.site_id for f in got} == {"a"}
    assert loop.stats.clock_probes_answered >= 1
    assert samples[0].t1_ns <= samples[0].t2_ns <= samples[0].t3_ns <= samples[0].t4_ns
    hello = next(f.packet.body for f in got if isinstance(f.packet.body, Hello))
    assert hello.display_name == layout.site("a").display_name
    # what went out is what the in-process hook saw (the seam `join` feeds its receiver from)
    published_heads = [f for f in got if f.packet.type == MessageType.HEAD]
    assert published_heads and len(heads) >= len(published_heads)
    first = published_heads[0]
    assert any(h.position == first.packet.body.position and t == first.packet.capture_ns for h, t in heads)


def test_the_clock_takes_the_port_after_the_one_the_os_chose_and_the_loop_says_where_both_are():
    import pytest

    layout = load_layout()
    config = SenderLoopConfig.for_site(layout, "a", publish="tcp://127.0.0.1:0", clock_next_port=True)
    with SenderLoop.open(config, SyntheticSource(ScriptedParticipant(layout, "a", 3), time.monotonic_ns(), 100.0)) \
            as loop:
        bound = loop.listening()
    port = int(bound["publish"].rpartition(":")[2])
    assert port > 0 and bound == {"publish": f"tcp://127.0.0.1:{port}", "clock": f"tcp://127.0.0.1:{port + 1}"}
    for contradiction in ({"clock_bind": "tcp://127.0.0.1:*"}, {"connect": True}):
        with pytest.raises(ValueError, match="the clock on the next port"):
            SenderLoopConfig.for_site(layout, "a", clock_next_port=True, **contradiction)
