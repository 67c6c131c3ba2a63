"""CURVE with an allow-list, on loopback: who may read, inject, answer clocks, and under which id.

Each party has its own ZeroMQ context (its own ZAP handler), as separate processes would. A
stranger's zero is only asserted after the trusted party has received what was sent meanwhile."""

import threading

import pytest
import zmq

from gazelink.protocol import codec
from gazelink.protocol.messages import Eyes, BlinkEvent, GazeState, Hello, TrackingState
from gazelink.protocol.transport import (ClockClient, ClockServer, Hub, Peer, Publisher, Security, Subscriber,
                                         curve_keypair)


def gaze(seq: int, site: str = "a") -> bytes:
    return codec.encode_frame(site, GazeState((0.0, 1.0, 0.5), 1.0, 1.0, 1.0, TrackingState.TRACKING, "", 0), seq, seq)


def hello(site: str) -> bytes:
    return codec.encode_frame(site, Hello(site, site, 1, "south"), 0, 0)


@pytest.fixture
def parties():
    keys = {name: curve_keypair() for name in ("a", "b", "c", "hub", "stranger")}
    contexts = {name: zmq.Context() for name in keys}
    yield keys, contexts
    for ctx in contexts.values():
        ctx.destroy(linger=0)


def security(keys, me, *trusted):
    return Security(keys[me], {t: keys[t].public for t in trusted}, me)


def pump(until, send, sub_polls, rounds=400):
    """Send and poll until `until()` holds (a bounded number of rounds, not a clock)."""
    for _ in range(rounds):
        send()
        for sub, got in sub_polls:
            got.extend(codec.decode_frame(r.data) for r in sub.poll(5))
        if until():
            return
    raise AssertionError("condition never met")


def test_only_trusted_subscribers_read_a_sender(parties):
    keys, ctx = parties
    pub = Publisher("tcp://127.0.0.1:*", security=security(keys, "a", "b"), context=ctx["a"])
    friend = Subscriber([Peer(pub.endpoint, keys["a"].public, "a")], security=security(keys, "b", "a"),
                        context=ctx["b"])
    stranger = Subscriber([Peer(pub.endpoint, keys["a"].public, "a")], security=security(keys, "stranger", "a"),
                          context=ctx["stranger"])
    friend.follow("a")
    stranger.follow("a")
    got, stolen = [], []
    pump(lambda: sum(f.packet.type.name == "HELLO" for f in got) >= 20,
         lambda: pub.send(hello("a")), [(friend, got), (stranger, stolen)])
    assert stolen == []
    for s in (friend, stranger, pub):
        s.close()


def test_a_trusted_peer_cannot_publish_under_another_sites_id(parties):
    keys, ctx = parties
    pub_b = Publisher("tcp://127.0.0.1:*", security=security(keys, "b", "c"), context=ctx["b"])
    sub = Subscriber([Peer(pub_b.endpoint, keys["b"].public, "b")], security=security(keys, "c", "b"),
                     context=ctx["c"])
    sub.follow("a")
    sub.follow("b")
    got = []

    def send():
        pub_b.send(hello("a"))
        pub_b.send(codec.encode_frame("a", BlinkEvent(1, 100, Eyes.BOTH, 1), 1, 1))
        pub_b.send(hello("b"))

    pump(lambda: sum(f.site_id == "b" for f in got) >= 10 and sub.forged >= 10, send, [(sub, got)])
    assert {f.site_id for f in got} == {"b"}
    sub.close()
    pub_b.close()


