"""`gazelink receive`: show every remote participant from this viewer's own viewpoint."""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import time
from collections import deque
from collections.abc import Sequence
from pathlib import Path
from typing import TextIO

import numpy as np

from gazelink.models.gltf import AvatarError, load_avatar, load_default_avatar
from gazelink.protocol import codec
from gazelink.protocol.layout import LayoutError, load_layout
from gazelink.protocol.messages import GazeState
from gazelink.commands.common import Fatal, StopFlag, configure_logging, env_default, log_effective, run_command
from gazelink.commands.keys import add_security_options
from gazelink.protocol.transport import clock_endpoint_for
from gazelink.security import site_security
from gazelink.receiver import animation, scene
from gazelink.receiver.outputs import FrameSink, PngSink, VideoSink
from gazelink.receiver.peer_watch import PeerWatch
from gazelink.receiver.session import Percentiles, Session
from gazelink.receiver.window import Window, WindowUnavailable, display_present, glfw_installed
from gazelink.receiver.stereo import DEFAULT_IPD, MODES, eye_to_room, views_for
from gazelink.receiver.viewpoint import Screen

log = logging.getLogger("gazelink.receive")
CLOCK_PROBE_NS = 250_000_000


def parse_site_map(items: Sequence[str], what: str) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in items:
        for part in filter(None, item.split(",")):
            site, sep, endpoint = part.partition("=")
            if not sep or not site or not endpoint:
                raise Fatal(f"{what}: expected SITE=ENDPOINT, got {part!r}")
            out[site.strip()] = endpoint.strip()
    return out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gazelink receive", description=__doc__)
    p.add_argument("--site", default=env_default("SITE", "b"), help="this (viewing) site's id")
    p.add_argument("--layout", default=env_default("LAYOUT", None), help="session layout TOML (default: bundled)")
    p.add_argument("--peer", action="append", default=[x for x in [env_default("PEERS", None)] if x],
                   help="SITE=ENDPOINT of a sender to subscribe to (repeatable; env GAZELINK_PEERS, comma-separated)")
    p.add_argument("--connect", action="append", default=[],
                   help="a proxy's XPUB endpoint carrying many sites")
    p.add_argument("--clock", action="append", default=[x for x in [env_default("CLOCK_PEERS", None)] if x],
                   help="SITE=ENDPOINT of a sender's clock server (default: peer port + 1)")
    p.add_argument("--track-head", metavar="ENDPOINT", default=env_default("TRACK_HEAD", None),
                   help="the local sender's publish endpoint: render from the participant's tracked eyes")
    p.add_argument("--stereo", choices=MODES, default=env_default("STEREO", "mono"),
                   help="output mode: mono, sbs, tb, anaglyph, frame-sequential")
    p.add_argument("--ipd", type=float, default=float(env_default("IPD", DEFAULT_IPD)),
                   help="viewer's interpupillary distance in metres (stereo)")
    p.add_argument("--avatar", default=env_default("AVATAR", None),
                   help="a glTF 2.0 (.glb) avatar for the remote participants (default: the bundled one)")
    p.add_argument("--width", type=int, default=int(env_default("WIDTH", 640)))
    p.add_argument("--height", type=int, default=int(env_default("HEIGHT", 360)))
    p.add_argument("--fps", type=float, default=float(env_default("FPS", 30.0)))
    p.add_argument("--samples", type=int, default=4, help="MSAA samples (0 = off)")
    p.add_argument("--on-arrival", action="store_true",
                   help="(window only) also draw a frame as soon as a remote gaze sample arrives, not "
                        "only on the --fps tick: the tick's wait (half a frame period on average) "
                        "leaves the path from a camera to this screen")
    p.add_argument("--duration", type=float, default=float(env_default("DURATION", 0.0)),
                   help="seconds to run (0: until interrupted)")
    p.add_argument("--window", choices=("auto", "on", "off"), default=env_default("WINDOW", "auto"),
                   help="show a live window: auto = when a display is there and no file output is asked for")
    p.add_argument("--video", default=env_default("VIDEO", None), help="write an MP4 here")
    p.add_argument("--frames", default=None, help="write every frame as PNG into this folder")
    p.add_argument("--stats", default=env_default("STATS", None), help="write a JSON summary here at exit")
    p.add_argument("--timeline", default=None, help="write per-frame avatar state (JSON lines) here")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    add_security_options(p)
    p.add_argument("-v", "--verbose", action="store_true")
    return p


def _remote_gaze(frame: codec.Frame | None, local_id: str) -> bool:
    """Whether a received frame is a remote participant's gaze sample (what --on-arrival draws for)."""
    return frame is not None and frame.site_id != local_id and isinstance(frame.packet.body, GazeState)


