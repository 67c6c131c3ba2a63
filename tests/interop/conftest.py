"""Interop tests: a real gazelink sender's sockets on loopback, and the other side's library.

liblsl reads its configuration when first used: `lsl_api.cfg` here keeps its discovery on this
machine (ResolveScope = machine, KnownPeers = 127.0.0.1, no IPv6), so the tests send nothing
beyond loopback.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

os.environ.setdefault("LSLAPICFG", str(Path(__file__).with_name("lsl_api.cfg")))

from tests.interop.helpers import Sender  # noqa: E402


@pytest.fixture
def sender() -> Iterator[Sender]:
    from gazelink.protocol.transport import ClockServer, Publisher

    pub = Publisher("tcp://127.0.0.1:*")
    server = ClockServer("tcp://127.0.0.1:*", clock=Sender.now)
    yield Sender(pub, server)
    pub.close()
    server.close()


@pytest.fixture
def unique_name() -> str:
    """An LSL stream name no other test (or machine user) has."""
    return f"gazelink-test-{uuid.uuid4().hex[:12]}"
