"""ZeroMQ transport: the only module that touches sockets.

- `Publisher`: one PUB socket per sender; frames carry their topic (see codec).
- `Subscriber`: per followed site, one CONFLATE socket per state kind (gaze, head), so the
  receiver only ever sees the newest state, and one blink socket with a bounded queue, so blink
  events are never conflated away; plus one hello socket for every site (discovery). All sockets
  connect to every endpoint, which works for direct peers and for a `zmq.proxy` (XSUB/XPUB) alike.
  ZeroMQ drops a connection that brings a message over MAXMSGSIZE, so one peer's oversized frames
  on some topic reach (and cut off) only the socket subscribed to that topic; and `poll` reads at
  most `POLL_BUDGET` frames per socket per call, so a flood on one socket cannot starve another.
- `ClockServer` / `ClockClient`: ROUTER/DEALER request-response for clock-offset probes
  (DEALER, not REQ: a lost reply must not wedge the socket).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import zmq

from gazelink.errors import UserError
from gazelink.protocol import codec
from gazelink.protocol.clock import ClockSample
from gazelink.protocol.messages import ClockRequest, ClockResponse, MessageType

log = logging.getLogger(__name__)

Clock = Callable[[], int]
STATE_KINDS = (MessageType.GAZE, MessageType.HEAD)
EVENT_KINDS = (MessageType.HELLO, MessageType.BLINK)
#: Kinds with a queued (not conflated) socket per followed site.
SITE_EVENT_KINDS = (MessageType.BLINK,)
#: Frames read from one socket per `Subscriber.poll` call before the next socket's turn.
POLL_BUDGET = 256
#: Per-subscriber queue at a publisher; state is tiny and 60 Hz, so this is seconds of events,
#: yet bounded.
PUB_HWM = 256
EVENT_HWM = 1024
#: Guard against a peer sending huge frames; protocol-level size checks happen in the codec.
MAX_ZMQ_MESSAGE = 64 * 1024


class TransportError(UserError, OSError):
    """An endpoint that cannot be bound or connected (in use, malformed, unreachable)."""


def _attach(sock: zmq.Socket, endpoint: str, *, bind: bool) -> None:
    try:
        (sock.bind if bind else sock.connect)(endpoint)
    except zmq.ZMQError as exc:
        sock.close()
        raise TransportError(f"cannot {'bind' if bind else 'connect'} {endpoint!r}: {exc}") from None


@dataclass(frozen=True, slots=True)
class Received:
    data: bytes
    recv_ns: int


@dataclass(frozen=True, slots=True)
class CurveKeys:
    """A CURVE key pair (Z85 text, as zmq.curve_keypair gives)."""

    public: bytes
    secret: bytes


def curve_keypair() -> CurveKeys:
    public, secret = zmq.curve_keypair()
    return CurveKeys(public, secret)


def _curve_server(sock: zmq.Socket, keys: CurveKeys | None) -> None:
    if keys is not None:
        sock.curve_secretkey = keys.secret
        sock.curve_publickey = keys.public
        sock.curve_server = True


def _curve_client(sock: zmq.Socket, server_public: bytes | None, keys: CurveKeys | None) -> None:
    if server_public is not None:
        own = keys or curve_keypair()
        sock.curve_serverkey = server_public
        sock.curve_publickey = own.public
        sock.curve_secretkey = own.secret


def clock_endpoint_for(endpoint: str) -> str:
    """By convention a sender's clock server listens on its publish port + 1."""
    head, sep, port = endpoint.rpartition(":")
    if not sep or not port.isdigit():
        raise ValueError(f"cannot derive a clock endpoint from {endpoint!r}; name it explicitly")
    return f"{head}:{int(port) + 1}"


def _linger(sock: zmq.Socket) -> None:
    sock.setsockopt(zmq.LINGER, 0)


