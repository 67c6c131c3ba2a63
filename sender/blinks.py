"""Blinks, winks and "eyes closed" from per-eye lid openness samples; which eyes to trust for gaze.

Feed `BlinkDetector.update(t_ns, openness_left, openness_right)` once per frame (openness 0..1 as
from `sender.lids`, NaN for an eye whose landmarks are missing). Each eye has a hysteresis state:
it *closes* when its openness drops below `close_threshold`, or in a *fast dip* (it fell by
`dip_drop` or more within about 200 ms to below `dip_level`), and *reopens* when it rises to
`open_threshold` or more. The dip is there because, seen by the iris model, a shut lid of our
avatar measures 0.26–0.46 of open at some poses but 0.43–0.6 at others (1 m in dim light, 35° yaw:
the model's upper and lower lid points stay on either side of the lash line; bench/bench_blinks.py
blinks_extra). A sample is *firmly* shut when it is below `close_threshold`, or a dip that reaches
this user's own shut level (`shut_margin` above the median bottom of their recent blinks, per eye);
onsets need a firmly shut eye, so a *shallow* closure — a dip that never gets below
`close_threshold` — fires at onset only once this user's blinks are known to bottom out there
(before that, a fast squint or a look down to the same level would look just the same), and is
otherwise published at its end if it reopened within `dip_max_duration_ns`. A closure *episode* runs
from the first eye closing to the last one reopening. Its measured span is from the moment the
openness fell through `open_threshold` on the way down to the moment it came back up through it
(both interpolated between samples).

Events (`LidEvent`), at most one onset and one end per episode:

- **Blink onset**, whichever comes first:
  - *closing together*: both eyes are coming down at once, seen on two consecutive samples — on
    each eye the previous sample already sat `together_step` below that eye's open level (the
    highest openness in the `together_window_ns` before it) and this one sits `together_drop`
    below it; one eye is firmly shut and the other below `together_partner`. This
    fires on the sample where the first eye crosses the threshold (or one later). It is there
    because, seen by the iris model, a shut lid of our avatar still measures 0.26–0.46 of open
    (sender/lids.py): the second eye may cross 0.4 a frame late or never, and waiting for it cost
    1–3 frames (bench/bench_blinks.py). A one-frame landmark glitch is rejected because the sample before
    it was open, a one-eye glitch or a wink because the other eye did not fall, and a squint or
    a downward look because neither eye goes below `close_threshold`;
  - otherwise (a step from open to shut, a slow closing): both eyes are closed and one of them
    has been firmly shut on `confirm_samples` samples (default 2, so the event comes one frame after the
    closing crosses the threshold; 1 gives zero frames but lets a one-frame landmark glitch
    through).

  Its `duration_ns` is the expected duration (the running median of this user's measured
  blinks, `nominal_duration_ns` until there are some).
- **Wink onset**: one eye has been closed for `wink_confirm_ns` while the other stayed open
  (never below `wink_other_open` in the episode). While the other eye is not seen at all (NaN:
  turned away, occluded) a one-eye closure counts as a blink of both. Winks need that wait to tell them from a blink
  whose second eye lags; the open eye's gaze is trusted throughout, so the wait costs no gaze.
- **Eyes closed**: the episode outlasted `max_duration_ns`; it is not a blink (the receiver sees the
  closure through the lid openness in the gaze state).
- **End**: when the episode is over, with the measured duration and the final kind: BLINK (both
  eyes closed together, `min_duration_ns` .. `max_duration_ns`), WINK (one eye, the other open),
  CLOSED (too long) or GLITCH (too short — or, for one eye shut while the other was half-way,
  below `close_threshold` on fewer than `confirm_samples` samples with no onset: noise; or a
  shallow closure held longer than `dip_max_duration_ns`: a squint or a look down). A blink's
  lowest openness per eye goes into this user's shut level.

The protocol's BlinkEvent is sent at onset with the expected duration (protocol/messages.py), so
`LidEvent.publish` marks the events to send: blink and wink onsets, and the end of a blink or wink
whose onset never fired (an asymmetric blink where one eye only half closed). So each episode is
published at most once; `blink_message` turns one into a `BlinkEvent`.

Gaze trust (`BlinkStep.trusted`): as a lid comes down over the iris, that eye's iris estimate
sinks with it, so an eye is trusted only while its openness is finite and at least
`trust_threshold`, it is not in a closure (nor within `reopen_guard_ns` of reopening), its lid has
not fallen by more than `drop_margin` within `drop_window_ns` (a closing that has not crossed a
threshold yet), and it is not more than `asymmetry_margin` less open than the other eye (a wink
beginning). Wrongly distrusting an eye costs little — the other eye's gaze is used alone, or the
last gaze is held for a frame — while trusting a covered one drags the gaze. Averaging only
trusted eyes (`combine_eyes`) keeps a winking eye from dragging the open eye's gaze.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from gazelink.protocol.messages import MAX_BLINK_NS, BlinkEvent, Eyes

MS = 1_000_000


class Kind(enum.Enum):
    BLINK = "blink"
    WINK = "wink"
    CLOSED = "closed"
    GLITCH = "glitch"


class Phase(enum.Enum):
    ONSET = "onset"
    END = "end"


@dataclass(frozen=True)
class LidEvent:
    phase: Phase
    kind: Kind
    eyes: Eyes
    #: Estimated start of the closure (openness fell through `open_threshold`).
    start_ns: int
    #: ONSET: the expected duration; END: the measured one.
    duration_ns: int
    #: Timestamp of the sample that produced the event.
    at_ns: int
    #: Send a protocol BlinkEvent for this one.
    publish: bool


@dataclass(frozen=True)
class BlinkParams:
    #: 0.4, not lower: seen by the iris model a shut lid still measures 0.26–0.46 of open on our
    #: avatar, so a lower threshold is crossed late or by one eye only (bench/bench_accuracy.py:
    #: onset median 3 → 2 frames after half-shut, F1 unchanged); not higher: a squint at 0.45
    #: must stay no blink.
    close_threshold: float = 0.4
    open_threshold: float = 0.6
    confirm_samples: int = 2
    min_duration_ns: int = 50 * MS
    #: Closures longer than this are "eyes closed", not blinks.
    max_duration_ns: int = 1000 * MS
    wink_confirm_ns: int = 100 * MS
    #: The "closing together" onset (module docstring). The open level is the highest openness
    #: in this window before the previous sample (150 ms: 4 frames at 30 fps, under a blink's
    #: closing of 60–140 ms plus the frame before it).
    together_window_ns: int = 150 * MS
    #: The previous sample is at least this far below the open level (the closing had begun). The
    #: rendered open eye's noise is about ±0.04; blinks' previous samples sit 0.16–0.6 below.
    together_step: float = 0.08
    #: This sample is at least this far below the open level on both eyes (no-blink clips:
    #: at most 0.24 in a frame; blinks: 0.47 or more by the crossing frame).
    together_drop: float = 0.3
    #: The eye not yet closed must be below this (rendered blinks: at most 0.46 on the frame the
    #: onset fires; squints and downward looks stay at 0.74 or more).
    together_partner: float = 0.55
    #: The *fast dip*: an eye also closes when its openness falls at least `dip_drop` below its
    #: open level (the highest openness in `together_window_ns` before the previous sample, so a
    #: fall within about 200 ms: a blink closes in 60-100 ms, a squint or a look down is slower)
    #: to below `dip_level`. Seen by the iris model a shut lid measures 0.26-0.46 of open at some
    #: poses and 0.43-0.6 at others (far, dim, 35 deg yaw: bench/bench_blinks.py, blinks_extra), so
    #: a fixed threshold under 0.5 misses those blinks, while one above 0.6 would take squints;
    #: squints, downward looks and gaze changes fall at most 0.23 on both eyes and 0.33 on one
    #: (to 0.67 or more), blinks 0.43 or more to 0.6 or less.
    dip_drop: float = 0.38
    dip_level: float = 0.6
    #: A fast dip that stays above `close_threshold` (a *shallow* closure) looks at onset just like
    #: a quick squint or a look down to the same level, so its onset fires only once this user's
    #: own shut level is known — the median of the lowest openness per eye over their last
    #: `duration_history` blinks — and the dip comes within `shut_margin` of it. Until then (and
    #: for a dip that stays above it) the closure is published at its end, if it reopened within
    #: `dip_max_duration_ns` (a squint or a look down is held longer).
    shut_margin: float = 0.12
    dip_max_duration_ns: int = 500 * MS
    #: In a wink the other eye's openness stays at or above this.
    wink_other_open: float = 0.6
    #: Expected blink duration until this user's own are measured (DESIGN.md: about 0.2 s).
    nominal_duration_ns: int = 200 * MS
    #: How many recent blink durations the expected duration is the median of.
    duration_history: int = 9
    #: An eye's gaze is trusted only at or above this openness.
    trust_threshold: float = 0.6
    #: ... and only this long after it reopened (the lid is still coming up over the iris).
    reopen_guard_ns: int = 40 * MS
    #: ... and not if its openness fell by more than this within `drop_window_ns` (closing).
    drop_margin: float = 0.2
    drop_window_ns: int = 70 * MS
    #: ... and not if it is this much less open than the other eye.
    asymmetry_margin: float = 0.15

    def __post_init__(self) -> None:
        if not 0.0 < self.close_threshold < self.open_threshold <= 1.0:
            raise ValueError("need 0 < close_threshold < open_threshold <= 1")
        if self.confirm_samples < 1 or self.duration_history < 1:
            raise ValueError("confirm_samples and duration_history must be at least 1")
        if not 0 <= self.min_duration_ns < self.max_duration_ns <= MAX_BLINK_NS:
            raise ValueError(f"need 0 <= min_duration_ns < max_duration_ns <= {MAX_BLINK_NS}")
        if not self.min_duration_ns <= self.nominal_duration_ns <= self.max_duration_ns:
            raise ValueError("nominal_duration_ns must be within min .. max duration")
        if min(self.wink_confirm_ns, self.reopen_guard_ns, self.drop_window_ns) < 0:
            raise ValueError("wink_confirm_ns, reopen_guard_ns and drop_window_ns must not be negative")
        if self.drop_margin <= 0 or self.asymmetry_margin <= 0:
            raise ValueError("drop_margin and asymmetry_margin must be positive")
        if not 0 < self.shut_margin < 1 or not self.min_duration_ns <= self.dip_max_duration_ns <= self.max_duration_ns:
            raise ValueError("need 0 < shut_margin < 1 and min_duration_ns <= dip_max_duration_ns <= max_duration_ns")
        if self.together_window_ns <= 0 or not 0 < self.together_step < self.together_drop < 1:
            raise ValueError("need together_window_ns > 0 and 0 < together_step < together_drop < 1")
        if not self.close_threshold <= self.dip_level <= self.open_threshold or not 0 < self.dip_drop < 1:
            raise ValueError("need close_threshold <= dip_level <= open_threshold and 0 < dip_drop < 1")
        if not self.close_threshold <= self.together_partner <= self.open_threshold:
            raise ValueError("together_partner must be within close_threshold .. open_threshold")


@dataclass(frozen=True)
class BlinkStep:
    events: tuple[LidEvent, ...]
    #: Per eye (left, right): may this sample's gaze from that eye be used?
    trusted: tuple[bool, bool]
    #: Per eye: in a closure (hysteresis state).
    closed: tuple[bool, bool]


def _crossing(t0: int, o0: float, t1: int, o1: float, level: float) -> int:
    """When the line from (t0, o0) to (t1, o1) passes `level` (clamped to the interval)."""
    if o0 == o1:
        return t1
    f = min(max((o0 - level) / (o0 - o1), 0.0), 1.0)
    return int(round(t0 + f * (t1 - t0)))


@dataclass
class _Eye:
    closed: bool = False
    n_closed: int = 0
    n_firm: int = 0  # firm samples in the current closure
    closed_at_ns: int = 0
    n_below: int = 0  # samples shut (below close_threshold, or a fast dip) in the current closure
    shut: bool = False  # this sample: below close_threshold, or a fast dip
    firm: bool = False  # this sample: below close_threshold, or a dip to this user's shut level
    start_ns: int = 0  # estimated start of the current closure
    down_ns: int | None = None  # when openness last fell through open_threshold (None: above it)
    reopen_ns: int | None = None
    prev: tuple[int, float] | None = None
    recent: deque[tuple[int, float]] = field(default_factory=deque)  # for the drop rule
    history: deque[tuple[int, float]] = field(default_factory=deque)  # for the closing-together rule

    def forget(self) -> None:
        """The eye was not seen: nothing before the gap counts as its recent past."""
        self.prev, self.shut, self.firm = None, False, False
        self.recent.clear()
        self.history.clear()

    def fall(self, p: BlinkParams) -> tuple[float, float, float] | None:
        """(open level, previous sample, this sample) for the closing-together rule: the level is
        the highest openness within `together_window_ns` before the previous sample; None while
        there is no such sample."""
        if len(self.history) < 3:
            return None
        (_, prev), (_, now) = self.history[-2], self.history[-1]
        return max(o for _, o in list(self.history)[:-2]), prev, now

    def dipped(self, p: BlinkParams) -> bool:
        """This sample is a fast dip: `dip_drop` below the open level and under `dip_level`."""
        fall = self.fall(p)
        return fall is not None and fall[2] < p.dip_level and fall[0] - fall[2] >= p.dip_drop

    def update(self, t: int, o: float, p: BlinkParams, shut_level: float | None) -> None:
        prev = self.prev
        self.recent.append((t, o))
        while self.recent and self.recent[0][0] < t - p.drop_window_ns:
            self.recent.popleft()
        self.history.append((t, o))
        # keep the previous sample, this one, and the window before the previous one
        while len(self.history) > 2 and self.history[0][0] < self.history[-2][0] - p.together_window_ns:
            self.history.popleft()
        if o < p.open_threshold:
            if self.down_ns is None:
                if prev is not None and prev[1] >= p.open_threshold:  # it came down through the threshold
                    self.down_ns = _crossing(prev[0], prev[1], t, o, p.open_threshold)
                else:
                    self.down_ns = t
        dipped = self.dipped(p)
        self.shut = o < p.close_threshold or dipped
        self.firm = o < p.close_threshold or (dipped and shut_level is not None and o <= shut_level + p.shut_margin)
        if not self.closed and self.shut:
            self.closed, self.n_closed, self.closed_at_ns, self.n_below = True, 1, t, 1
            self.n_firm = int(self.firm)
            self.start_ns = self.down_ns if self.down_ns is not None else t
        elif self.closed and o >= p.open_threshold:
            self.closed, self.n_closed = False, 0
            self.reopen_ns = _crossing(prev[0], prev[1], t, o, p.open_threshold) if prev else t
        elif self.closed:
            self.n_closed += 1
            self.n_firm += self.firm
            self.n_below += self.shut
        if o >= p.open_threshold:
            self.down_ns = None
        self.prev = (t, o)


@dataclass
class _Episode:
    start_ns: int
    eyes_closed: set[int] = field(default_factory=set)  # 0 left, 1 right
    both_closed: bool = False
    min_open: list[float] = field(default_factory=lambda: [1.0, 1.0])
    unseen: list[bool] = field(default_factory=lambda: [False, False])  # an eye read NaN in it
    #: The most samples any eye spent below close_threshold in it.
    most_below: int = 0
    #: Its onset fired, or some eye was firmly shut in it (below close_threshold, or at this
    #: user's shut level) on `confirm_samples` samples.
    firm: bool = False
    onset: LidEvent | None = None
    closed_reported: bool = False


_EYES = (Eyes.LEFT, Eyes.RIGHT)


class BlinkDetector:
    def __init__(self, params: BlinkParams | None = None) -> None:
        self.params = params or BlinkParams()
        self._eyes = (_Eye(), _Eye())
        self._episode: _Episode | None = None
        self._durations: deque[int] = deque(maxlen=self.params.duration_history)
        h = self.params.duration_history
        self._shut: tuple[deque[float], deque[float]] = (deque(maxlen=h), deque(maxlen=h))

    def shut_level(self, i: int) -> float | None:
        """Eye i's (0 left, 1 right) openness at the bottom of this user's recent blinks; None
        before the first."""
        return float(np.median(np.fromiter(self._shut[i], np.float64))) if self._shut[i] else None

    @property
    def expected_duration_ns(self) -> int:
        """The duration a new blink's onset event announces."""
        if not self._durations:
            return self.params.nominal_duration_ns
        return int(np.median(np.fromiter(self._durations, np.int64)))

    def reset(self) -> None:
        """Forget the lid state (face lost); measured blink durations are kept."""
        self._eyes = (_Eye(), _Eye())
        self._episode = None

    def update(self, t_ns: int, openness_left: float, openness_right: float) -> BlinkStep:
        p = self.params
        values = (float(openness_left), float(openness_right))
        for eye, o in zip(self._eyes, values, strict=True):
            if math.isfinite(o):
                eye.update(t_ns, o, p, self.shut_level(self._eyes.index(eye)))
            else:
                eye.forget()  # don't interpolate across a gap
        events: list[LidEvent] = []
        closed = tuple(e.closed for e in self._eyes)
        if self._episode is None and any(closed):
            self._episode = _Episode(start_ns=min(e.start_ns for e in self._eyes if e.closed))
        ep = self._episode
        if ep is not None:
            for i, o in enumerate(values):
                if math.isfinite(o):
                    ep.min_open[i] = min(ep.min_open[i], o)
                else:
                    ep.unseen[i] = True
            ep.eyes_closed |= {i for i in (0, 1) if closed[i]}
            # a second eye may have started down earlier than the first crossed close_threshold
            ep.start_ns = min([ep.start_ns] + [e.start_ns for e in self._eyes if e.closed])
            ep.both_closed |= all(closed)
            ep.firm |= any(e.n_firm >= p.confirm_samples for e in self._eyes if e.closed)
            ep.most_below = max([ep.most_below] + [e.n_below for e in self._eyes if e.closed])
            if ep.onset is None and any(e.firm for e in self._eyes if e.closed):
                onset = self._onset(t_ns, ep, closed)
                if onset is not None:
                    ep.onset, ep.firm = onset, True
                    events.append(onset)
            if not ep.closed_reported and t_ns - ep.start_ns > p.max_duration_ns:
                ep.closed_reported = True
                events.append(LidEvent(Phase.ONSET, Kind.CLOSED, self._episode_eyes(ep), ep.start_ns,
                                       t_ns - ep.start_ns, t_ns, publish=False))
            if not any(closed):
                events.append(self._end(t_ns, ep))
                self._episode = None
        trusted = (self._trusted(0, values, t_ns), self._trusted(1, values, t_ns))
        return BlinkStep(tuple(events), trusted, (closed[0], closed[1]))

    def _trusted(self, i: int, values: tuple[float, float], t_ns: int) -> bool:
        p, eye, o, other = self.params, self._eyes[i], values[i], values[1 - i]
        if not math.isfinite(o) or eye.closed or o < p.trust_threshold:
            return False
        if eye.reopen_ns is not None and t_ns - eye.reopen_ns < p.reopen_guard_ns:
            return False
        if max(r for _, r in eye.recent) - o > p.drop_margin:
            return False
        return not (math.isfinite(other) and other - o > p.asymmetry_margin)

    @staticmethod
    def _episode_eyes(ep: _Episode) -> Eyes:
        if ep.both_closed or len(ep.eyes_closed) != 1:
            return Eyes.BOTH
        return _EYES[next(iter(ep.eyes_closed))]

    def _onset(self, t_ns: int, ep: _Episode, closed: tuple[bool, ...]) -> LidEvent | None:
        p = self.params
        left, right = self._eyes
        expected = min(max(self.expected_duration_ns, t_ns - ep.start_ns), p.max_duration_ns)
        if any(closed) and self._closing_together():
            return LidEvent(Phase.ONSET, Kind.BLINK, Eyes.BOTH, ep.start_ns, expected, t_ns, publish=True)
        if all(closed) and max(left.n_firm, right.n_firm) >= p.confirm_samples:
            return LidEvent(Phase.ONSET, Kind.BLINK, Eyes.BOTH, ep.start_ns, expected, t_ns, publish=True)
        if closed.count(True) == 1:
            i = closed.index(True)
            eye, other = self._eyes[i], 1 - i
            if ep.unseen[other] and eye.n_firm >= p.confirm_samples:
                # the other eye is not visible (turned away, occluded): a wink can't be told apart
                return LidEvent(Phase.ONSET, Kind.BLINK, Eyes.BOTH, ep.start_ns, expected, t_ns, publish=True)
            if (eye.n_firm >= p.confirm_samples and t_ns - eye.closed_at_ns >= p.wink_confirm_ns
                    and ep.min_open[other] >= p.wink_other_open and not ep.both_closed):
                return LidEvent(Phase.ONSET, Kind.WINK, _EYES[i], ep.start_ns, expected, t_ns, publish=True)
        return None

    def _closing_together(self) -> bool:
        """Both eyes are coming down at once, seen on two samples (module docstring)."""
        p = self.params
        falls = [f for f in (eye.fall(p) for eye in self._eyes) if f is not None]
        if len(falls) < len(self._eyes):
            return False
        if not any(eye.firm for eye in self._eyes):
            return False
        for level, prev, now in falls:
            if level - prev < p.together_step or level - now < p.together_drop:
                return False
            if now >= p.together_partner:
                return False
        return True

    def _end(self, t_ns: int, ep: _Episode) -> LidEvent:
        p = self.params
        reopened = [self._eyes[i].reopen_ns for i in ep.eyes_closed]
        end_ns = max(r for r in reopened if r is not None) if any(r is not None for r in reopened) else t_ns
        duration = max(end_ns - ep.start_ns, 0)
        eyes = self._episode_eyes(ep)
        if duration > p.max_duration_ns:
            kind = Kind.CLOSED
        elif ep.both_closed or (len(ep.eyes_closed) == 1 and ep.unseen[1 - next(iter(ep.eyes_closed))]):
            kind = Kind.BLINK if duration >= p.min_duration_ns else Kind.GLITCH
            eyes = Eyes.BOTH
        elif len(ep.eyes_closed) == 1 and ep.min_open[1 - next(iter(ep.eyes_closed))] >= p.wink_other_open:
            kind = Kind.WINK if duration >= max(p.min_duration_ns, p.wink_confirm_ns) else Kind.GLITCH
        else:  # one eye closed, the other half-way: an asymmetric blink
            # unless that eye was shut on fewer than confirm_samples samples and nothing fired: a
            # landmark glitch while both lids were lowered (looking down) and kept it from ending
            real = ep.onset is not None or ep.most_below >= p.confirm_samples
            kind = Kind.BLINK if duration >= p.min_duration_ns and real else Kind.GLITCH
            eyes = Eyes.BOTH
        if kind in (Kind.BLINK, Kind.WINK) and not ep.firm and duration > p.dip_max_duration_ns:
            kind = Kind.GLITCH  # a shallow closure held this long: a squint or a look down
        if kind is Kind.BLINK:
            self._durations.append(duration)
            for i in (0, 1):
                if not ep.unseen[i]:
                    self._shut[i].append(ep.min_open[i])
        publish = ep.onset is None and kind in (Kind.BLINK, Kind.WINK)
        return LidEvent(Phase.END, kind, eyes, ep.start_ns, duration, t_ns, publish=publish)


