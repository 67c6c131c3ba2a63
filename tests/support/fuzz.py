"""Shared pieces of the property tests and the fuzz campaign (bench/fuzz_campaign.py): byte
mutations of real inputs, and a check that nothing non-finite got through.

The property tests run few examples by default (`GAZELINK_PROPERTY_EXAMPLES`, default 40), so the
suite stays fast; the campaign runs the same mutations a million times."""

from __future__ import annotations

import math
import os
import random
from collections.abc import Iterator
from typing import Any

import numpy as np
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

#: Hypothesis settings for every property test: bounded, no timing deadline (a loaded machine
#: must not fail a test), no example database written into the work tree.
PROPERTY_SETTINGS = settings(
    max_examples=int(os.environ.get("GAZELINK_PROPERTY_EXAMPLES", "40")),
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

#: Bytes that tend to matter: msgpack markers (nil, false, float32/64, uint/int 64, str8, array16,
#: map16, the reserved 0xc1), limits of signed and unsigned fields.
INTERESTING = (0x00, 0x01, 0x7F, 0x80, 0xC0, 0xC1, 0xC2, 0xCA, 0xCB, 0xCF, 0xD3, 0xD9, 0xDC, 0xDE, 0xFF)


def mutate(data: bytes, rng: random.Random, n_ops: int | None = None) -> bytes:
    """`data` with a few random byte-level changes: flips, interesting bytes, cuts, insertions,
    duplicated ranges. Used by the campaign (fast, seeded)."""
    out = bytearray(data)
    for _ in range(n_ops if n_ops is not None else rng.randint(1, 4)):
        op = rng.randrange(6)
        i = rng.randrange(len(out) + 1)
        if op == 0 and out:
            out[min(i, len(out) - 1)] ^= 1 << rng.randrange(8)
        elif op == 1 and out:
            out[min(i, len(out) - 1)] = rng.choice(INTERESTING)
        elif op == 2:
            del out[i:i + rng.randint(1, 8)]
        elif op == 3:
            out[i:i] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 8)))
        elif op == 4 and out:
            j = rng.randrange(len(out))
            out[i:i] = out[j:j + rng.randint(1, 16)]
        elif op == 5:
            del out[i:]
    return bytes(out)


@st.composite
def mutations(draw: st.DrawFn, data: bytes) -> bytes:
    """The Hypothesis form of `mutate`: shrinks to the fewest, smallest changes."""
    out = bytearray(data)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.integers(0, 4))
        i = draw(st.integers(0, len(out)))
        if op == 0 and out:
            out[min(i, len(out) - 1)] ^= 1 << draw(st.integers(0, 7))
        elif op == 1 and out:
            out[min(i, len(out) - 1)] = draw(st.sampled_from(INTERESTING))
        elif op == 2:
            del out[i:i + draw(st.integers(1, 8))]
        elif op == 3:
            out[i:i] = draw(st.binary(min_size=1, max_size=8))
        else:
            del out[i:]
    return bytes(out)


def numbers_in(value: Any) -> Iterator[float]:
    """Every float in a decoded value (structs, dataclasses, arrays, tuples, dicts)."""
    if isinstance(value, bool | int | str | bytes) or value is None:
        return
    if isinstance(value, float):
        yield value
    elif isinstance(value, np.ndarray):
        if value.dtype.kind == "f":
            yield from (float(v) for v in value.ravel())
    elif isinstance(value, dict):
        for v in value.values():
            yield from numbers_in(v)
    elif isinstance(value, list | tuple):
        for v in value:
            yield from numbers_in(v)
    elif hasattr(value, "__struct_fields__"):
        for name in value.__struct_fields__:
            yield from numbers_in(getattr(value, name))
    elif hasattr(value, "__dataclass_fields__"):
        for name in value.__dataclass_fields__:
            yield from numbers_in(getattr(value, name))


def all_finite(value: Any) -> bool:
    return all(math.isfinite(v) for v in numbers_in(value))
