"""gazelink.meeting: the remote avatars' live heads reach the sender's snapping, in-process.

Real parts: a receiver Session fed encoded HeadPose frames, the sender's RoomResolver (what
GazeEstimator.set_remote_heads sets), a synthetic source behind HeadsBeforeFrames."""

import re
import numpy as np
from gazelink.models.gltf import load_default_avatar
from gazelink.protocol.layout import load_layout
from gazelink.protocol.messages import HeadPose
from gazelink.receiver.session import Session
from gazelink.sender.encoder import Encoder
from gazelink.sender.gaze_tail import RoomResolver
from gazelink.sender.sources import SyntheticSource
from gazelink.sender.synthetic import ScriptedParticipant

from gazelink.meeting import HeadsBeforeFrames, RemoteHeads, snap_targets_of

S = 1_000_000_000


def test_a_remote_head_that_moved_is_where_the_snapping_aims():
    layout = load_layout(None)
    session = Session(layout, "a", load_default_avatar())
    resolver = RoomResolver(layout, "a")
    seat = resolver.heads["b"][0].copy()
    eye = layout.site("a").default_viewer_eye()
    before = resolver.screen_targets(eye)["b"]
    moved = seat + np.array([0.25, 0.05, 0.0])  # b leant aside
    session.handle(Encoder("b").encode(HeadPose(tuple(float(v) for v in moved), (1.0, 0.0, 0.0, 0.0)), 5 * S), 5 * S)

    heads = RemoteHeads(resolver.set_remote_heads)
    source = HeadsBeforeFrames(SyntheticSource(ScriptedParticipant(layout, "a", 0), 0, 60.0), heads)
    heads.offer(session)  # the receive thread, at a frame
    assert np.allclose(resolver.heads["b"][0], seat)  # nothing applied until the sender's next take
    source.take(source.next_time())  # the send thread
    assert np.allclose(resolver.heads["b"][0], moved) and heads.applied == 1
    after = resolver.screen_targets(eye)["b"]
    assert abs(after[0] - before[0]) > 0.01  # on the screen, b's eyes are where b now is
    source.take(source.next_time())
    assert heads.applied == 1  # each offer once


def test_sources_without_an_estimator_have_no_snapping():
    layout = load_layout(None)
    assert snap_targets_of(SyntheticSource(ScriptedParticipant(layout, "a", 0), 0, 60.0)) is None
    heads = RemoteHeads(None)
    heads.offer(Session(layout, "a", load_default_avatar()))
    heads.apply()
    assert heads.applied == 0


def test_the_status_line_says_waiting_then_connected_with_the_peer_s_tracking():
    """A real receive loop (headless GL) dialling site b: before b runs, "waiting"; once b's send
    loop publishes, "connected" with b's tracking state; our own tracking from our sent samples."""
    from gazelink.protocol.messages import TrackingState
    from gazelink.receiver.loop import ReceiverLoop, ReceiverLoopConfig

    from gazelink.meeting import Site, status_line
    from tests.receiver.test_loop import sending

    layout = load_layout(None)
    titles: list[str] = []
    site = Site(RemoteHeads(None), clock=lambda: len(titles) * S, set_title=titles.append)
    with sending(layout, "b") as sender:
        config = ReceiverLoopConfig("a", clocks=(("b", sender.server.endpoint),),
                                    peers=(("b", sender.publisher.endpoint),), width=160, height=90, samples=0)
        loop = ReceiverLoop.open(config, layout, load_default_avatar(), viewer_head=site.viewer_head)
        assert status_line(loop, None) == "gazelink a | b: waiting | you: no estimate yet"
        with loop:
            site.receiver = loop
            loop.run(stop=lambda: loop.session.received["gaze"] >= 5 and len(titles) >= 3)
    assert titles[0].startswith("gazelink a | b: ")
    assert any("b: connected, " in t and "latency" in t for t in titles), titles
    site.own_tracking = TrackingState.FIXATION
    assert status_line(loop, site.own_tracking).endswith("| you: fixation")


def test_the_s_key_cycles_the_stereo_modes():
    from gazelink.receiver.loop import ReceiverLoop, ReceiverLoopConfig
    from gazelink.receiver.stereo import MODES

    from gazelink.meeting import Site

    layout = load_layout(None)
    site = Site(RemoteHeads(None))
    config = ReceiverLoopConfig("a", peers=(("b", "tcp://127.0.0.1:9"),), width=160, height=90, samples=0)
    with ReceiverLoop.open(config, layout, load_default_avatar()) as loop:
        site.receiver = loop
        seen = []
        for _ in MODES:
            site.on_key("s")
            seen.append(loop.stereo)
            loop.run(stop=lambda: loop.rendered >= len(seen))  # each mode draws
    assert sorted(seen) == sorted(MODES) and seen[-1] == "mono"


def test_the_status_line_shows_a_peer_s_retries_and_capped_backoff_then_connected():
    """A receive loop dialling b before b runs: the status line counts the retries and shows the
    backoff, which grows and stops at the cap (so a peer that comes back waits at most that for
    the next try); once b publishes there, "connected", the retries reset."""
    import socket

    from gazelink.protocol.transport import RECONNECT_MAX_MS, RECONNECT_MS, LinkState
    from gazelink.receiver.loop import ReceiverLoop, ReceiverLoopConfig

    from gazelink.meeting import peer_links, status_line
    from tests.receiver.test_loop import sending

    layout = load_layout(None)
    # b's port, held but not listening: dials are refused, and no one else can take it meanwhile
    holder = socket.socket()
    holder.bind(("127.0.0.1", 0))
    endpoint = f"tcp://127.0.0.1:{holder.getsockname()[1]}"
    config = ReceiverLoopConfig("a", peers=(("b", endpoint),), width=160, height=90, samples=0)
    backoffs: list[int] = []

    def retried(loop: ReceiverLoop, times: int) -> bool:
        link = peer_links(loop)["b"]
        if link is not None and link.retry_ms is not None and (not backoffs or backoffs[-1] != link.retry_ms):
            backoffs.append(link.retry_ms)
        return link is not None and link.retries >= times

    with ReceiverLoop.open(config, layout, load_default_avatar()) as loop:
        loop.run(stop=lambda: retried(loop, 5))
        link = peer_links(loop)["b"]
        assert link is not None and link.state is LinkState.RETRYING and link.connects == 0
        assert re.fullmatch(r"gazelink a \| b: reconnecting(, retrying in [0-9.]+ s)? \| you: no estimate yet",
                            status_line(loop, None)), status_line(loop, None)
        assert backoffs == sorted(backoffs) and backoffs[0] < backoffs[-1] == RECONNECT_MAX_MS, backoffs
        assert all(RECONNECT_MS <= b <= RECONNECT_MAX_MS for b in backoffs)
        holder.close()
        with sending(layout, "b", publish=endpoint):
            # frames and the monitor's events come on separate sockets: wait for both
            loop.run(stop=lambda: loop.session.received["gaze"] >= 3 and (link := peer_links(loop)["b"]) is not None
                     and link.state is LinkState.CONNECTED)
        link = peer_links(loop)["b"]
        assert link is not None and link.state is LinkState.CONNECTED and link.retries == 0 and link.connects == 1
        assert status_line(loop, None).startswith("gazelink a | b: connected, ")
