"""transport.bind_pair: a publisher and its clock on the next port, bound as a held pair; with a
port the OS chooses, a taken next port makes it let both go and choose again (real sockets)."""

from __future__ import annotations

import errno
import socket

import pytest

from gazelink.protocol.transport import (ClockServer, Publisher, TransportError, any_port, bind_pair,
                                         clock_endpoint_for)


def port_of(endpoint: str) -> int:
    return int(endpoint.rpartition(":")[2])


def bindable(port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def test_port_zero_gives_a_held_pair_the_clock_on_the_next_port():
    pub, clock = bind_pair(Publisher, ClockServer, "tcp://127.0.0.1:0")
    try:
        assert port_of(pub.endpoint) != 0 and port_of(clock.endpoint) == port_of(pub.endpoint) + 1
        assert not bindable(port_of(pub.endpoint)) and not bindable(port_of(clock.endpoint))  # held, both
    finally:
        pub.close()
        clock.close()


def taken(port: int) -> list[socket.socket]:
    """`port` on loopback made taken: a socket of ours bound there, or none where another
    process has it already (taken all the same: the test must not depend on who holds it)."""
    sock = socket.socket()
    try:
        sock.bind(("127.0.0.1", port))
    except OSError as exc:
        sock.close()
        if exc.errno != errno.EADDRINUSE:
            raise
        return []
    return [sock]


def test_a_taken_next_port_lets_the_first_go_and_the_os_chooses_again():
    tried: list[Publisher] = []
    blockers: list[socket.socket] = []

    def first(endpoint: str) -> Publisher:
        pub = Publisher(endpoint)
        tried.append(pub)
        if len(tried) == 1:  # someone else takes the port after the first choice
            blockers.extend(taken(port_of(pub.endpoint) + 1))
        return pub

    try:
        pub, clock = bind_pair(first, ClockServer, "tcp://127.0.0.1:*")
        try:
            assert len(tried) == 2 and pub is tried[1]
            assert port_of(clock.endpoint) == port_of(pub.endpoint) + 1
            assert tried[0]._sock.closed and not pub._sock.closed  # the first choice was let go
        finally:
            pub.close()
            clock.close()
    finally:
        for b in blockers:
            b.close()


def test_a_fixed_port_whose_next_is_taken_is_one_error_naming_it_and_leaves_nothing_bound():
    held: list[socket.socket] = []
    try:
        while not held:  # a port the OS chooses whose next one we can hold too
            first_choice = socket.socket()
            first_choice.bind(("127.0.0.1", 0))
            port = first_choice.getsockname()[1]
            held = taken(port + 1) if port < 65535 else []
            first_choice.close()  # port is free, port + 1 is taken (by us)
        made: list[Publisher] = []

        def first(endpoint: str) -> Publisher:
            made.append(Publisher(endpoint))
            return made[-1]

        with pytest.raises(TransportError, match=f"cannot bind 'tcp://127.0.0.1:{port + 1}'"):
            bind_pair(first, ClockServer, f"tcp://127.0.0.1:{port}")
        # tried once, and closed again (ZeroMQ lets the port go in its I/O thread, a moment later)
        assert len(made) == 1 and made[0]._sock.closed
    finally:
        for s in held:
            s.close()


def test_giving_up_after_its_tries_says_so():
    def next_port_taken(endpoint: str) -> ClockServer:
        held = taken(port_of(endpoint))  # whatever the first choice was
        try:
            return ClockServer(endpoint)
        finally:
            for sock in held:
                sock.close()

    with pytest.raises(TransportError, match="after each of 3 ports the system chose"):
        bind_pair(Publisher, next_port_taken, "tcp://127.0.0.1:0", tries=3)


def test_which_endpoints_let_the_os_choose_and_which_have_a_next_port():
    assert any_port("tcp://127.0.0.1:0") and any_port("tcp://*:*") and not any_port("tcp://127.0.0.1:5551")
    assert not any_port("ipc:///tmp/x:0")
    assert clock_endpoint_for("tcp://*:5551") == "tcp://*:5552"
    for bad in ("tcp://127.0.0.1:0", "tcp://127.0.0.1:*", "tcp://127.0.0.1:65535", "ipc:///tmp/x:5"):
        with pytest.raises(ValueError):
            clock_endpoint_for(bad)
