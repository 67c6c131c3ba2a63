"""`gazelink replay FILE`: republish a recording's frames, byte for byte, with their original timing.

A frame received `d` ns after the first replayed frame is published `d / speed` ns after the
replay starts (the rule `gazelink send --replay` keeps too: gazelink.sender.replay_timing). The
timing is computed by `schedule()` (a pure function of the recording) and
kept by `run()` with an injected clock, so a test can check it exactly. The replayed frames are
the recorded bytes: their sequence numbers and capture times are the original ones. (To make a
live participant out of a recording, with fresh sequence numbers and times, use
`gazelink send --replay`.)
"""

from __future__ import annotations

import argparse
import logging
import os
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass

from gazelink.protocol import codec
from gazelink.protocol.recording import Record, RecordingError, RecordingReader
from gazelink.commands.common import Fatal, StopFlag, add_verbosity, configure_logging, log_effective, run_command
from gazelink.commands.options import endpoint, env, number, seconds, speed
from gazelink.protocol.transport import ClockServer, TransportError, any_port, bind_pair, clock_endpoint_for
from gazelink.commands.keys import add_security_options
from gazelink.commands.ready import ReadyFile, add_ready_option
from gazelink.security import site_security
from gazelink.sender import replay_timing
from gazelink.sender.replay_timing import Due

log = logging.getLogger("gazelink.replay")

Clock = Callable[[], int]
S = 1_000_000_000
#: The last stretch before a frame is due is spent spinning: waking from a sleep or a poll
#: comes a few tenths of a millisecond late, spinning does not.
SPIN_NS = 300_000
#: How many distinct site names a replay remembers (for its error messages).
MAX_SITES_NAMED = 64
#: Low among real-time priorities: above every normal process, below the kernel's own threads.
REALTIME_PRIORITY = 10


def schedule(lap: Callable[[], Iterable[Record]], start_ns: int, *, speed: float = 1.0,
             loop: bool = False) -> Iterator[Due[Record]]:
    """When each frame is due, by its receive time (`sender.replay_timing.schedule`)."""
    return replay_timing.schedule(lap, start_ns, _received_at, speed=speed, loop=loop)


def _received_at(rec: Record) -> int:
    return rec.recv_ns


@dataclass
class ReplayStats:
    sent: int = 0
    laps: int = 0
    #: how late frames were handed to the socket (clock just before sending, minus due time)
    late_max_ns: int = 0
    late_sum_ns: int = 0
    stopped_by: RecordingError | None = None


def run(items: Iterable[Due], send: Callable[[bytes], None], clock: Clock,
        wait_until: Callable[[int], None], *, end_ns: int | None = None,
        stopped: Callable[[], bool] = lambda: False,
        on_due: Callable[[Due], None] = lambda due: None) -> ReplayStats:
    """Sends each frame at its due time. A bad record ends the replay; it is returned in
    `stopped_by`, after everything before it was sent."""
    stats = ReplayStats()
    it = iter(items)
    while not stopped():
        try:
            due = next(it)
        except StopIteration:
            break
        except RecordingError as exc:
            stats.stopped_by = exc
            break
        if end_ns is not None and due.at_ns >= end_ns:
            break
        on_due(due)
        wait_until(due.at_ns)
        if stopped():
            break
        late = clock() - due.at_ns
        send(due.record.payload)
        stats.sent += 1
        stats.laps = due.lap + 1
        stats.late_max_ns = max(stats.late_max_ns, late)
        stats.late_sum_ns += late
    return stats


class Waiter:
    """Waits until a clock time: idles (`idle(ns)`, e.g. sleeping or serving clock probes) until
    `spin_ns` before it, then spins."""

    def __init__(self, clock: Clock, idle: Callable[[int], None], *, spin_ns: int = SPIN_NS,
                 stopped: Callable[[], bool] = lambda: False, max_idle_ns: int = 20_000_000) -> None:
        self._clock = clock
        self._idle = idle
        self._spin = spin_ns
        self._stopped = stopped
        self._max_idle = max_idle_ns

    def __call__(self, t_ns: int) -> None:
        while (left := t_ns - self._clock()) > self._spin:
            if self._stopped():
                return
            self._idle(min(left - self._spin, self._max_idle))
        while self._clock() < t_ns:
            pass