def _check_new(path: str | None, force: bool) -> None:
    if path and not force and Path(path).exists():
        raise Fatal(f"{path} exists; pass --force to overwrite it")


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    c = float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


LOOKING_AT_DEG = 3.0


def timeline_entry(session: Session, t_s: float, now_ns: int, viewer: np.ndarray) -> dict[str, object]:
    """Per avatar: its gaze target, both eyes' angle to the viewer's eyes, the lids, and whom
    its lines of sight actually meet ("you", another site, or "")."""
    out: dict[str, object] = {}
    others = {site: scene.eye_centres_room(st, session.model).mean(axis=0) for site, st in session.avatars.items()}
    for site, st in session.avatars.items():
        dirs = animation.eye_directions(st, session.model.eye_centres)
        centres = scene.eye_centres_room(st, session.model)
        candidates = {"you": viewer} | {k: v for k, v in others.items() if k != site}
        worst = {name: max(_angle_deg(d, point - c) for d, c in zip(dirs, centres, strict=True))
                 for name, point in candidates.items()}
        best = min(worst, key=worst.__getitem__)
        out[site] = {"target": st.gaze.target if st.gaze else None,
                     "gaze_to_viewer_deg": [round(_angle_deg(d, viewer - c), 3) for d, c in zip(dirs, centres, strict=True)],
                     "looking_at": best if worst[best] < LOOKING_AT_DEG else "",
                     "lids": [round(w, 3) for w in animation.lid_weights(st, now_ns)],
                     "stale": animation.is_stale(st, now_ns)}
    return {"t": round(t_s, 4), "avatars": out}


def viewer_eye_display(screen: Screen, tracked_room: np.ndarray | None, seated: np.ndarray) -> np.ndarray:
    """The viewer's eye midpoint in the display frame: tracked if we have it and it is in front
    of the screen, else the seated default."""
    if tracked_room is None:
        return seated
    eye = screen.rotation.T @ (tracked_room - screen.centre)
    return eye if eye[2] > 0.05 else seated


