"""The impairing relay keeps TCP's promises (order, every byte) while delaying and stalling."""

import socket
import threading
import time

import pytest

from gazelink.relay import Impairment, Relay


def echo_server() -> tuple[socket.socket, tuple[str, int]]:
    server = socket.create_server(("127.0.0.1", 0))

    def serve():
        conn, _ = server.accept()
        with conn:
            while data := conn.recv(65536):
                conn.sendall(data)

    threading.Thread(target=serve, daemon=True).start()
    return server, server.getsockname()


def round_trips(imp: Impairment, n: int) -> tuple[list[float], bytes, Relay]:
    server, target = echo_server()
    relay = Relay(("127.0.0.1", 0), target, imp, seed=1).start()
    rtts, received = [], b""
    with socket.create_connection(relay.address) as sock:
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        for i in range(n):
            msg = f"{i:06d};".encode()
            t0 = time.monotonic()
            sock.sendall(msg)
            got = b""
            while len(got) < len(msg):
                got += sock.recv(65536)
            rtts.append(time.monotonic() - t0)
            received += got
    relay.close()
    server.close()
    return rtts, received, relay


def test_every_byte_in_order_and_never_sooner_than_the_delay():
    rtts, received, relay = round_trips(Impairment(delay_s=0.02, jitter_s=0.01), 30)
    assert received == b"".join(f"{i:06d};".encode() for i in range(30))
    assert min(rtts) >= 2 * (0.02 - 0.01)  # two ways, each at least delay - jitter
    assert relay.stats.stalls == 0


def test_loss_is_a_stall_of_the_stream_not_a_gap():
    rtts, received, relay = round_trips(Impairment(delay_s=0.0, loss=1.0, stall_s=0.05), 5)
    assert received == b"".join(f"{i:06d};".encode() for i in range(5))
    assert min(rtts) >= 2 * 0.05 and relay.stats.stalls == 10


def test_impossible_settings_are_refused():
    with pytest.raises(ValueError):
        Impairment(delay_s=0.01, jitter_s=0.02)
    with pytest.raises(ValueError):
        Impairment(loss=1.5)
