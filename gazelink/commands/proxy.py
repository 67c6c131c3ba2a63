"""`gazelink proxy`: where N sites meet — ZeroMQ's XSUB/XPUB forwarding, nothing home-made.

Senders: `gazelink send --connect tcp://PROXY:5550`; receivers: `gazelink receive --connect
tcp://PROXY:5560 --clock b=tcp://B:5552 ...` (clock probes go to each sender directly)."""

from __future__ import annotations

import argparse
import logging
import time
from collections.abc import Sequence

from gazelink.commands.common import StopFlag, add_verbosity, configure_logging, log_effective, run_command
from gazelink.commands.options import endpoint, env, seconds
from gazelink.protocol.transport import Proxy

log = logging.getLogger("gazelink.proxy")


def _run(argv: Sequence[str] | None) -> int:
    p = argparse.ArgumentParser(prog="gazelink proxy", description=__doc__)
    p.add_argument("--xsub", type=endpoint, default=env("PROXY_XSUB", endpoint, "tcp://127.0.0.1:5550"),
                   help="where senders connect (env GAZELINK_PROXY_XSUB)")
    p.add_argument("--xpub", type=endpoint, default=env("PROXY_XPUB", endpoint, "tcp://127.0.0.1:5560"),
                   help="where receivers connect (env GAZELINK_PROXY_XPUB)")
    p.add_argument("--duration", type=seconds, default=0.0, help="seconds to run (0: until interrupted)")
    add_verbosity(p)
    args = p.parse_args(argv)
    configure_logging(args.verbose, args.quiet)
    proxy = Proxy(args.xsub, args.xpub)
    log_effective("proxy", {"xsub": proxy.xsub, "xpub": proxy.xpub, "duration": args.duration or "until stopped"})
    stop = StopFlag().install()
    end = time.monotonic() + args.duration if args.duration > 0 else None
    try:
        proxy.run(lambda: stop.stopped or (end is not None and time.monotonic() >= end))
    finally:
        proxy.close()
    log.info("forwarded %d frames", proxy.forwarded)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(_run, argv)
