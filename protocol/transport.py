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
- `Hub`: where N sites meet (XSUB/XPUB), checking each frame's site against its sender's key.

Security (`Security`, docs in README "A meeting between two machines"): with keys, every
socket speaks CURVE. Bound sockets are CURVE servers whose ZAP handler (`ZapHandler`, one
thread per context, RFC 27) admits only the allow-listed public keys and names the key's site
as the ZAP user id; connecting sockets prove the server's key (`Peer.server_key`), so a
subscriber knows whose frames it reads and drops any frame a peer publishes under another
site's id (`Peer.site_id`). Without keys, plaintext (the commands allow that only on loopback
or with --insecure).
"""

from __future__ import annotations

import atexit
import base64
import enum
import hashlib
import itertools
import logging
import os
import threading
import time
import weakref
from collections import Counter, deque
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, replace
from typing import Protocol, TypeVar

import zmq
from zmq.utils import z85
from zmq.utils.monitor import recv_monitor_message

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
#: Reconnecting to a peer that is gone: the first retry after RECONNECT_MS, each next one twice
#: as late, up to RECONNECT_MAX_MS (ZeroMQ's own backoff; it adds up to one first interval of
#: random jitter). The cap bounds how long a peer that comes back (restarted, cable back in) or a
#: receiver that dials before its sender binds waits for the next try: under half a second,
#: while a peer that stays away is tried ~2.5 times a second, not 10.
RECONNECT_MS = 100
RECONNECT_MAX_MS = 400
#: How many connection times a link keeps (for the restart figures of bench/bench_join.py).
MAX_CONNECTS_KEPT = 1000
#: Guard against a peer sending huge frames; protocol-level size checks happen in the codec.
MAX_ZMQ_MESSAGE = 64 * 1024
#: The hub reads frames up to this size so that it can count oversized ones before dropping
#: them; beyond it libzmq drops the connection itself (memory guard).
HUB_MAX_ZMQ_MESSAGE = 1024 * 1024
ZAP_DOMAIN = b"gazelink"
ZAP_ENDPOINT = "inproc://zeromq.zap.01"


class TransportError(UserError, OSError):
    """An endpoint that cannot be bound or connected (in use, malformed, unreachable); `errno`
    is ZeroMQ's (EADDRINUSE: the port is taken)."""


def _attach(sock: zmq.Socket, endpoint: str, *, bind: bool) -> None:
    try:
        (sock.bind if bind else sock.connect)(endpoint)
    except zmq.ZMQError as exc:
        sock.close()
        error = TransportError(f"cannot {'bind' if bind else 'connect'} {endpoint!r}: {exc}")
        error.errno = exc.errno  # bind_pair tells a taken port from a bad endpoint by it
        raise error from None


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


def is_z85_key(key: bytes) -> bool:
    """Whether `key` is a 32-byte CURVE key in Z85 text (40 characters)."""
    if len(key) != 40:
        return False
    try:
        return len(z85.decode(key)) == 32
    except (ValueError, KeyError, TypeError):
        return False


def key_fingerprint(public: bytes) -> str:
    """Short digest of a Z85 public key, as `gazelink keys show` prints it."""
    return "SHA256:" + base64.b64encode(hashlib.sha256(public).digest()).decode("ascii").rstrip("=")[:16]


@dataclass(frozen=True)
class Security:
    """How this process's sockets authenticate. `keys` None: plaintext. `trusted`: site id ->
    public key (Z85) of every peer allowed in; our own key is admitted as `site_id`."""

    keys: CurveKeys | None = None
    trusted: Mapping[str, bytes] = field(default_factory=dict)
    site_id: str = ""

    @property
    def curve(self) -> bool:
        return self.keys is not None

    def key_of(self, site_id: str) -> bytes | None:
        if self.keys is not None and site_id == self.site_id:
            return self.keys.public
        return self.trusted.get(site_id)

    def admitted(self) -> dict[bytes, str]:
        """Raw 32-byte key -> site, as ZAP presents client keys."""
        out = {z85.decode(key): site for site, key in self.trusted.items()}
        if self.keys is not None and self.site_id:
            out[z85.decode(self.keys.public)] = self.site_id
        return out


PLAINTEXT = Security()


@dataclass(frozen=True, slots=True)
class Peer:
    """An endpoint to connect to. `server_key` (Z85): the CURVE key the other end must prove
    (None: plaintext). `site_id`: the only site whose frames it may carry ("" for a hub, which
    checks that itself against each sender's key)."""

    endpoint: str
    server_key: bytes | None = None
    site_id: str = ""


def _peer(p: str | Peer) -> Peer:
    return p if isinstance(p, Peer) else Peer(p)


def frame_site(data: bytes | memoryview) -> str | None:
    """The site id in a frame's topic (`kind.site\0...`), or None when there is none."""
    head = bytes(data[: codec.MAX_TOPIC_SIZE + 1])
    end = head.find(b"\x00")
    if end < 0:
        return None
    _, dot, site = head[:end].partition(b".")
    return site.decode("ascii", "replace") if dot else None