def _run(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args.verbose)
    layout = load_layout(args.layout)
    local = layout.site(args.site)
    peers = parse_site_map(args.peer, "--peer")
    clocks = {site: clock_endpoint_for(ep) for site, ep in peers.items()} | parse_site_map(args.clock, "--clock")
    endpoints = list(peers.values()) + args.connect + ([args.track_head] if args.track_head else [])
    if not endpoints:
        raise Fatal("nothing to receive from: give --peer SITE=ENDPOINT or --connect ENDPOINT")
    if not (16 <= args.width <= 7680 and 16 <= args.height <= 4320):
        raise Fatal(f"--width/--height {args.width}x{args.height} out of range")
    if not 1 <= args.fps <= 240:
        raise Fatal("--fps must be 1..240")
    if not 0.04 <= args.ipd <= 0.08:
        raise Fatal(f"--ipd {args.ipd} m is not a human interpupillary distance (0.04 .. 0.08)")
    files_asked = args.video is not None or args.frames is not None
    use_window = args.window == "on" or (args.window == "auto" and not files_asked
                                          and display_present() and glfw_installed())
    if args.on_arrival and args.stereo == "frame-sequential":
        raise Fatal("--on-arrival and --stereo frame-sequential do not mix: the eyes alternate per tick")
    if args.on_arrival and (files_asked or not use_window):
        raise Fatal("--on-arrival draws frames at irregular times: it is for a live window, "
                    "not for --video or --frames (a video's frames keep its --fps)")
    if not use_window and not files_asked:
        args.video = f"gazelink-out/receive-{local.id}.mp4"
    for path in (args.video, args.stats, args.timeline):
        _check_new(path, args.force)
    log_effective("receive", {"site": local.id, "layout": layout.source, "peers": endpoints, "clock": clocks,
                              "size": f"{args.width}x{args.height}", "fps": args.fps, "stereo": args.stereo, "track_head": args.track_head, "video": args.video,
                              "frames": args.frames, "window": use_window, "duration": args.duration or "until stopped"})

    from gazelink.receiver.render import Renderer, create_current_context  # GL once the arguments are good

    model = load_avatar(args.avatar) if args.avatar else load_default_avatar()
    meshes = scene.scene_meshes(layout, model)
    window = Window(args.width, args.height, f"gazelink — {local.display_name}") if use_window else None
    ctx = create_current_context() if window is not None else None
    renderer = Renderer(args.width, args.height, meshes, samples=args.samples, eye=model.eye, ctx=ctx)
    centre, rot = local.display_pose()
    screen = Screen(local.display.width, local.display.height, centre, rot)
    seated_eye = local.default_viewer_eye()

    session = Session(layout, local.id, model)
    clock = time.monotonic_ns
    sec = site_security(args.config_dir, local.id, endpoints + list(clocks.values()), insecure=args.insecure)
    sub = sec.subscriber(peers | ({local.id: args.track_head} if args.track_head else {}), args.connect, clock)
    for site in session.remote_sites():
        sub.follow(site)
    if args.track_head:
        sub.follow(local.id)
    clients = {site: sec.clock_client(site, ep, local.id, clock) for site, ep in clocks.items()}
    sinks: list[FrameSink] = []
    if args.video:
        sinks.append(VideoSink(args.video, args.width, args.height, args.fps))
    if args.frames:
        sinks.append(PngSink(args.frames))
    timeline: TextIO | None = None
    if args.timeline:
        os.makedirs(Path(args.timeline).parent or ".", exist_ok=True)
        timeline = open(args.timeline, "w", encoding="utf-8")  # noqa: SIM115

    stop = StopFlag().install()
    start = clock()
    watch = PeerWatch(session.remote_sites(), peers, start)
    period = int(1e9 / args.fps)
    end = start + int(args.duration * 1e9) if args.duration > 0 else None
    tick = 0
    next_probe = start
    render_ms: deque[float] = deque(maxlen=100_000)
    late_frames = 0
    rendered = on_arrival = 0
    try:
        while not stop.stopped and not (window is not None and window.closed):
            due = start + tick * period
            if end is not None and due >= end:
                break
            arrived = False
            while (remaining := due - clock()) > 0 and not arrived:
                for r in sub.poll(timeout_ms=max(0, min(50, remaining // 1_000_000))):
                    frame = session.handle(r.data, r.recv_ns)
                    arrived |= args.on_arrival and _remote_gaze(frame, local.id)
            on_arrival += arrived
            for r in sub.poll(0):
                session.handle(r.data, r.recv_ns)
            now = clock()
            if now >= next_probe:
                for site, client in clients.items():
                    for sample in client.exchange(timeout_ms=5):
                        session.add_clock_sample(site, sample)
                next_probe = now + CLOCK_PROBE_NS
            watch.check(now, session.last_heard)
            t0 = clock()
            viewer_display = viewer_eye_display(screen, session.viewer_eyes, seated_eye)
            views = views_for(args.stereo, screen, viewer_display, args.width, args.height, tick, args.ipd)
            viewer_room = eye_to_room(screen, viewer_display)
            items = session.step(now, viewer_room)
            renderer.render_views(items, views)
            image = renderer.read() if sinks else None  # a window alone needs no read-back
            if window is not None:
                renderer.blit_to_screen()
                window.present()
            render_ms.append((clock() - t0) / 1e6)
            rendered += 1
            if arrived:  # (no sinks here) this frame stands in for the next tick; the one after is due
                frames_due = max(0, (clock() - start) // period + 2 - tick)
            else:
                # a frame per tick keeps the video's duration true even when rendering falls behind
                frames_due = max(1, (clock() - start) // period + 1 - tick)
                late_frames += frames_due - 1
            for _ in range(frames_due):
                for sink in sinks:
                    sink.write(image)  # type: ignore[arg-type]
            if timeline is not None:
                entry = timeline_entry(session, (now - start) / 1e9, now, viewer_room)
                timeline.write(json.dumps(entry) + "\n")
            renderer.prepare()  # the next frame's room, while waiting for its tick
            tick += frames_due
            if tick % int(args.fps * 2) == 0:
                log.debug("t=%.1fs received=%s", (now - start) / 1e9, dict(session.received))
    finally:
        for sink in sinks:
            sink.close()
        if timeline is not None:
            timeline.close()
        sub.close()
        for client in clients.values():
            client.close()
        renderer.release()
        if window is not None:
            window.close()
    summary = session.summary()
    rms = Percentiles.of(render_ms)
    summary |= {"frames": tick, "late_frames": late_frames, "rendered": rendered, "rendered_on_arrival": on_arrival,
                "render_ms": None if rms is None else rms.__dict__,
                "video": args.video, "seconds": (clock() - start) / 1e9}
    log.info("received %s, dropped %s", summary["received"], summary["dropped"])
    if args.stats:
        Path(args.stats).write_text(json.dumps(summary, indent=2))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    from gazelink.receiver.render import RenderUnavailable

    return run_command(_run, argv, (LayoutError, RenderUnavailable, WindowUnavailable, AvatarError))
