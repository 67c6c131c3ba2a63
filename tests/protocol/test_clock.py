import threading
import time

import pytest

from gazelink.protocol.clock import ClockOffsetEstimator, ClockSample
from gazelink.protocol.transport import ClockClient, ClockServer


def test_sample_arithmetic():
    # server is 1000 ns ahead; 100 ns each way; server holds the request 50 ns
    s = ClockSample(t1_ns=0, t2_ns=1100, t3_ns=1150, t4_ns=250)
    assert s.offset_ns == 1000 and s.delay_ns == 200


def test_estimator_trusts_lowest_delay_samples():
    est = ClockOffsetEstimator(window=16, best=2)
    offset = 5_000
    # queued replies (asymmetric delay) bias the offset; symmetric fast ones do not
    for i, extra in enumerate([0, 40_000, 90_000, 0, 70_000, 20_000]):
        t1 = i * 1_000_000
        t2 = t1 + 100 + offset
        t3 = t2 + 10
        t4 = t3 - offset + 100 + extra
        est.add(ClockSample(t1, t2, t3, t4))
    assert est.offset_ns == pytest.approx(offset, abs=1)
    assert est.uncertainty_ns == pytest.approx(100)


def test_estimator_ignores_impossible_samples_and_starts_at_zero():
    est = ClockOffsetEstimator()
    assert est.offset_ns == 0.0 and not est.ready
    est.add(ClockSample(100, 0, 0, 50))  # t4 before t1 with no server time
    assert not est.ready


def test_offset_over_real_sockets_matches_injected_offset():
    injected = 3_217_000_000  # the sender's clock is 3.217 s ahead
    server = ClockServer("tcp://127.0.0.1:*", clock=lambda: time.monotonic_ns() + injected)
    client = ClockClient(server.endpoint, "b")
    est = ClockOffsetEstimator()
    try:
        probes = 0
        while len(est._samples) < 20:
            probes += 1  # a server that never answers fails here, it does not hang the run
            assert probes <= 1000, f"only {len(est._samples)} answers to {probes - 1} probes"
            client.probe()
            for _ in range(100):
                server.serve(timeout_ms=5)
                samples = client.collect(timeout_ms=5)
                if samples:
                    break
            for s in samples:
                est.add(s)
    finally:
        client.close()
        server.close()
    assert abs(est.offset_ns - injected) <= est.uncertainty_ns + 50_000
    assert server.answered >= 20


def test_an_exchange_gives_way_when_something_more_urgent_waits_and_only_then():
    # a server nobody serves: its answer never comes, so only giving way ends the wait early
    # (the long timeout is a hang guard: a give_way that is never asked would sit it out)
    silent = ClockServer("tcp://127.0.0.1:*")
    client = ClockClient(silent.endpoint, "b")
    asked: list[int] = []

    def urgent_on_the_third_ask() -> bool:
        asked.append(1)
        return len(asked) >= 3

    try:
        assert client.exchange(timeout_ms=600_000, give_way=urgent_on_the_third_ask) == []
        assert client.gave_way == 1 and len(asked) == 3
    finally:
        client.close()
        silent.close()
    # answered exchanges, asked to give way never, do not count as given way
    server = ClockServer("tcp://127.0.0.1:*")
    client = ClockClient(server.endpoint, "b")
    done = threading.Event()
    serving = threading.Thread(target=lambda: [server.serve(timeout_ms=5) for _ in iter(done.is_set, True)])
    serving.start()
    try:
        samples: list = []
        for _ in range(1000):  # the first probes may go before the link is up
            samples = client.exchange(timeout_ms=50, give_way=lambda: False)
            if samples:
                break
        assert len(samples) == 1 and client.gave_way == 0
    finally:
        done.set()
        serving.join()
        client.close()
        server.close()