class Publisher:
    """`curve`: encrypt and authenticate with CURVE (this publisher is the CURVE server)."""

    def __init__(self, endpoint: str, *, bind: bool = True, context: zmq.Context | None = None,
                 curve: CurveKeys | None = None) -> None:
        self._ctx = context or zmq.Context.instance()
        self._sock = self._ctx.socket(zmq.PUB)
        _linger(self._sock)
        self._sock.setsockopt(zmq.SNDHWM, PUB_HWM)
        _curve_server(self._sock, curve)
        _attach(self._sock, endpoint, bind=bind)
        self.endpoint = self._sock.getsockopt_string(zmq.LAST_ENDPOINT) if bind else endpoint

    def send(self, frame: bytes) -> None:
        # PUB never blocks: at the high-water mark it drops, which is what state wants.
        self._sock.send(frame, copy=len(frame) > 256)

    def close(self) -> None:
        self._sock.close()


class Subscriber:
    """Receives frames of the followed sites. Sites can be added while running."""

    def __init__(
        self,
        endpoints: Iterable[str],
        *,
        clock: Clock = time.monotonic_ns,
        context: zmq.Context | None = None,
        follow_all_events: bool = True,
        curve_server_key: bytes | None = None,
    ) -> None:
        self._ctx = context or zmq.Context.instance()
        self._curve_server_key = curve_server_key
        self._curve_keys = curve_keypair() if curve_server_key is not None else None
        self._endpoints = list(endpoints)
        self._clock = clock
        self._poller = zmq.Poller()
        self._sockets: list[zmq.Socket] = []
        self.sites: set[str] = set()
        self._events = self._new_socket(conflate=False)
        if follow_all_events:
            # Hello from anyone: that is how new sites are discovered.
            self._events.setsockopt(zmq.SUBSCRIBE, codec.TOPIC_KIND_PREFIX[MessageType.HELLO])

    def _new_socket(self, *, conflate: bool) -> zmq.Socket:
        sock = self._ctx.socket(zmq.SUB)
        _linger(sock)
        sock.setsockopt(zmq.MAXMSGSIZE, MAX_ZMQ_MESSAGE)
        _curve_client(sock, self._curve_server_key, self._curve_keys)
        if conflate:
            sock.setsockopt(zmq.CONFLATE, 1)  # must precede connect
        else:
            sock.setsockopt(zmq.RCVHWM, EVENT_HWM)
        for endpoint in self._endpoints:
            _attach(sock, endpoint, bind=False)
        self._poller.register(sock, zmq.POLLIN)
        self._sockets.append(sock)
        return sock

    def follow(self, site_id: str) -> None:
        if site_id in self.sites:
            return
        self.sites.add(site_id)
        for kind in STATE_KINDS:
            sock = self._new_socket(conflate=True)
            sock.setsockopt(zmq.SUBSCRIBE, codec.topic(kind, site_id))
        for kind in SITE_EVENT_KINDS:
            sock = self._new_socket(conflate=False)
            sock.setsockopt(zmq.SUBSCRIBE, codec.topic(kind, site_id))

    def poll(self, timeout_ms: int = 0) -> list[Received]:
        """What has arrived (at most `POLL_BUDGET` frames per socket; the rest waits for the
        next call), waiting at most `timeout_ms` for the first frame."""
        out: list[Received] = []
        ready = dict(self._poller.poll(timeout_ms))
        for sock in self._sockets:
            if sock not in ready:
                continue
            for _ in range(POLL_BUDGET):
                try:
                    data = sock.recv(zmq.NOBLOCK)
                except zmq.Again:
                    break
                out.append(Received(data, self._clock()))
        return out

    def close(self) -> None:
        for sock in self._sockets:
            sock.close()


