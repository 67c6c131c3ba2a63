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


# -- blink accounting: restarts, wrap-around, reordering, floods (issue 14) ------------------

MS = 1_000_000
S = 1_000_000_000


def gaze_count(count):
    return GazeState((0.0, 1.2, 0.35), 1.0, 1.0, 1.0, TrackingState.FIXATION, "", count)


def blink(count, start_ns=0):
    return BlinkEvent(start_ns, 200 * MS, Eyes.BOTH, count)


def blinks_played(s, site="b"):
    return len(s.avatars[site].blinks)


def test_one_frame_with_the_largest_blink_count_does_not_blind_the_receiver():
    s = Session(LAYOUT, "a", MODEL)
    for k in range(1, 6):
        s.handle(frame(blink(k, k * S), seq=k), k * S)
        s.handle(frame(gaze_count(k), seq=k), k * S)
    s.handle(frame(gaze_count(2**32 - 1), seq=6), 6 * S)  # one valid but absurd frame
    s.handle(frame(blink(6, 7 * S), seq=6), 7 * S)
    s.handle(frame(gaze_count(6), seq=7), 7 * S)
    assert blinks_played(s) >= 1 and s.avatars["b"].blinks[-1].start_ns == 7 * S
    s.step(9 * S, np.asarray(LAYOUT.site("a").seat.eyes))
    assert s.summary()["missed_blinks"] == 0


def test_a_restarted_sender_counting_from_zero_again_is_followed():
    s = Session(LAYOUT, "a", MODEL)
    for k in range(1, 51):
        s.handle(frame(gaze_count(k), seq=k), k * 100 * MS)
        s.handle(frame(blink(k, k * 100 * MS), seq=k), k * 100 * MS)
    t0 = 6 * S  # the sender restarts: its counter begins at 0 again
    s.step(t0, np.asarray(LAYOUT.site("a").seat.eyes))
    s.handle(frame(gaze_count(0), seq=0), t0)
    s.handle(frame(gaze_count(0), seq=1), t0 + 33 * MS)
    s.handle(frame(blink(1, t0 + 100 * MS), seq=0), t0 + 100 * MS)
    assert blinks_played(s) == 1  # played, not taken for an old blink
    s.handle(frame(gaze_count(1), seq=2), t0 + 133 * MS)
    s.handle(frame(gaze_count(3), seq=3), t0 + 166 * MS)  # blink 2 and 3: no events come
    s.step(t0 + 3 * S, np.asarray(LAYOUT.site("a").seat.eyes))
    summary = s.summary()
    assert summary["missed_blinks"] == 2 and summary["blink_count_discontinuities"] == 1


def test_a_gaze_sample_that_counts_a_blink_before_its_event_arrives_does_not_lose_it():
    s = Session(LAYOUT, "a", MODEL)
    s.handle(frame(gaze_count(0), seq=0), 0)
    s.handle(frame(gaze_count(1), seq=1), 10 * MS)  # gaze socket first
    s.handle(frame(blink(1, 5 * MS), seq=0), 11 * MS)  # then the event socket
    assert blinks_played(s) == 1
    s.step(3 * S, np.asarray(LAYOUT.site("a").seat.eyes))
    assert s.summary()["missed_blinks"] == 0


def test_the_counter_wraps_at_two_to_the_32():
    s = Session(LAYOUT, "a", MODEL)
    counts = [2**32 - 2, 2**32 - 1, 0, 1]
    for i, c in enumerate(counts):
        t = i * 300 * MS
        s.handle(frame(blink(c, t), seq=i), t)
        s.handle(frame(gaze_count(c), seq=i), t)
    assert blinks_played(s) == 4  # 0 and 1 follow 2^32 - 1
    s.step(3 * S, np.asarray(LAYOUT.site("a").seat.eyes))
    assert s.summary()["missed_blinks"] == 0


def test_blink_events_far_in_the_future_are_bounded_in_number_and_age():
    s = Session(LAYOUT, "a", MODEL)
    for k in range(2_000):
        s.handle(frame(blink(k + 1, 2**62 + k * S), seq=k), 1 * S)
    av = s.avatars["b"]
    assert len(av.blinks) <= 8 and all(b.start_ns == 1 * S for b in av.blinks)
    s.step(2 * S, np.asarray(LAYOUT.site("a").seat.eyes))
    assert s.avatars["b"].blinks == ()  # played at arrival, then over


def test_a_head_pose_that_puts_the_head_on_a_saccades_start_keeps_the_fixation_finite():
    s = Session(LAYOUT, "a", MODEL)
    eyes = np.asarray(LAYOUT.site("a").seat.eyes)
    s.handle(frame(GazeState((0.0, 1.2, 0.35), 1, 1, 1, TrackingState.FIXATION, "", 0), seq=0), 0)
    for t in range(0, 400, 33):
        s.step(t * MS, eyes)
    s.handle(frame(GazeState((1.5, 1.0, -0.35), 1, 1, 1, TrackingState.SACCADE, "", 0), seq=1), 400 * MS)
    s.step(400 * MS, eyes)
    s.handle(frame(HeadPose((0.0, 1.2, 0.35), (1.0, 0.0, 0.0, 0.0))), 410 * MS)
    for t in range(410, 900, 33):
        s.step(t * MS, eyes)
        assert np.all(np.isfinite(s.avatars["b"].fixation)), t


def test_the_blink_queue_stays_bounded_when_idle_blinks_join_received_ones():
    s = Session(LAYOUT, "a", MODEL)
    for k in range(20):  # long blinks, no gaze: the avatar is idle and blinks on its own too
        s.handle(frame(BlinkEvent(0, 5 * S, Eyes.BOTH, 100 + k), seq=100 + k), 0)
    for t in range(0, 4 * S, 100 * MS):
        s.step(t, np.asarray(LAYOUT.site("a").seat.eyes))
        assert len(s.avatars["b"].blinks) <= 8


def test_a_site_heard_again_after_a_silence_is_a_resumption_with_its_blinks_so_far():
    """Blinks are counted per site; a silence longer than RESUME_GAP_NS, then a frame, is one
    resumption (when it went quiet, when it was back, its blinks before), and steady frames
    (or a shorter gap) are none."""
    from gazelink.receiver.session import RESUME_GAP_NS

    s = Session(LAYOUT, "a", MODEL)
    ms = 1_000_000
    s.handle(frame(Hello("b", "B", 1, "north"), seq=0), 0)
    s.handle(frame(BlinkEvent(0, 150 * ms, Eyes.BOTH, 1), seq=0), 10 * ms)
    s.handle(frame(Hello("b", "B", 1, "north"), seq=1), 10 * ms + RESUME_GAP_NS)  # just not a silence
    quiet = 10 * ms + RESUME_GAP_NS
    s.handle(frame(Hello("b", "B", 1, "north"), seq=0), quiet + RESUME_GAP_NS + 1)  # b is back
    s.handle(frame(BlinkEvent(0, 150 * ms, Eyes.BOTH, 1), seq=0), quiet + RESUME_GAP_NS + 2)
    summary = s.summary()
    assert summary["blink_events_by_site"] == {"b": 2}
    assert summary["resumed"] == [{"site": "b", "silent_since_ns": quiet, "back_ns": quiet + RESUME_GAP_NS + 1,
                                   "blink_events_before": 1}]
