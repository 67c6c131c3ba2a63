"""gazelink's VMC and VRChat OSC messages, parsed by python-osc UDP servers on loopback."""

from __future__ import annotations

import math

import numpy as np
import pytest
from gazelink.protocol.messages import BlinkEvent, Eyes, TrackingState

from gazelink.interop.mapping import quat_to_matrix
from gazelink.interop.vmc import VmcOutput
from gazelink.interop.vrchat import VrchatOutput
from tests.interop.helpers import HEAD, OscPeer, gaze_at, make_bridge, pump, synced


@pytest.fixture
def peer():
    p = OscPeer()
    yield p
    p.close()


def _run(sender, bridge, peer, until, send):
    def done() -> bool:
        peer.drain()
        return until()

    pump(sender, bridge, done, send=send)


def test_vrchat_gets_pitch_yaw_in_degrees_and_eyes_closed(sender, peer):
    out = VrchatOutput("127.0.0.1", peer.port, rate_hz=100)
    bridge = make_bridge(sender, [out])
    synced(sender, bridge)
    # VRChat's own example: a target 15° up, 20° to the right, 50 cm from the eye root
    gaze = gaze_at(20, 15, 0.5)
    _run(sender, bridge, peer, lambda: len(peer.of("/tracking/eye/LeftRightPitchYaw")) >= 3,
         lambda: sender.send(gaze))
    lp, ly, rp, ry = peer.of("/tracking/eye/LeftRightPitchYaw")[-1]
    assert all(isinstance(v, float) for v in (lp, ly, rp, ry))
    # up is negative pitch, right positive yaw; the left eye, further from a target on the
    # right, turns further right than the right eye (vergence at 50 cm)
    assert -17 < lp < -13 and -17 < rp < -13
    assert 20 < ly < 26 and 14 < ry < 20 and ly - ry > 3
    (closed,) = peer.of("/tracking/eye/EyesClosedAmount")[-1]
    assert closed == pytest.approx(1 - 0.7, abs=1e-6)  # the more closed eye (right, openness 0.7)
    bridge.close()


def test_vrchat_shuts_the_lids_for_a_blink_and_goes_quiet_when_the_sender_vanishes(sender, peer):
    out = VrchatOutput("127.0.0.1", peer.port, rate_hz=200)
    bridge = make_bridge(sender, [out], stale_after_ns=300_000_000)
    synced(sender, bridge)
    _run(sender, bridge, peer, lambda: bool(peer.of("/tracking/eye/EyesClosedAmount")),
         lambda: sender.send(gaze_at(0, 0, 1.0)))
    start = sender.now()
    sender.send(BlinkEvent(start, 400_000_000, Eyes.BOTH, 4))
    _run(sender, bridge, peer, lambda: (1.0,) in peer.of("/tracking/eye/EyesClosedAmount"),
         lambda: sender.send(gaze_at(0, 0, 1.0)))
    # the sender stops: once stale, nothing more goes to VRChat (it falls back to auto look)
    pump(sender, bridge, lambda: not bridge.live(bridge._clock()))
    sent = out.sent
    for _ in range(50):
        bridge.step(timeout_ms=2)
    assert out.sent == sent
    bridge.close()


def test_vmc_bundle_has_blendshapes_apply_eye_bones_status_and_time(sender, peer):
    out = VmcOutput("127.0.0.1", peer.port, rate_hz=100)
    bridge = make_bridge(sender, [out])
    synced(sender, bridge)
    gaze = gaze_at(-15, -10, 1.0)  # 15° to the left, 10° down
    _run(sender, bridge, peer, lambda: len(peer.of("/VMC/Ext/Bone/Pos")) >= 2 and len(peer.of("/VMC/Ext/T")) >= 2,
         lambda: sender.send(gaze))
    shapes = {name: v for name, v in peer.of("/VMC/Ext/Blend/Val")}
    assert set(shapes) == {"Blink_L", "Blink_R", "LookUp", "LookDown", "LookLeft", "LookRight"}
    assert all(0.0 <= v <= 1.0 for v in shapes.values())
    assert shapes["Blink_L"] == pytest.approx(0.2, abs=1e-6) and shapes["Blink_R"] == pytest.approx(0.3, abs=1e-6)
    assert shapes["LookLeft"] == pytest.approx(15 / 45, abs=0.02) and shapes["LookRight"] == 0.0
    assert shapes["LookDown"] == pytest.approx(10 / 45, abs=0.02) and shapes["LookUp"] == 0.0
    assert peer.of("/VMC/Ext/Blend/Apply")
    bones = {args[0]: args[1:] for args in peer.of("/VMC/Ext/Bone/Pos")}
    assert set(bones) == {"LeftEye", "RightEye"}
    for name, (px, _, _, qx, qy, qz, qw) in bones.items():
        assert (px < 0) == (name == "LeftEye")  # Unity: +x is right
        assert math.hypot(qx, qy, qz, qw) == pytest.approx(1.0, abs=1e-5)
        forward = quat_to_matrix((qw, qx, qy, qz)) @ np.array([0.0, 0.0, 1.0])  # Unity +z forward
        yaw_right = math.degrees(math.atan2(forward[0], forward[2]))
        pitch_up = math.degrees(math.asin(forward[1]))
        assert -19 < yaw_right < -11 and -11 < pitch_up < -9
    loaded, calib_state, calib_mode, tracking = peer.of("/VMC/Ext/OK")[-1]
    assert (loaded, calib_state, calib_mode, tracking) == (1, 3, 0, 1)
    times = [t for (t,) in peer.of("/VMC/Ext/T")]
    assert times == sorted(times) and times[-1] > 0
    bridge.close()


def test_vmc_reports_tracking_lost(sender, peer):
    out = VmcOutput("127.0.0.1", peer.port, rate_hz=100)
    bridge = make_bridge(sender, [out])
    synced(sender, bridge)
    lost = gaze_at(0, 0, 1.0, confidence=0.0, tracking=TrackingState.LOST)
    _run(sender, bridge, peer, lambda: bridge.gaze_in > 0 and bool(peer.of("/VMC/Ext/OK")), lambda: sender.send(lost))
    _run(sender, bridge, peer, lambda: len(peer.of("/VMC/Ext/OK")) >= 3, lambda: None)
    assert peer.of("/VMC/Ext/OK")[-1][3] == 0
    bridge.close()


def test_a_send_error_is_counted_not_fatal():
    # port 0 cannot be sent to: sendto fails at once, on this machine (loopback only)
    out = VrchatOutput("127.0.0.1", 0)
    out.gaze(gaze_at(0, 0, 1.0), HEAD, 0)
    out.tick(10**9, True)
    assert out.errors == 1 and out.sent == 0
    out.close()
    vmc = VmcOutput("127.0.0.1", 0)
    vmc.tick(10**9, False)
    assert vmc.errors == 1
    vmc.close()
