"""`gazelink join`: one command runs a site of a meeting, in one process.

Its source (camera by default; --video, --synthetic, --hid, --replay as in `send`) → estimator →
publish; the remote sites → a window (or --video/--frames, headless), drawn from the viewer's head
pose taken straight from the same estimator; the remote sites' live heads go to the sender's
snapping. Two topologies:

  direct:    gazelink join --site a --listen tcp://*:5551 --peer b=tcp://HOST_B:5551
             (each site listens on one port, its clock on the next, and dials the other)
  via a hub: gazelink join --site a --hub tcp://HUB        (the hub's 5550/5560/5570)

Beyond loopback every socket is CURVE with this site's key and its trusted peers (see
`gazelink keys`); `--invite LINE` trusts the site (or hub) an invitation names and dials it."""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import time
from collections.abc import Sequence
from pathlib import Path

from gazelink.commands.common import (
    Fatal,
    StopFlag,
    configure_logging,
    env_default,
    log_effective,
    run_command,
)
from gazelink.commands.keys import add_security_options
from gazelink.commands.ready import ReadyFile, add_ready_option
from gazelink.commands.receive import SAMPLES, parse_site_map
from gazelink.commands.send import add_source_options, open_source, source_name
from gazelink.keys import Invitation, KeysError, KeyStore, TrustedPeer
from gazelink.live_calibration import CalibratingSource, LiveCalibration
from gazelink.meeting import HeadsBeforeFrames, RemoteHeads, Site, snap_targets_of
from gazelink.models.gltf import AvatarError, load_avatar, load_default_avatar
from gazelink.protocol.layout import LayoutError, load_layout
from gazelink.protocol.transport import any_port, clock_endpoint_for
from gazelink.receiver.loop import ReceiverLoop, ReceiverLoopConfig, RenderMode
from gazelink.receiver.keys import Action, action_for, help_text
from gazelink.receiver.outputs import ViewerOutputs, unused_path
from gazelink.receiver.stereo import DEFAULT_IPD, MODES
from gazelink.receiver.window import (
    Window,
    WindowUnavailable,
    display_present,
    glfw_installed,
    why_no_window,
)
from gazelink.security import HUB_SITE, site_security
from gazelink.site_stamps import SiteStamps
from gazelink.sender.loop import SenderLoop, SenderLoopConfig

