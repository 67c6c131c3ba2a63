"""Fixtures the command tests share."""

from collections.abc import Iterator

import pytest

from tests.support.netns import Lan


@pytest.fixture
def lan(request: pytest.FixtureRequest) -> Iterator[Lan]:
    """Machines on one LAN (network namespaces), torn down after the test; skipped with the
    reason where namespaces cannot be made here."""
    why = Lan.unavailable()
    if why:
        pytest.skip(why)
    net = Lan(request.node.name[5:11])
    yield net
    net.close()
