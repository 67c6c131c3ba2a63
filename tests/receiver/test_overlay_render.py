"""The status overlay's pass, on real headless GL (EGL, llvmpipe): the panel's texture lands in
the framebuffer where it is placed, blended by its alpha, and nowhere else."""

import numpy as np
import pytest

from gazelink.protocol.layout import load_layout
from gazelink.receiver import scene
from gazelink.receiver.overlay import Overlay, rasterise, overlay_lines
from gazelink.receiver.status import PeerStatus, SiteStatus
from gazelink.receiver.stereo import views_for
from gazelink.receiver.viewpoint import Screen

LAYOUT = load_layout()
W, H = 320, 180
STATUS = SiteStatus("a", "Alice", (PeerStatus("b", "Bob", "connected", "tcp://127.0.0.1:1", "fixation", 12.0),
                                   PeerStatus("c", "Carol", "reconnecting", retry_in_s=0.4)), "tracking")


def frame(renderer, panel=None, version=1):
    site = LAYOUT.site("a")
    centre, rot = site.display_pose()
    screen = Screen(site.display.width, site.display.height, centre, rot)
    views = views_for("mono", screen, site.default_viewer_eye(), W, H, 0, 0.063)
    renderer.render_views(scene.room_items(), views)
    if panel is not None:
        renderer.draw_overlay(panel.rgba, panel.x, panel.y, version)
    image = renderer.read()
    renderer.prepare()
    return image.astype(int)


@pytest.mark.parametrize("samples", [0, 4])
def test_the_panel_is_blended_where_it_is_placed_and_nowhere_else(make_renderer, samples):
    renderer = make_renderer(W, H, samples)
    panel = rasterise(overlay_lines(STATUS), W, H)
    h, w = panel.rgba.shape[:2]
    base = frame(renderer)
    shown = frame(renderer, panel)
    inside = np.zeros((H, W), bool)
    inside[panel.y:panel.y + h, panel.x:panel.x + w] = True
    assert np.array_equal(shown[~inside], base[~inside])  # not a pixel elsewhere
    rgb, alpha = panel.rgba[..., :3].astype(float), panel.rgba[..., 3:].astype(float) / 255
    expected = rgb * alpha + base[inside].reshape(h, w, 3) * (1 - alpha)
    assert np.abs(shown[inside].reshape(h, w, 3) - expected).max() <= 2  # GL's 8-bit blend rounding
    # the text reads: its pixels bright over a panel that darkens what it covers
    text = panel.rgba[..., :3].max(axis=2) > 150
    drawn = shown[inside].reshape(h, w, 3)
    assert text.sum() > 300
    assert drawn[text].mean() > 130 > drawn[~text].mean() + 40
    assert drawn[~text].mean() < base[inside].mean() - 20


def test_the_texture_is_uploaded_only_when_the_text_changes(make_renderer):
    renderer = make_renderer(W, H)
    overlay = Overlay(visible=True)
    for _ in range(3):
        panel = overlay.update(STATUS, W, H)
        frame(renderer, panel, overlay.version)
    assert renderer.overlay_uploads() == 1
    moved_on = SiteStatus("a", "Alice", (PeerStatus("b", "Bob", "quiet"), STATUS.peers[1]), "tracking")
    first = frame(renderer, overlay.update(STATUS, W, H), overlay.version)
    second = frame(renderer, overlay.update(moved_on, W, H), overlay.version)
    assert renderer.overlay_uploads() == 2 and not np.array_equal(first, second)
