"""The eye-contact experiment's design: conditions, offsets and the seeded, balanced trial order.

As in the paper (seed/DIGEST.md, "The eye-contact experiment"): three conditions — the viewer at
70 cm, at 150 cm, and at 70 cm with the avatar's head turned 35° to the viewer's right; targets at
horizontal offsets on the viewer's face plane, −20 … +20 cm in 2 cm steps (positive = the
viewer's right), each shown `repetitions` times.

Order: conditions run in blocks (a person cannot change their viewing distance between trials);
the block order is a row of a Latin square picked by the seed, so consecutive seeds counterbalance
it across participants. Inside a block, each repetition is a sub-block holding every offset once,
shuffled — so every (condition, offset) comes exactly `repetitions` times and repetition r of an
offset never comes before repetition r−1 of it.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Condition:
    name: str
    distance_m: float  # viewer's eyes to the screen (and to the avatar's eyes, which lie in it)
    head_yaw_deg: float = 0.0  # avatar's head turn, positive = towards the viewer's right

    def __post_init__(self) -> None:
        if not 0.2 <= self.distance_m <= 5.0:
            raise ValueError(f"condition {self.name!r}: distance {self.distance_m} m is outside 0.2 .. 5 m")
        if not -60.0 <= self.head_yaw_deg <= 60.0:
            raise ValueError(f"condition {self.name!r}: head yaw {self.head_yaw_deg}° is outside ±60°")


CONDITIONS: tuple[Condition, ...] = (
    Condition("70cm", 0.70),
    Condition("150cm", 1.50),
    Condition("70cm-35deg", 0.70, 35.0),
)
_NAME = re.compile(r"^(\d{2,3})cm(?:-(\d{1,2})deg)?\Z")


def condition_named(name: str) -> Condition:
    """A condition from its name: one of CONDITIONS, or any `<D>cm` / `<D>cm-<yaw>deg`."""
    for c in CONDITIONS:
        if c.name == name:
            return c
    m = _NAME.match(name)
    if m is None:
        raise ValueError(f"unknown condition {name!r} (expected e.g. 70cm, 150cm, 70cm-35deg)")
    return Condition(name, int(m.group(1)) / 100.0, float(m.group(2) or 0.0))


def default_offsets_cm() -> tuple[float, ...]:
    return tuple(float(x) for x in range(-20, 21, 2))


def parse_offsets(text: str) -> tuple[float, ...]:
    """'-20:20:2' (start:stop:step, inclusive) or a comma list '-4,0,4' → offsets in cm."""
    try:
        if ":" in text:
            start, stop, step = (float(x) for x in text.split(":"))
            if step <= 0 or stop < start:
                raise ValueError
            n = int(math.floor((stop - start) / step + 1e-9)) + 1
            values = tuple(round(start + i * step, 6) for i in range(n))
        else:
            values = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise ValueError(f"offsets {text!r}: expected START:STOP:STEP or a comma list of cm") from None
    if not values or len(set(values)) != len(values) or any(not math.isfinite(v) or abs(v) > 100 for v in values):
        raise ValueError(f"offsets {text!r}: need distinct finite values within ±100 cm")
    return values


@dataclass(frozen=True)
class Trial:
    index: int  # position in the session, 0-based
    condition: Condition
    offset_cm: float
    repetition: int  # 1-based


def latin_square_row(n: int, row: int) -> list[int]:
    """Row `row` of the cyclic n×n Latin square (each item once per row and per column)."""
    return [(row + i) % n for i in range(n)]


def trial_list(conditions: Sequence[Condition] = CONDITIONS, offsets_cm: Sequence[float] | None = None,
               repetitions: int = 2, seed: int = 1) -> list[Trial]:
    """The whole session's trials in presentation order (see the module docstring)."""
    if not conditions:
        raise ValueError("no conditions")
    if repetitions < 1:
        raise ValueError("repetitions must be at least 1")
    offsets = tuple(default_offsets_cm() if offsets_cm is None else offsets_cm)
    if not offsets:
        raise ValueError("no offsets")
    rng = np.random.default_rng(seed)
    order = latin_square_row(len(conditions), seed % len(conditions))
    trials: list[Trial] = []
    for ci in order:
        for rep in range(1, repetitions + 1):
            for k in rng.permutation(len(offsets)):
                trials.append(Trial(len(trials), conditions[ci], offsets[int(k)], rep))
    return trials