class RecordingClock:
    """The recording's own time as replayed now (for the clock server, so receivers can map
    the replayed capture and blink times onto their own clock)."""

    def __init__(self, clock: Clock, speed: float, start_ns: int, origin_ns: int) -> None:
        self._clock = clock
        self._speed = speed
        self._lap_start = start_ns
        self._origin = origin_ns

    def follow(self, due: Due) -> None:
        self._lap_start, self._origin = due.lap_start_ns, due.origin_ns

    def __call__(self) -> int:
        return max(0, self._origin + round((self._clock() - self._lap_start) * self._speed))


def site_of(payload: bytes) -> str | None:
    """The site a frame's topic names ("<kind>.<site>" NUL ...), without decoding the message."""
    end = payload.find(b"\x00", 0, codec.MAX_TOPIC_SIZE + 1)
    if end < 0:
        return None
    _kind, dot, site = payload[:end].partition(b".")
    return site.decode("ascii", "replace") if dot and site else None


def frames_from(reader: RecordingReader, start_ns: int | None, site: str | None,
                seen: set[str]) -> Iterator[Record]:
    """One pass: the frames from `start_ns` (None: the first) of `site` (None: all sites)."""
    for rec in reader.frames() if start_ns is None else reader.seek(start_ns):
        name = site_of(rec.payload)
        if name is not None and len(seen) < MAX_SITES_NAMED:  # garbage topics must not grow it
            seen.add(name)
        if site is None or name == site:
            yield rec


def last_ns(reader: RecordingReader) -> int | None:
    """Receive time of the last readable frame, from the index plus the tail after it."""
    idx = reader.index()
    last = max((s.max_ns for s in idx.spans if s.count), default=None)
    try:
        for rec in reader.frames(idx.tail_start):
            last = rec.recv_ns if last is None else max(last, rec.recv_ns)
    except RecordingError:
        pass
    return last


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gazelink replay", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", help="recording to replay (.gzr)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--bind", type=endpoint, default=env("BIND", endpoint, "tcp://127.0.0.1:5551"),
                       help="endpoint to publish on (env GAZELINK_BIND; default tcp://127.0.0.1:5551); port 0: "
                            "one the OS chooses, with the next one free for the clock (--ready-file says which)")
    where.add_argument("--connect", type=endpoint, default=None, help="publish into a proxy's XSUB endpoint instead")
    p.add_argument("--clock-bind", type=endpoint, default=None,
                   help="clock-probe endpoint, answered in recording time (default: publish port + 1)")
    p.add_argument("--no-clock", action="store_true", help="do not answer clock probes")
    add_ready_option(p)
    p.add_argument("--speed", type=speed, default=1.0, help="speed factor (default 1)")
    p.add_argument("--loop", action="store_true", help="start again after the last frame")
    p.add_argument("--seek", type=seconds, default=0.0, metavar="SECONDS",
                   help="start at this many seconds after the recording's first frame")
    p.add_argument("--site", default=None, help="replay only this site's frames (default: all sites)")
    p.add_argument("--duration", type=seconds, default=0.0, help="seconds to replay for (0: to the end)")
    p.add_argument("--wait", type=number(0.0, 3600.0), default=1.0,
                   help="seconds between binding and the first frame, for subscribers to join (default 1)")
    p.add_argument("--realtime", action="store_true",
                   help="run with real-time priority (SCHED_FIFO; needs CAP_SYS_NICE): keeps the timing "
                        "when other processes compete for the CPU")
    add_security_options(p)
    add_verbosity(p)
    return p


