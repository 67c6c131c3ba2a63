"""Loopback TCP ports from the operating system for tests that start a `gazelink` subprocess.

`gazelink send` binds its publisher on the port it is given and its clock server on port + 1, so
a test needs two adjacent free ports. The kernel picks the first (bind to port 0), which spreads
parallel test workers over its ephemeral range instead of a fixed 5995-5999; the pair is checked
free by binding both. The ports are released just before the subprocess binds them: a test that
can read the port back from a socket it holds (`Publisher(...).endpoint`) should do that instead.
"""

from __future__ import annotations

import socket


def _bound(port: int) -> socket.socket | None:
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        s.bind(("127.0.0.1", port))
    except OSError:
        s.close()
        return None
    return s


def free_port() -> int:
    """A loopback port no socket holds now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_port_pair() -> int:
    """A port p with p and p + 1 both free now (a publisher and its clock server)."""
    for _ in range(64):
        first = _bound(0)
        assert first is not None
        port = int(first.getsockname()[1])
        second = _bound(port + 1) if port < 65535 else None
        first.close()
        if second is not None:
            second.close()
            return port
    raise RuntimeError("no two adjacent free loopback ports in 64 tries")


def endpoint(port: int) -> str:
    return f"tcp://127.0.0.1:{port}"
