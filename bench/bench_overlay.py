"""What the status overlay costs a frame: headless EGL (llvmpipe here), the default room with one
avatar, mono, MSAA 4, with read-back, at 640×360 and 1280×720.

    .venv/bin/python bench/bench_overlay.py [--frames N] [--rounds R] [--out bench/results/overlay.json]

Three ways, interleaved round by round so a loaded machine disturbs them alike: no overlay; the
overlay drawn with the same text (the texture stays: what a window does between status updates,
twice a second); the overlay worded anew every frame (rasterised with OpenCV and uploaded: the
worst case, never what the loop does). Each figure is the median over rounds of the per-round p50.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

from gazelink.machine import describe
from gazelink.models.gltf import load_default_avatar
from gazelink.protocol.layout import load_layout
from gazelink.receiver import scene
from gazelink.receiver.overlay import Overlay
from gazelink.receiver.render import Renderer
from gazelink.receiver.status import PeerStatus, SiteStatus
from gazelink.receiver.stereo import views_for
from gazelink.receiver.viewpoint import Screen

WAYS = ("none", "same text", "new text each frame")


def status(frame: int) -> SiteStatus:
    peers = (PeerStatus("b", "Site B", "connected", "tcp://192.0.2.20:5551", "fixation", 3.0 + frame % 7),
             PeerStatus("c", "Site C", "reconnecting", retry_in_s=0.8))
    return SiteStatus("a", "Site A", peers, "tracking")


def run(renderer: Renderer, items: list, views: list, way: str, frames: int) -> list[float]:
    overlay = Overlay(visible=True)
    times = []
    for f in range(frames + 5):
        t0 = time.perf_counter()
        renderer.render_views(items, views)
        if way != "none":
            panel = overlay.update(status(f if way == WAYS[2] else 0), renderer.width, renderer.height)
            renderer.draw_overlay(panel.rgba, panel.x, panel.y, overlay.version)
        renderer.finish()
        renderer.read()
        if f >= 5:  # the first frames build buffers and textures
            times.append((time.perf_counter() - t0) * 1e3)
        renderer.prepare()
    return times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    layout, model = load_layout(), load_default_avatar()
    site = layout.site("a")
    centre, rot = site.display_pose()
    screen = Screen(site.display.width, site.display.height, centre, rot)
    items = scene.room_items() + scene.avatar_items(scene.seat_state(layout, "b"), model, 0)
    sizes: dict[str, object] = {}
    out = {"machine": describe(), "frames": args.frames, "rounds": args.rounds, "sizes": sizes}
    for width, height in ((640, 360), (1280, 720)):
        renderer = Renderer(width, height, scene.scene_meshes(layout, model), samples=4, eye=model.eye)
        views = views_for("mono", screen, site.default_viewer_eye(), width, height, 0, 0.063)
        p50s: dict[str, list[float]] = {w: [] for w in WAYS}
        for _ in range(args.rounds):
            for way in WAYS:
                p50s[way].append(statistics.median(run(renderer, items, views, way, args.frames)))
        renderer.release()
        size = {w: {"p50_ms": round(statistics.median(v), 3), "rounds_ms": [round(x, 3) for x in v]}
                for w, v in p50s.items()}
        sizes[f"{width}x{height}"] = size
        print(f"{width}x{height}: " + "; ".join(f"{w} {s['p50_ms']:.2f} ms" for w, s in size.items()))
    if args.out:
        Path(args.out).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
