"""`gazelink record`: join a live session and write every frame, byte for byte, to a recording.

Crash-safe: what was received is handed to the kernel after every poll of the socket (at most
20 ms apart), so after `kill -9` only the frames of that last poll can be missing; the file stays
a readable recording (docs/recording.md). SIGINT/SIGTERM or --duration close it cleanly."""

from __future__ import annotations

import argparse
import logging
import time
from collections.abc import Sequence

from gazelink.protocol.layout import load_layout
from gazelink.protocol.recording import FORMAT_VERSION, RecordingWriter
from gazelink.commands.common import (Fatal, StopFlag, add_verbosity, configure_logging,
                                      env_default, log_effective, run_command)
from gazelink.commands.options import endpoint, env, seconds
from gazelink.commands.keys import add_security_options
from gazelink.security import site_security

log = logging.getLogger("gazelink.record")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gazelink record", description=__doc__)
    p.add_argument("output", help="recording file to create (.gzr)")
    p.add_argument("--connect", action="append", type=endpoint,
                   default=[x for x in [env("RECORD_CONNECT", endpoint, None)] if x],
                   help="a sender's or proxy's publish endpoint (repeatable)")
    p.add_argument("--layout", default=env_default("LAYOUT", None), help="session layout stored in the header")
    p.add_argument("--duration", type=seconds, default=0.0, help="seconds to record (0: until interrupted)")
    p.add_argument("--force", action="store_true", help="overwrite an existing recording")
    add_security_options(p)
    add_verbosity(p)
    return p


def _run(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args.verbose, args.quiet)
    if not args.connect:
        raise Fatal("nothing to record: give --connect ENDPOINT")
    if not 0 <= args.duration < 1e7:
        raise Fatal("--duration must be a number of seconds >= 0")
    layout = load_layout(args.layout)
    log_effective("record", {"output": args.output, "connect": args.connect,
                             "duration": args.duration or "until stopped"})
    clock = time.monotonic_ns
    meta = {"tool": "gazelink record", "created_unix": time.time(), "layout_source": layout.source,
            "layout_toml": layout.text, "endpoints": args.connect, "clock": "CLOCK_MONOTONIC ns"}
    writer = RecordingWriter(args.output, meta, force=args.force, clock=clock)
    tap = site_security(args.config_dir, "", args.connect, insecure=args.insecure).tap(args.connect, clock)
    stop = StopFlag().install()
    end = clock() + int(args.duration * 1e9) if args.duration > 0 else None
    try:
        while not stop.stopped and (end is None or clock() < end):
            for r in tap.poll(timeout_ms=20):
                writer.write(r.data, r.recv_ns)
            writer.flush()  # at most 20 ms of data is ever only in our buffers
    finally:
        tap.close()
        writer.close()
    log.info("recorded %d frames to %s (format version %d)", writer.records, args.output, FORMAT_VERSION)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(_run, argv)
