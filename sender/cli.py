"""`gazelink send`: publish one participant's gaze, blinks and head pose."""

from __future__ import annotations

import argparse
import json
import logging
import time
from collections.abc import Sequence
from pathlib import Path

from protocol import codec
from protocol.layout import LayoutError, load_layout
from protocol.messages import PROTOCOL_VERSION, Hello, MessageType
from protocol.recording import RecordingError
from protocol.settings import Fatal, StopFlag, configure_logging, env_default, log_effective, run_command
from protocol.transport import ClockServer, Publisher, clock_endpoint_for
from sender.encoder import Encoder
from sender.sources import ReplaySource, Source, SyntheticSource
from sender.synthetic import ScriptedParticipant

log = logging.getLogger("gazelink.send")
HELLO_PERIOD_NS = 1_000_000_000


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gazelink send", description=__doc__)
    p.add_argument("--site", default=env_default("SITE", "a"), help="this site's id (env GAZELINK_SITE)")
    p.add_argument("--layout", default=env_default("LAYOUT", None), help="session layout TOML (default: bundled)")
    p.add_argument("--bind", default=env_default("BIND", "tcp://127.0.0.1:5551"),
                   help="endpoint to publish on (env GAZELINK_BIND)")
    p.add_argument("--connect", default=env_default("CONNECT", None),
                   help="connect to a proxy's XSUB endpoint instead of binding")
    p.add_argument("--clock-bind", default=env_default("CLOCK_BIND", None),
                   help="clock-sync endpoint (default: publish port + 1)")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--synthetic", action="store_true", help="a scripted participant (default)")
    src.add_argument("--replay", metavar="FILE", help="replay gaze from a recording, original timing")
    p.add_argument("--replay-site", default=None, help="which recorded site to replay")
    p.add_argument("--speed", type=float, default=1.0, help="replay speed factor")
    p.add_argument("--loop", action="store_true", help="replay in a loop")
    p.add_argument("--rate", type=float, default=float(env_default("RATE", 60.0)), help="samples per second")
    p.add_argument("--seed", type=int, default=int(env_default("SEED", 0)))
    p.add_argument("--duration", type=float, default=float(env_default("DURATION", 0.0)),
                   help="seconds to run (0: until interrupted)")
    p.add_argument("--stats", default=env_default("STATS", None), help="write a JSON summary here at exit")
    p.add_argument("-v", "--verbose", action="store_true")
    return p


def _run(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args.verbose)
    layout = load_layout(args.layout)
    site = layout.site(args.site)
    clock = time.monotonic_ns
    pub_endpoint = args.connect or args.bind
    clock_bind = args.clock_bind or clock_endpoint_for(args.bind)
    log_effective("send", {"site": site.id, "layout": layout.source, "publish": pub_endpoint,
                           "clock": clock_bind, "source": args.replay or "synthetic",
                           "rate": args.rate, "duration": args.duration or "until stopped"})
    start = clock()
    source: Source
    if args.replay:
        replay = ReplaySource(args.replay, start, site_id=args.replay_site, speed=args.speed, loop=args.loop)
        if replay.stopped_early:
            log.warning("recording is damaged; replaying up to the last good record (%s)", replay.stopped_early)
        source = replay
    else:
        source = SyntheticSource(ScriptedParticipant(layout, site.id, args.seed), start, args.rate)
    publisher = Publisher(pub_endpoint, bind=args.connect is None)
    server = ClockServer(clock_bind, clock=clock)
    encoder = Encoder(site.id)
    hello = Hello(site.id, site.display_name[:64], PROTOCOL_VERSION, site.seat.name)
    stop = StopFlag().install()
    end = start + int(args.duration * 1e9) if args.duration > 0 else None
    next_hello = start
    blinks = 0
    try:
        while not stop.stopped:
            due = source.next_time()
            if due is None:
                log.info("source finished")
                break
            wake = min(due, next_hello)
            if end is not None and wake >= end:
                break
            # serve clock probes while waiting, so a sender never starves them
            while (remaining := wake - clock()) > 0 and not stop.stopped:
                server.serve(timeout_ms=max(0, min(20, remaining // 1_000_000)))
            now = clock()
            if now >= next_hello:
                publisher.send(encoder.encode(hello, now))
                next_hello = now + HELLO_PERIOD_NS
            if now >= due:
                for body in source.take(now):
                    blinks += body.TYPE == MessageType.BLINK
                    publisher.send(encoder.encode(body, now))
            server.serve(timeout_ms=0)
    finally:
        publisher.close()
        server.close()
    stats = {"site": site.id, "sent": encoder.sent, "blink_events": blinks,
             "clock_probes_answered": server.answered, "seconds": (clock() - start) / 1e9}
    log.info("sent %s", stats["sent"])
    if args.stats:
        Path(args.stats).write_text(json.dumps(stats, indent=2))
    if args.replay and replay.stopped_early and not stop.stopped:
        raise Fatal(f"replayed up to the last good record, then stopped: {replay.stopped_early}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(_run, argv, (LayoutError, RecordingError, codec.DecodeError))
