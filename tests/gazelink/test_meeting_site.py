"""gazelink.meeting: the remote avatars' live heads reach the sender's snapping, in-process.

Real parts: a receiver Session fed encoded HeadPose frames, the sender's RoomResolver (what
GazeEstimator.set_remote_heads sets), a synthetic source behind HeadsBeforeFrames."""

import numpy as np

from gazelink.meeting import HeadsBeforeFrames, RemoteHeads, snap_targets_of
from gazelink.models.gltf import load_default_avatar
from gazelink.protocol.layout import load_layout
from gazelink.protocol.messages import HeadPose
from gazelink.receiver.session import Session
from gazelink.sender.encoder import Encoder
from gazelink.sender.gaze_tail import RoomResolver
from gazelink.sender.sources import SyntheticSource
from gazelink.sender.synthetic import ScriptedParticipant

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
