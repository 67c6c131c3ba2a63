"""The send loop: source → encoder → publisher, with the clock server answered while waiting.

One object runs what `gazelink send`, `gazelink bench latency` and a coming `gazelink join` run:
it asks the source when its next message is due (`Source.next_time`; a camera source's estimator
runs inside `take`), sleeps until then answering clock probes, publishes what is due stamped with
its capture time, lets the source work ahead (`Source.idle`: the face mesh's refresh) and sends a
Hello every `hello_period_ns`.

The work ahead runs part-way (`idle_split`, by default half-way) through the wait for the next
message, not the moment one is published: that moment is when whatever draws the sample on this
machine starts its frame (the site's own view, tracking the viewer's head; a receiver beside it,
as in `gazelink bench latency`), and on two cores the refresh took the core its renderer wanted
(docs/loops.md, "Latency"). It keeps `idle_reserve_ns` (its own time) before the next message
is due, so where the gap is short (a 60 Hz camera), or the next message is due at once (a camera
whose `read` blocks, without a warm-up), it runs at once, as before. A source's warm-up lead
(the iris model woken just before a frame) is its own `next_time`: the loop only keeps the
appointment.

Time is injected: `clock` gives monotonic ns and `wait(timeout_ms)` blocks at most that long
(by default the clock server's `serve`, so probes never starve); tests drive both.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

from gazelink.protocol.layout import SessionLayout
from gazelink.protocol.messages import PROTOCOL_VERSION, Body, Hello, MessageType, display_name
from gazelink.protocol.transport import Clock, ClockServer, CurveKeys, Publisher, bind_pair
from gazelink.sender.encoder import Encoder
from gazelink.sender.sources import Source, Stamped

log = logging.getLogger("gazelink.send")

#: A sent message and its capture time (monotonic ns), for whoever listens in the same process.
SentHook = Callable[[Body, int], None]


def never() -> bool:
    return False


@dataclass(frozen=True)
class SenderLoopConfig:
    """What a send loop needs besides its source. `connect`: publish to a proxy's XSUB endpoint
    instead of binding `publish`; `clock_bind` None: no clock server (a bench, a test), unless
    `clock_next_port`: the clock server on the port after the one `publish` got, which may then
    be one the OS chooses (`tcp://HOST:0`; transport.bind_pair)."""

    site_id: str
    display_name: str
    seat: str
    publish: str = "tcp://127.0.0.1:5551"
    connect: bool = False
    clock_bind: str | None = None
    clock_next_port: bool = False
    curve: CurveKeys | None = None
    #: Seconds to run; 0: until stopped or the source ends.
    duration_s: float = 0.0
    hello_period_ns: int = 1_000_000_000
    #: The longest single wait, so a stop request is seen this soon.
    max_wait_ms: int = 20
    #: How far through the wait from a publish to the next due message the source's work ahead
    #: runs (0: at once; the module docstring says why half-way) ...
    idle_split: float = 0.5
    #: ... leaving it this long before that message (about twice a face-mesh refresh on VM B).
    idle_reserve_ns: int = 8_000_000

    def __post_init__(self) -> None:
        if self.duration_s < 0:
            raise ValueError("duration must be at least 0 seconds")
        if self.hello_period_ns <= 0 or self.max_wait_ms <= 0:
            raise ValueError("hello period and wait slice must be positive")
        if not 0.0 <= self.idle_split < 1.0 or self.idle_reserve_ns < 0:
            raise ValueError("idle_split must be at least 0 and below 1, idle_reserve_ns at least 0")
        if self.clock_next_port and (self.clock_bind is not None or self.connect):
            raise ValueError("the clock on the next port needs a bound publisher and no clock endpoint of its own")

    @staticmethod
    def for_site(layout: SessionLayout, site_id: str, **settings: object) -> SenderLoopConfig:
        """The config of `site_id`'s sender in `layout` (name and seat from there)."""
        site = layout.site(site_id)
        # the keywords are this class's own fields; mypy cannot match **object to each field's type
        return SenderLoopConfig(site.id, site.display_name[:64], site.seat.name, **settings)  # type: ignore[arg-type]

    @property
    def hello(self) -> Hello:
        return Hello(self.site_id, display_name(self.display_name), PROTOCOL_VERSION, self.seat)


