"""Blink accounting for one remote sender: which blinks its gaze stream's counter announced, which
blink events came, and which never did. Pure functions over a frozen ledger; time injected.

The counter (`blink_count`, u32) arrives twice: on every gaze sample (the state socket) and on
each blink event (the event socket). The two sockets are not ordered with respect to each other,
so an event may come before or after the gaze sample that first shows its count; either order
counts the blink once and plays it. The rules (docs/protocol.md, "Blink accounting"):

- Counts compare in serial-number arithmetic modulo 2^32, so the counter wraps.
- A gaze counter step of 1..`MAX_STEP` announces that many blinks; each waits up to
  `MATCH_WINDOW_NS` for its event, then is counted missed.
- Any other step (backwards, or a huge jump such as one frame with 2^32 − 1) is a discontinuity.
  It is adopted only when the next gaze sample continues from it (a restarted sender counting
  from 0 again, or a long outage), and no blinks are counted missed for it; a lone outlier is
  ignored, so one bad frame cannot blind the receiver.
- An event is played unless an event with the same count came within `SEEN_WINDOW_NS` (a
  duplicate). Everything the ledger remembers is bounded in number and age.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

COUNTER_MODULUS = 2**32
#: A larger step between two gaze samples is not believable as blinks (30 s of blinking at the
#: fastest human rate between two samples): it is a discontinuity.
MAX_STEP = 64
#: How long a blink the counter announced waits for its event before it is counted missed.
MATCH_WINDOW_NS = 1_000_000_000
#: How long an event's count is remembered, to recognise a duplicate (a path that delivers twice)
#: and to match a gaze sample that comes after it; longer than the match window.
SEEN_WINDOW_NS = 2_000_000_000
#: At most this many announced-but-unmatched and seen counts are kept (each).
MAX_REMEMBERED = 128


def forward_steps(old: int, new: int) -> int:
    """How many increments take the counter from `old` to `new` (modulo 2^32)."""
    return (new - old) % COUNTER_MODULUS


@dataclass(frozen=True)
class BlinkLedger:
    count: int | None = None  # the gaze stream's counter as adopted; None before the first sample
    candidate: int | None = None  # a discontinuous count waiting for the next sample to confirm it
    candidate_ns: int = 0
    awaiting: tuple[tuple[int, int], ...] = ()  # (count, announced at) with no event yet
    seen: tuple[tuple[int, int], ...] = ()  # (count, received at) of events
    missed: int = 0
    discontinuities: int = 0


def _expire(ledger: BlinkLedger, now_ns: int) -> BlinkLedger:
    keep = tuple(a for a in ledger.awaiting if now_ns - a[1] <= MATCH_WINDOW_NS)
    seen = tuple(s for s in ledger.seen if now_ns - s[1] <= SEEN_WINDOW_NS)
    if len(keep) == len(ledger.awaiting) and len(seen) == len(ledger.seen):
        return ledger
    return replace(ledger, awaiting=keep, seen=seen, missed=ledger.missed + len(ledger.awaiting) - len(keep))


def expire(ledger: BlinkLedger, now_ns: int) -> BlinkLedger:
    """Counts as missed the announced blinks whose event did not come in time."""
    return _expire(ledger, now_ns)


def on_gaze_count(ledger: BlinkLedger, count: int, now_ns: int) -> BlinkLedger:
    """The counter value a gaze sample carries."""
    led = _expire(ledger, now_ns)
    if led.count is None:
        return replace(led, count=count)
    step = forward_steps(led.count, count)
    if step == 0:
        return replace(led, candidate=None) if led.candidate is not None else led
    if step <= MAX_STEP:
        seen_counts = {c for c, _ in led.seen}
        new = tuple(((led.count + k) % COUNTER_MODULUS, now_ns) for k in range(1, step + 1))
        awaiting = led.awaiting + tuple(a for a in new if a[0] not in seen_counts)
        dropped = max(0, len(awaiting) - MAX_REMEMBERED)
        return replace(led, count=count, candidate=None, awaiting=awaiting[dropped:], missed=led.missed + dropped)
    if led.candidate is not None and forward_steps(led.candidate, count) <= MAX_STEP:
        # Confirmed: a new counting from here. Events of the old counting are forgotten, those
        # since the discontinuity kept (a restarted sender's first events often come first).
        seen = tuple(s for s in led.seen if s[1] >= led.candidate_ns - MATCH_WINDOW_NS)
        return replace(led, count=count, candidate=None, awaiting=(), seen=seen,
                       discontinuities=led.discontinuities + 1)
    return replace(led, candidate=count, candidate_ns=now_ns)


def on_event(ledger: BlinkLedger, count: int, now_ns: int) -> tuple[BlinkLedger, bool]:
    """A blink event's counter value; returns the ledger and whether the blink is new (play it)."""
    led = _expire(ledger, now_ns)
    if any(c == count for c, _ in led.seen):
        return led, False
    seen = (led.seen + ((count, now_ns),))[-MAX_REMEMBERED:]
    awaiting = tuple(a for a in led.awaiting if a[0] != count)
    return replace(led, seen=seen, awaiting=awaiting), True
