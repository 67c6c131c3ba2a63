"""The overlay's words and layout (receiver.overlay), pure: no GL."""

import numpy as np

from gazelink.receiver.overlay import PANEL_RGBA, STATE_RGB, Overlay, overlay_lines, peer_line, rasterise
from gazelink.receiver.status import PeerStatus, SiteStatus

BOB = PeerStatus("b", "Bob", "connected", "tcp://10.0.0.2:5551", "fixation", 12.4)
CAROL = PeerStatus("c", "Carol", "reconnecting", "tcp://10.0.0.3:5551", retry_in_s=1.6)
STATUS = SiteStatus("a", "Alice", (BOB, CAROL), "tracking", "anaglyph")


def test_each_peer_says_its_state_latency_tracking_and_backoff():
    assert peer_line(BOB) == "b Bob: connected | 12 ms | fixation"
    assert peer_line(CAROL) == "c Carol: reconnecting, retrying in 2 s"
    soon = PeerStatus("c", "Carol", "reconnecting", retry_in_s=0.43)
    assert peer_line(soon) == "c Carol: reconnecting, retrying in 0.4 s"
    assert peer_line(PeerStatus("b", "Bob", "connected")) == "b Bob: connected | - | no gaze yet"
    assert peer_line(PeerStatus("b", "Bob", "untrusted")) == "b Bob: untrusted"
    assert peer_line(PeerStatus("b", "Bob", "quiet", latency_ms=9.0)) == "b Bob: quiet"
    # the clock-offset estimate's error can put a sample's one-way latency just below zero
    assert peer_line(PeerStatus("b", "Bob", "connected", latency_ms=-1.2)) == "b Bob: connected | 0 ms | no gaze yet"


def test_the_lines_name_this_site_each_peer_our_tracking_and_the_keys_in_order():
    lines = overlay_lines(STATUS)
    assert [t for t, _ in lines] == ["gazelink a Alice | anaglyph", peer_line(BOB), peer_line(CAROL), "you: tracking",
                                     "q quit, f full screen, c calibrate, s stereo mode, o status overlay"]
    assert lines[1][1] == STATE_RGB["connected"] and lines[2][1] == STATE_RGB["reconnecting"]
    none_yet = SiteStatus("a", "Alice", (), None)
    assert overlay_lines(none_yet)[1][0] == "you: no estimate yet"


def test_the_panel_fits_its_text_in_the_corner_translucent_with_opaque_text():
    small, large = rasterise(overlay_lines(STATUS), 640, 360), rasterise(overlay_lines(STATUS), 1920, 1080)
    for panel, (w, h) in ((small, (640, 360)), (large, (1920, 1080))):
        ph, pw = panel.rgba.shape[:2]
        assert panel.rgba.dtype == np.uint8 and panel.rgba.shape[2] == 4
        assert 0 < panel.x < 20 * h / 360 and panel.x == panel.y
        assert panel.x + pw <= w and panel.y + ph <= h
        assert pw < w * 0.75 and ph < h * 0.4  # a corner, not the frame
        # the panel's own colour is most of it; text pixels are more opaque and bright
        assert (panel.rgba == PANEL_RGBA).all(axis=2).mean() > 0.6
        text = panel.rgba[..., :3].max(axis=2) > 150
        assert text.mean() > 0.02 and (panel.rgba[..., 3][text] > PANEL_RGBA[3]).all()
    assert large.rgba.shape[0] > 2.5 * small.rgba.shape[0]  # text grows with the frame
    # a longer name makes a wider panel, cut at the frame's edge
    wide = rasterise([("x" * 300, (255, 255, 255))], 640, 360)
    assert wide.x + wide.rgba.shape[1] <= 640


def test_the_same_text_makes_no_new_panel_a_change_does():
    overlay = Overlay()
    assert not overlay.visible and overlay.toggle() and overlay.visible
    first = overlay.update(STATUS, 640, 360)
    assert overlay.update(SiteStatus("a", "Alice", (BOB, CAROL), "tracking", "anaglyph"), 640, 360) is first
    assert overlay.version == 1
    overlay.update(SiteStatus("a", "Alice", (BOB, PeerStatus("c", "Carol", "connected")), "tracking"), 640, 360)
    assert overlay.version == 2
