from __future__ import annotations

import socket
import time
from collections.abc import Callable
from itertools import pairwise

import zmq

from gazelink.protocol import codec
from gazelink.protocol.messages import BlinkEvent, Eyes, GazeState, Hello, TrackingState
from gazelink.protocol import transport
from gazelink.protocol.transport import Publisher, Subscriber, Tap


def gaze(i: int) -> GazeState:
    return GazeState((0.0, 1.0, float(i) / 100), 1.0, 1.0, 1.0, TrackingState.TRACKING, "", 0)


def _wait_joined(pub, sub, site):
    """PUB/SUB joins asynchronously: publish hellos until one arrives."""
    for _ in range(200):
        pub.send(codec.encode_frame(site, Hello(site, "x", 1, "south"), 0, 0))
        if any(codec.decode_frame(r.data).packet.type.name == "HELLO" for r in sub.poll(10)):
            return
    raise AssertionError("subscriber never joined")


def _wait_state_joined(pub, sub, site):
    """The state sockets subscribe on their own: publish gaze until one arrives, then drain."""
    _wait_joined(pub, sub, site)
    for _ in range(2000):
        pub.send(codec.encode_frame(site, gaze(99), 0, 0))
        if any(codec.decode_frame(r.data).packet.type.name == "GAZE" for r in sub.poll(10)):
            while sub.poll(20):
                pass
            return
    raise AssertionError("the state subscription never joined")


def _poll_until(sub, done, what):
    """Frames polled until `done(frames)` holds (each poll drains what has arrived)."""
    frames = []
    for _ in range(2000):
        frames += [codec.decode_frame(r.data) for r in sub.poll(10)]
        if done(frames):
            return frames
    raise AssertionError(f"never got {what}: {frames}")


