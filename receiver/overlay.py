"""The status overlay: a small translucent panel in the frame's top-left corner.

Pure (no GL): `overlay_lines` words a SiteStatus, `rasterise` draws the lines with OpenCV into
a straight-alpha RGBA image, and `Overlay` keeps the current image and whether it is shown; its
`version` changes only when the text does, so the render layer uploads the texture only then."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from gazelink.receiver import keys
from gazelink.receiver.status import PeerStatus, SiteStatus, seconds

#: The panel's distance from the frame's top-left corner, and its padding, in pixels at 360 rows.
MARGIN = 8
PADDING = 6
#: The panel behind the text: dark, translucent (the scene shows through).
PANEL_RGBA = (16, 18, 22, 150)
#: Text colour per peer state: green when frames arrive, amber while it is not there, red refused.
STATE_RGB = {"connected": (120, 230, 120), "waiting": (235, 200, 90), "reconnecting": (235, 170, 70),
             "quiet": (190, 190, 190), "untrusted": (240, 90, 80)}
TEXT_RGB = (235, 235, 235)
HINT_RGB = (170, 175, 185)
NOTE_RGB = (250, 220, 120)
FONT = cv2.FONT_HERSHEY_SIMPLEX


def peer_line(p: PeerStatus) -> str:
    parts = [f"{p.site} {p.name}: {p.state}"]
    if p.state == "reconnecting" and p.retry_in_s is not None:
        parts[0] += f", retrying in {seconds(p.retry_in_s)}"
    if p.state == "connected":
        # a one-way latency below 0 is the clock-offset estimate's error (a millisecond or two
        # on a loaded machine), not time running backwards: shown as 0
        parts.append("-" if p.latency_ms is None else f"{max(0.0, p.latency_ms):.0f} ms")
        parts.append(p.tracking or "no gaze yet")
    return " | ".join(parts)


def overlay_lines(status: SiteStatus, hint: str | None = None) -> list[tuple[str, tuple[int, int, int]]]:
    """The panel's lines, top down, each with its colour: this site, each peer, our own tracking,
    the session's note if any, then the keys (`hint`; default: all of receiver.keys)."""
    lines = [(f"gazelink {status.site} {status.name} | {status.stereo}", TEXT_RGB)]
    lines += [(peer_line(p), STATE_RGB.get(p.state, TEXT_RGB)) for p in status.peers]
    lines.append((f"you: {status.own_tracking or 'no estimate yet'}", TEXT_RGB))
    if status.note:
        lines.append((status.note, NOTE_RGB))
    lines.append((keys.hint() if hint is None else hint, HINT_RGB))
    return lines


@dataclass(frozen=True)
class Panel:
    """A rasterised overlay: `rgba` (H, W, 4) uint8, top row first, straight alpha; where its
    top-left corner goes in the frame (pixels from the frame's top-left)."""

    rgba: np.ndarray
    x: int
    y: int


def text_scale(frame_height: int) -> float:
    """Text about 2.5 % of the frame's height: readable at 360 rows, not huge at 1080."""
    return max(0.35, round(frame_height / 900, 2))


def rasterise(lines: list[tuple[str, tuple[int, int, int]]], frame_width: int, frame_height: int) -> Panel:
    """The lines on the translucent panel, sized to the text (cut at the frame's edges)."""
    scale = text_scale(frame_height)
    k = frame_height / 360
    margin, pad = max(2, round(MARGIN * k)), max(2, round(PADDING * k))
    thickness = 1 if scale < 0.8 else 2
    sizes = [cv2.getTextSize(text, FONT, scale, thickness) for text, _ in lines]
    line_h = max(h + base for (_, h), base in sizes) + max(2, round(3 * k))
    width = min(max(w for (w, _), _ in sizes) + 2 * pad, frame_width - margin)
    height = min(line_h * len(lines) + 2 * pad, frame_height - margin)
    shape = (max(1, height), max(1, width))
    # all lines' anti-aliased coverage in one image, and each line's colour across its band of
    # rows; then one pass lays the text over the panel (text over panel: alpha only rises)
    coverage = np.zeros(shape, np.uint8)
    colour = np.empty((*shape, 3), np.uint16)
    colour[:] = TEXT_RGB
    for i, (text, rgb) in enumerate(lines):
        baseline = pad + (i + 1) * line_h - sizes[i][1] - max(1, round(1.5 * k))
        cv2.putText(coverage, text, (pad, baseline), FONT, scale, 255, thickness, cv2.LINE_AA)
        colour[pad + i * line_h:pad + (i + 1) * line_h] = rgb
    c = coverage.astype(np.uint16)[..., None]  # integer blending: the panel is re-made twice a second
    base = np.asarray(PANEL_RGBA, np.uint16)
    rgba = np.empty((*shape, 4), np.uint8)
    rgba[..., :3] = (base[:3] * (255 - c) + colour * c + 127) // 255
    rgba[..., 3] = (base[3] * (255 - c[..., 0]) + 255 * c[..., 0] + 127) // 255
    return Panel(rgba, margin, margin)


class Overlay:
    """The overlay's state in a loop: shown or not, and the panel for the newest text. `version`
    counts the panels made: the same text makes no new panel (and no new texture upload)."""

    def __init__(self, visible: bool = False, hint: str | None = None) -> None:
        self.visible = visible
        #: the keys line (None: every key of receiver.keys)
        self.hint = hint
        self.panel: Panel | None = None
        self.version = 0
        #: the lines the panel shows
        self.lines: list[tuple[str, tuple[int, int, int]]] | None = None

    def toggle(self) -> bool:
        self.visible = not self.visible
        return self.visible

    def update(self, status: SiteStatus, frame_width: int, frame_height: int) -> Panel:
        lines = overlay_lines(status, self.hint)
        if lines != self.lines or self.panel is None:
            self.panel = rasterise(lines, frame_width, frame_height)
            self.lines = lines
            self.version += 1
        return self.panel