def _user_id(frame: zmq.Frame) -> str | None:
    """The ZAP user id (the sender's site) a received frame carries; None without one."""
    try:
        user_id = frame.get("User-Id")
    except zmq.ZMQError:
        return None
    return user_id if isinstance(user_id, str) else None  # a str for this property; typed as any


class OncePer:
    """Logs a warning the first time for each key (a peer, a key, a forged site), then counts
    silently: a hostile or broken peer must not flood the log."""

    def __init__(self, logger: logging.Logger) -> None:
        self._log = logger
        self.counts: Counter[object] = Counter()

    def warn(self, key: object, message: str, *args: object) -> None:
        self.counts[key] += 1
        if self.counts[key] == 1:
            self._log.warning(message, *args)

    @property
    def total(self) -> int:
        return sum(self.counts.values())


class ZapHandler:
    """The ZAP handler of one context: admits CURVE clients whose key is allow-listed and
    replies with the key's site id as user id; refuses every other key, logging once per key
    with the address it came from. Runs in a daemon thread (ZAP is synchronous REQ/REP)."""

    # Keyed by the context itself (weakly), never by id(): a new context may reuse a dead one's id.
    _handlers: weakref.WeakKeyDictionary[zmq.Context, ZapHandler] = weakref.WeakKeyDictionary()
    _lock = threading.Lock()

    @classmethod
    def install(cls, ctx: zmq.Context, security: Security) -> ZapHandler:
        with cls._lock:
            handler = cls._handlers.get(ctx)
            if handler is None:
                handler = cls._handlers[ctx] = ZapHandler(ctx)
        handler.admit(security)
        return handler

    def __init__(self, ctx: zmq.Context) -> None:
        self._sock = ctx.socket(zmq.REP)
        self._sock.setsockopt(zmq.LINGER, 0)
        self._sock.bind(ZAP_ENDPOINT)
        self._admitted: dict[bytes, str] = {}
        self.refused = OncePer(log)
        self.accepted: Counter[str] = Counter()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="gazelink-zap", daemon=True)
        self._thread.start()
        atexit.register(self.stop)

    def admit(self, security: Security) -> None:
        self._admitted.update(security.admitted())

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                if not self._sock.poll(100):
                    continue
                request = self._sock.recv_multipart()
                self._sock.send_multipart(self._answer(request))
            except zmq.ZMQError:
                return  # context terminated
        self._sock.close()

    def _answer(self, request: list[bytes]) -> list[bytes]:
        if len(request) < 6:
            return [b"1.0", b"", b"500", b"malformed ZAP request", b"", b""]
        version, request_id, _domain, address, _identity, mechanism, *credentials = request
        ip = address.decode("ascii", "replace")
        if mechanism == b"CURVE" and credentials and len(credentials[0]) == 32:
            site = self._admitted.get(credentials[0])
            if site is not None:
                self.accepted[site] += 1
                return [version, request_id, b"200", b"OK", site.encode("ascii"), b""]
            public = z85.encode(credentials[0])
            self.refused.warn(public, "refused a connection from %s: its key %s is not trusted "
                              "(if it is a peer, trust its invitation: gazelink keys trust ...)",
                              ip, key_fingerprint(public))
            return [version, request_id, b"400", b"untrusted key", b"", b""]
        self.refused.warn((ip, mechanism), "refused a %s connection from %s: only CURVE is accepted here",
                          mechanism.decode("ascii", "replace"), ip)
        return [version, request_id, b"400", b"CURVE required", b"", b""]

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1)


def _curve_server(sock: zmq.Socket, keys: CurveKeys | None, security: Security | None = None,
                  ctx: zmq.Context | None = None) -> None:
    if security is not None and security.keys is not None:
        assert ctx is not None
        ZapHandler.install(ctx, security)
        keys = security.keys
        sock.zap_domain = ZAP_DOMAIN
    if keys is not None:
        sock.curve_secretkey = keys.secret
        sock.curve_publickey = keys.public
        sock.curve_server = True


def _curve_client(sock: zmq.Socket, server_public: bytes | None, keys: CurveKeys | None) -> None:
    """Set before each connect: libzmq takes the server key per connection, so one socket can
    dial several servers, each proving its own key."""
    if server_public is not None:
        own = keys or curve_keypair()
        sock.curve_serverkey = server_public
        sock.curve_publickey = own.public
        sock.curve_secretkey = own.secret


def clock_endpoint_for(endpoint: str) -> str:
    """By convention a sender's clock server listens on its publish port + 1."""
    head, sep, port = endpoint.rpartition(":")
    if not sep or not port.isdigit() or not 0 < int(port) < 65535 or not endpoint.startswith("tcp://"):
        raise ValueError(f"cannot derive a clock endpoint from {endpoint!r}; name it explicitly")
    return f"{head}:{int(port) + 1}"


def any_port(endpoint: str) -> bool:
    """Whether `endpoint` asks for a port the OS chooses (`tcp://HOST:*` or `tcp://HOST:0`)."""
    return endpoint.startswith("tcp://") and endpoint.rpartition(":")[2] in ("*", "0")


