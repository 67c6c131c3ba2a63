"""What a process publishes on a ZeroMQ endpoint, for tests that run the CLI over real sockets."""

from __future__ import annotations

import subprocess
import time

from gazelink.protocol.transport import Received, Tap


def capture(endpoint: str, proc: subprocess.Popen, timeout: float = 60,
            tap: Tap | None = None) -> tuple[list[Received], str, int]:
    """Everything published on `endpoint` until `proc` exits (and a little after): the messages,
    its stderr and its exit code. Pass a `tap` opened before `proc` started to miss nothing of
    its first messages."""
    tap = tap or Tap([endpoint])
    got: list[Received] = []
    deadline = time.monotonic() + timeout
    try:
        while proc.poll() is None and time.monotonic() < deadline:
            got += tap.poll(timeout_ms=50)
        got += tap.poll(timeout_ms=200)
    finally:
        tap.close()
    _, err = proc.communicate(timeout=10)
    return got, err, proc.returncode