class Tap:
    """Every frame on the endpoints, unconflated (for recording). Bounded queue."""

    def __init__(self, endpoints: Iterable[str], *, clock: Clock = time.monotonic_ns,
                 context: zmq.Context | None = None) -> None:
        self._ctx = context or zmq.Context.instance()
        self._clock = clock
        self._sock = self._ctx.socket(zmq.SUB)
        _linger(self._sock)
        self._sock.setsockopt(zmq.RCVHWM, 100_000)
        self._sock.setsockopt(zmq.MAXMSGSIZE, MAX_ZMQ_MESSAGE)
        self._sock.setsockopt(zmq.SUBSCRIBE, b"")
        for endpoint in endpoints:
            _attach(self._sock, endpoint, bind=False)

    def poll(self, timeout_ms: int = 0) -> list[Received]:
        out: list[Received] = []
        if not self._sock.poll(timeout_ms, zmq.POLLIN):
            return out
        while True:
            try:
                out.append(Received(self._sock.recv(zmq.NOBLOCK), self._clock()))
            except zmq.Again:
                return out

    def close(self) -> None:
        self._sock.close()


class ClockServer:
    """Answers clock probes from any number of receivers; call `serve()` from the send loop."""

    def __init__(self, endpoint: str, *, clock: Clock = time.monotonic_ns,
                 context: zmq.Context | None = None) -> None:
        self._ctx = context or zmq.Context.instance()
        self._clock = clock
        self._sock = self._ctx.socket(zmq.ROUTER)
        _linger(self._sock)
        self._sock.setsockopt(zmq.MAXMSGSIZE, MAX_ZMQ_MESSAGE)
        self._sock.setsockopt(zmq.RCVHWM, 64)
        _attach(self._sock, endpoint, bind=True)
        self.endpoint = self._sock.getsockopt_string(zmq.LAST_ENDPOINT)
        self.answered = 0
        self.rejected = 0

    def serve(self, timeout_ms: int = 0) -> int:
        """Answer every pending probe; returns how many were answered."""
        answered = 0
        if not self._sock.poll(timeout_ms, zmq.POLLIN):
            return 0
        while True:
            try:
                parts = self._sock.recv_multipart(zmq.NOBLOCK)
            except zmq.Again:
                break
            t2 = self._clock()
            try:
                if len(parts) != 2:
                    raise codec.DecodeError("truncated", f"{len(parts)} frames")
                packet = codec.decode_message(parts[1])
                if not isinstance(packet.body, ClockRequest):
                    raise codec.DecodeError("unknown_type", packet.type.name)
            except codec.DecodeError as exc:
                self.rejected += 1
                if self.rejected == 1 or self.rejected % 1000 == 0:
                    log.warning("clock server: dropped bad probe (%s; %d so far)", exc, self.rejected)
                continue
            reply = ClockResponse(packet.body.request_id, packet.capture_ns, t2, self._clock())
            self._sock.send_multipart([parts[0], codec.encode_message(reply, packet.seq, reply.t3_ns)])
            answered += 1
        self.answered += answered
        return answered

    def close(self) -> None:
        self._sock.close()