class _Bound(Protocol):
    endpoint: str

    def close(self) -> None: ...


First = TypeVar("First", bound=_Bound)
Second = TypeVar("Second", bound=_Bound)
#: How often `bind_pair` lets the OS choose again when the port after its choice is taken.
PAIR_TRIES = 64


def bind_pair(first: Callable[[str], First], second: Callable[[str], Second], endpoint: str,
              *, tries: int = PAIR_TRIES) -> tuple[First, Second]:
    """`first(endpoint)` bound, and `second` bound on the port after the one it got (a sender's
    clock on its publish port + 1, the convention its peers dial by).

    With a port the OS chooses (`any_port`), the next one may be taken (the kernel hands out
    ports next to each other to other sockets too): then both are let go and the OS chooses
    again, so the pair returned is held, never merely checked free. A fixed port is tried once.
    """
    chosen = any_port(endpoint)
    if not chosen:
        clock_endpoint_for(endpoint)  # a ValueError before anything is bound
    for _ in range(tries if chosen else 1):
        one = first(endpoint)
        try:
            return one, second(clock_endpoint_for(one.endpoint))
        except (TransportError, ValueError) as exc:
            one.close()
            # the port after the OS's choice is taken (or past 65535): choose again
            if not chosen or (isinstance(exc, TransportError) and exc.errno != zmq.EADDRINUSE):
                raise
    raise TransportError(f"cannot bind {endpoint!r} with the next port free for its clock: "
                         f"the next port was taken after each of {tries} ports the system chose")


def _linger(sock: zmq.Socket) -> None:
    sock.setsockopt(zmq.LINGER, 0)


def _backoff(sock: zmq.Socket) -> None:
    sock.setsockopt(zmq.RECONNECT_IVL, RECONNECT_MS)
    sock.setsockopt(zmq.RECONNECT_IVL_MAX, RECONNECT_MAX_MS)


def _client_keys(security: Security | None) -> CurveKeys | None:
    return security.keys if security is not None else None


class Publisher:
    """`curve`: encrypt with CURVE, admitting any client (the latency bench). `security`: the
    real path: bound, only trusted subscribers are let in; connected (to a hub), `server_key` is
    the hub's key."""

    def __init__(self, endpoint: str, *, bind: bool = True, context: zmq.Context | None = None,
                 curve: CurveKeys | None = None, security: Security | None = None,
                 server_key: bytes | None = None) -> None:
        self._ctx = context or zmq.Context.instance()
        self._sock = self._ctx.socket(zmq.PUB)
        _linger(self._sock)
        self._sock.setsockopt(zmq.SNDHWM, PUB_HWM)
        if bind:
            _curve_server(self._sock, curve, security, self._ctx)
        else:
            _curve_client(self._sock, server_key, _client_keys(security) or curve)
        _attach(self._sock, endpoint, bind=bind)
        self.endpoint = self._sock.getsockopt_string(zmq.LAST_ENDPOINT) if bind else endpoint

    def send(self, frame: bytes) -> None:
        # PUB never blocks: at the high-water mark it drops, which is what state wants.
        self._sock.send(frame, copy=len(frame) > 256)

    def close(self) -> None:
        self._sock.close()


class _Forgeries:
    """Frames a peer published under a site id that is not its own: dropped, counted, and
    logged once per (peer, claimed site)."""

    def __init__(self) -> None:
        self.log = OncePer(log)

    def allowed(self, peer: Peer, data: bytes) -> bool:
        if not peer.site_id:
            return True
        claimed = frame_site(data)
        if claimed == peer.site_id:
            return True
        self.log.warn((peer.endpoint, claimed), "dropped frames from %s (site %s) that claim to be site %r: "
                      "a site may publish only under its own id", peer.endpoint, peer.site_id, claimed)
        return False

    @property
    def dropped(self) -> int:
        return self.log.total


_HANDSHAKE_EVENTS = (zmq.EVENT_HANDSHAKE_SUCCEEDED | zmq.EVENT_HANDSHAKE_FAILED_AUTH
                     | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL | zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL)
#: What says where a connection stands: dialling, up, down, and when the next try comes.
_LINK_EVENTS = zmq.EVENT_CONNECT_DELAYED | zmq.EVENT_CONNECTED | zmq.EVENT_DISCONNECTED | zmq.EVENT_CONNECT_RETRIED


class LinkState(enum.Enum):
    CONNECTING = "connecting"  # dialled, no answer yet
    CONNECTED = "connected"  # the connection is up (with CURVE: the handshake succeeded)
    RETRYING = "retrying"  # the peer is gone or refused: ZeroMQ tries again at `Link.retry_at_ns`