log = logging.getLogger("gazelink.join")
#: A hub's ports from its base (`gazelink hub`'s defaults): senders in, receivers out, clock.
HUB_XSUB, HUB_XPUB, HUB_CLOCK = 5550, 5560, 5570


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gazelink join", description=__doc__,
                                epilog="keys in the window:\n" + help_text(),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    site = env_default("SITE", None)
    p.add_argument("--site", default=site, required=site is None, help="this site's id (env GAZELINK_SITE)")
    p.add_argument("--layout", default=env_default("LAYOUT", None), help="session layout TOML (default: bundled)")
    p.add_argument("--listen", default=env_default("LISTEN", "tcp://*:5551"),
                   help="where this site publishes (its clock on the next port); default tcp://*:5551; port 0: "
                        "one the OS chooses, with the next one free (--ready-file says which)")
    p.add_argument("--peer", action="append", default=[x for x in [env_default("PEERS", None)] if x],
                   help="SITE=tcp://HOST:PORT of another site to dial (repeatable; env GAZELINK_PEERS)")
    p.add_argument("--hub", default=env_default("HUB", None),
                   help=f"meet through a hub: tcp://HOST (its ports {HUB_XSUB}/{HUB_XPUB}/{HUB_CLOCK}) "
                        f"or tcp://HOST:PORT (PORT, +10, +20)")
    p.add_argument("--invite", action="append", default=[], metavar="INVITATION",
                   help="trust the site (or hub) this invitation names and dial it (repeatable)")
    add_source_options(p)
    if len(os.sched_getaffinity(0)) == 1 and "GAZELINK_WARM_UP_MS" not in os.environ:
        # one CPU: the iris model runs on one lane, with no idle inference thread to wake, and
        # the pre-frame warm-up's throw-away run (~0.1 of the core at 30 fps) is taken from the
        # view's rendering beside it, for no latency seen (bench/bench_join.py, README)
        p.set_defaults(warm_up_ms="0")
    p.add_argument("--stereo", choices=MODES, default=env_default("STEREO", "mono"))
    p.add_argument("--ipd", type=float, default=float(env_default("IPD", DEFAULT_IPD)),
                   help="viewer's interpupillary distance in metres (stereo)")
    p.add_argument("--avatar", default=env_default("AVATAR", None), help="a glTF 2.0 (.glb) avatar")
    p.add_argument("--width", type=int, default=int(env_default("WIDTH", 640)))
    p.add_argument("--height", type=int, default=int(env_default("HEIGHT", 360)))
    p.add_argument("--fps", type=float, default=float(env_default("FPS", 30.0)))
    p.add_argument("--samples", type=SAMPLES, default=None,
                   help="MSAA samples: auto (the default: off on a software rasteriser such as llvmpipe, "
                        "whose CPU the estimator needs; else 4), 0 (off), 2, 4 or 8")
    p.add_argument("--on-arrival", action="store_true",
                   help="also draw a frame as soon as a remote gaze sample arrives, not only on the --fps "
                        "tick (the tick's wait leaves the camera-to-screen path); a video still gets one "
                        "frame per tick")
    p.add_argument("--window", choices=("auto", "on", "off"), default=env_default("WINDOW", "auto"),
                   help="a live window: auto = when a display and glfw are there and no file output is asked")
    p.add_argument("--overlay", action="store_true",
                   help="draw the status overlay (peers, latency, tracking, keys) into --out-video/--frames "
                        "too; a window shows it from the start either way (o toggles it)")
    p.add_argument("--out-video", default=None, metavar="FILE.mp4",
                   help="write the view as an MP4 (headless; --video is the source, as in `send`)")
    p.add_argument("--frames", default=None, help="write every frame as PNG into this folder")
    p.add_argument("--timeline", default=None, help="write per-frame avatar state (JSON lines) here")
    p.add_argument("--stats", default=env_default("STATS", None),
                   help="write the session's counters, latencies and per-stage stamps (JSON) here at exit")
    p.add_argument("--duration", type=float, default=float(env_default("DURATION", 0.0)),
                   help="seconds to run (0: until interrupted or the window closes)")
    p.add_argument("--record-video", metavar="FILE.mkv", default=None,
                   help="log the camera's frames (lossless FFV1) with their capture times")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    add_ready_option(p)
    add_security_options(p)
    p.add_argument("-v", "--verbose", action="store_true")
    return p


def hub_endpoints(hub: str) -> tuple[str, str, str]:
    """`tcp://HOST[:PORT]` -> the hub's xsub, xpub and clock endpoints."""
    scheme, sep, rest = hub.partition("://")
    if scheme != "tcp" or not sep or not rest:
        raise Fatal(f"--hub: expected tcp://HOST or tcp://HOST:PORT, got {hub!r}")
    host, colon, port = rest.rpartition(":")
    if not colon or "]" in port:
        host, base = rest, HUB_XSUB
    elif port.isdigit():
        base = int(port)
    else:
        raise Fatal(f"--hub: expected tcp://HOST or tcp://HOST:PORT, got {hub!r}")
    return f"tcp://{host}:{base}", f"tcp://{host}:{base + 10}", f"tcp://{host}:{base + 20}"


def take_invitations(lines: Sequence[str], config_dir: str | None, peers: dict[str, str]) -> str | None:
    """Trust each invitation's site; a site's address is added to `peers`, a hub's returned."""
    store = KeyStore(config_dir)
    hub = None
    for line in lines:
        inv = Invitation.parse(line)
        if inv.public == store.keys().public:
            raise KeysError("that invitation is this site's own; paste it at the other site")
        if store.trust(TrustedPeer(inv.site_id, inv.public, inv.address)):
            log.info("now trusting site %s at %s", inv.site_id, inv.address)
        if inv.site_id == HUB_SITE:
            hub = inv.address
        else:
            peers.setdefault(inv.site_id, inv.address)
    return hub


def _check_new(path: str | None, force: bool) -> None:
    if path and not force and Path(path).exists():
        raise Fatal(f"{path} exists; pass --force to overwrite it")


