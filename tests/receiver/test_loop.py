"""The receive loop as a library object: real ZeroMQ sockets from the product's own send loop, real
headless rendering; a fake clock where the frame pacing is checked. Each run stops on what
arrived or was drawn, never on a wall-clock limit."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import numpy as np
import pytest

from gazelink.models.gltf import load_default_avatar
from gazelink.protocol.layout import load_layout
from gazelink.receiver.loop import (
    CLOCK_GIVE_WAY,
    FrameReport,
    ReceiverLoop,
    ReceiverLoopConfig,
    RenderMode,
    ViewerHeadFeed,
)
from gazelink.sender.loop import SenderLoop, SenderLoopConfig
from gazelink.sender.sources import SyntheticSource
from gazelink.sender.synthetic import ScriptedParticipant

MS = 1_000_000


@pytest.fixture(scope="module")
def layout():
    return load_layout()


@pytest.fixture(scope="module")
def model():
    return load_default_avatar()


@contextmanager
def sending(layout, site: str, *, rate: float = 60.0, on_sent=None,
            publish: str = "tcp://127.0.0.1:*") -> Iterator[SenderLoop]:
    """`site`'s scripted participant published by the product's send loop, in a thread."""
    config = SenderLoopConfig.for_site(layout, site, publish=publish, clock_bind="tcp://127.0.0.1:*")
    loop = SenderLoop.open(config, SyntheticSource(ScriptedParticipant(layout, site, 5), time.monotonic_ns(), rate),
                           on_sent=on_sent)
    done = threading.Event()
    runner = threading.Thread(target=lambda: loop.run(stop=done.is_set))
    runner.start()
    try:
        yield loop
    finally:
        done.set()
        runner.join()
        loop.close()


class CountingSink:
    """The video file's edge: what would be written, one entry per frame."""

    def __init__(self) -> None:
        self.shapes: list[tuple[int, ...]] = []
        self.closed = False

    def write(self, rgb: np.ndarray) -> None:
        self.shapes.append(rgb.shape)

    def close(self) -> None:
        self.closed = True


def _config(sender: SenderLoop, **settings) -> ReceiverLoopConfig:
    return ReceiverLoopConfig("a", (sender.publisher.endpoint,), (("b", sender.server.endpoint),),
                              width=160, height=90, samples=0, **settings)


def test_the_loop_draws_the_remote_participant_a_frame_per_tick_and_probes_their_clock(layout, model):
    sink = CountingSink()
    with sending(layout, "b") as sender:
        loop = ReceiverLoop.open(_config(sender, fps=30.0), layout, model, sinks=[sink])
        with loop:
            summary = loop.run(stop=lambda: loop.session.received["gaze"] >= 10 and "b" in loop.session.clocks
                               and loop.session.clocks["b"].ready)
    assert sink.closed and len(sink.shapes) == summary["frames"] >= 1
    assert set(sink.shapes) == {(90, 160, 3)}
    assert summary["received"]["gaze"] >= 10 and summary["dropped_total"] == 0
    assert "b" in summary["clock_offset_ns"]
    assert abs(summary["clock_offset_ns"]["b"]) < 50 * MS  # one machine, one clock
    assert "b" in loop.session.avatars


def test_in_arrival_mode_each_frame_is_drawn_for_a_gaze_sample_and_stamped(layout, model):
    reports: list[FrameReport] = []
    with sending(layout, "b", rate=60.0) as sender:
        loop = ReceiverLoop.open(_config(sender, mode=RenderMode.ARRIVAL), layout, model, on_frame=reports.append)
        with loop:
            summary = loop.run(stop=lambda: len(reports) >= 15)
    assert summary["rendered"] == summary["rendered_on_arrival"] == len(reports) == 15
    seqs = [r.arrived[1] for r in reports]
    assert all(r.arrived[0] == "b" for r in reports) and seqs == sorted(seqs)
    for r in reports:
        assert r.arrived[2] <= r.animated_ns <= r.drawn_ns <= r.done_ns


def test_a_clock_probe_never_comes_between_a_sample_s_arrival_and_its_frame(layout, model):
    # a probe due on every pass (clock_probe_ns 1): before the tenth session each frame waited for
    # an exchange (up to 5 ms for its answer) after its sample arrived; now the frame goes first
    reports: list[FrameReport] = []
    with sending(layout, "b", rate=60.0) as sender:
        loop = ReceiverLoop.open(_config(sender, mode=RenderMode.ARRIVAL, clock_probe_ns=1), layout, model,
                                 on_frame=reports.append)
        client = loop.clocks["b"]
        exchange, probes = client.exchange, []

        def timed(timeout_ms: int = 5, give_way=None) -> list:
            probes.append(time.monotonic_ns())
            return exchange(timeout_ms, give_way)

        client.exchange = timed
        with loop:
            loop.run(stop=lambda: len(reports) >= 15 and loop.session.clocks["b"].ready)
    assert len(probes) >= len(reports) >= 15
    starts = np.asarray(probes)
    for r in reports:
        inside = (starts >= r.arrived[2]) & (starts <= r.drawn_ns)
        assert not inside.any(), "a clock exchange between a sample's arrival and its frame"


