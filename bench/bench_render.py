"""Render speed: 1280×720, four avatars in the room, headless EGL (llvmpipe here), with read-back.

    .venv/bin/python bench/bench_render.py [--frames N] [--size 1280x720] [--rounds R]
        [--avatar default] [--avatar FILE.vrm ...] [--before REV] [--out bench/results/render.json]

Prints frame time p50/p99 and fps for mono and each stereo mode, per avatar, and writes JSON,
with the CPU per frame of the calling thread (llvmpipe runs the vertex stage and binning there)
and of llvmpipe's rasteriser threads.
With several avatars (default: the bundled one, and the skinned, textured VRM 0.x test avatar
tests/assets/avatars/derived/vrm0_materials_face.vrm), the runs interleave — round by round, mode
by mode, avatar by avatar — so a loaded machine disturbs them alike; each figure is the median
over rounds, with the rounds' spread.

`--before REV` also runs receiver/render.py as it was at git revision REV (loaded from git into
this process, beside today's; the rest of the code is today's), interleaved with today's run by
run, the order swapped each round, and checks that both draw the same pixels (where they do not,
as where a level of detail draws a coarser head, how much they differ: "pixel_difference"); the
JSON then holds both ("before", "after") and their ratio. `--room-before REV` makes the "before" run draw
the room of models/room.py at REV (with today's renderer unless --before names one too): the
cost of a change to the room; the pixels then differ, by design, and are not compared.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import threading
import time
import types
from pathlib import Path

import numpy as np

from gazelink import machine
from gazelink.models.gltf import load_avatar, load_default_avatar
from gazelink.models.room import build_room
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


BROUGHT = Path(__file__).resolve().parents[1] / "tests" / "assets" / "avatars" / "derived" / "vrm0_materials_face.vrm"
MODES = ("mono", "sbs", "anaglyph", "frame-sequential")


def module_at(rev: str, path: str) -> types.ModuleType:
    """The file `path` of the repository at git revision `rev`, loaded as its own module."""
    root = Path(__file__).resolve().parents[1]
    source = subprocess.run(["git", "show", f"{rev}:{path}"], cwd=root, check=True,
                            capture_output=True, text=True).stdout
    module = types.ModuleType(f"{Path(path).stem}_at_{rev}")
    sys.modules[module.__name__] = module  # dataclasses look their module up by name
    exec(compile(source, f"{rev}:{path}", "exec"), module.__dict__)
    return module


def renderer_at(rev: str):
    """The Renderer class of receiver/render.py at git revision `rev`, as its own module."""
    return module_at(rev, "receiver/render.py").Renderer


def thread_cpu_ns() -> dict[str, int]:
    """CPU time so far (ns) of this process's threads by role: "main" (the calling thread, which
    runs llvmpipe's vertex stage and binning), "rasteriser" (llvmpipe's threads), "other"; from
    /proc (Linux), empty elsewhere."""
    out = {"main": 0, "rasteriser": 0, "other": 0}
    me = str(threading.get_native_id())
    for task in Path("/proc/self/task").glob("*"):
        try:
            comm = (task / "comm").read_text().strip()
            ns = int((task / "schedstat").read_text().split()[0])
        except (OSError, ValueError, IndexError):
            continue  # a thread that ended meanwhile
        role = "main" if task.name == me else "rasteriser" if comm.startswith("llvmpipe") else "other"
        out[role] += ns
    return out if any(out.values()) else {}


def run(renderer, model, layout, screen, eye, viewer_room, mode, frames, width, height, last=None,
        cpu_ms=None, threads_ms=None) -> list[float]:
    """Frame times (ms) of one mode: a live session, every avatar's stream delivering a gaze
    sample each frame, with read-back. `last`, a list, gets the last frame read; `cpu_ms` the
    process's CPU time per frame (all threads, llvmpipe's rasterisers too: the work a frame takes,
    which a loaded machine inflates far less than its wall time); `threads_ms` a dict of lists,
    the CPU per frame of each thread role (thread_cpu_ns)."""
    gaze = GazeState(tuple(float(v) for v in viewer_room), 1.0, 1.0, 1.0, TrackingState.FIXATION, "", 0)
    states = four_avatars(layout, model, viewer_room)
    times = []
    cpu = 0.0
    start: dict[str, int] = {}
    for f in range(frames + 10):
        if f == 10:
            start = thread_cpu_ns()
        now = f * 16_666_667
        t0, c0 = time.perf_counter(), time.process_time()
        items = scene.room_items()
        states = [animation.advance(animation.on_gaze(s, gaze, now), now, viewer_room) for s in states]
        for s in states:
            items += scene.avatar_items(s, model, now)
        renderer.render_views(items, views_for(mode, screen, eye, width, height, f))
        image = renderer.read()
        if f >= 10:
            times.append((time.perf_counter() - t0) * 1000)
            cpu += time.process_time() - c0
    if last is not None:
        last.append(image)
    if cpu_ms is not None:
        cpu_ms.append(cpu * 1000 / frames)
    if threads_ms is not None:
        end = thread_cpu_ns()
        for role, ns in end.items():
            threads_ms.setdefault(role, []).append((ns - start.get(role, 0)) / 1e6 / frames)
    return times


def summary(p50s: list[float], p99s: list[float], cpu: list[float], threads: dict[str, list[float]]) -> dict:
    p50 = float(np.median(p50s))
    return {"cpu_ms_per_frame_by_thread": {role: round(float(np.median(v)), 2) for role, v in threads.items()},
            "p50_ms": round(p50, 2), "p99_ms": round(float(np.median(p99s)), 2), "fps_p50": round(1000 / p50, 1),
            "p50_ms_rounds": [round(v, 2) for v in p50s], "cpu_ms_per_frame": round(float(np.median(cpu)), 2),
            "cpu_ms_per_frame_rounds": [round(v, 2) for v in cpu]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--size", default="1280x720")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--avatar", action="append", help="'default' or an avatar file (repeatable)")
    ap.add_argument("--before", metavar="REV", help="also run receiver/render.py of this git revision, interleaved")
    ap.add_argument("--room-before", metavar="REV",
                    help="the before run draws the room of models/room.py at this git revision")
    ap.add_argument("--out", default="bench/results/render.json")
    args = ap.parse_args()
    width, height = map(int, args.size.split("x"))
    layout = load_layout()
    site = layout.site("a")
    centre, rot = site.display_pose()
    screen = Screen(site.display.width, site.display.height, centre, rot)
    eye = site.default_viewer_eye()
    viewer_room = centre + rot @ eye
    versions = {"after": Renderer}
    if args.before is not None or args.room_before is not None:
        versions = {"before": Renderer if args.before is None else renderer_at(args.before), "after": Renderer}
    r = layout.room
    room_before = None if args.room_before is None else \
        module_at(args.room_before, "models/room.py").build_room(r.width, r.depth, r.height, r.table_height)
    avatars = {}
    for name in args.avatar or ["default", str(BROUGHT)]:
        model = load_default_avatar() if name == "default" else load_avatar(name)
        label = "default" if name == "default" else Path(name).name
        meshes = scene.scene_meshes(layout, model)
        drawn = {v: meshes if v == "after" or room_before is None else meshes | {"room": room_before} for v in versions}
        renderers = {v: cls(width, height, drawn[v], samples=0, eye=model.eye) for v, cls in versions.items()}
        avatars[label] = (model, renderers)
    first = next(iter(avatars.values()))[1]["after"]
    results: dict = {"renderer": first.ctx.info["GL_RENDERER"], "size": args.size, "avatars": 4,
                     "machine": machine.describe(), "load_average": list(os.getloadavg()), "rounds": args.rounds,
                     "by_avatar": {}}
    if "default" in avatars:
        # the default heads' levels of detail: their triangles, and how tall this bench's four
        # heads appear in mono (the level drawn follows from it)
        model = avatars["default"][0]
        meshes = scene.scene_meshes_avatar(model)
        mono = views_for("mono", screen, eye, width, height)[0]
        results["head_triangles"] = {name: len(m.indices) for name, m in meshes.items() if name.startswith("head")}
        pixels = [scene.head_pixels(item.model, mono.proj, mono.view, height)
                  for s in four_avatars(layout, model, viewer_room) for item in scene.avatar_items(s, model, 0)
                  if item.mesh == "head"]
        results["head_pixels_mono"] = [round(p, 1) for p in pixels]
        results["head_levels_mono"] = [scene.head_level(p) for p in pixels]
    if args.before:
        results["before_rev"] = args.before
    if args.room_before:
        results["room_before_rev"] = args.room_before
        results["room_triangles"] = {"before": len(room_before.indices) if room_before is not None else 0,
                                     "after": len(build_room(r.width, r.depth, r.height, r.table_height).indices)}
    p50s: dict[tuple[str, str, str], list[float]] = {}
    p99s: dict[tuple[str, str, str], list[float]] = {}
    cpus: dict[tuple[str, str, str], list[float]] = {}
    threads: dict[tuple[str, str, str], dict[str, list[float]]] = {}
    same: dict[tuple[str, str], bool] = {}
    differ: dict[tuple[str, str], dict[str, float]] = {}
    for r in range(args.rounds):
        for mode in MODES:
            for label, (model, renderers) in avatars.items():
                order = list(renderers) if r % 2 == 0 else list(renderers)[::-1]
                last: dict[str, list] = {}
                for version in order:
                    last[version] = []
                    a = np.asarray(run(renderers[version], model, layout, screen, eye, viewer_room, mode, args.frames,
                                       width, height, last[version], cpus.setdefault((version, label, mode), []),
                                       threads.setdefault((version, label, mode), {})))
                    p50s.setdefault((version, label, mode), []).append(float(np.percentile(a, 50)))
                    p99s.setdefault((version, label, mode), []).append(float(np.percentile(a, 99)))
                if "before" in last and room_before is None:
                    ok = bool(np.array_equal(last["before"][0], last["after"][0]))
                    same[(label, mode)] = same.get((label, mode), True) and ok
                    d = np.abs(last["before"][0].astype(np.int16) - last["after"][0].astype(np.int16)).max(axis=2)
                    differ[(label, mode)] = {"mean": round(float(d.mean()), 3),
                                             "over_16_percent": round(float((d > 16).mean() * 100), 3)}
    for (version, label, mode), runs in p50s.items():
        key = (version, label, mode)
        entry = summary(runs, p99s[key], cpus[key], threads[key])
        by_avatar = results["by_avatar"] if version == "after" else results.setdefault("before", {})
        by_avatar.setdefault(label, {})[mode] = entry
        print(f"{version:6s} {label:26s} {mode:17s} p50 {entry['p50_ms']:6.2f} ms  p99 {entry['p99_ms']:6.2f} ms"
              f"  ({entry['fps_p50']:.0f} fps; rounds {entry['p50_ms_rounds']}; CPU {entry['cpu_ms_per_frame']} ms"
              f" {entry['cpu_ms_per_frame_by_thread']})"
              f"  [{results['renderer']}, {args.size}, 4 avatars]")
    if "before" in versions:
        before, after = results["before"], results["by_avatar"]
        results["speedup_p50"] = {label: {mode: round(before[label][mode]["p50_ms"] / e["p50_ms"], 2)
                                          for mode, e in modes.items()} for label, modes in after.items()}
        results["same_pixels"] = {f"{label} {mode}": ok for (label, mode), ok in same.items()}
        results["pixel_difference"] = {f"{label} {mode}": d for (label, mode), d in differ.items()}
        results["cpu_ratio"] = {label: {mode: round(before[label][mode]["cpu_ms_per_frame"] / e["cpu_ms_per_frame"], 2)
                                        for mode, e in modes.items()} for label, modes in after.items()}
        print("after / before fps:", results["speedup_p50"])
        print("before / after CPU per frame:", results["cpu_ratio"])
        if room_before is None:
            print("same pixels:", all(same.values()), "" if all(same.values()) else results["pixel_difference"])
        else:
            print("rooms differ (--room-before): pixels not compared; room triangles", results["room_triangles"])
    results["modes"] = results["by_avatar"].get("default", next(iter(results["by_avatar"].values())))
    results["load_average_after"] = list(os.getloadavg())
    for _, renderers in avatars.values():
        for renderer in renderers.values():
            renderer.release()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