@dataclass(frozen=True, slots=True)
class Link:
    """Where the connection to one peer stands, from its socket's monitor. `retry_at_ns` (the
    subscriber's clock) and `retry_ms` (the backoff, doubling to RECONNECT_MAX_MS) while
    RETRYING; `retries`: tries since the link was last up; `refused`: the peer refused this
    site's key (until a handshake succeeds); `connects`: how many times it came up; `since_ns`:
    when its state last changed."""

    endpoint: str
    site_id: str
    state: LinkState = LinkState.CONNECTING
    retry_at_ns: int | None = None
    retry_ms: int | None = None
    retries: int = 0
    refused: bool = False
    connects: int = 0
    since_ns: int = 0


_monitor_ids = itertools.count()


def _unbounded_monitor(sock: zmq.Socket, events: int) -> zmq.Socket:
    """`sock`'s event monitor, read from a PAIR with no high-water mark. libzmq sends monitor
    events from the context's I/O thread and blocks it once the monitor's pipe is full: with
    pyzmq's `get_monitor_socket` (1000 events), a subscriber left unpolled while its peer is
    gone (a retry every 400 ms is ~5 events a second) silences every socket of the process
    within minutes. With a receive HWM of 0 the inproc pipe has no limit, so the I/O thread
    never waits; what an unpolled monitor holds is a few dozen bytes an event."""
    endpoint = f"inproc://gazelink-monitor-{os.getpid()}-{next(_monitor_ids)}"
    sock.monitor(endpoint, events)
    monitor = sock.context.socket(zmq.PAIR)
    monitor.setsockopt(zmq.RCVHWM, 0)  # before connecting: the pipe takes its limit then
    monitor.setsockopt(zmq.LINGER, 0)
    monitor.connect(endpoint)
    return monitor


def _stop_monitors(monitors: dict[zmq.Socket, tuple[Peer, bytes | None, zmq.Socket]]) -> None:
    """Stop each monitor, then close its reader. The order matters: libzmq sends an event with a
    blocking send, so an event of a socket whose monitor reader is already gone (a redial, a
    close while connecting) blocks the context's I/O thread for good, and with it every socket
    of the process."""
    for monitor, (_, _, sock) in monitors.items():
        if not sock.closed:
            sock.disable_monitor()
        monitor.close()
    monitors.clear()


class _Handshakes:
    """Says why a CURVE connection to a peer fails, once per peer and reason (ZeroMQ itself only
    retries, silently): the peer refused our key, or the peer did not prove the key we trust.
    It also keeps each watched peer's `Link` (plaintext peers too) for a status display."""

    def __init__(self, clock: Clock = time.monotonic_ns) -> None:
        self.log = OncePer(log)
        #: monitor -> (peer, its server key, the socket it watches)
        self._monitors: dict[zmq.Socket, tuple[Peer, bytes | None, zmq.Socket]] = {}
        self.ok: set[str] = set()
        self.links: dict[str, Link] = {}
        #: endpoint -> when it came up (for CURVE: the handshake succeeded), newest last
        self.connected_at: dict[str, deque[int]] = {}
        self._clock = clock
        # also when dropped unclosed: garbage collection may close a reader before its socket
        self._stopper = weakref.finalize(self, _stop_monitors, self._monitors)

    def watch(self, sock: zmq.Socket, peer: Peer, poller: zmq.Poller) -> None:
        monitor = _unbounded_monitor(sock, _HANDSHAKE_EVENTS | _LINK_EVENTS)
        self._monitors[monitor] = (peer, peer.server_key, sock)
        self.links[peer.endpoint] = Link(peer.endpoint, peer.site_id, since_ns=self._clock())
        poller.register(monitor, zmq.POLLIN)

    @property
    def watching(self) -> bool:
        return bool(self._monitors)

    def handle(self, ready: dict[zmq.Socket, int]) -> None:
        for monitor, (peer, key, _) in self._monitors.items():
            while monitor in ready:
                try:
                    message = recv_monitor_message(monitor, zmq.NOBLOCK)
                except zmq.Again:
                    break
                self._on_link(peer, key, int(message["event"]), int(message["value"]))
                if key is not None:
                    self._on_handshake(peer, key, int(message["event"]))

    def _on_link(self, peer: Peer, key: bytes | None, event: int, value: int) -> None:
        before = link = self.links[peer.endpoint]
        now = self._clock()
        if event == zmq.EVENT_CONNECT_RETRIED:  # value: the wait before this try, in ms
            link = replace(link, state=LinkState.RETRYING, retry_at_ns=now + value * 1_000_000,
                           retry_ms=value, retries=link.retries + 1)
        elif event == zmq.EVENT_DISCONNECTED:
            link = replace(link, state=LinkState.RETRYING)  # the retry's time comes with CONNECT_RETRIED
        elif event == zmq.EVENT_CONNECT_DELAYED and link.state is not LinkState.RETRYING:
            link = replace(link, state=LinkState.CONNECTING)
        elif (event == zmq.EVENT_CONNECTED and key is None) or event == zmq.EVENT_HANDSHAKE_SUCCEEDED:
            # with CURVE the link is up only once the peer proved its key
            link = replace(link, state=LinkState.CONNECTED, retry_at_ns=None, retry_ms=None, retries=0, refused=False)
            if before.state is not LinkState.CONNECTED:  # (a plaintext link says so twice: connected, handshake)
                link = replace(link, connects=link.connects + 1)
                self.connected_at.setdefault(peer.endpoint, deque(maxlen=MAX_CONNECTS_KEPT)).append(now)
        elif event == zmq.EVENT_HANDSHAKE_FAILED_AUTH:
            link = replace(link, refused=True)
        if link.state is not before.state:
            link = replace(link, since_ns=now)
        self.links[peer.endpoint] = link

    def _on_handshake(self, peer: Peer, key: bytes, event: int) -> None:
        if event == zmq.EVENT_HANDSHAKE_SUCCEEDED:
            if peer.endpoint not in self.ok:
                log.info("connected to %s (CURVE, key %s)", peer.endpoint, key_fingerprint(key))
            self.ok.add(peer.endpoint)
        elif event == zmq.EVENT_HANDSHAKE_FAILED_AUTH:
            self.log.warn((peer.endpoint, "auth"), "%s refused this site's key: it does not trust it yet "
                          "(give it this site's invitation: gazelink keys invite)", peer.endpoint)
        elif event & _HANDSHAKE_EVENTS:
            self.log.warn((peer.endpoint, "proto"), "%s did not prove the key trusted for %s (%s): "
                          "a wrong invitation, or someone else at that address", peer.endpoint,
                          f"site {peer.site_id}" if peer.site_id else "it",
                          key_fingerprint(key))

    def close(self) -> None:
        """Stop each monitor, then close its reader (see `_stop_monitors`). The watched sockets
        may outlive this call."""
        self._stopper()


