"""`gazelink receive`: show every remote participant from this viewer's own viewpoint."""

from __future__ import annotations

import argparse
import json
import logging
from collections.abc import Sequence
from pathlib import Path

from gazelink.models.gltf import AvatarError, load_avatar, load_default_avatar
from gazelink.protocol.layout import LayoutError, load_layout
from gazelink.commands.common import (Fatal, StopFlag, add_verbosity, configure_logging,
                                      env_default, log_effective, run_command)
from gazelink.commands.keys import add_security_options
from gazelink.protocol.transport import clock_endpoint_for
from gazelink.security import site_security
from gazelink.receiver.loop import (
    LOOP_KEYS,
    ReceiverLoop,
    ReceiverLoopConfig,
    RenderMode,
    timeline_entry,
    viewer_eye_display,
)
from gazelink.receiver.outputs import DEFAULT_VIDEO_SUFFIX, ViewerOutputs, unused_path, video_codec
from gazelink.commands.options import (
    check_output_folder,
    check_outputs,
    choice,
    endpoint,
    env,
    number,
    seconds,
    site_endpoint,
    whole,
)
from gazelink.receiver.keys import help_text
from gazelink.receiver.window import Window, WindowUnavailable, display_present, glfw_installed, why_no_window
from gazelink.receiver.stereo import DEFAULT_IPD, MODES

log = logging.getLogger("gazelink.receive")
__all__ = ["build_parser", "main", "parse_site_map", "timeline_entry", "viewer_eye_display"]


def parse_site_map(items: Sequence[str], what: str) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in items:
        for part in filter(None, item.split(",")):
            site, sep, endpoint = part.partition("=")
            if not sep or not site or not endpoint:
                raise Fatal(f"{what}: expected SITE=ENDPOINT, got {part!r}")
            out[site.strip()] = endpoint.strip()
    return out


WIDTH = whole(16, 7680)
HEIGHT = whole(16, 4320)
FPS = number(1.0, 240.0)
IPD_M = number(0.04, 0.08)
MSAA_CHOICES = (0, 2, 4, 8)


def samples_option(text: str) -> int | None:
    """--samples: `auto` (None: off on a software rasteriser, else 4) or one of MSAA_CHOICES."""
    return None if text.strip().lower() == "auto" else whole(choices=MSAA_CHOICES)(text)


samples_option.__name__ = "MSAA samples"
SAMPLES = samples_option
#: The keys of a live window, as --help lists them (calibration belongs to `join`, which estimates).
KEYS_EPILOG = "keys in the window:\n" + help_text(LOOP_KEYS)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gazelink receive", description=__doc__, epilog=KEYS_EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--site", default=env_default("SITE", "b"), help="this (viewing) site's id")
    p.add_argument("--layout", default=env_default("LAYOUT", None), help="session layout TOML (default: bundled)")
    p.add_argument("--peer", action="append", type=site_endpoint,
                   default=[x for x in [env("PEERS", site_endpoint, None)] if x],
                   help="SITE=ENDPOINT of a sender to subscribe to (repeatable; env GAZELINK_PEERS, comma-separated)")
    p.add_argument("--connect", action="append", default=[], type=endpoint,
                   help="a proxy's XPUB endpoint carrying many sites")
    p.add_argument("--clock", action="append", type=site_endpoint,
                   default=[x for x in [env("CLOCK_PEERS", site_endpoint, None)] if x],
                   help="SITE=ENDPOINT of a sender's clock server (default: peer port + 1)")
    p.add_argument("--track-head", metavar="ENDPOINT", type=endpoint, default=env("TRACK_HEAD", endpoint, None),
                   help="the local sender's publish endpoint: render from the participant's tracked eyes")
    p.add_argument("--stereo", choices=MODES, default=env("STEREO", choice(MODES), "mono"),
                   help="output mode: mono, sbs, tb, anaglyph, frame-sequential")
    p.add_argument("--ipd", type=IPD_M, default=env("IPD", IPD_M, DEFAULT_IPD),
                   help="viewer's interpupillary distance in metres (stereo)")
    p.add_argument("--avatar", default=env_default("AVATAR", None),
                   help="an avatar file for the remote participants (default: the bundled one): VRM 0.x "
                        "or 1.0 (.vrm), or glTF 2.0 (.glb, or .gltf with its .bin) with ARKit-style "
                        "(eyeBlinkLeft, eyeLookInLeft, ...) or Blink_L/Blink_R morph targets; "
                        "`gazelink avatar check FILE` shows what it finds")
    p.add_argument("--width", type=WIDTH, default=env("WIDTH", WIDTH, 640))
    p.add_argument("--height", type=HEIGHT, default=env("HEIGHT", HEIGHT, 360))
    p.add_argument("--fps", type=FPS, default=env("FPS", FPS, 30.0))
    p.add_argument("--samples", type=SAMPLES, default=None,
                   help="MSAA samples: auto (the default: off on a software rasteriser such as llvmpipe, "
                        "whose CPU the estimator needs; else 4), 0 (off), 2, 4 or 8")
    p.add_argument("--on-arrival", action="store_true",
                   help="(window only) also draw a frame as soon as a remote gaze sample arrives, not "
                        "only on the --fps tick: the tick's wait (half a frame period on average) "
                        "leaves the path from a camera to this screen")
    p.add_argument("--duration", type=seconds, default=env("DURATION", seconds, 0.0),
                   help="seconds to run (0: until interrupted)")
    p.add_argument("--window", choices=("auto", "on", "off"),
                   default=env("WINDOW", choice(("auto", "on", "off")), "auto"),
                   help="show a live window: auto = when a display is there and no file output is asked for")
    p.add_argument("--overlay", action="store_true",
                   help="draw the status overlay (peers, latency, tracking, keys) into --video/--frames too; "
                        "a window shows it from the start either way (o toggles it)")
    p.add_argument("--video", default=env_default("VIDEO", None),
                   help="write a video here: .webm (VP9, plays in browsers), .mkv (lossless FFV1) "
                        "or .mp4 (MPEG-4 Part 2)")
    p.add_argument("--frames", default=None, help="write every frame as PNG into this folder")
    p.add_argument("--stats", default=env_default("STATS", None), help="write a JSON summary here at exit")
    p.add_argument("--timeline", default=None, help="write per-frame avatar state (JSON lines) here")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    add_security_options(p)
    add_verbosity(p)
    return p




