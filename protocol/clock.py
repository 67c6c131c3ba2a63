"""NTP-style clock-offset estimation between a receiver and a remote sender.

The receiver (client) stamps t1 when it sends a probe and t4 when the answer arrives; the
sender (server) stamps t2 on receipt and t3 on reply. Pure arithmetic, no I/O; clocks are
injected by the caller.
"""

from __future__ import annotations

import statistics
from collections import deque
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class ClockSample:
    t1_ns: int  # client send (client clock)
    t2_ns: int  # server receive (server clock)
    t3_ns: int  # server send (server clock)
    t4_ns: int  # client receive (client clock)

    @property
    def offset_ns(self) -> float:
        """Server clock minus client clock, assuming symmetric paths."""
        return ((self.t2_ns - self.t1_ns) + (self.t3_ns - self.t4_ns)) / 2

    @property
    def delay_ns(self) -> int:
        """Round-trip time spent on the network (server processing removed)."""
        return (self.t4_ns - self.t1_ns) - (self.t3_ns - self.t2_ns)


class ClockOffsetEstimator:
    """Keeps the last `window` samples and trusts the `best` with the lowest delay.

    A sample delayed by queueing on one leg is biased by half that delay; the lowest-delay
    samples are the least biased, which is why NTP filters the same way.
    """

    def __init__(self, window: int = 32, best: int = 4) -> None:
        if not 1 <= best <= window:
            raise ValueError("need 1 <= best <= window")
        self._samples: deque[ClockSample] = deque(maxlen=window)
        self._best = best

    def add(self, sample: ClockSample) -> None:
        if sample.delay_ns < 0:
            return  # impossible round trip: a clock stepped; ignore the sample
        self._samples.append(sample)

    @property
    def ready(self) -> bool:
        return bool(self._samples)

    @property
    def offset_ns(self) -> float:
        """Estimated remote-minus-local offset; 0 until a sample has arrived."""
        if not self._samples:
            return 0.0
        best = sorted(self._samples, key=lambda s: s.delay_ns)[: self._best]
        return statistics.median(s.offset_ns for s in best)

    @property
    def uncertainty_ns(self) -> float:
        """Half the lowest round-trip delay: the offset's error bound for asymmetric paths."""
        if not self._samples:
            return float("inf")
        return min(s.delay_ns for s in self._samples) / 2

    def to_local_ns(self, remote_ns: int) -> float:
        return remote_ns - self.offset_ns