def test_clock_answers_only_from_the_real_sender_and_only_to_trusted_sites(parties):
    keys, ctx = parties
    real = ClockServer("tcp://127.0.0.1:*", security=security(keys, "a", "b", "c"), context=ctx["a"])
    forged = ClockServer("tcp://127.0.0.1:*", clock=lambda: 10**18, context=ctx["stranger"],
                         security=Security(keys["stranger"], {"b": keys["b"].public}, "stranger"))
    honest = ClockClient(real.endpoint, "b", server_key=keys["a"].public, security=security(keys, "b", "a"),
                         context=ctx["b"])
    fooled = ClockClient(forged.endpoint, "b", server_key=keys["a"].public, security=security(keys, "b", "a"),
                         context=ctx["b"])
    stranger = ClockClient(real.endpoint, "stranger", server_key=keys["a"].public,
                           security=Security(keys["stranger"], {}, "stranger"), context=ctx["stranger"])
    liar = ClockClient(real.endpoint, "b", server_key=keys["a"].public, security=security(keys, "c", "a"),
                       context=ctx["c"])  # trusted as c, probing as b
    samples, forged_samples, stolen, lies = [], [], [], []
    for _ in range(400):
        for client in (honest, fooled, stranger, liar):
            client.probe()
        real.serve(5)
        forged.serve(0)
        samples += honest.collect(1)
        forged_samples += fooled.collect(0)
        stolen += stranger.collect(0)
        lies += liar.collect(0)
        if len(samples) >= 20 and real.rejected >= 5:
            break
    assert len(samples) >= 20 and forged_samples == [] and stolen == [] and lies == []
    assert forged.answered == 0 and real.rejected >= 5
    for s in (honest, fooled, stranger, liar, real, forged):
        s.close()


def test_hub_forwards_trusted_sites_under_their_own_ids_only(parties):
    keys, ctx = parties
    hub = Hub("tcp://127.0.0.1:*", "tcp://127.0.0.1:*", security=security(keys, "hub", "a", "b", "c"),
              context=ctx["hub"])
    stop = threading.Event()
    thread = threading.Thread(target=hub.run, args=(stop.is_set, 10))
    thread.start()
    try:
        pub_a = Publisher(hub.xsub, bind=False, server_key=keys["hub"].public, security=security(keys, "a", "hub"),
                          context=ctx["a"])
        pub_b = Publisher(hub.xsub, bind=False, server_key=keys["hub"].public, security=security(keys, "b", "hub"),
                          context=ctx["b"])
        intruder = Publisher(hub.xsub, bind=False, server_key=keys["hub"].public,
                             security=Security(keys["stranger"], {}, "stranger"), context=ctx["stranger"])
        viewer = Subscriber([Peer(hub.xpub, keys["hub"].public)], security=security(keys, "c", "hub"), context=ctx["c"])
        eavesdropper = Subscriber([Peer(hub.xpub, keys["hub"].public)], context=ctx["stranger"],
                                  security=Security(keys["stranger"], {}, "stranger"))
        for s in (viewer, eavesdropper):
            s.follow("a")
        got, stolen = [], []

        def send():
            pub_a.send(gaze(1))
            pub_a.send(hello("a"))
            pub_b.send(gaze(999, "a"))  # b posing as a
            pub_b.send(hello("b"))
            intruder.send(gaze(666, "a"))
            pub_a.send(hello("a") + b"\0" * 2000)  # oversized

        pump(lambda: hub.dropped["wrong_site"] >= 5 and hub.dropped["oversized"] >= 5
             and sum(f.site_id == "b" for f in got) >= 5 and sum(f.packet.type.name == "GAZE" for f in got) >= 1,
             send, [(viewer, got), (eavesdropper, stolen)])
        assert {f.packet.seq for f in got if f.packet.type.name == "GAZE"} == {1}
        assert stolen == []
        for s in (pub_a, pub_b, intruder, viewer, eavesdropper):
            s.close()
    finally:
        stop.set()
        thread.join()
        hub.close()


def test_a_subscriber_says_why_its_connection_fails(parties, caplog):
    keys, ctx = parties
    pub = Publisher("tcp://127.0.0.1:*", security=security(keys, "a", "c"), context=ctx["a"])  # b not trusted
    impostor = Publisher("tcp://127.0.0.1:*", security=security(keys, "stranger", "b"), context=ctx["stranger"])
    sub = Subscriber([Peer(pub.endpoint, keys["a"].public, "a"), Peer(impostor.endpoint, keys["a"].public, "a")],
                     security=security(keys, "b", "a"), context=ctx["b"])
    with caplog.at_level("WARNING", "gazelink.protocol.transport"):
        for _ in range(400):
            sub.poll(5)
            if sub.handshakes.log.total >= 2:
                break
    messages = [r.getMessage() for r in caplog.records]
    assert any(m.startswith(f"{pub.endpoint} refused this site's key") for m in messages), messages
    assert any(m.startswith(f"{impostor.endpoint} did not prove the key trusted for site a") for m in messages)
    for s in (sub, pub, impostor):
        s.close()
