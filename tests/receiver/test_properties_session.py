"""Property tests of the receiver's session: any sequence of frames — valid ones with extreme
values, reordered, repeated, or mutated bytes — is applied or dropped and counted, never raises,
and never puts a non-finite number into what is drawn."""

from __future__ import annotations

import json
import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from gazelink.models.avatar import build_default_avatar
from gazelink.protocol import codec
from gazelink.protocol.layout import load_layout
from gazelink.protocol.messages import BlinkEvent, Eyes, GazeState, HeadPose, Hello, TrackingState
from gazelink.receiver import animation
from gazelink.receiver.session import Session
from tests.support.fuzz import PROPERTY_SETTINGS, all_finite, mutations

LAYOUT = load_layout()
MODEL = build_default_avatar()
MS = 1_000_000
VIEWER = np.asarray(LAYOUT.site("a").seat.eyes)

metres = st.floats(-100.0, 100.0)
unit = st.floats(0.0, 1.0)
u32 = st.integers(0, 2**32 - 1)
time_ns = st.integers(0, 2**63 - 1)
point = st.tuples(metres, metres, metres) | st.sampled_from([(0.0, 1.2, 0.35), (0.0, 1.2, -0.35), (0.0, 0.0, 0.0)])


@st.composite
def unit_quaternions(draw: st.DrawFn) -> tuple[float, float, float, float]:
    q = np.array(draw(st.tuples(*[st.floats(-1.0, 1.0)] * 4)))
    n = float(np.linalg.norm(q))
    if n < 1e-3:
        return (1.0, 0.0, 0.0, 0.0)
    return tuple(float(v) for v in q / n)  # type: ignore[return-value]


gaze = st.builds(GazeState, point, unit, unit, unit, st.sampled_from(TrackingState),
                 st.sampled_from(["", "a", "b", "zz"]), u32)
head = st.builds(HeadPose, point, unit_quaternions())
blink = st.builds(BlinkEvent, time_ns | st.integers(0, 10**10), st.integers(0, 5 * 10**9), st.sampled_from(Eyes), u32)
hello = st.builds(Hello, st.sampled_from(["a", "b"]), st.text(max_size=10), st.integers(1, 255),
                  st.sampled_from(["north", "south"]))


@st.composite
def frames(draw: st.DrawFn) -> bytes:
    body = draw(gaze | head | blink | hello)
    site = body.site_id if isinstance(body, Hello) else draw(st.sampled_from(["a", "b", "zz"]))
    data = codec.encode_frame(site, body, draw(u32), draw(time_ns))
    return draw(mutations(data)) if draw(st.booleans()) and draw(st.booleans()) else data


@PROPERTY_SETTINGS
@given(st.lists(st.tuples(frames(), st.integers(0, 200)), max_size=40), st.integers(0, 2**40))
def test_any_frames_leave_the_session_drawable_and_finite(events, t0):
    s = Session(LAYOUT, "a", MODEL)
    now = t0
    for data, dt_ms in events:
        now += dt_ms * MS
        s.handle(data, now)
        items = s.step(now, VIEWER)
        for item in items:
            assert np.all(np.isfinite(item.model)) and all(math.isfinite(w) for w in item.morph)
    for state in s.avatars.values():
        assert all_finite((state.fixation, state.head_position, state.head_rotation, state.openness))
        assert np.all(np.isfinite(animation.eye_directions(state, MODEL.eye_centres)))
        assert len(state.blinks) <= animation.MAX_QUEUED_BLINKS
    json.dumps(s.summary())  # the stats a command writes stay plain JSON
