"""The Pacer: a fresh state on arrival when the pace allows, faster input thinned to the rate."""

from __future__ import annotations

import statistics

from gazelink.interop.output import Pacer

MS = 1_000_000


def _run(p: Pacer, arrivals_ns: list[int], end_ns: int) -> dict[int, int]:
    """Poll every 1 ms; returns, per arrival that was sent, its delay to its first send."""
    first: dict[int, int] = {}
    newest, i = None, 0
    for t in range(0, end_ns, MS):
        while i < len(arrivals_ns) and arrivals_ns[i] <= t:
            newest = arrivals_ns[i]
            p.fresh()
            i += 1
        if newest is not None and p.due(t):
            p.sent(t)
            first.setdefault(newest, t - newest)
    return first


def test_input_at_the_rate_goes_out_on_arrival_despite_jitter():
    p = Pacer(60.0)
    arrivals = [5 * MS + i * p.period_ns + (1_500_000 if i % 2 else -1_500_000) for i in range(600)]
    delays = _run(p, arrivals, arrivals[-1] + 2 * MS)
    assert len(delays) == 600 and max(delays.values()) <= MS  # all of them, each within a poll (jitter ±1.5 ms)


def test_faster_input_is_thinned_to_the_rate_and_what_is_sent_is_not_delayed():
    p = Pacer(30.0)
    arrivals = [i * 16_666_667 for i in range(6000)]  # 100 s at 60 Hz
    delays = _run(p, arrivals, 100_000 * MS)
    assert 2970 <= len(delays) <= 3030
    assert statistics.median(delays.values()) <= MS


def test_an_unchanged_state_is_repeated_every_repeat_interval():
    p = Pacer(10.0)
    assert p.due(0)
    p.sent(0)
    assert not p.due(99 * MS) and p.due(100 * MS)
    p.fresh()
    assert not p.due(74 * MS) and p.due(75 * MS) is False  # first seen at 74 ms: too soon ...
    assert p.due(100 * MS)  # ... so it waits for the full period
    p.sent(100 * MS)
    p.fresh()
    assert p.due(175 * MS)  # first seen 75 ms after the last send: early enough