def test_state_is_conflated_and_blinks_are_not():
    pub = Publisher("tcp://127.0.0.1:*")
    sub = Subscriber([pub.endpoint])
    sub.follow("a")
    try:
        _wait_state_joined(pub, sub, "a")
        for i in range(50):
            pub.send(codec.encode_frame("a", gaze(i), i, i))
            if i % 10 == 0:
                pub.send(codec.encode_frame("a", BlinkEvent(i, 200, Eyes.BOTH, i // 10 + 1), i, i))
        polls = []

        def newest_and_all_events(frames):
            polls.append(sum(f.packet.type.name == "GAZE" for f in frames))
            got = [f.packet for f in frames]
            return any(p.type.name == "GAZE" and p.seq == 49 for p in got) and \
                sum(p.type.name == "BLINK" for p in got) == 5

        frames = _poll_until(sub, newest_and_all_events, "gaze 49 and five blinks")
    finally:
        sub.close()
        pub.close()
    gazes = [f.packet.seq for f in frames if f.packet.type.name == "GAZE"]
    blinks = [f.packet.body.blink_count for f in frames if f.packet.type.name == "BLINK"]
    # conflated: a poll never hands over more than the newest gaze, and the newest comes last
    assert polls[0] <= 1 and all(b - a <= 1 for a, b in pairwise(polls))
    assert gazes[-1] == 49 and gazes == sorted(gazes)
    assert len(gazes) < 10
    assert blinks == [1, 2, 3, 4, 5]  # every event, in order


def test_waiting_says_a_frame_has_come_without_taking_it():
    pub = Publisher("tcp://127.0.0.1:*")
    sub = Subscriber([pub.endpoint])
    sub.follow("a")
    try:
        assert not sub.waiting()  # nothing was ever sent
        _wait_state_joined(pub, sub, "a")
        pub.send(codec.encode_frame("a", gaze(7), 7, 7))
        for _ in range(100_000):  # a hang guard, not a limit: it comes in well under a millisecond
            if sub.waiting():
                break
            time.sleep(0.001)
        assert sub.waiting()  # asking again takes nothing
        got = [codec.decode_frame(r.data).packet for r in sub.poll(0)]
        assert [p.seq for p in got if p.type.name == "GAZE"] == [7]  # (a late hello may come too)
    finally:
        sub.close()
        pub.close()


def test_subscriber_ignores_sites_it_does_not_follow_for_state():
    pub = Publisher("tcp://127.0.0.1:*")
    sub = Subscriber([pub.endpoint])
    sub.follow("a")
    try:
        _wait_state_joined(pub, sub, "a")
        pub.send(codec.encode_frame("c", gaze(1), 1, 1))
        pub.send(codec.encode_frame("a", gaze(2), 2, 2))
        frames = _poll_until(sub, lambda fs: any(f.packet.seq == 2 for f in fs), "site a's gaze")
        sites = {f.site_id for f in frames}
    finally:
        sub.close()
        pub.close()
    assert sites == {"a"}


def test_works_through_a_zmq_proxy():
    ctx = zmq.Context.instance()
    xsub, xpub = ctx.socket(zmq.XSUB), ctx.socket(zmq.XPUB)
    xsub.bind("tcp://127.0.0.1:*")
    xpub.bind("tcp://127.0.0.1:*")
    poller = zmq.Poller()
    poller.register(xsub, zmq.POLLIN)
    poller.register(xpub, zmq.POLLIN)
    pub = Publisher(xsub.getsockopt_string(zmq.LAST_ENDPOINT), bind=False)
    tap = Tap([xpub.getsockopt_string(zmq.LAST_ENDPOINT)])
    got = []
    try:
        for i in range(400):
            pub.send(codec.encode_frame("a", gaze(i % 50), i, i))
            for sock, _ in poller.poll(5):  # a hand-driven proxy so the test stays single-threaded
                other = xpub if sock is xsub else xsub
                other.send_multipart(sock.recv_multipart())
            got += tap.poll(0)
            if len(got) > 5:
                break
    finally:
        for s in (pub, tap):
            s.close()
        xsub.close(0)
        xpub.close(0)
    assert len(got) > 5
    assert codec.decode_frame(got[-1].data).site_id == "a"


def test_curve_encrypted_stream_needs_the_server_key():
    from gazelink.protocol.transport import curve_keypair

    keys = curve_keypair()
    pub = Publisher("tcp://127.0.0.1:*", curve=keys)
    good = Subscriber([pub.endpoint], curve_server_key=keys.public)
    plain = Subscriber([pub.endpoint])
    try:
        _wait_joined(pub, good, "a")
        for _ in range(20):
            pub.send(codec.encode_frame("a", Hello("a", "x", 1, "south"), 0, 0))
        time.sleep(0.1)
        assert plain.poll(50) == []  # a subscriber without the key gets nothing
    finally:
        for s in (good, plain, pub):
            s.close()


def test_proxy_forwards_subscriptions_up_and_frames_down():
    import threading

    from gazelink.protocol.transport import Proxy

    proxy = Proxy("tcp://127.0.0.1:*", "tcp://127.0.0.1:*")
    stop = threading.Event()
    thread = threading.Thread(target=proxy.run, args=(stop.is_set,), daemon=True)
    thread.start()
    pub_a = Publisher(proxy.xsub, bind=False)
    pub_b = Publisher(proxy.xsub, bind=False)
    sub = Subscriber([proxy.xpub])
    sub.follow("a")
    sub.follow("b")
    try:
        sites = set()
        for i in range(200):
            pub_a.send(codec.encode_frame("a", gaze(i % 50), i, i))
            pub_b.send(codec.encode_frame("b", gaze(i % 50), i, i))
            sites |= {codec.decode_frame(r.data).site_id for r in sub.poll(5)}
            if sites == {"a", "b"}:
                break
    finally:
        stop.set()
        thread.join(timeout=5)
        for s in (pub_a, pub_b, sub, proxy):
            s.close()
    assert sites == {"a", "b"} and proxy.forwarded > 0


def test_oversized_frames_on_one_blink_topic_do_not_silence_the_other_sites():
    """One peer (here: through the same endpoint, as through a hub) sends 70 kB frames on a blink
    topic; every hello and blink of the followed site still arrives."""
    from gazelink.protocol.transport import MAX_ZMQ_MESSAGE

    pub = Publisher("tcp://127.0.0.1:*")
    sub = Subscriber([pub.endpoint])
    sub.follow("b")
    huge = b"blink.evil\x00" + b"\x00" * (MAX_ZMQ_MESSAGE + 5_000)
    rounds = 50
    try:
        joined: set[str] = set()
        for _ in range(300):  # both subscriptions reach the publisher
            pub.send(codec.encode_frame("b", Hello("b", "B", 1, "south"), 0, 0))
            pub.send(codec.encode_frame("b", BlinkEvent(0, 200, Eyes.BOTH, 1), 0, 0))
            joined |= {codec.decode_frame(r.data).packet.type.name for r in sub.poll(10)}
            if joined == {"HELLO", "BLINK"}:
                break
        while sub.poll(10):
            pass
        for i in range(rounds):
            pub.send(huge)
            pub.send(codec.encode_frame("b", Hello("b", "B", 1, "south"), i, i))
            pub.send(huge)
            pub.send(codec.encode_frame("b", BlinkEvent(i, 200, Eyes.BOTH, i + 2), i, i))
        got: list[str] = []
        for _ in range(300):  # until all of them have come (a bounded number of reads)
            got += [codec.decode_frame(r.data).packet.type.name for r in sub.poll(10)]
            if len(got) >= 2 * rounds:
                break
    finally:
        sub.close()
        pub.close()
    assert got.count("HELLO") == rounds and got.count("BLINK") == rounds


def test_a_flood_on_one_socket_is_read_a_bounded_batch_at_a_time(monkeypatch):
    from gazelink.protocol import transport

    budget, sent = 16, 100  # within the publisher's queue (PUB_HWM), so all of them arrive
    monkeypatch.setattr(transport, "POLL_BUDGET", budget, raising=False)
    pub = Publisher("tcp://127.0.0.1:*")
    sub = Subscriber([pub.endpoint])
    sub.follow("b")
    batches = []
    try:
        _wait_joined(pub, sub, "b")
        for i in range(sent):
            pub.send(codec.encode_frame("b", Hello("b", "B", 1, "south"), i, i))
        total = 0
        for _ in range(1000):  # until all of them have come (a bounded number of reads)
            batch = sub.poll(10)
            batches.append(len(batch))
            total += len(batch)
            if total >= sent:
                break
    finally:
        sub.close()
        pub.close()
    assert max(batches) <= budget and sum(batches) >= sent


def test_a_link_to_a_peer_already_listening_is_seen_connected():
    """The link is watched from before it dials: a connection made at once (the peer was there)
    is not missed, so the status says connected once frames come."""
    from gazelink.protocol.transport import LinkState

    pub = Publisher("tcp://127.0.0.1:*")
    sub = Subscriber([pub.endpoint])
    try:
        _wait_joined(pub, sub, "a")
        sub.poll(0)  # the monitor's events queued before the frame came are in by now
        link = sub.links()[pub.endpoint]
        assert link.state is LinkState.CONNECTED and link.connects == 1 and link.retries == 0, link
        assert len(sub.connected_at(pub.endpoint)) == 1
    finally:
        sub.close()
        pub.close()


def test_a_peer_that_is_not_there_is_retried_with_a_growing_backoff_and_its_link_says_so():
    """The subscriber's link to a peer: retrying while nothing listens, each wait twice the last
    up to the cap; connected once a publisher binds there; retrying from the first wait again once
    it is gone. The retry times are on the subscriber's (injected) clock. (One poll may bring
    several retries on a loaded machine: the wait is checked against the count of tries.)"""
    import socket

    from gazelink.protocol.transport import RECONNECT_MAX_MS, RECONNECT_MS, LinkState

    def backoff(tries: int) -> int:
        return min(RECONNECT_MS * 2 ** (tries - 1), RECONNECT_MAX_MS)

    def retrying_until(sub, ep, now, done):
        seen = []
        while True:
            sub.poll(20)
            link = sub.links()[ep]
            if link.state is LinkState.RETRYING and link.retry_ms is not None and link.retries not in seen:
                assert link.retry_ms == backoff(link.retries), link
                # stamped by this poll (the clock moves only between polls): its time plus the wait
                assert link.retry_at_ns == now[0] + link.retry_ms * 1_000_000, link
                seen.append(link.retries)
                if done(link):
                    return seen
            now[0] += 1_000_000

    holder = socket.socket()  # bound, not listening: a dial is refused at once, and no one takes the port
    holder.bind(("127.0.0.1", 0))
    ep = f"tcp://127.0.0.1:{holder.getsockname()[1]}"
    now = [0]
    sub = Subscriber([ep], clock=lambda: now[0])
    try:
        assert sub.links()[ep].state is LinkState.CONNECTING
        seen = retrying_until(sub, ep, now, lambda link: link.retry_ms == RECONNECT_MAX_MS)
        capped_at = next(k for k in range(1, 64) if backoff(k) == RECONNECT_MAX_MS)  # 100, 200, 400 ms
        assert RECONNECT_MAX_MS > RECONNECT_MS and seen == sorted(seen) and seen[-1] >= capped_at > 2
        holder.close()
        pub = Publisher(ep)
        while sub.links()[ep].state is not LinkState.CONNECTED:
            sub.poll(20)
        assert sub.links()[ep].retry_at_ns is None and sub.links()[ep].retries == 0
        pub.close()
        # a fresh loss starts from the first wait: the first try after it waits RECONNECT_MS
        retrying_until(sub, ep, now, lambda link: True)
    finally:
        sub.close()
        holder.close()


def _drop_a_subscriber_then_meet_on_its_context(monkeypatch, drops: int,
                                                first: Callable[[Subscriber], None]) -> None:
    """A subscriber whose peer drops it `drops` times (each drop: connected, disconnected,
    retried, a failed handshake: four link events), after `first` was done to it; then a fresh
    publisher and subscriber on the same context must still meet. The context is the test's
    own: were its I/O thread blocked, no other test would be."""
    monkeypatch.setattr(transport, "RECONNECT_MS", 1)
    monkeypatch.setattr(transport, "RECONNECT_MAX_MS", 1)
    ctx = zmq.Context()
    flapper = socket.socket()
    flapper.bind(("127.0.0.1", 0))
    flapper.listen(64)
    flapper.settimeout(30)  # a hang guard only: each accept waits on the subscriber's redial
    dropped = Subscriber([f"tcp://127.0.0.1:{flapper.getsockname()[1]}"], context=ctx)
    pub = sub = None
    healthy = False
    try:
        first(dropped)
        for _ in range(drops):  # each redial comes after the I/O thread sent the last drop's events
            conn, _ = flapper.accept()
            conn.close()
        pub = Publisher("tcp://127.0.0.1:*", context=ctx)
        sub = Subscriber([pub.endpoint], context=ctx)
        _wait_joined(pub, sub, "a")
        healthy = True
    finally:
        for s in (sub, pub, dropped):
            if s is not None:
                s.close()
        flapper.close()
        if healthy:  # a blocked I/O thread would hang the context's destroy too
            ctx.destroy(linger=0)


def test_a_subscriber_nobody_polls_never_silences_the_other_sockets(monkeypatch):
    """libzmq sends a socket's monitor events from its context's I/O thread and blocks that
    thread when the monitor's pipe is full: a subscriber nobody polls piles up link events
    (some 6000 here, against the 1000 a monitor pipe holds by default)."""
    _drop_a_subscriber_then_meet_on_its_context(monkeypatch, 1500, first=lambda sub: None)


def test_closing_the_link_monitors_before_their_sockets_never_silences_the_context(monkeypatch):
    """libzmq sends a monitor event with a blocking send: once a monitor's reader is closed, the
    next event of the socket it watches (a redial, a close while connecting) blocks the
    context's I/O thread for good. `Subscriber.close` closes the monitors first and the
    sockets after, so the sockets must be able to go on making events in between."""
    _drop_a_subscriber_then_meet_on_its_context(monkeypatch, 50, first=lambda sub: sub.handshakes.close())
