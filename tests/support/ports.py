"""Loopback ports for tests, never guessed free: the OS chooses and the holder reports.

- A `gazelink` command binds port 0 and says where it bound in its `--ready-file`
  (`tests.support.live.listening`); a socket in the test binds port 0 itself and passes its
  real endpoint (`Publisher("tcp://127.0.0.1:*").endpoint`).
- `Vacancies`: a peer that is not there, as a port the test holds bound but never listens on:
  a dialler is refused (and retries), and no other process can take the port meanwhile.
- `dialled_before_it_exists()`: the one case that still needs a port free for a process that
  binds it later: two `gazelink join` sites that dial each other, where the second one's address
  is on the first one's command line before the second exists.
"""

from __future__ import annotations

import socket
from collections.abc import Iterator
from contextlib import contextmanager

import pytest

#: A ZeroMQ endpoint on loopback where the OS chooses the port.
ANY = "tcp://127.0.0.1:0"


def endpoint(port: int) -> str:
    return f"tcp://127.0.0.1:{port}"


def _held(port: int) -> socket.socket | None:
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        s.bind(("127.0.0.1", port))
    except OSError:
        s.close()
        return None
    return s


class Vacancies:
    """Endpoints where no one listens, each with the next port (a sender's clock) vacant too,
    held until `close` (a socket bound without SO_REUSEADDR keeps every other bind off it, and,
    never listening, refuses every connection)."""

    def __init__(self) -> None:
        self._held: list[socket.socket] = []

    def endpoint(self) -> str:
        for _ in range(64):
            first = _held(0)
            assert first is not None
            port = first.getsockname()[1]
            second = _held(port + 1) if port < 65535 else None
            if second is not None:
                self._held += [first, second]
                return endpoint(port)
            first.close()
        raise AssertionError("no two adjacent loopback ports to hold in 64 tries")

    def close(self) -> None:
        for s in self._held:
            s.close()
        self._held.clear()


@pytest.fixture
def vacant() -> Iterator[Vacancies]:
    """`vacant.endpoint()`: a peer that is not there, for as long as the test runs."""
    v = Vacancies()
    try:
        yield v
    finally:
        v.close()


@contextmanager
def dialled_before_it_exists() -> Iterator[str]:
    """An endpoint (its next port too) for a `gazelink join` site whose address must be on
    another site's command line before it starts: two sites dial each other, so one of them is
    dialled before it exists. Held vacant while the block runs (start the dialling site in it),
    let go at its end for the dialled site, which binds it a moment later. Another process may
    take it in between: that site then stops with "cannot bind ... in use" (exit 2), which its
    caller can tell and start again. Everything else binds port 0."""
    v = Vacancies()
    try:
        yield v.endpoint()
    finally:
        v.close()