def blink_message(event: LidEvent, blink_count: int) -> BlinkEvent:
    """The protocol message for a published event; `blink_count` is the count this blink makes."""
    if not event.publish:
        raise ValueError(f"a {event.kind.value} {event.phase.value} event is not published")
    return BlinkEvent(start_ns=max(event.start_ns, 0), duration_ns=min(event.duration_ns, MAX_BLINK_NS),
                      eyes=event.eyes, blink_count=blink_count)


def trusted_eyes(openness_left: float, openness_right: float, threshold: float = 0.6) -> tuple[bool, bool]:
    """Stateless trust per eye from openness alone (the detector's `trusted` adds the hysteresis)."""
    return (math.isfinite(openness_left) and openness_left >= threshold,
            math.isfinite(openness_right) and openness_right >= threshold)


def combine_eyes(left: np.ndarray | None, right: np.ndarray | None,
                 trusted: tuple[bool, bool]) -> np.ndarray | None:
    """Mean of the trusted eyes' gaze (directions or points); None when no eye is trusted."""
    use = [np.asarray(v, np.float64) for v, ok in zip((left, right), trusted, strict=True) if ok and v is not None]
    use = [v for v in use if np.all(np.isfinite(v))]
    if not use:
        return None
    return np.mean(use, axis=0)
