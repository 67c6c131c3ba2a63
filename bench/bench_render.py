"""Render speed: 1280×720, four avatars in the room, headless EGL (llvmpipe here), with read-back.

    .venv/bin/python bench/bench_render.py [--frames N] [--size 1280x720] [--out bench/results/render.json]

Prints frame time p50/p99 and fps for mono and each stereo mode, and writes JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import time
from pathlib import Path

import numpy as np

from gazelink.models.gltf import load_default_avatar
from gazelink.protocol.layout import load_layout
from gazelink.protocol.messages import GazeState, TrackingState
from gazelink.receiver import animation, scene
from gazelink.receiver.render import Renderer
from gazelink.receiver.stereo import views_for
from gazelink.receiver.viewpoint import Screen


def four_avatars(layout, model, viewer_room):
    """Four remote participants side by side across the table, all in view, each looking at the
    viewer."""
    states = []
    for i, x in enumerate((-0.36, -0.12, 0.12, 0.36)):
        pos = np.array([x, 1.2, -0.65 - 0.1 * abs(x)])
        to_viewer = viewer_room - pos
        yaw = math.atan2(to_viewer[0], to_viewer[2])
        rot = np.array([[math.cos(yaw), 0, math.sin(yaw)], [0, 1, 0], [-math.sin(yaw), 0, math.cos(yaw)]])
        st = animation.initial_state(pos, rot, seed=i)
        st = animation.on_gaze(st, GazeState(tuple(viewer_room), 1.0, 1.0, 1.0, TrackingState.FIXATION, "", 0), 0)
        states.append(st)
    return states


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--size", default="1280x720")
    ap.add_argument("--out", default="bench/results/render.json")
    args = ap.parse_args()
    width, height = map(int, args.size.split("x"))
    layout = load_layout()
    site = layout.site("a")
    model = load_default_avatar()
    centre, rot = site.display_pose()
    screen = Screen(site.display.width, site.display.height, centre, rot)
    eye = site.default_viewer_eye()
    viewer_room = centre + rot @ eye
    renderer = Renderer(width, height, scene.scene_meshes(layout, model), samples=0, eye=model.eye)
    results = {"renderer": renderer.ctx.info["GL_RENDERER"], "size": args.size, "avatars": 4,
               "machine": f"{platform.machine()} {platform.processor() or ''}".strip(), "modes": {}}
    gaze = GazeState(tuple(float(v) for v in viewer_room), 1.0, 1.0, 1.0, TrackingState.FIXATION, "", 0)
    for mode in ("mono", "sbs", "anaglyph", "frame-sequential"):
        states = four_avatars(layout, model, viewer_room)
        times = []
        for f in range(args.frames + 10):
            now = f * 16_666_667
            t0 = time.perf_counter()
            items = scene.room_items()
            # a live session: every avatar's stream delivers a gaze sample each frame
            states = [animation.advance(animation.on_gaze(s, gaze, now), now, viewer_room) for s in states]
            for s in states:
                items += scene.avatar_items(s, model, now)
            renderer.render_views(items, views_for(mode, screen, eye, width, height, f))
            renderer.read()
            if f >= 10:
                times.append((time.perf_counter() - t0) * 1000)
        a = np.asarray(times)
        results["modes"][mode] = {"p50_ms": round(float(np.percentile(a, 50)), 2),
                                  "p99_ms": round(float(np.percentile(a, 99)), 2),
                                  "fps_p50": round(1000 / float(np.percentile(a, 50)), 1)}
        print(f"{mode:17s} p50 {results['modes'][mode]['p50_ms']:6.2f} ms  p99 {results['modes'][mode]['p99_ms']:6.2f} ms"
              f"  ({results['modes'][mode]['fps_p50']:.0f} fps)  [{results['renderer']}, {args.size}, 4 avatars]")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