class ClockClient:
    """Sends probes to one sender's ClockServer and turns answers into ClockSamples."""

    def __init__(self, endpoint: str, client_id: str, *, clock: Clock = time.monotonic_ns,
                 context: zmq.Context | None = None) -> None:
        self._ctx = context or zmq.Context.instance()
        self._clock = clock
        self._client_id = client_id
        self._sock = self._ctx.socket(zmq.DEALER)
        _linger(self._sock)
        self._sock.setsockopt(zmq.SNDHWM, 4)
        self._sock.setsockopt(zmq.MAXMSGSIZE, MAX_ZMQ_MESSAGE)
        _attach(self._sock, endpoint, bind=False)
        self._next_id = 0
        self._outstanding: dict[int, int] = {}  # request id -> t1
        self.rejected = 0

    def probe(self) -> None:
        self._next_id = (self._next_id + 1) % 2**32
        t1 = self._clock()
        msg = codec.encode_message(ClockRequest(self._client_id, self._next_id), self._next_id, t1)
        try:
            self._sock.send(msg, zmq.NOBLOCK)
        except zmq.Again:
            return  # server unreachable for now; try again next time
        self._outstanding[self._next_id] = t1
        if len(self._outstanding) > 64:  # answers that never came
            self._outstanding.pop(next(iter(self._outstanding)))

    def collect(self, timeout_ms: int = 0) -> list[ClockSample]:
        samples: list[ClockSample] = []
        if not self._sock.poll(timeout_ms, zmq.POLLIN):
            return samples
        while True:
            try:
                data = self._sock.recv(zmq.NOBLOCK)
            except zmq.Again:
                return samples
            t4 = self._clock()
            try:
                packet = codec.decode_message(data)
            except codec.DecodeError:
                self.rejected += 1
                continue
            body = packet.body
            if not isinstance(body, ClockResponse) or self._outstanding.pop(body.request_id, None) != body.t1_ns:
                self.rejected += 1
                continue
            samples.append(ClockSample(body.t1_ns, body.t2_ns, body.t3_ns, t4))

    def exchange(self, timeout_ms: int = 5) -> list[ClockSample]:
        """One probe, waiting at most `timeout_ms` for its answer: t4 is stamped on arrival, not
        whenever the caller next looks, which is what keeps the measured delay honest. Answers
        that come late (to earlier probes) are discarded: their t4 would be stamped late."""
        self.collect(0)  # drop late answers first
        self.probe()
        t1 = self._outstanding.get(self._next_id)
        deadline = self._clock() + timeout_ms * 1_000_000
        while (left := deadline - self._clock()) > 0:
            fresh = [s for s in self.collect(timeout_ms=max(1, left // 1_000_000)) if s.t1_ns == t1]
            if fresh:
                return fresh
        return []

    def close(self) -> None:
        self._sock.close()


class Proxy:
    """ZeroMQ's own XSUB/XPUB forwarding for N sites: senders connect their PUB to `xsub`,
    receivers their SUBs to `xpub`; subscriptions flow upstream, frames downstream, untouched.
    `run()` is zmq.proxy driven by a poll loop so that it can stop."""

    def __init__(self, xsub: str, xpub: str, *, context: zmq.Context | None = None) -> None:
        self._ctx = context or zmq.Context.instance()
        self._front = self._ctx.socket(zmq.XSUB)
        self._back = self._ctx.socket(zmq.XPUB)
        for sock in (self._front, self._back):
            _linger(sock)
        self._back.setsockopt(zmq.SNDHWM, PUB_HWM)
        _attach(self._front, xsub, bind=True)
        _attach(self._back, xpub, bind=True)
        self.xsub = self._front.getsockopt_string(zmq.LAST_ENDPOINT)
        self.xpub = self._back.getsockopt_string(zmq.LAST_ENDPOINT)
        self.forwarded = 0

    def run(self, should_stop: Callable[[], bool], poll_ms: int = 50) -> None:
        poller = zmq.Poller()
        poller.register(self._front, zmq.POLLIN)
        poller.register(self._back, zmq.POLLIN)
        while not should_stop():
            for sock, _ in poller.poll(poll_ms):
                other = self._back if sock is self._front else self._front
                while True:
                    try:
                        parts = sock.recv_multipart(zmq.NOBLOCK)
                    except zmq.Again:
                        break
                    other.send_multipart(parts)
                    self.forwarded += sock is self._front

    def close(self) -> None:
        self._front.close()
        self._back.close()


# ---------------------------------------------------------------------------------------------
# Plain multipart sockets for foreign ZeroMQ protocols (gazelink.interop: Pupil's Network API).
# They carry other projects' bytes; the caller parses and validates them.

#: Pupil's gaze and blink messages are small; a video frame (which we never subscribe to) is not.
MAX_FOREIGN_MESSAGE = 1024 * 1024


class MultipartPublisher:
    """A bound PUB socket sending [topic, payload, ...] messages."""

    def __init__(self, endpoint: str, *, context: zmq.Context | None = None) -> None:
        self._ctx = context or zmq.Context.instance()
        self._sock = self._ctx.socket(zmq.PUB)
        _linger(self._sock)
        self._sock.setsockopt(zmq.SNDHWM, PUB_HWM)
        _attach(self._sock, endpoint, bind=True)
        self.endpoint = self._sock.getsockopt_string(zmq.LAST_ENDPOINT)

    def send(self, parts: list[bytes]) -> None:
        self._sock.send_multipart(parts)

    def close(self) -> None:
        self._sock.close()


class MultipartSubscriber:
    """A SUB socket (connected, or bound for a server's inbound side) for the given topic
    prefixes; `poll` returns every message that has arrived with its arrival time."""

    def __init__(self, endpoint: str, topics: Iterable[bytes], *, bind: bool = False,
                 clock: Clock = time.monotonic_ns, context: zmq.Context | None = None) -> None:
        self._ctx = context or zmq.Context.instance()
        self._clock = clock
        self._sock = self._ctx.socket(zmq.SUB)
        _linger(self._sock)
        self._sock.setsockopt(zmq.RCVHWM, EVENT_HWM)
        self._sock.setsockopt(zmq.MAXMSGSIZE, MAX_FOREIGN_MESSAGE)
        for t in topics:
            self._sock.setsockopt(zmq.SUBSCRIBE, t)
        _attach(self._sock, endpoint, bind=bind)
        self.endpoint = self._sock.getsockopt_string(zmq.LAST_ENDPOINT) if bind else endpoint

    def poll(self, timeout_ms: int = 0) -> list[tuple[list[bytes], int]]:
        out: list[tuple[list[bytes], int]] = []
        if not self._sock.poll(timeout_ms, zmq.POLLIN):
            return out
        while True:
            try:
                out.append((self._sock.recv_multipart(zmq.NOBLOCK), self._clock()))
            except zmq.Again:
                return out

    def close(self) -> None:
        self._sock.close()


class ReplyServer:
    """A bound REP socket; `serve(handler)` answers each pending request with handler(parts)."""

    def __init__(self, endpoint: str, *, context: zmq.Context | None = None) -> None:
        self._ctx = context or zmq.Context.instance()
        self._sock = self._ctx.socket(zmq.REP)
        _linger(self._sock)
        self._sock.setsockopt(zmq.MAXMSGSIZE, MAX_FOREIGN_MESSAGE)
        _attach(self._sock, endpoint, bind=True)
        self.endpoint = self._sock.getsockopt_string(zmq.LAST_ENDPOINT)

    def serve(self, handler: Callable[[list[bytes]], list[bytes]], timeout_ms: int = 0) -> int:
        answered = 0
        if not self._sock.poll(timeout_ms, zmq.POLLIN):
            return 0
        while True:
            try:
                parts = self._sock.recv_multipart(zmq.NOBLOCK)
            except zmq.Again:
                return answered
            self._sock.send_multipart(handler(parts))  # REP must answer before the next receive
            answered += 1

    def close(self) -> None:
        self._sock.close()


class RequestClient:
    """A REQ socket to a request/reply server. REQ is lock-step, so a request whose answer does
    not come in time closes the socket and the next request opens a fresh one."""

    def __init__(self, endpoint: str, *, context: zmq.Context | None = None) -> None:
        self._ctx = context or zmq.Context.instance()
        self._endpoint = endpoint
        self._sock: zmq.Socket | None = None
        self._open()

    def _open(self) -> None:
        self._sock = self._ctx.socket(zmq.REQ)
        _linger(self._sock)
        self._sock.setsockopt(zmq.MAXMSGSIZE, MAX_FOREIGN_MESSAGE)
        _attach(self._sock, self._endpoint, bind=False)

    def request(self, parts: list[bytes], timeout_ms: int) -> list[bytes] | None:
        """The reply, or None when none came within `timeout_ms`."""
        if self._sock is None:
            self._open()
        assert self._sock is not None
        self._sock.send_multipart(parts)
        if self._sock.poll(timeout_ms, zmq.POLLIN):
            return self._sock.recv_multipart()
        self._sock.close()
        self._sock = None
        return None

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
