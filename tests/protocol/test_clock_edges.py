"""The clock-offset estimator at its edges: defaults, bounds, the median of the best and the
conversion's sign (each one a mutant its other tests let through, bench/mutation.sh)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from gazelink.protocol.clock import ClockOffsetEstimator, ClockSample


def sample(offset_ns: int, delay_ns: int, t1_ns: int = 1_000_000) -> ClockSample:
    """A probe sent at t1 whose answer shows `offset_ns` (server minus client) and `delay_ns`."""
    t2 = t1_ns + offset_ns + delay_ns // 2
    t3 = t2 + 10_000  # 10 µs in the server, not counted as delay
    return ClockSample(t1_ns, t2, t3, t1_ns + delay_ns + 10_000)


def test_the_sample_helper_means_what_it_says():
    s = sample(5_000, 300)
    assert s.offset_ns == 5_000 and s.delay_ns == 300


def test_a_sample_is_frozen_and_slotted():
    s = sample(0, 100)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.t1_ns = 5  # type: ignore[misc]
    assert not hasattr(s, "__dict__")


def test_the_offset_is_the_median_of_the_best_not_their_mean():
    est = ClockOffsetEstimator(window=8, best=3)
    for offset, delay in ((0, 100), (0, 110), (900, 120), (50_000, 5_000)):
        est.add(sample(offset, delay))
    assert est.offset_ns == 0  # median of 0, 0, 900 (their mean would be 300)


def test_by_default_the_four_lowest_delays_of_the_last_32_count():
    est = ClockOffsetEstimator()
    for offset, delay in ((100, 10), (200, 12), (300, 14), (400, 16), (10_000, 18)):
        est.add(sample(offset, delay))
    assert est.offset_ns == 250  # median of the four best: 100..400; with five it would be 300
    est = ClockOffsetEstimator()
    est.add(sample(7_000, 2))  # the best sample, then 32 newer ones push it out of the window
    for _ in range(32):
        est.add(sample(3_000, 500))
    assert est.offset_ns == 3_000 and est.uncertainty_ns == 250


@pytest.mark.parametrize("window,best", [(1, 1), (4, 4), (4, 1)])
def test_best_may_be_one_or_the_whole_window(window, best):
    est = ClockOffsetEstimator(window=window, best=best)
    est.add(sample(42, 100))
    assert est.offset_ns == 42


@pytest.mark.parametrize("window,best", [(4, 0), (4, 5), (0, 1)])
def test_best_outside_one_to_window_is_refused(window, best):
    with pytest.raises(ValueError, match=r"^need 1 <= best <= window$"):
        ClockOffsetEstimator(window=window, best=best)


def test_a_zero_delay_sample_counts_and_a_negative_one_does_not():
    est = ClockOffsetEstimator()
    est.add(ClockSample(0, 10, 20, 5))  # stepped clock: t4 - t1 < t3 - t2
    assert not est.ready and est.offset_ns == 0.0
    est.add(ClockSample(0, 500, 600, 100))  # delay exactly 0, offset 500
    assert est.ready and est.offset_ns == 500 and est.uncertainty_ns == 0


def test_before_any_sample_the_uncertainty_is_infinite():
    assert ClockOffsetEstimator().uncertainty_ns == math.inf


def test_a_remote_time_becomes_local_by_taking_the_offset_off():
    est = ClockOffsetEstimator()
    est.add(sample(2_000_000, 200))  # the server runs 2 ms ahead
    assert est.to_local_ns(10_000_000) == 8_000_000