class Subscriber:
    """Receives frames of the followed sites. Sites can be added while running.

    Each endpoint (a `Peer`, or a plain string: plaintext, any site) gets its own sockets, so
    every frame is known to come from one peer; a peer bound to a site may deliver only that
    site's frames (`forged` counts the others)."""

    def __init__(
        self,
        endpoints: Iterable[str | Peer],
        *,
        clock: Clock = time.monotonic_ns,
        context: zmq.Context | None = None,
        follow_all_events: bool = True,
        curve_server_key: bytes | None = None,
        security: Security | None = None,
    ) -> None:
        self._ctx = context or zmq.Context.instance()
        peers = [_peer(e) for e in endpoints]
        if curve_server_key is not None:  # the latency bench: one server key for plain endpoints
            peers = [p if p.server_key else Peer(p.endpoint, curve_server_key, p.site_id) for p in peers]
        self.peers = peers
        self._keys = _client_keys(security) or (curve_keypair() if any(p.server_key for p in peers) else None)
        self._clock = clock
        self._poller = zmq.Poller()
        self._frames = zmq.Poller()  # the frame sockets only, not their links' monitors
        # (socket, its peer, how many frames a poll takes from it: 1 for conflated state)
        self._sockets: list[tuple[zmq.Socket, Peer, int]] = []
        self._forgeries = _Forgeries()
        self.handshakes = _Handshakes(clock)
        self.sites: set[str] = set()
        for peer in peers:
            events = self._new_socket(peer, conflate=False, watch=True)
            if follow_all_events:
                # Hello from anyone: that is how new sites are discovered. Blinks come on a
                # socket per followed site (`follow`), so one site's oversized frames cut off
                # only its own socket.
                events.setsockopt(zmq.SUBSCRIBE, codec.TOPIC_KIND_PREFIX[MessageType.HELLO])

    def _new_socket(self, peer: Peer, *, conflate: bool, watch: bool = False) -> zmq.Socket:
        sock = self._ctx.socket(zmq.SUB)
        _linger(sock)
        sock.setsockopt(zmq.MAXMSGSIZE, MAX_ZMQ_MESSAGE)
        _curve_client(sock, peer.server_key, self._keys)
        _backoff(sock)
        if conflate:
            sock.setsockopt(zmq.CONFLATE, 1)  # must precede connect
        else:
            sock.setsockopt(zmq.RCVHWM, EVENT_HWM)
        if watch:  # before connecting: a refused dial's first retry comes at once
            self.handshakes.watch(sock, peer, self._poller)
        _attach(sock, peer.endpoint, bind=False)
        self._poller.register(sock, zmq.POLLIN)
        self._frames.register(sock, zmq.POLLIN)
        self._sockets.append((sock, peer, 1 if conflate else POLL_BUDGET))
        return sock

    def waiting(self) -> bool:
        """Whether a frame has arrived that `poll` would take (nothing is taken)."""
        return bool(self._frames.poll(0))

    def follow(self, site_id: str) -> None:
        if site_id in self.sites:
            return
        self.sites.add(site_id)
        for peer in self.peers:
            if peer.site_id and peer.site_id != site_id:
                continue  # that peer may not publish this site's state anyway
            for kind in STATE_KINDS:
                sock = self._new_socket(peer, conflate=True)
                sock.setsockopt(zmq.SUBSCRIBE, codec.topic(kind, site_id))
            for kind in SITE_EVENT_KINDS:
                sock = self._new_socket(peer, conflate=False)
                sock.setsockopt(zmq.SUBSCRIBE, codec.topic(kind, site_id))

    @property
    def forged(self) -> int:
        """Frames dropped because a peer published them under another site's id."""
        return self._forgeries.dropped

    def links(self) -> dict[str, Link]:
        """endpoint -> where its connection stands (as of the last `poll`)."""
        return dict(self.handshakes.links)

    def connected_at(self, endpoint: str) -> list[int]:
        """When `endpoint` came up (this subscriber's clock), oldest first."""
        return list(self.handshakes.connected_at.get(endpoint, ()))

    def poll(self, timeout_ms: int = 0) -> list[Received]:
        """What has arrived (at most `POLL_BUDGET` frames per socket; the rest waits for the
        next call), waiting at most `timeout_ms` for the first frame."""
        out: list[Received] = []
        ready = dict(self._poller.poll(timeout_ms))
        for sock, peer, budget in self._sockets:
            if sock not in ready:
                continue
            for _ in range(budget):
                try:
                    data = sock.recv(zmq.NOBLOCK)
                except zmq.Again:
                    break
                if self._forgeries.allowed(peer, data):
                    out.append(Received(data, self._clock()))
        self.handshakes.handle(ready)
        return out

    def close(self) -> None:
        self.handshakes.close()
        for sock, _, _ in self._sockets:
            sock.close()