def _run(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args.verbose)
    layout = load_layout(args.layout)
    local = layout.site(args.site)
    peers = parse_site_map(args.peer, "--peer")
    hub = take_invitations(args.invite, args.config_dir, peers) if args.invite else None
    hub = args.hub or hub
    for peer in peers:
        if peer == local.id:
            raise Fatal(f"--peer {peer}=...: that is this site; name the other sites")
        layout.site(peer)  # an unknown site: one line naming the layout's sites
    if hub is None and not peers:
        raise Fatal("no one to meet: give --peer SITE=tcp://HOST:PORT, --hub tcp://HOST or --invite LINE")
    if hub is not None and peers:
        raise Fatal("--hub and --peer do not mix: meet directly or through the hub")

    endpoints: tuple[str, ...]  # the hub's XPUB the receiver subscribes to; none when direct
    direct: tuple[tuple[str, str], ...]  # (site, endpoint) of each peer dialled directly
    clocks: tuple[tuple[str, str], ...]  # (site, clock endpoint)
    if hub is not None:
        xsub, xpub, hub_clock = hub_endpoints(hub)
        sender_config = SenderLoopConfig.for_site(layout, local.id, publish=xsub, connect=True,
                                                  duration_s=max(args.duration, 0.0))
        endpoints, direct, clocks = (xpub,), (), ((HUB_SITE, hub_clock),)
    else:
        if not any_port(args.listen):
            try:
                clock_endpoint_for(args.listen)
            except ValueError:
                raise Fatal(f"--listen: expected tcp://HOST:PORT (its clock on PORT + 1), "
                            f"got {args.listen!r}") from None
        # the clock on the port after the one the publisher gets, bound as a pair (transport.bind_pair)
        sender_config = SenderLoopConfig.for_site(layout, local.id, publish=args.listen, clock_next_port=True,
                                                  duration_s=max(args.duration, 0.0))
        endpoints, direct = (), tuple(peers.items())
        clocks = tuple((site, clock_endpoint_for(ep)) for site, ep in peers.items())

    if args.on_arrival and args.stereo == "frame-sequential":
        raise Fatal("--on-arrival and --stereo frame-sequential do not mix: the eyes alternate per tick")
    files_asked = args.out_video is not None or args.frames is not None
    if args.window == "on" and not glfw_installed():
        raise Fatal("--window on: glfw is not installed (pip install 'gazelink[window]'); "
                    "or write the view with --out-video FILE.mp4")
    if args.window == "on" and not display_present():
        raise Fatal("--window on: no display (DISPLAY/WAYLAND_DISPLAY unset); "
                    "or write the view with --out-video FILE.mp4")
    use_window = args.window == "on" or (args.window == "auto" and not files_asked
                                          and display_present() and glfw_installed())
    if not use_window and not files_asked:
        args.out_video = f"gazelink-out/join-{local.id}.mp4"
        why = "window off" if args.window == "off" else why_no_window()
        log.warning("no window (%s): writing the view to %s instead", why, args.out_video)
    for path in (args.out_video, args.stats, args.timeline):
        _check_new(path, args.force)
    try:
        receiver_config = ReceiverLoopConfig(
            local.id, endpoints, clocks, direct, width=args.width, height=args.height, fps=args.fps,
            samples=args.samples, stereo=args.stereo, ipd=args.ipd,
            mode=RenderMode.TICK_AND_ARRIVAL if args.on_arrival else RenderMode.TICK,
            duration_s=max(args.duration, 0.0), overlay=use_window or args.overlay)
    except ValueError as exc:
        raise Fatal(str(exc)) from None

    ready = ReadyFile(args.ready_file, "join")
    sockets = [sender_config.publish, sender_config.clock_bind or "", *endpoints, *(ep for _, ep in direct),
               *(ep for _, ep in clocks)]
    # before the source: a refused start (no trusted peers) opens no camera
    sec = site_security(args.config_dir, local.id, sockets, insecure=args.insecure)
    # an untrusted peer or hub: one line now, before any file or camera is opened (as the sockets will ask)
    for site_id, endpoint in (*direct, *clocks):
        sec.peer(endpoint, site_id)
    for endpoint in (*endpoints, *([sender_config.publish] if hub else [])):
        sec.peer(endpoint)
    log_effective("join", {"site": local.id, "layout": layout.source, "source": source_name(args),
                           "publish": sender_config.publish,
                           "clock": "publish port + 1" if sender_config.clock_next_port else "(the hub's)",
                           "peers": dict(direct) or f"hub {hub}", "curve": sec.curve, "window": use_window,
                           "video": args.out_video, "duration": args.duration or "until stopped"})

    clock = time.monotonic_ns
    # per-stage stamps only when asked for: the receive loop then waits for the GPU each frame
    stamps = SiteStamps() if args.stats else None
    model = load_avatar(args.avatar) if args.avatar else load_default_avatar()
    source, live, replay = open_source(args, layout, local.id, clock)
    heads = RemoteHeads(snap_targets_of(source))
    site = Site(heads, clock=clock)
    # c in the window: a calibration with the estimator this source runs frame by frame (camera, video)
    estimator = getattr(source, "estimator", None) if hasattr(source, "last") else None
    calibration = LiveCalibration(layout, local.id, estimator, clock,
                                  unused_path(f"gazelink-out/calibration-{local.id}.toml"))

    def on_key(key: str) -> None:
        if action_for(key) is Action.CALIBRATE:
            calibration.start()
        else:
            site.on_key(key)
    outputs: ViewerOutputs | None = None
    window = None
    sender: SenderLoop | None = None
    try:
        sender = SenderLoop.open(sender_config, HeadsBeforeFrames(CalibratingSource(source, calibration), heads),
                                 clock=clock, on_sent=site.on_sent, sockets=sec,
                                 on_batch=stamps.on_batch if stamps is not None else None)
        listening_ns = clock()  # the publisher and clock are bound: peers can reach this site now
        if use_window:
            window = Window(args.width, args.height, f"gazelink — {local.display_name}", on_key=on_key)
            site.set_title = window.set_title
        outputs = ViewerOutputs(args.out_video, args.frames, args.timeline, args.width, args.height, args.fps)
        receiver = ReceiverLoop.open(receiver_config, layout, model, sinks=outputs.sinks, window=window,
                                     timeline=outputs.timeline, clock=clock, viewer_head=site.viewer_head,
                                     sockets=sec, on_frame=stamps.on_frame if stamps is not None else None,
                                     # a camera or video: its frames drawn right after each estimate
                                     viewer_moved=site.viewer_feed.version if estimator is not None else None)
        calibration.attach(receiver)
    except BaseException:
        if outputs is not None:
            outputs.close()
        if window is not None:
            window.close()
        if sender is not None:
            sender.close()
        elif live is not None:
            live.close()
        raise
    stop = StopFlag().install()
    with sender, receiver, ready:
        ready.announce(sender.listening())
        outcome = site.run(sender, receiver, lambda: stop.stopped)
    stats: dict[str, object] = {"site": local.id, "sender": outcome.sender,
                                "receiver": outcome.receiver | {"video": args.out_video},
                                "remote_heads_applied": heads.applied, "curve": sec.curve,
                                # both loops' CPU, start-up included: what one site costs
                                "cpu_s": round(sum(os.times()[:2]), 3),
                                # CLOCK_MONOTONIC (shared by every process on this machine)
                                "listening_ns": listening_ns,
                                # each dialled endpoint's connection at the end (retries, backoff, connects)
                                "links": {ep: dataclasses.asdict(link)
                                          | {"state": link.state.value,
                                             "connected_at_ns": receiver.subscriber.connected_at(ep)}
                                          for ep, link in receiver.subscriber.links().items()}}
    if stamps is not None:
        stats["stamps"] = stamps.as_dict()
    if live is not None:
        stats["sender"] = outcome.sender | {"frames": live.frames, "lost_frames": live.lost}
    received = outcome.receiver.get("received")
    log.info("sent %s; received %s, dropped %s", outcome.sender.get("sent"), received,
             outcome.receiver.get("dropped"))
    if args.stats:
        Path(args.stats).write_text(json.dumps(stats, indent=2))
    if outcome.sender_error is not None:
        raise outcome.sender_error
    if replay is not None and replay.stopped_early and not stop.stopped:
        raise Fatal(f"replayed up to the last good record, then stopped: {replay.stopped_early}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    from gazelink.receiver.render import RenderUnavailable

    return run_command(_run, argv, (LayoutError, RenderUnavailable, WindowUnavailable, AvatarError))