class SenderSockets(Protocol):
    """Makes a send loop's sockets with a site's security (gazelink.security.SiteSecurity is one:
    CURVE with the allow-list beyond loopback)."""

    def publisher(self, endpoint: str, *, bind: bool) -> Publisher: ...

    def clock_server(self, endpoint: str, clock: Clock) -> ClockServer: ...


class FrameOut(Protocol):
    #: where it publishes (a bound socket: the endpoint the OS gave it)
    endpoint: str

    def send(self, frame: bytes) -> None: ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class SentBatch:
    """One wake's messages, stamped at each step (monotonic ns): `taken` when the source had
    handed them over (for a camera: the estimate done), `encoded`, `published` (the last one
    sent); `seqs` the sequence number each was sent with, `handed_ns` when each was handed to
    the socket (just before its send: a receiver on another core may hold a message before
    its send call returns, never before it began)."""

    messages: tuple[tuple[Body, int], ...]
    seqs: tuple[int, ...]
    taken_ns: int
    encoded_ns: int
    published_ns: int
    handed_ns: tuple[int, ...]


@dataclass
class SenderStats:
    site: str
    sent: dict[str, int] = field(default_factory=dict)
    blink_events: int = 0
    clock_probes_answered: int = 0
    seconds: float = 0.0
    #: True when the source ran out (a replay's end, a video's last frame).
    finished: bool = False

    def as_dict(self) -> dict[str, object]:
        return {"site": self.site, "sent": self.sent, "blink_events": self.blink_events,
                "clock_probes_answered": self.clock_probes_answered, "seconds": self.seconds}


