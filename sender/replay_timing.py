"""When a replayed recording's items are due: the one rule `gazelink replay` (recorded bytes,
by receive time) and `gazelink send --replay` (recorded messages, by capture time) both keep.

An item recorded `d` ns after its pass's first item is due `d / speed` ns after the pass
starts. With `loop`, the next pass starts one mean item spacing (scaled) after the previous
pass's last item, so the rhythm carries on across the seam (a single item: one second).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Generic, TypeVar

T = TypeVar("T")
S = 1_000_000_000
#: A loop starts its next lap this long after the last item when the recording has one item.
SINGLE_ITEM_LAP_NS = S


@dataclass(frozen=True, slots=True)
class Due(Generic[T]):
    """An item and the clock time it is due at; `lap_start_ns` is when its lap's first item
    is due and `origin_ns` that item's recorded time (together they map clock to recording time)."""

    at_ns: int
    item: T
    lap: int
    lap_start_ns: int
    origin_ns: int

    @property
    def record(self) -> T:  # what `gazelink replay` calls its items
        return self.item


def scaled(delta_ns: int, speed: float) -> int:
    return delta_ns if speed == 1.0 else round(delta_ns / speed)


def schedule(lap: Callable[[], Iterable[T]], start_ns: int, time_of: Callable[[T], int], *,
             speed: float = 1.0, loop: bool = False) -> Iterator[Due[T]]:
    """When each item is due. `lap()` gives the items of one pass in order, `time_of` an item's
    recorded time (monotonic ns of the recording)."""
    if speed <= 0:
        raise ValueError("speed must be > 0")
    lap_start = start_ns
    n = 0
    while True:
        first = last = 0
        count = 0
        for item in lap():
            t = time_of(item)
            if not count:
                first = last = t
            last = max(last, t)
            count += 1
            yield Due(lap_start + scaled(t - first, speed), item, n, lap_start, first)
        if not loop or not count:
            return
        span = last - first
        gap = max(1, span // (count - 1)) if count > 1 else SINGLE_ITEM_LAP_NS
        lap_start += scaled(span + gap, speed)
        n += 1
