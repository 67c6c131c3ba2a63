"""gazelink's LSL outlet, read by a real pylsl inlet (liblsl) that resolves it by name."""

from __future__ import annotations

import msgspec
import pylsl
import pytest
from gazelink.protocol.messages import BlinkEvent, Eyes, TrackingState

from gazelink.interop.lsl import CHANNELS, LslOutput, lsl_minus_monotonic_s
from tests.interop.helpers import HEAD, SENDER_AHEAD_NS, gaze_at, make_bridge, offset_error_bound_s, pump, synced


def _inlet(name: str) -> pylsl.StreamInlet:
    found = pylsl.resolve_byprop("name", name, 1, 30.0)  # returns as soon as it is found
    assert found, f"no LSL stream {name!r} resolved"
    inlet = pylsl.StreamInlet(found[0], max_buflen=10, recover=False)
    inlet.open_stream(30.0)
    return inlet


def test_a_pylsl_inlet_reads_gaze_values_and_capture_timestamps(sender, unique_name):
    out = LslOutput(unique_name, "a", ["b", "c"])
    bridge = make_bridge(sender, [out])
    inlet = _inlet(unique_name)
    info = inlet.info(30.0)
    assert info.type() == "Gaze" and info.channel_count() == len(CHANNELS)
    ch = info.desc().child("channels").child("channel")
    labels = []
    while not ch.empty():
        labels.append((ch.child_value("label"), ch.child_value("type"), ch.child_value("unit")))
        ch = ch.next_sibling()
    assert labels[:3] == [("FixationX", "IntersectionX", "m"), ("FixationY", "IntersectionY", "m"),
                          ("FixationZ", "IntersectionZ", "m")]
    assert ("Confidence", "Confidence", "normalized") in labels
    assert info.desc().child("acquisition").child_value("manufacturer") == "gazelink"
    synced(sender, bridge)

    gaze = msgspec.structs.replace(gaze_at(10, -5, 1.5), tracking=TrackingState.SACCADE, target="c")
    got: list = []
    captures: list[int] = []

    def send() -> None:
        captures.append(sender.send(gaze))

    def arrived() -> bool:
        sample, ts = inlet.pull_sample(timeout=0.0)
        if sample is not None:
            got.append((sample, ts))
        return bool(got)

    pump(sender, bridge, arrived, send=send)
    sample, ts = got[0]
    assert sample[:3] == pytest.approx(gaze.fixation, abs=1e-6)
    assert sample[3:6] == pytest.approx([0.8, 0.7, 0.9], abs=1e-6)
    assert sample[6] == int(TrackingState.SACCADE) and sample[7] == 1.0  # "c" is target index 1
    assert sample[8:11] == pytest.approx(HEAD.position, abs=1e-6)  # no HeadPose sent: the seat's
    # The first sample out is the first one sent after the inlet connected; which one that is,
    # the timestamp itself says: it must be one capture time, mapped off the sender's clock.
    offset_s = lsl_minus_monotonic_s()
    mapped = [(c - SENDER_AHEAD_NS) / 1e9 + offset_s for c in captures]
    # off by at most the bridge's clock estimate's bound, and by LSL's own correction, whose
    # true value on one host (one clock) is 0
    correction = inlet.time_correction()
    err_s = min(abs(ts + correction - m) for m in mapped)
    assert err_s <= offset_error_bound_s(bridge.offset) + abs(correction), \
        f"timestamp {err_s * 1e3:.3f} ms off every capture time"
    inlet.close_stream()
    bridge.close()


def test_blinks_arrive_as_markers_at_their_onset(sender, unique_name):
    out = LslOutput(unique_name, "a", [])
    bridge = make_bridge(sender, [out])
    inlet = _inlet(f"{unique_name}-blinks")
    assert inlet.info(30.0).type() == "Markers"
    synced(sender, bridge)
    start = sender.now() - 200_000_000
    got: list = []

    def arrived() -> bool:
        sample, ts = inlet.pull_sample(timeout=0.0)
        if sample is not None:
            got.append((sample, ts))
        return bool(got)

    pump(sender, bridge, arrived, send=lambda: sender.send(BlinkEvent(start, 150_000_000, Eyes.BOTH, 9)))
    (text,), ts = got[0]
    assert text == "blink eyes=both duration_ms=150.0 count=9"
    expected = (start - SENDER_AHEAD_NS) / 1e9 + lsl_minus_monotonic_s()
    assert abs(ts - expected) <= offset_error_bound_s(bridge.offset)
    bridge.close()