def raise_priority() -> None:
    """SCHED_FIFO for this thread and the threads it starts later (ZeroMQ's I/O thread)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(REALTIME_PRIORITY))
    except (PermissionError, AttributeError, OSError) as exc:
        raise Fatal(f"--realtime: cannot take real-time priority here ({exc}); run without it") from None



def _sleep(ns: int) -> None:
    time.sleep(ns / S)


def _serving(server: ClockServer) -> Callable[[int], None]:
    """An idle wait of `ns` that answers the clock's probes meanwhile."""
    def idle(ns: int) -> None:
        server.serve(timeout_ms=ns // 1_000_000)
    return idle


def _run(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args.verbose, args.quiet)
    if not 0 < args.speed <= 1000:
        raise Fatal("--speed must be in (0, 1000]")
    for name in ("seek", "duration", "wait"):
        if not 0 <= getattr(args, name) < 1e7:
            raise Fatal(f"--{name} must be a number of seconds >= 0")
    site = None if args.site in (None, "all") else args.site
    reader = RecordingReader(args.file)
    first = reader.first_ns()
    if first is None:
        raise Fatal(f"{args.file} holds no frames")
    start_at = first + round(args.seek * S) if args.seek > 0 else None
    clock: Clock = time.monotonic_ns
    pub_endpoint = args.connect or args.bind
    # by default the clock on the port after the one the publisher gets (bound as a pair:
    # transport.bind_pair); publishing into a hub, no clock unless --clock-bind names one
    clock_next = not args.no_clock and not args.clock_bind and not args.connect
    clock_bind = None if args.no_clock else args.clock_bind
    if clock_next and not any_port(args.bind):
        try:
            clock_endpoint_for(args.bind)
        except ValueError as exc:
            raise Fatal(f"{exc} (or pass --no-clock)") from None
    ready = ReadyFile(args.ready_file, "replay")
    log_effective("replay", {"file": args.file, "version": reader.version, "publish": pub_endpoint,
                             "clock": clock_bind or ("publish port + 1" if clock_next else "off"),
                             "speed": args.speed, "loop": args.loop,
                             "seek_s": args.seek, "site": site or "all",
                             "duration": args.duration or "to the end", "realtime": args.realtime})
    if not reader.index().closed:
        log.info("%s was not closed cleanly (recorder stopped abruptly?); replaying what is readable",
                 args.file)
    if args.realtime:
        raise_priority()  # before the socket exists, so ZeroMQ's I/O thread inherits it
    endpoints = [pub_endpoint] + ([clock_bind] if clock_bind else [])
    sec = site_security(args.config_dir, site or "", endpoints, insecure=args.insecure)
    start = clock() + round(args.wait * S)
    rec_clock = RecordingClock(clock, args.speed, start, first if start_at is None else start_at)
    server: ClockServer | None = None
    if clock_next:
        publisher, server = bind_pair(lambda ep: sec.publisher(ep, bind=True),
                                      lambda ep: sec.clock_server(ep, rec_clock), pub_endpoint)
    else:
        publisher = sec.publisher(pub_endpoint, bind=args.connect is None)
    try:
        idle: Callable[[int], None] = _sleep
        if clock_bind:
            server = sec.clock_server(clock_bind, rec_clock)
        if server is not None:
            idle = _serving(server)  # answer clock probes while waiting for the next frame
        bound = {} if args.connect else {"publish": publisher.endpoint}
        ready.announce(bound | ({"clock": server.endpoint} if server else {}))
        stop = StopFlag().install()
        wait_until = Waiter(clock, idle, stopped=lambda: stop.stopped)
        seen: set[str] = set()
        items = schedule(lambda: frames_from(reader, start_at, site, seen), start, speed=args.speed,
                         loop=args.loop)
        end = start + round(args.duration * S) if args.duration > 0 else None
        stats = run(items, publisher.send, clock, wait_until, end_ns=end,
                    stopped=lambda: stop.stopped, on_due=rec_clock.follow)
    finally:
        ready.close()
        publisher.close()
        if server:
            server.close()
    if stats.sent:
        log.info("replayed %d frames in %d lap(s); handed to the socket late by at most %.3f ms "
                 "(mean %.3f ms)", stats.sent, stats.laps, stats.late_max_ns / 1e6,
                 stats.late_sum_ns / stats.sent / 1e6)
    if stats.stopped_by is not None:
        raise Fatal(f"replayed {stats.sent} frames up to the last good record, then stopped: {stats.stopped_by}")
    if not stats.sent and not stop.stopped:
        if start_at is not None and not seen:
            end_s = ((last_ns(reader) or first) - first) / S
            raise Fatal(f"--seek {args.seek:g} s is past the end of {args.file} ({end_s:.3f} s long)")
        if site is not None and site not in seen:
            held = ", ".join(sorted(seen)) or "no decodable topics"
            after = f" after {args.seek:g} s" if start_at is not None else ""
            raise Fatal(f"no frames from site {site!r} in {args.file}{after} (it holds {held})")
        raise Fatal(f"nothing to replay in {args.file}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(_run, argv, (RecordingError, TransportError))