def _run(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args.verbose, args.quiet)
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
        args.video = str(unused_path(f"gazelink-out/receive-{local.id}{DEFAULT_VIDEO_SUFFIX}"))
        why = "window off" if args.window == "off" else why_no_window()
        # glfw missing is a part left out of the install, not a headless machine: a warning
        say = log.warning if args.window != "off" and not glfw_installed() else log.info
        say("no window (%s) and no --video/--frames: writing what this viewer sees to %s", why, args.video)
    check_outputs({"--video": args.video, "--stats": args.stats, "--timeline": args.timeline}, args.force)
    check_output_folder(args.frames, args.force, "--frames", "frame-*.png")
    if args.video:
        video_codec(args.video)  # an unknown suffix is refused before anything starts
    direct = peers | ({local.id: args.track_head} if args.track_head else {})
    config = ReceiverLoopConfig(
        local.id, tuple(args.connect), tuple(clocks.items()), tuple(direct.items()),
        follow_local=args.track_head is not None,
        width=args.width, height=args.height, fps=args.fps, samples=args.samples, stereo=args.stereo, ipd=args.ipd,
        mode=RenderMode.TICK_AND_ARRIVAL if args.on_arrival else RenderMode.TICK, duration_s=max(args.duration, 0.0),
        overlay=use_window or args.overlay)
    log_effective("receive", {"site": local.id, "layout": layout.source, "peers": endpoints, "clock": clocks,
                              "size": f"{args.width}x{args.height}", "fps": args.fps, "stereo": args.stereo,
                              "track_head": args.track_head, "video": args.video, "frames": args.frames,
                              "window": use_window, "duration": args.duration or "until stopped",
                              "stats": args.stats, "timeline": args.timeline})
    sec = site_security(args.config_dir, local.id, endpoints + list(clocks.values()), insecure=args.insecure)

    model = load_avatar(args.avatar) if args.avatar else load_default_avatar()
    window = Window(args.width, args.height, f"gazelink — {local.display_name}") if use_window else None
    outputs: ViewerOutputs | None = None
    try:
        outputs = ViewerOutputs(args.video, args.frames, args.timeline, args.width, args.height, args.fps)
        loop = ReceiverLoop.open(config, layout, model, sinks=outputs.sinks, window=window,
                                 timeline=outputs.timeline, sockets=sec)
        if window is not None:
            window.on_key = loop.on_key
    except BaseException:
        if outputs is not None:
            outputs.close()
        if window is not None:
            window.close()
        raise
    stop = StopFlag().install()
    with loop:
        summary = loop.run(lambda: stop.stopped)
    summary["video"] = args.video
    log.info("received %s, dropped %s", summary["received"], summary["dropped"])
    if args.stats:
        Path(args.stats).write_text(json.dumps(summary, indent=2))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    from gazelink.receiver.render import RenderUnavailable

    return run_command(_run, argv, (LayoutError, RenderUnavailable, WindowUnavailable, AvatarError))