class Tap:
    """Every frame on the endpoints, unconflated (for recording). Bounded queue per peer."""

    def __init__(self, endpoints: Iterable[str | Peer], *, clock: Clock = time.monotonic_ns,
                 context: zmq.Context | None = None, security: Security | None = None) -> None:
        self._ctx = context or zmq.Context.instance()
        self._clock = clock
        self._forgeries = _Forgeries()
        peers = [_peer(e) for e in endpoints]
        keys = _client_keys(security) or (curve_keypair() if any(p.server_key for p in peers) else None)
        self._sockets: list[tuple[zmq.Socket, Peer]] = []
        self._poller = zmq.Poller()
        for peer in peers:
            sock = self._ctx.socket(zmq.SUB)
            _linger(sock)
            sock.setsockopt(zmq.RCVHWM, 100_000)
            sock.setsockopt(zmq.MAXMSGSIZE, MAX_ZMQ_MESSAGE)
            sock.setsockopt(zmq.SUBSCRIBE, b"")
            _curve_client(sock, peer.server_key, keys)
            _attach(sock, peer.endpoint, bind=False)
            self._poller.register(sock, zmq.POLLIN)
            self._sockets.append((sock, peer))

    @property
    def forged(self) -> int:
        return self._forgeries.dropped

    def poll(self, timeout_ms: int = 0) -> list[Received]:
        out: list[Received] = []
        ready = dict(self._poller.poll(timeout_ms))
        for sock, peer in self._sockets:
            if sock not in ready:
                continue
            while True:
                try:
                    data = sock.recv(zmq.NOBLOCK)
                except zmq.Again:
                    break
                if self._forgeries.allowed(peer, data):
                    out.append(Received(data, self._clock()))
        return out

    def close(self) -> None:
        for sock, _ in self._sockets:
            sock.close()


class ClockServer:
    """Answers clock probes from any number of receivers; call `serve()` from the send loop.
    With `security`, only trusted receivers get in, and a probe must name its sender's own
    site as client id."""

    def __init__(self, endpoint: str, *, clock: Clock = time.monotonic_ns,
                 context: zmq.Context | None = None, security: Security | None = None) -> None:
        self._ctx = context or zmq.Context.instance()
        self._clock = clock
        self._sock = self._ctx.socket(zmq.ROUTER)
        _linger(self._sock)
        self._sock.setsockopt(zmq.MAXMSGSIZE, MAX_ZMQ_MESSAGE)
        self._sock.setsockopt(zmq.RCVHWM, 64)
        self._curve = security is not None and security.curve
        _curve_server(self._sock, None, security, self._ctx)
        _attach(self._sock, endpoint, bind=True)
        self.endpoint = self._sock.getsockopt_string(zmq.LAST_ENDPOINT)
        self.answered = 0
        self.rejected = 0
        self._impostors = OncePer(log)

    def serve(self, timeout_ms: int = 0) -> int:
        """Answer every pending probe; returns how many were answered."""
        answered = 0
        if not self._sock.poll(timeout_ms, zmq.POLLIN):
            return 0
        while True:
            try:
                frames = self._sock.recv_multipart(zmq.NOBLOCK, copy=False)
            except zmq.Again:
                break
            t2 = self._clock()
            parts = [f.bytes for f in frames]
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
            if self._curve:
                user = _user_id(frames[1])
                if user != packet.body.client_id:
                    self.rejected += 1
                    self._impostors.warn((user, packet.body.client_id), "clock server: site %s sent probes "
                                         "as site %r; refused", user, packet.body.client_id)
                    continue
            reply = ClockResponse(packet.body.request_id, packet.capture_ns, t2, self._clock())
            self._sock.send_multipart([parts[0], codec.encode_message(reply, packet.seq, reply.t3_ns)])
            answered += 1
        self.answered += answered
        return answered

    def close(self) -> None:
        self._sock.close()


