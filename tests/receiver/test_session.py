import numpy as np

from gazelink.models.avatar import build_default_avatar
from gazelink.protocol import codec
from gazelink.protocol.clock import ClockSample
from gazelink.protocol.layout import load_layout
from gazelink.protocol.messages import BlinkEvent, Eyes, GazeState, HeadPose, Hello, TrackingState
from gazelink.receiver.session import Session

LAYOUT = load_layout()
MODEL = build_default_avatar()


def frame(body, seq=0, t=1_000, site="b"):
    return codec.encode_frame(site, body, seq, t)


def test_malformed_frames_are_dropped_counted_and_the_session_goes_on():
    s = Session(LAYOUT, "a", MODEL)
    good = frame(GazeState((0.0, 1.2, 0.35), 1.0, 1.0, 1.0, TrackingState.FIXATION, "a", 0))
    bad = [b"", b"garbage", good[:-4], good.replace(b"GZLK", b"GZLX"), b"x" * 5000,
           good[:7] + good[7:11] + b"\x09" + good[12:]]
    for data in bad:
        s.handle(data, 2_000)
    s.handle(good, 2_000)
    assert s.drops.total == len(bad)
    assert set(s.drops.counts) <= set(codec.DECODE_ERROR_CODES)
    assert s.received["gaze"] == 1 and s.avatars["b"].gaze.target == "a"
    items = s.step(3_000, np.asarray(LAYOUT.site("a").seat.eyes))
    assert {i.mesh for i in items} == {"room", "head", "eyeball_left", "eyeball_right"}


def test_unknown_sites_and_our_own_echo_are_not_drawn():
    s = Session(LAYOUT, "a", MODEL)
    s.handle(frame(Hello("zz", "Stranger", 1, "east"), site="zz"), 0)
    s.handle(frame(Hello("a", "Me", 1, "south"), site="a"), 0)
    assert s.avatars == {} and s.drops.counts["unknown_site"] == 1


def test_latency_uses_the_estimated_clock_offset():
    s = Session(LAYOUT, "a", MODEL)
    offset = 5_000_000_000  # the sender's clock runs 5 s ahead
    s.add_clock_sample("b", ClockSample(0, offset + 100, offset + 110, 210))
    capture = offset + 1_000_000
    s.handle(frame(GazeState((0.0, 1.2, 0.35), 1.0, 1.0, 1.0, TrackingState.FIXATION, "", 0), t=capture),
             1_000_000 + 2_500_000)
    assert abs(s.latency_ms[-1] - 2.5) < 0.001


def test_head_pose_and_blinks_reach_the_avatar():
    s = Session(LAYOUT, "a", MODEL)
    s.handle(frame(HeadPose((0.1, 1.25, -0.35), (1.0, 0.0, 0.0, 0.0))), 0)
    s.handle(frame(BlinkEvent(0, 200_000_000, Eyes.BOTH, 1)), 0)
    av = s.avatars["b"]
    assert np.allclose(av.head_position, (0.1, 1.25, -0.35)) and len(av.blinks) == 1
    assert s.summary()["blink_events"] == 1


def test_gaze_at_the_viewer_lands_on_the_viewers_tracked_eyes():
    from gazelink.receiver import scene
    from gazelink.commands.receive import viewer_eye_display
    from gazelink.receiver.stereo import eye_to_room
    from gazelink.receiver.viewpoint import Screen

    s = Session(LAYOUT, "a", MODEL)
    site = LAYOUT.site("a")
    centre, rot = site.display_pose()
    screen = Screen(site.display.width, site.display.height, centre, rot)
    tracked = np.asarray(site.seat.eyes) + np.array([0.08, -0.03, 0.05])  # the viewer leaned
    s.handle(frame(HeadPose(tuple(map(float, tracked)), (0.0, 0.0, 1.0, 0.0)), site="a"), 0)  # our own sender
    s.handle(frame(GazeState((0.0, 1.2, 0.35), 1.0, 1.0, 1.0, TrackingState.FIXATION, "a", 0)), 0)
    viewer = eye_to_room(screen, viewer_eye_display(screen, s.viewer_eyes, site.default_viewer_eye()))
    assert np.allclose(viewer, tracked)
    goal = scene.resolve_goal(s.avatars["b"], "a", viewer, {}, MODEL)
    assert np.allclose(goal, tracked)  # not the seat, not the message's fixation: the live eyes
    behind = np.asarray(centre) - rot[:, 2] * 0.1  # a bogus pose behind the screen is ignored
    assert np.allclose(viewer_eye_display(screen, behind, site.default_viewer_eye()), site.default_viewer_eye())