class SenderLoop:
    """Runs one source until stopped, its duration is up or it ends; owns and closes its parts."""

    def __init__(self, config: SenderLoopConfig, source: Source, publisher: FrameOut,
                 server: ClockServer | None = None, *, clock: Callable[[], int] = time.monotonic_ns,
                 wait: Callable[[int], object] | None = None, on_sent: SentHook | None = None,
                 on_batch: Callable[[SentBatch], None] | None = None) -> None:
        self.config = config
        self.source = source
        self.publisher = publisher
        self.server = server
        self.encoder = Encoder(config.site_id)
        self._clock = clock
        self._wait = wait if wait is not None else (server.serve if server is not None else _sleep_ms)
        self._on_sent = on_sent
        self._on_batch = on_batch
        self._hello = config.hello
        self.stats = SenderStats(config.site_id)

    @classmethod
    def open(cls, config: SenderLoopConfig, source: Source, *, clock: Callable[[], int] = time.monotonic_ns,
             on_sent: SentHook | None = None, on_batch: Callable[[SentBatch], None] | None = None,
             sockets: SenderSockets | None = None) -> SenderLoop:
        """The loop with its real sockets: a publisher on `config.publish`, a clock server on
        `config.clock_bind` (if any); made by `sockets` (a site's security), else plaintext
        (or `config.curve`, admitting any client: the latency bench)."""
        def bind_publisher(endpoint: str) -> Publisher:
            if sockets is not None:
                return sockets.publisher(endpoint, bind=not config.connect)
            return Publisher(endpoint, bind=not config.connect, curve=config.curve)

        def bind_clock(endpoint: str) -> ClockServer:
            return sockets.clock_server(endpoint, clock) if sockets is not None else ClockServer(endpoint, clock=clock)

        server: ClockServer | None = None
        if config.clock_next_port:
            publisher, server = bind_pair(bind_publisher, bind_clock, config.publish)
        else:
            publisher = bind_publisher(config.publish)
            try:
                if config.clock_bind:
                    server = bind_clock(config.clock_bind)
            except BaseException:
                publisher.close()
                raise
        return cls(config, source, publisher, server, clock=clock, on_sent=on_sent, on_batch=on_batch)

    def listening(self) -> dict[str, str]:
        """The endpoints this loop's sockets are bound on, as the OS gave them (`publish`, unless
        it publishes into a hub; `clock`, if it answers probes)."""
        bound = {} if self.config.connect else {"publish": self.publisher.endpoint}
        return bound | ({"clock": self.server.endpoint} if self.server is not None else {})

    def __enter__(self) -> SenderLoop:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self.publisher.close()
        if self.server is not None:
            self.server.close()
        close = getattr(self.source, "close", None)
        if close is not None:
            close()

    def _serve_until(self, t_ns: int, stop: Callable[[], bool]) -> None:
        """Wait until `t_ns`, answering clock probes (in slices, so a stop is seen)."""
        while (remaining := t_ns - self._clock()) > 0 and not stop():
            self._wait(max(0, min(self.config.max_wait_ms, remaining // 1_000_000)))

    def run(self, stop: Callable[[], bool] = never) -> SenderStats:
        """Send until `stop()` says so, the configured duration is up or the source ends."""
        clock = self._clock
        start = clock()
        end = start + int(self.config.duration_s * 1e9) if self.config.duration_s > 0 else None
        next_hello = start
        idle_from: int | None = None  # when the last publish was, while its work ahead waits
        while not stop():
            due = self.source.next_time()
            if due is None and idle_from is not None:
                due = idle_from  # the source has ended: its last work ahead at once, as after any take
            if due is None:
                log.info("source finished")
                self.stats.finished = True
                break
            if idle_from is not None:  # (a hello due meanwhile waits for it: they come once a second)
                self._serve_until(idle_after(idle_from, due, self.config.idle_split, self.config.idle_reserve_ns), stop)
                if stop():
                    break
                self.source.idle()
                idle_from = None
                continue  # the source's next time, asked again after its work ahead
            wake = min(due, next_hello)
            if end is not None and wake >= end:
                break
            self._serve_until(wake, stop)
            if stop():
                break  # a stop seen while waiting sends nothing more: what is counted sent went out before it
            now = clock()
            if now >= next_hello:
                self.publisher.send(self.encoder.encode(self._hello, now))
                next_hello = now + self.config.hello_period_ns
            if now >= due:
                self._publish(self.source.take(now), now)
                idle_from = clock()
            if self.server is not None:
                self.server.serve(timeout_ms=0)
        self.stats.sent = self.encoder.sent
        self.stats.seconds = (clock() - start) / 1e9
        if self.server is not None:
            self.stats.clock_probes_answered = self.server.answered
        return self.stats

    def _publish(self, items: Sequence[Body | Stamped], now: int) -> None:
        if not items:
            return  # a source's step that hands over nothing (an estimator source's warm-up)
        taken = self._clock()
        messages = tuple((it.body, it.capture_ns) if isinstance(it, Stamped) else (it, now) for it in items)
        seqs, frames = [], []
        for body, captured in messages:
            seqs.append(self.encoder.sequence(type(body)))
            frames.append(self.encoder.encode(body, captured))
        encoded = self._clock()
        handed = []
        for data in frames:
            handed.append(self._clock())
            self.publisher.send(data)
        published = self._clock()
        for body, captured in messages:
            self.stats.blink_events += body.TYPE == MessageType.BLINK
            if self._on_sent is not None:
                self._on_sent(body, captured)
        if self._on_batch is not None:
            self._on_batch(SentBatch(messages, tuple(seqs), taken, encoded, published, tuple(handed)))


def idle_after(published_ns: int, due_ns: int, split: float, reserve_ns: int = 0) -> int:
    """When the work ahead runs: `split` of the way from the publish to the next due time, but
    no later than `reserve_ns` before it (at once where that leaves no time, or it is already due)."""
    gap = due_ns - published_ns
    return published_ns + max(0, min(round(gap * split), gap - reserve_ns))


def _sleep_ms(timeout_ms: int) -> None:
    time.sleep(timeout_ms / 1000)