def test_a_clock_probe_that_keeps_giving_way_still_gets_its_answer(layout, model):
    # a loaded machine: a frame is waiting whenever a draw ends, so a probe that always gave way
    # would never be answered (CI saw a meeting end with no clock offset); after CLOCK_GIVE_WAY
    # tries in a row the next one waits its answer out
    with sending(layout, "b", rate=60.0) as sender:
        loop = ReceiverLoop.open(_config(sender, mode=RenderMode.ARRIVAL, clock_probe_ns=1), layout, model)
        loop.subscriber.waiting = lambda: True  # something is always waiting
        passes = []
        with loop:
            loop.run(stop=lambda: passes.append(1) or len(passes) > 3000
                     or ("b" in loop.session.clocks and loop.session.clocks["b"].ready))
    assert loop.clocks["b"].gave_way >= CLOCK_GIVE_WAY
    assert "b" in loop.session.clocks and loop.session.clocks["b"].ready, f"no clock after {len(passes)} passes"


def test_in_one_process_the_viewer_s_head_comes_from_the_local_send_loop_not_a_socket(layout, model):
    """The seam `gazelink join` uses: site a's own send loop hands its head poses to a's receive
    loop through a ViewerHeadFeed; the receive loop subscribes to site b only."""
    feed = ViewerHeadFeed()
    with sending(layout, "a", on_sent=feed.offer), sending(layout, "b") as remote:
        loop = ReceiverLoop.open(_config(remote), layout, model, viewer_head=feed.latest)
        with loop:
            loop.run(stop=lambda: loop.session.viewer_eyes is not None and loop.rendered >= 3)
        latest = feed.latest()
    assert latest is not None
    assert "a" not in loop.subscriber.sites  # nothing of the viewer's own came over a socket
    # the viewer is drawn from where the local estimator put their eyes (that pose or a later one)
    assert np.linalg.norm(loop.session.viewer_eyes - np.asarray(latest.position)) < 0.05
    seat = np.asarray(layout.site("a").seat.eyes)
    assert np.linalg.norm(loop.session.viewer_eyes - seat) < 0.3


class SteppingClock:
    """Monotonic ns that advance `step_ns` each time they are read: drawing a frame takes
    several reads, so with a step near the frame period the loop falls behind its ticks."""

    def __init__(self, step_ns: int) -> None:
        self.now = 0
        self.step = step_ns

    def __call__(self) -> int:
        self.now += self.step
        return self.now


def test_a_loop_that_falls_behind_still_writes_a_frame_for_every_tick(layout, model):
    clock = SteppingClock(12 * MS)  # a 30 fps tick is 33 ms: each frame's reads run past it
    sink = CountingSink()
    with sending(layout, "b") as sender:
        loop = ReceiverLoop.open(_config(sender, fps=30.0, duration_s=2.0), layout, model, sinks=[sink],
                                 clock=clock)
        with loop:
            summary = loop.run()
    assert summary["late_frames"] > 0 and summary["rendered"] < summary["frames"]
    assert len(sink.shapes) == summary["frames"]
    # the video lasts its 2 s at 30 fps, catch-up frames included: one frame per tick that starts
    # before the end (the tick is a whole number of ns, so the 61st starts 20 ns before it)
    assert summary["frames"] == -(-2_000_000_000 // loop.config.period_ns) == 61


def _stop_after(n: int) -> Callable[[], bool]:
    calls = iter(range(n + 1))
    return lambda: next(calls, n) >= n


def test_a_stop_request_ends_the_loop_and_closes_every_part(layout, model):
    sink = CountingSink()
    with sending(layout, "b") as sender:
        loop = ReceiverLoop.open(_config(sender), layout, model, sinks=[sink])
        with loop:
            summary = loop.run(stop=_stop_after(4))
    assert summary["rendered"] == 4 and sink.closed


@pytest.mark.parametrize("follow", [True, False])
def test_following_the_viewer_s_head_draws_each_tick_s_frame_after_the_local_pose(layout, model, follow):
    """With `viewer_moved` (join's own estimator beside the loop), a tick's frame is drawn as soon
    as the viewer's head pose moves within that tick's period, not at the tick (so on one core
    the estimator's next frame never waits behind the drawing); every tick still gets one video
    frame. Without it, frames come at the ticks."""
    feed = ViewerHeadFeed()
    sink = CountingSink()
    reports: list[FrameReport] = []
    with sending(layout, "a", rate=20.0, on_sent=feed.offer), sending(layout, "b") as remote:
        loop = ReceiverLoop.open(_config(remote, fps=5.0), layout, model, sinks=[sink], viewer_head=feed.latest,
                                 viewer_moved=feed.version if follow else None, on_frame=reports.append)
        with loop:
            summary = loop.run(stop=lambda: loop.rendered >= 10)
    early = [r for r in reports if r.for_viewer]
    assert summary["rendered_for_viewer"] == len(early) <= feed.version()
    if follow:
        assert len(early) >= 5  # a pose comes every 50 ms, a tick every 200 ms
    else:
        assert early == []
    assert len(sink.shapes) == summary["frames"]  # one video frame a tick either way