class ClockClient:
    """Sends probes to one sender's ClockServer and turns answers into ClockSamples.
    `server_key`: the sender's (or hub's) public key: answers from anyone else never arrive,
    as the CURVE handshake with an impostor fails."""

    def __init__(self, endpoint: str, client_id: str, *, clock: Clock = time.monotonic_ns,
                 context: zmq.Context | None = None, server_key: bytes | None = None,
                 security: Security | None = None) -> None:
        self._ctx = context or zmq.Context.instance()
        self._clock = clock
        self._client_id = client_id
        self._sock = self._ctx.socket(zmq.DEALER)
        _linger(self._sock)
        self._sock.setsockopt(zmq.SNDHWM, 4)
        self._sock.setsockopt(zmq.MAXMSGSIZE, MAX_ZMQ_MESSAGE)
        _curve_client(self._sock, server_key, _client_keys(security))
        _backoff(self._sock)
        self._poller = zmq.Poller()
        self.handshakes = _Handshakes(clock)
        self.handshakes.watch(self._sock, Peer(endpoint, server_key), self._poller)  # before connecting
        _attach(self._sock, endpoint, bind=False)
        self._next_id = 0
        self._outstanding: dict[int, int] = {}  # request id -> t1
        self.rejected = 0
        self.gave_way = 0  # exchanges given up because something more urgent arrived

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
        if self.handshakes.watching:
            self.handshakes.handle(dict(self._poller.poll(0)))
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

    def exchange(self, timeout_ms: int = 5, give_way: Callable[[], bool] | None = None) -> list[ClockSample]:
        """One probe, waiting at most `timeout_ms` for its answer: t4 is stamped on arrival, not
        whenever the caller next looks, which is what keeps the measured delay honest. Answers
        that come late (to earlier probes) are discarded: their t4 would be stamped late.

        `give_way`: asked between waits of at most 1 ms; once it says True the exchange is given
        up (`gave_way` counts it) — a receiver's gaze sample must not sit in its socket while
        the loop waits on a clock answer that a busy peer sends late."""
        self.collect(0)  # drop late answers first
        self.probe()
        t1 = self._outstanding.get(self._next_id)
        deadline = self._clock() + timeout_ms * 1_000_000
        slice_ms = 1 if give_way is not None else timeout_ms
        while (left := deadline - self._clock()) > 0:
            if give_way is not None and give_way():
                self.gave_way += 1
                return []
            fresh = [s for s in self.collect(timeout_ms=max(1, min(slice_ms, left // 1_000_000))) if s.t1_ns == t1]
            if fresh:
                return fresh
        return []

    def close(self) -> None:
        self.handshakes.close()
        self._sock.close()


class Hub:
    """Where N sites meet: senders connect their PUB to `xsub`, receivers their SUBs to `xpub`;
    subscriptions flow upstream, frames downstream. Every frame from a sender is checked before
    it is forwarded: it must decode, fit the protocol's size, and (with CURVE) carry the site
    id its sender's key is trusted as (the ZAP user id). The rest is dropped and counted in
    `dropped` by reason, logged once per sender and reason. `clock`: also answer clock probes
    there (receivers then measure their offset to the hub)."""

    def __init__(self, xsub: str, xpub: str, *, clock: str | None = None, context: zmq.Context | None = None,
                 security: Security | None = None) -> None:
        self._ctx = context or zmq.Context.instance()
        self._front = self._ctx.socket(zmq.XSUB)
        self._back = self._ctx.socket(zmq.XPUB)
        for sock in (self._front, self._back):
            _linger(sock)
            _curve_server(sock, None, security, self._ctx)
        self._curve = security is not None and security.curve
        self._front.setsockopt(zmq.MAXMSGSIZE, HUB_MAX_ZMQ_MESSAGE)
        self._back.setsockopt(zmq.MAXMSGSIZE, MAX_ZMQ_MESSAGE)
        self._back.setsockopt(zmq.SNDHWM, PUB_HWM)
        _attach(self._front, xsub, bind=True)
        _attach(self._back, xpub, bind=True)
        self.xsub = self._front.getsockopt_string(zmq.LAST_ENDPOINT)
        self.xpub = self._back.getsockopt_string(zmq.LAST_ENDPOINT)
        self.clock = ClockServer(clock, context=self._ctx, security=None if security is None else
                                 Security(security.keys, security.trusted, "")) if clock else None
        self.forwarded = 0
        self.dropped: Counter[str] = Counter()
        self._warn = OncePer(log)

    def _check(self, frames: list[zmq.Frame]) -> str | None:
        """Why a sender's message must not be forwarded, or None."""
        if len(frames) != 1:
            return "multipart"
        data = frames[0].buffer
        if len(data) > codec.MAX_FRAME_SIZE:
            return "oversized"
        try:
            frame = codec.decode_frame(data)
        except codec.DecodeError as exc:
            return exc.code
        if self._curve and frame.site_id != _user_id(frames[0]):
            return "wrong_site"
        return None

    def _from_senders(self) -> None:
        while True:
            try:
                frames = self._front.recv_multipart(zmq.NOBLOCK, copy=False)
            except zmq.Again:
                return
            why = self._check(frames)
            if why is None:
                self._back.send_multipart(frames, copy=False)
                self.forwarded += 1
                continue
            self.dropped[why] += 1
            sender = _user_id(frames[0]) if self._curve else "(plaintext)"
            claimed = frame_site(frames[0].buffer) if len(frames) == 1 else None
            if why == "wrong_site":
                self._warn.warn((sender, why), "hub: site %s tried to publish as site %r; dropped", sender, claimed)
            else:
                self._warn.warn((sender, why), "hub: dropped a %s frame (%d bytes) from %s",
                                why, sum(len(f.buffer) for f in frames), sender)

    def run(self, should_stop: Callable[[], bool], poll_ms: int = 50) -> None:
        poller = zmq.Poller()
        poller.register(self._front, zmq.POLLIN)
        poller.register(self._back, zmq.POLLIN)
        if self.clock is not None:
            poller.register(self.clock._sock, zmq.POLLIN)
        while not should_stop():
            for sock, _ in poller.poll(poll_ms):
                if sock is self._front:
                    self._from_senders()
                elif sock is self._back:
                    while True:  # subscriptions, upstream
                        try:
                            self._front.send_multipart(self._back.recv_multipart(zmq.NOBLOCK))
                        except zmq.Again:
                            break
                elif self.clock is not None:
                    self.clock.serve(0)

    def close(self) -> None:
        self._front.close()
        self._back.close()
        if self.clock is not None:
            self.clock.close()


#: The former name: a hub without keys is the plain forwarding proxy it grew out of.
Proxy = Hub


# ---------------------------------------------------------------------------------------------
# Plain multipart sockets for foreign ZeroMQ protocols (gazelink.interop: Pupil's Network API).
# They carry other projects' bytes; the caller parses and validates them.

#: Pupil's gaze and blink messages are small; a video frame (which we never subscribe to) is not.
MAX_FOREIGN_MESSAGE = 1024 * 1024


class _ForeignSocket:
    """One plain socket of `kind` (lingering briefly on close), which `close` closes."""

    def __init__(self, kind: int, context: zmq.Context | None) -> None:
        self._ctx = context or zmq.Context.instance()
        self._sock = self._ctx.socket(kind)
        _linger(self._sock)

    def _bind(self, endpoint: str) -> None:
        _attach(self._sock, endpoint, bind=True)
        self.endpoint = self._sock.getsockopt_string(zmq.LAST_ENDPOINT)

    def close(self) -> None:
        self._sock.close()


class MultipartPublisher(_ForeignSocket):
    """A bound PUB socket sending [topic, payload, ...] messages."""

    def __init__(self, endpoint: str, *, context: zmq.Context | None = None) -> None:
        super().__init__(zmq.PUB, context)
        self._sock.setsockopt(zmq.SNDHWM, PUB_HWM)
        self._bind(endpoint)

    def send(self, parts: list[bytes]) -> None:
        self._sock.send_multipart(parts)


class MultipartSubscriber(_ForeignSocket):
    """A SUB socket (connected, or bound for a server's inbound side) for the given topic
    prefixes; `poll` returns every message that has arrived with its arrival time."""

    def __init__(self, endpoint: str, topics: Iterable[bytes], *, bind: bool = False,
                 clock: Clock = time.monotonic_ns, context: zmq.Context | None = None) -> None:
        super().__init__(zmq.SUB, context)
        self._clock = clock
        self._sock.setsockopt(zmq.RCVHWM, EVENT_HWM)
        self._sock.setsockopt(zmq.MAXMSGSIZE, MAX_FOREIGN_MESSAGE)
        for t in topics:
            self._sock.setsockopt(zmq.SUBSCRIBE, t)
        if bind:
            self._bind(endpoint)
        else:
            _attach(self._sock, endpoint, bind=False)
            self.endpoint = endpoint

    def poll(self, timeout_ms: int = 0) -> list[tuple[list[bytes], int]]:
        out: list[tuple[list[bytes], int]] = []
        if not self._sock.poll(timeout_ms, zmq.POLLIN):
            return out
        while True:
            try:
                out.append((self._sock.recv_multipart(zmq.NOBLOCK), self._clock()))
            except zmq.Again:
                return out


class ReplyServer(_ForeignSocket):
    """A bound REP socket; `serve(handler)` answers each pending request with handler(parts)."""

    def __init__(self, endpoint: str, *, context: zmq.Context | None = None) -> None:
        super().__init__(zmq.REP, context)
        self._sock.setsockopt(zmq.MAXMSGSIZE, MAX_FOREIGN_MESSAGE)
        self._bind(endpoint)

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
