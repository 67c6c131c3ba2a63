"""The receive loop's status overlay, with real parts: the product's send loop publishing site b
on loopback, a real subscriber, headless GL. The overlay follows b from connected (latency,
tracking) to reconnecting with its backoff once b's sender is gone, and lands in what the sinks
get; the o key shows and hides it."""

from __future__ import annotations

import re

import numpy as np

from gazelink.models.gltf import load_default_avatar
from gazelink.protocol.layout import load_layout
from gazelink.receiver.loop import ReceiverLoop, ReceiverLoopConfig
from tests.receiver.test_loop import sending

W, H = 320, 180


class LastFrame:
    def __init__(self) -> None:
        self.image: np.ndarray | None = None
        self.written = 0

    def write(self, rgb: np.ndarray) -> None:
        self.image = rgb.copy()
        self.written += 1

    def close(self) -> None:
        pass


def shown(loop: ReceiverLoop, words: str) -> bool:
    return loop.overlay.lines is not None and any(words in text for text, _ in loop.overlay.lines)


def test_the_overlay_follows_a_peer_from_connected_to_reconnecting_and_is_drawn_into_the_frames():
    layout, sink = load_layout(None), LastFrame()
    assert not ReceiverLoopConfig("a", peers=(("b", "tcp://127.0.0.1:9"),)).overlay  # off unless asked
    with sending(layout, "b") as sender:
        config = ReceiverLoopConfig("a", clocks=(("b", sender.server.endpoint),),
                                    peers=(("b", sender.publisher.endpoint),), width=W, height=H, samples=0,
                                    overlay=True)
        loop = ReceiverLoop.open(config, layout, load_default_avatar(), sinks=[sink])
        loop.run(stop=lambda: shown(loop, "b Site B: connected | ") and not shown(loop, "no gaze yet"))
    try:
        connected = next(t for t, _ in loop.overlay.lines if t.startswith("b "))
        assert re.fullmatch(r"b Site B: connected \| \d+ ms \| (lost|tracking|fixation|saccade)", connected), connected
        assert [t for t, _ in loop.overlay.lines][0] == "gazelink a Site A | mono"
        # the keys this loop acts on; calibrating is a site's with an estimator (join)
        assert loop.overlay.lines[-1][0] == "q quit, f full screen, s stereo mode, o status overlay"
        # b's sender is gone: its link retries, and the overlay says when
        loop.run(stop=lambda: shown(loop, "b Site B: reconnecting, retrying in "))
        status = loop.status()
        assert status.peers[0].state == "reconnecting" and status.peers[0].retry_in_s is not None
        panel = loop.overlay.panel
        assert panel is not None and sink.image is not None
        h, w = panel.rgba.shape[:2]
        with_overlay = sink.image[panel.y:panel.y + h, panel.x:panel.x + w].astype(int)
        text = panel.rgba[..., :3].max(axis=2) > 150
        assert with_overlay[text].mean() > 130 > with_overlay[~text].mean() + 40
        assert loop.on_key("o") is not None and not loop.overlay.visible
        written = sink.written
        loop.run(stop=lambda: sink.written > written)
        without = sink.image[panel.y:panel.y + h, panel.x:panel.x + w].astype(int)
        assert without[~text].mean() > with_overlay[~text].mean() + 20  # the panel's shade is gone
        assert abs(without[text].mean() - without[~text].mean()) < 30  # and so is its text
    finally:
        loop.close()
