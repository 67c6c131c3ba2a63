"""A user-space TCP relay that makes a network worse: delay, jitter and loss, for tests and the
meeting benchmark (these machines' kernels have no netem).

    python -m gazelink.relay --listen HOST:PORT --to HOST:PORT [--delay-ms 100] [--jitter-ms 10]
                             [--loss 0.05] [--seed 0]

Every connection to `listen` is forwarded to `to`; each chunk read from either side is held
until its due time, then written on. What the three mean for a TCP stream:

- **delay**: each chunk is due `delay` after it was read (one way).
- **jitter**: plus a uniform draw in [-jitter, +jitter]; but a TCP stream never reorders, so a
  chunk is never due before the one ahead of it (jitter shows as bunching, not reordering).
- **loss**: TCP does not lose data; a lost segment is retransmitted, and everything behind it
  waits (head-of-line blocking). So with probability `loss` per chunk the chunk stalls for a
  retransmission, `stall` (default max(200 ms, one round trip = 2 x delay): at 60 Hz the next
  segments come quickly, so fast retransmit recovers in about a round trip; 200 ms is Linux's
  minimum retransmission timeout, where the timer fires instead), and every later chunk waits
  behind it. The receiver then gets a burst of late frames, which is what ZeroMQ over a lossy
  link looks like.

A chunk is whatever one recv() returned (ZeroMQ writes a frame or a batch of frames per send), so
loss is per write burst rather than per IP packet; at 60 Hz state that is near per message.
"""

from __future__ import annotations

import argparse
import logging
import random
import signal
import socket
import threading
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

log = logging.getLogger("gazelink.relay")
CHUNK = 65536


@dataclass(frozen=True, slots=True)
class Impairment:
    delay_s: float = 0.0
    jitter_s: float = 0.0
    loss: float = 0.0
    stall_s: float | None = None  # None: max(200 ms, 2 x delay)

    def __post_init__(self) -> None:
        if self.delay_s < 0 or self.jitter_s < 0 or not 0.0 <= self.loss <= 1.0:
            raise ValueError("delay and jitter must be >= 0 and loss in [0, 1]")
        if self.jitter_s > self.delay_s:
            raise ValueError("jitter larger than the delay would need a chunk due before it was read")

    @property
    def stall(self) -> float:
        return self.stall_s if self.stall_s is not None else max(0.2, 2 * self.delay_s)


class _Pipe:
    """One direction of one connection: a reader thread stamps due times, a writer thread keeps
    them. The due times never decrease (TCP keeps order)."""

    def __init__(self, src: socket.socket, dst: socket.socket, imp: Impairment, rng: random.Random,
                 stats: RelayStats) -> None:
        self._src, self._dst, self._imp, self._rng, self._stats = src, dst, imp, rng, stats
        self._queue: deque[tuple[float, bytes]] = deque()
        self._ready = threading.Condition()
        self._eof = False
        self._last_due = 0.0
        self.threads = [threading.Thread(target=self._read, daemon=True),
                        threading.Thread(target=self._write, daemon=True)]
        for t in self.threads:
            t.start()

    def _due(self, now: float) -> float:
        imp = self._imp
        due = now + imp.delay_s + (self._rng.uniform(-imp.jitter_s, imp.jitter_s) if imp.jitter_s else 0.0)
        if imp.loss and self._rng.random() < imp.loss:
            due += imp.stall
            self._stats.stalls += 1
        self._last_due = max(self._last_due, due)
        return self._last_due

    def _read(self) -> None:
        try:
            while data := self._src.recv(CHUNK):
                with self._ready:
                    self._queue.append((self._due(time.monotonic()), data))
                    self._stats.chunks += 1
                    self._ready.notify()
        except OSError:
            pass
        with self._ready:
            self._eof = True
            self._ready.notify()

    def _write(self) -> None:
        try:
            while True:
                with self._ready:
                    while not self._queue and not self._eof:
                        self._ready.wait()
                    if not self._queue:
                        break
                    due, data = self._queue.popleft()
                wait = due - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                self._dst.sendall(data)
        except OSError:
            pass
        for sock in (self._dst, self._src):  # one side gone: the connection is over
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass


@dataclass
class RelayStats:
    connections: int = 0
    chunks: int = 0
    stalls: int = 0


class Relay:
    """Listens on `listen` and forwards each connection to `target`, impaired."""

    def __init__(self, listen: tuple[str, int], target: tuple[str, int], impairment: Impairment,
                 seed: int = 0) -> None:
        self._target = target
        self._imp = impairment
        self._rng = random.Random(seed)
        self.stats = RelayStats()
        self._server = socket.create_server(listen)
        self.address = self._server.getsockname()[:2]
        self._stopped = threading.Event()
        self._socks: list[socket.socket] = []

    def serve(self) -> None:
        """Accept connections until `close()`."""
        while not self._stopped.is_set():
            try:
                client, _ = self._server.accept()
            except OSError:
                return
            try:
                upstream = socket.create_connection(self._target)
            except OSError as exc:
                log.warning("relay: cannot reach %s:%d: %s", *self._target, exc)
                client.close()
                continue
            for sock in (client, upstream):
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._socks += [client, upstream]
            self.stats.connections += 1
            _Pipe(client, upstream, self._imp, self._rng, self.stats)
            _Pipe(upstream, client, self._imp, self._rng, self.stats)

    def start(self) -> Relay:
        threading.Thread(target=self.serve, daemon=True).start()
        return self

    def close(self) -> None:
        self._stopped.set()
        self._server.close()
        for sock in self._socks:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            sock.close()


def _host_port(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit():
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host, int(port)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m gazelink.relay", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--listen", type=_host_port, required=True)
    p.add_argument("--to", type=_host_port, required=True)
    p.add_argument("--delay-ms", type=float, default=0.0)
    p.add_argument("--jitter-ms", type=float, default=0.0)
    p.add_argument("--loss", type=float, default=0.0, help="probability that a chunk stalls (see above)")
    p.add_argument("--stall-ms", type=float, default=None)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        imp = Impairment(args.delay_ms / 1e3, args.jitter_ms / 1e3, args.loss,
                         None if args.stall_ms is None else args.stall_ms / 1e3)
    except ValueError as exc:
        p.error(str(exc))
    relay = Relay(args.listen, args.to, imp, args.seed)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    relay.start()
    log.info("relay %s:%d -> %s:%d: delay %g ms, jitter %g ms, loss %g (stall %g ms)", *relay.address, *args.to,
             args.delay_ms, args.jitter_ms, args.loss, imp.stall * 1e3)
    stop.wait()
    relay.close()
    log.info("relay: %d connections, %d chunks, %d stalls", relay.stats.connections, relay.stats.chunks,
             relay.stats.stalls)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
