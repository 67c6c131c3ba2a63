"""`gazelink hub` (formerly `proxy`): where N sites meet.

Senders: `gazelink send --site a --connect tcp://HUB:5550`; receivers: `gazelink receive --site b
--connect tcp://HUB:5560 --clock hub=tcp://HUB:5570` (or each sender's clock directly). Beyond
loopback every connection is CURVE: only sites in the hub's trusted peers get in, each may
publish only under its own site id, and frames that are oversized or malformed are dropped and
counted. The hub's own invitation (`gazelink keys invite --site hub --address tcp://HUB:5550`)
is what the sites trust."""

from __future__ import annotations

import argparse
import json
import logging
import time
from collections.abc import Sequence
from pathlib import Path

from gazelink.commands.common import StopFlag, add_verbosity, configure_logging, env_default, log_effective, run_command
from gazelink.commands.options import endpoint, env, seconds
from gazelink.commands.keys import add_security_options
from gazelink.commands.ready import ReadyFile, add_ready_option
from gazelink.protocol.transport import Hub
from gazelink.security import HUB_SITE, site_security

log = logging.getLogger("gazelink.hub")


def _run(argv: Sequence[str] | None) -> int:
    p = argparse.ArgumentParser(prog="gazelink hub", description=__doc__)
    p.add_argument("--xsub", type=endpoint, default=env("PROXY_XSUB", endpoint, "tcp://127.0.0.1:5550"),
                   help="where senders connect (env GAZELINK_PROXY_XSUB)")
    p.add_argument("--xpub", type=endpoint, default=env("PROXY_XPUB", endpoint, "tcp://127.0.0.1:5560"),
                   help="where receivers connect (env GAZELINK_PROXY_XPUB)")
    p.add_argument("--clock-bind", type=endpoint, default=env("HUB_CLOCK", endpoint, None),
                   help="also answer clock probes here (env GAZELINK_HUB_CLOCK)")
    p.add_argument("--duration", type=seconds, default=env("DURATION", seconds, 0.0),
                   help="seconds to run (0: until interrupted)")
    p.add_argument("--stats", default=env_default("STATS", None), help="write a JSON summary here at exit")
    add_ready_option(p)
    add_security_options(p)
    add_verbosity(p)
    args = p.parse_args(argv)
    configure_logging(args.verbose, args.quiet)
    ready = ReadyFile(args.ready_file, "hub")
    sec = site_security(args.config_dir, HUB_SITE, [args.xsub, args.xpub, args.clock_bind], insecure=args.insecure)
    hub = Hub(args.xsub, args.xpub, clock=args.clock_bind, security=sec.security)
    log_effective("hub", {"xsub": hub.xsub, "xpub": hub.xpub, "clock": hub.clock.endpoint if hub.clock else "off",
                          "curve": sec.curve, "duration": args.duration or "until stopped"})
    stop = StopFlag().install()
    end = time.monotonic() + args.duration if args.duration > 0 else None
    try:
        ready.announce({"xsub": hub.xsub, "xpub": hub.xpub} | ({"clock": hub.clock.endpoint} if hub.clock else {}))
        hub.run(lambda: stop.stopped or (end is not None and time.monotonic() >= end))
    finally:
        ready.close()
        hub.close()
    log.info("forwarded %d frames, dropped %s", hub.forwarded, dict(hub.dropped) or "none")
    if args.stats:
        Path(args.stats).write_text(json.dumps({"forwarded": hub.forwarded, "dropped": dict(hub.dropped),
                                                "curve": sec.curve}, indent=2))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(_run, argv)
