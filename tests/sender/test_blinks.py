import math
from dataclasses import dataclass

import numpy as np
import pytest

from gazelink.protocol.messages import MAX_BLINK_NS, BlinkEvent, Eyes
from gazelink.sender.blinks import (BlinkDetector, BlinkParams, Kind, LidEvent, Phase, blink_message, combine_eyes,
                           trusted_eyes)
from gazelink.sender.fixation import FixationTracker, Movement

S = 1_000_000_000
MS = 1_000_000


@dataclass(frozen=True)
class Truth:
    kind: Kind  # BLINK, WINK or CLOSED
    eyes: Eyes
    start_s: float
    duration_s: float
    lag_s: float = 0.0  # the right eye lags the left by this much (real blinks are not in lock-step)


def closure(t: np.ndarray, start: float, duration: float, depth: float = 0.0) -> np.ndarray:
    """Openness through one closure: a fast cosine close over the first third, a slower reopening."""
    out = np.ones_like(t)
    close = duration / 3.0
    x = t - start
    c = (x >= 0) & (x < close)
    out[c] = depth + (1 - depth) * 0.5 * (1 + np.cos(np.pi * x[c] / close))
    r = (x >= close) & (x < duration)
    out[r] = depth + (1 - depth) * 0.5 * (1 - np.cos(np.pi * (x[r] - close) / (duration - close)))
    return out


def render(truths: list[Truth], seconds: float, fps: float, noise: float, rng: np.random.Generator,
           glitches: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t_ns, noisy left, noisy right, clean left, clean right) openness at `fps`."""
    t = np.arange(int(seconds * fps)) / fps
    left, right = np.ones_like(t), np.ones_like(t)
    for tr in truths:
        if tr.eyes in (Eyes.LEFT, Eyes.BOTH):
            left = np.minimum(left, closure(t, tr.start_s, tr.duration_s))
        if tr.eyes in (Eyes.RIGHT, Eyes.BOTH):
            right = np.minimum(right, closure(t, tr.start_s + tr.lag_s, tr.duration_s))
    nl = np.clip(left + rng.normal(0, noise, len(t)), 0, 1)
    nr = np.clip(right + rng.normal(0, noise, len(t)), 0, 1)
    # landmark glitches: single frames where one eye (or both) reads nearly shut
    busy = np.zeros(len(t), bool)
    for tr in truths:
        busy |= (t > tr.start_s - 0.3) & (t < tr.start_s + tr.duration_s + 0.3)
    free = np.flatnonzero(~busy)
    for i in rng.choice(free, glitches, replace=False):
        which = rng.integers(3)
        if which in (0, 2):
            nl[i] = 0.05
        if which in (1, 2):
            nr[i] = 0.05
    return (t * S).astype(np.int64), nl, nr, left, right


def script(rng: np.random.Generator, seconds: float) -> list[Truth]:
    """Conversation-like lids: a blink every 2–4 s lasting 0.12–0.4 s, some winks, one long closure."""
    truths, t = [], 1.0
    while t < seconds - 3.0:
        u = rng.random()
        if u < 0.1:
            truths.append(Truth(Kind.WINK, Eyes.LEFT if rng.random() < 0.5 else Eyes.RIGHT, t,
                                rng.uniform(0.3, 0.6)))
        elif u < 0.13:
            truths.append(Truth(Kind.CLOSED, Eyes.BOTH, t, rng.uniform(1.5, 3.0)))
        else:
            truths.append(Truth(Kind.BLINK, Eyes.BOTH, t, rng.uniform(0.12, 0.4), lag_s=rng.uniform(-0.01, 0.01)))
        t += truths[-1].duration_s + rng.uniform(1.5, 3.5)
    return truths


def run(detector: BlinkDetector, t, left, right):
    events: list[LidEvent] = []
    steps = []
    for ti, ol, o_r in zip(t, left, right, strict=True):
        step = detector.update(int(ti), float(ol), float(o_r))
        events.extend(step.events)
        steps.append(step)
    return events, steps


def score(truths: list[Truth], published: list[LidEvent]) -> tuple[float, float, float]:
    """Precision, recall, F1 of published events against the true blinks and winks: a match has the
    same eyes and is sent while that closure is under way."""
    wanted = [tr for tr in truths if tr.kind in (Kind.BLINK, Kind.WINK)]
    matched: set[int] = set()
    tp = 0
    for ev in published:
        for k, tr in enumerate(wanted):
            if k in matched or ev.eyes != tr.eyes:
                continue
            if tr.start_s * S <= ev.at_ns <= (tr.start_s + tr.duration_s + 0.05) * S:
                matched.add(k)
                tp += 1
                break
    precision = tp / len(published) if published else 1.0
    recall = tp / len(wanted) if wanted else 1.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    return precision, recall, f1


@pytest.mark.parametrize("fps", [30.0, 60.0])
def test_blink_f1_and_onset_delay_on_a_noisy_sequence(fps):
    rng = np.random.default_rng(7)
    truths = script(rng, 180.0)
    t, left, right, clean_l, clean_r = render(truths, 180.0, fps, noise=0.05, rng=rng, glitches=20)
    events, _ = run(BlinkDetector(), t, left, right)
    published = [e for e in events if e.publish]
    precision, recall, f1 = score(truths, published)
    n_blinks = sum(tr.kind is Kind.BLINK for tr in truths)
    assert n_blinks >= 40 and any(tr.kind is Kind.WINK for tr in truths)
    assert any(tr.kind is Kind.CLOSED for tr in truths)
    assert f1 >= 0.95, (precision, recall)
    # the only false positives are long closures, which look like any blink at their onset
    long = [tr for tr in truths if tr.kind is Kind.CLOSED]
    wrong = [e for e in published if score(truths, [e])[0] < 1.0]
    assert all(any(tr.start_s * S <= e.at_ns <= (tr.start_s + tr.duration_s) * S for tr in long) for e in wrong)
    # once each closure is over, the end events classify them all correctly
    ends = [e for e in events if e.phase is Phase.END and e.kind in (Kind.BLINK, Kind.WINK)]
    assert score(truths, ends) == (1.0, 1.0, 1.0)
    assert sum(e.kind is Kind.CLOSED and e.phase is Phase.END for e in events) == len(long)
    # onset delay, as bench/bench_blinks.py measures it on rendered blinks: frames from the first
    # frame in which the true lid (the lower of the two) is half shut to the onset event
    frame_ns = S / fps
    lower = np.minimum(clean_l, clean_r)
    delays = []
    for tr in truths:
        if tr.kind is not Kind.BLINK:
            continue
        i0, i1 = int(tr.start_s * fps), int((tr.start_s + tr.duration_s) * fps) + 2
        half = i0 + int(np.flatnonzero(lower[i0:i1] < 0.5)[0])
        onsets = [e for e in published if i0 <= round(e.at_ns / frame_ns) <= i1 and e.phase is Phase.ONSET]
        assert onsets, tr
        delays.append(round(onsets[0].at_ns / frame_ns) - half)
    assert len(delays) == n_blinks
    assert min(delays) >= 0 and max(delays) <= 1
    assert np.mean(np.array(delays) == 0) > 0.3  # often on the half-shut frame itself


def test_measured_durations_and_the_end_events():
    rng = np.random.default_rng(3)
    truths = [Truth(Kind.BLINK, Eyes.BOTH, 1.0 + 2.0 * k, d) for k, d in enumerate((0.15, 0.25, 0.35, 0.3, 0.3))]
    t, left, right, _, _ = render(truths, 12.0, 30.0, noise=0.0, rng=rng)
    detector = BlinkDetector()
    events, _ = run(detector, t, left, right)
    ends = [e for e in events if e.phase is Phase.END]
    assert [e.kind for e in ends] == [Kind.BLINK] * 5 and not any(e.publish for e in ends)
    for ev, tr in zip(ends, truths, strict=True):
        # the span below the open threshold (0.6) of this closure shape is ~0.6 of its duration
        assert ev.duration_ns / S == pytest.approx(0.6 * tr.duration_s, abs=0.02)
        assert ev.start_ns / S == pytest.approx(tr.start_s + 0.2 * tr.duration_s / 3 * 1.4, abs=0.03)
    # each onset announces the median of the blinks measured before it
    onsets = [e for e in events if e.phase is Phase.ONSET]
    assert onsets[0].duration_ns == BlinkParams().nominal_duration_ns
    assert onsets[-1].duration_ns == pytest.approx(np.median([e.duration_ns for e in ends[:4]]), abs=1)


def sunk_gaze(openness: float, rng: np.random.Generator) -> np.ndarray:
    """One eye's gaze estimate while looking straight at the screen (-z): as the lid covers the
    iris the estimate sinks, 12° when shut, plus 0.3° of noise."""
    down = math.radians(12.0 * (1.0 - openness)) + rng.normal(0, math.radians(0.3))
    return np.array([0.0, -math.sin(down), -math.cos(down)])


@pytest.mark.parametrize("seed", [5, 6, 7])
def test_winks_are_the_closing_eye_and_lids_do_not_drag_the_gaze(seed):
    rng = np.random.default_rng(seed)
    truths = [Truth(Kind.WINK, Eyes.RIGHT, 1.0, 0.5), Truth(Kind.WINK, Eyes.LEFT, 3.0, 0.4),
              Truth(Kind.BLINK, Eyes.BOTH, 4.5, 0.25)]
    t, left, right, clean_l, clean_r = render(truths, 6.0, 30.0, noise=0.03, rng=rng)
    detector = BlinkDetector()
    tracker = FixationTracker()
    events, steps = [], []
    err_trusted, err_naive, movements = [], [], []
    true_dir = np.array([0.0, 0.0, -1.0])
    for ti, ol, o_r, cl, cr in zip(t, left, right, clean_l, clean_r, strict=True):
        step = detector.update(int(ti), float(ol), float(o_r))
        events.extend(step.events)
        steps.append(step)
        gl, gr = sunk_gaze(cl, rng), sunk_gaze(cr, rng)
        sample = tracker.update(int(ti), combine_eyes(gl, gr, step.trusted))
        naive = (gl + gr) / 2
        movements.append(sample.movement)
        err_trusted.append(math.degrees(math.acos(np.clip(sample.direction @ true_dir, -1, 1))))
        err_naive.append(math.degrees(math.acos(np.clip(naive @ true_dir / np.linalg.norm(naive), -1, 1))))
    published = [(e.kind, e.eyes) for e in events if e.publish]
    assert published == [(Kind.WINK, Eyes.RIGHT), (Kind.WINK, Eyes.LEFT), (Kind.BLINK, Eyes.BOTH)]
    ends = [(e.kind, e.eyes) for e in events if e.phase is Phase.END]
    assert ends == published
    # during each wink the open eye is trusted all along and the winking one not while it is down
    for tr in truths[:2]:
        span = (t >= tr.start_s * S) & (t < (tr.start_s + tr.duration_s) * S)
        i_open, i_wink = (0, 1) if tr.eyes is Eyes.RIGHT else (1, 0)
        wink_o = (left, right)[i_wink]
        assert all(steps[i].trusted[i_open] for i in np.flatnonzero(span))
        assert not any(steps[i].trusted[i_wink] for i in np.flatnonzero(span & (wink_o < 0.6)))
    assert max(err_naive) > 5.0  # what averaging both eyes would do
    assert max(err_trusted[5:]) < 1.0
    assert Movement.SACCADE not in movements


def test_glitches_and_squints_publish_nothing():
    rng = np.random.default_rng(11)
    truths = [Truth(Kind.CLOSED, Eyes.BOTH, 1.0, 2.5)]
    t, left, right, _, _ = render(truths, 10.0, 30.0, noise=0.03, rng=rng, glitches=15)
    # and a squint: both eyes half closed (never below the close threshold)
    squint = (t > 6 * S) & (t < 7 * S)
    left[squint] = right[squint] = 0.45
    events, steps = run(BlinkDetector(), t, left, right)
    # only the long closure's onset is published (at onset it looks like any blink)
    assert [e.at_ns / S for e in events if e.publish] == [pytest.approx(1.5, abs=0.1)]
    kinds = [(e.phase, e.kind) for e in events if e.kind is not Kind.GLITCH]
    assert kinds == [(Phase.ONSET, Kind.BLINK), (Phase.ONSET, Kind.CLOSED), (Phase.END, Kind.CLOSED)]
    glitch_frames = ((left < 0.35) | (right < 0.35)) & ~((t > 0.9 * S) & (t < 3.6 * S))
    # each glitch frame ends one glitch; so does the squint (a fast dip held past dip_max_duration_ns)
    assert sum(e.kind is Kind.GLITCH for e in events) == np.count_nonzero(glitch_frames) + 1 >= 11
    # the squint is no blink, and its samples are not trusted for gaze
    assert not any(steps[i].trusted[0] or steps[i].trusted[1] for i in np.flatnonzero(squint))


def test_the_long_closure_announces_a_blink_at_onset_then_says_eyes_closed():
    rng = np.random.default_rng(2)
    t, left, right, _, _ = render([Truth(Kind.CLOSED, Eyes.BOTH, 1.0, 2.0)], 4.0, 30.0, 0.0, rng)
    events, _ = run(BlinkDetector(), t, left, right)
    assert [(e.phase, e.kind, e.publish) for e in events] == [
        (Phase.ONSET, Kind.BLINK, True), (Phase.ONSET, Kind.CLOSED, False), (Phase.END, Kind.CLOSED, False)]
    closed_onset = events[1]
    assert closed_onset.at_ns - closed_onset.start_ns > BlinkParams().max_duration_ns


def test_both_eyes_closing_together_fire_on_the_crossing_frame():
    t = np.arange(20) * (S // 30)
    o = np.array([1.0] * 5 + [0.5, 0.2, 0.05, 0.05, 0.3, 0.7] + [1.0] * 9)
    for confirm in (1, 2, 3):
        events, _ = run(BlinkDetector(BlinkParams(confirm_samples=confirm)), t, o, o)
        onset = next(e for e in events if e.phase is Phase.ONSET)
        assert onset.at_ns == t[6] and onset.eyes is Eyes.BOTH and onset.publish
        # the closure started when openness fell through 0.6, between frames 4 and 5
        assert t[4] < onset.start_ns < t[5]


def test_a_step_from_open_to_shut_waits_for_confirm_samples():
    # no sample on the way down, as a landmark glitch would look on its first frame; on the
    # second, both eyes have been shut on two samples, which the closing-together rule accepts
    t = np.arange(20) * (S // 30)
    o = np.array([1.0] * 5 + [0.05, 0.05, 0.05, 0.05, 0.3, 0.7] + [1.0] * 9)
    for confirm, frame in ((1, 5), (2, 6), (3, 6)):
        events, _ = run(BlinkDetector(BlinkParams(confirm_samples=confirm)), t, o, o)
        onset = next(e for e in events if e.phase is Phase.ONSET)
        assert onset.at_ns == t[frame] and onset.eyes is Eyes.BOTH


def test_a_second_eye_that_only_half_shuts_but_falls_with_the_first_is_a_blink_at_onset():
    # our avatar's shut lid, seen by the iris model: one eye 0.25, the other never below 0.42
    t = np.arange(20) * (S // 30)
    left = np.array([0.95, 0.9, 1.0, 0.92, 0.97, 0.66, 0.25, 0.24, 0.57, 0.91] + [0.97] * 10)
    right = np.array([0.98, 0.96, 0.97, 0.98, 0.98, 0.79, 0.46, 0.42, 0.72, 0.92] + [0.97] * 10)
    events, _ = run(BlinkDetector(), t, left, right)
    assert [(e.phase, e.kind, e.eyes, e.publish, e.at_ns) for e in events] == [
        (Phase.ONSET, Kind.BLINK, Eyes.BOTH, True, t[6]), (Phase.END, Kind.BLINK, Eyes.BOTH, False, t[9])]


def test_a_lagging_second_eye_is_a_blink_once_it_has_come_down_with_the_first():
    t = np.arange(20) * (S // 30)
    left = np.array([1.0] * 5 + [0.5, 0.2, 0.05, 0.1, 0.4, 0.7] + [1.0] * 9)
    # two frames behind, and it never shuts
    right = np.array([1.0] * 5 + [0.95, 0.9, 0.6, 0.45, 0.6, 0.9] + [1.0] * 9)
    events, _ = run(BlinkDetector(), t, left, right)
    assert [(e.phase, e.kind, e.eyes, e.publish, e.at_ns) for e in events] == [
        (Phase.ONSET, Kind.BLINK, Eyes.BOTH, True, t[8]), (Phase.END, Kind.BLINK, Eyes.BOTH, False, t[10])]


def test_an_asymmetric_blink_whose_second_eye_half_closes_is_published_at_its_end():
    t = np.arange(20) * (S // 30)
    left = np.array([1.0] * 5 + [0.5, 0.2, 0.05, 0.1, 0.4, 0.7] + [1.0] * 9)
    # the second eye, already a little lowered, comes down slowly and only to 0.58 (no fast dip)
    right = np.array([0.85] * 5 + [0.8, 0.72, 0.65, 0.58, 0.6, 0.9] + [1.0] * 9)
    events, _ = run(BlinkDetector(), t, left, right)
    assert [(e.phase, e.kind, e.eyes, e.publish) for e in events] == [(Phase.END, Kind.BLINK, Eyes.BOTH, True)]
    # falling from open to 0.58 within 150 ms is a fast dip: closed too, so the onset fires
    right = np.array([1.0] * 5 + [0.9, 0.8, 0.7, 0.58, 0.6, 0.9] + [1.0] * 9)
    events, _ = run(BlinkDetector(), t, left, right)
    assert [(e.phase, e.kind, e.eyes, e.publish, e.at_ns) for e in events] == [
        (Phase.ONSET, Kind.BLINK, Eyes.BOTH, True, t[8]), (Phase.END, Kind.BLINK, Eyes.BOTH, False, t[10])]


def shallow_blinks(n: int, bottom: float = 0.47) -> tuple[np.ndarray, np.ndarray]:
    """n blinks 1.5 s apart whose shut lid measures `bottom` (as the iris model sees our avatar at
    1 m in dim light or at 35 deg yaw: bench/bench_blinks.py blinks_extra), with a little noise."""
    one = [0.95, 0.68, bottom + 0.04, bottom, bottom + 0.02, 0.66, 0.88]
    o = np.full(45 * n + 30, 0.95)
    for k in range(n):
        o[30 + 45 * k: 37 + 45 * k] = one
    o += np.random.default_rng(3).normal(0, 0.015, len(o))
    return np.arange(len(o)) * (S // 30), o


def test_shallow_blinks_the_first_published_at_its_end_then_at_onset_once_the_shut_level_is_known():
    t, o = shallow_blinks(4)
    detector = BlinkDetector()
    events, _ = run(detector, t, o, o + 0.01)
    published = [e for e in events if e.publish]
    assert [(e.phase, e.kind, e.eyes) for e in published] == [(Phase.END, Kind.BLINK, Eyes.BOTH)] + [
        (Phase.ONSET, Kind.BLINK, Eyes.BOTH)] * 3
    # the end: when the lids came back up through 0.6; later onsets: on the frame the lids fell to
    # within shut_margin of the learned level, the second of the closing
    assert published[0].at_ns == t[35]
    assert [e.at_ns for e in published[1:]] == [t[30 + 45 * k + 2] for k in (1, 2, 3)]
    assert detector.shut_level(0) == pytest.approx(0.47, abs=0.03)


def test_a_fast_squint_or_look_down_to_a_shallow_blinks_level_publishes_nothing_when_held():
    # the lids fall as fast as in a blink, to where a shallow blink's bottom would be, but stay
    t = np.arange(90) * (S // 30)
    o = np.array([0.95] * 30 + [0.7, 0.5] + [0.48] * 20 + [0.7] + [0.95] * 37)
    events, _ = run(BlinkDetector(), t, o, o + 0.01)
    assert not [e for e in events if e.publish]
    assert [e.kind for e in events] == [Kind.GLITCH]


def test_one_eye_glitch_squints_and_downward_looks_publish_nothing():
    t = np.arange(60) * (S // 30)
    cases = {}
    # a one-frame landmark glitch on one eye, the other open; and on one eye while both lids are
    # lowered by a look down (a fast fall to 0.5, 0.3 s before)
    o = np.full(60, 0.97)
    g = o.copy()
    g[10] = 0.05
    cases["glitch"] = (g, o)
    down = o.copy()
    down[20:40] = 0.5
    g = down.copy()
    g[29] = 0.05
    cases["glitch while looking down"] = (g, down)
    # squints and downward looks, fast (one frame) or over two, to 0.42 .. 0.6 on both eyes
    for level in (0.42, 0.5, 0.6):
        sq = o.copy()
        sq[20:40] = level
        cases[f"fast squint {level}"] = (sq, sq)
        sq2 = sq.copy()
        sq2[20] = (0.97 + level) / 2
        cases[f"squint {level} over two frames"] = (sq2, sq2 + 0.02)
    for name, (left, right) in cases.items():
        events, _ = run(BlinkDetector(), t, left, right)
        assert not [e for e in events if e.publish], name


def test_a_fast_wink_stays_a_wink_even_when_the_other_eye_narrows():
    t = np.arange(40) * (S // 30)
    wink = np.array([1.0] * 10 + [0.5, 0.1, 0.05, 0.05, 0.05, 0.2, 0.5, 0.8] + [1.0] * 22)
    other = np.array([1.0] * 10 + [0.85, 0.7, 0.68, 0.7, 0.7, 0.8, 0.9, 1.0] + [1.0] * 22)
    events, _ = run(BlinkDetector(), t, other, wink)
    assert [(e.kind, e.eyes) for e in events if e.publish] == [(Kind.WINK, Eyes.RIGHT)]
    assert [(e.phase, e.kind) for e in events][-1] == (Phase.END, Kind.WINK)


def test_nan_openness_is_not_trusted_and_does_not_break_a_blink():
    t = np.arange(20) * (S // 30)
    o = np.array([1.0] * 5 + [0.5, 0.2, 0.05, 0.05, 0.3, 0.7] + [1.0] * 9)
    left = o.copy()
    left[2] = np.nan
    events, steps = run(BlinkDetector(), t, left, o)
    assert steps[2].trusted == (False, True)
    assert [e.kind for e in events if e.publish] == [Kind.BLINK]
    assert trusted_eyes(float("nan"), 0.9) == (False, True)
    assert trusted_eyes(0.3, 0.59) == (False, False)


def test_with_one_eye_out_of_view_the_other_eyes_closure_is_a_blink():
    t = np.arange(20) * (S // 30)
    o = np.array([1.0] * 5 + [0.5, 0.2, 0.05, 0.05, 0.3, 0.7] + [1.0] * 9)
    unseen = np.full(20, np.nan)
    events, steps = run(BlinkDetector(), t, o, unseen)
    assert [(e.phase, e.kind, e.eyes, e.publish, e.at_ns) for e in events] == [
        (Phase.ONSET, Kind.BLINK, Eyes.BOTH, True, t[7]), (Phase.END, Kind.BLINK, Eyes.BOTH, False, t[10])]
    assert all(not s.trusted[1] for s in steps)


def test_combine_eyes_uses_only_trusted_eyes():
    a, b = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    np.testing.assert_allclose(combine_eyes(a, b, (True, True)), [0.5, 0.5, 0.0])
    np.testing.assert_allclose(combine_eyes(a, b, (False, True)), b)
    assert combine_eyes(a, b, (False, False)) is None
    np.testing.assert_allclose(combine_eyes(a, None, (True, True)), a)  # an eye not seen is not averaged in
    np.testing.assert_allclose(combine_eyes(a, np.array([np.nan, 0.0, 0.0]), (True, True)), a)  # nor a NaN one
    assert combine_eyes(None, None, (True, True)) is None


def test_blink_message_is_the_protocol_event():
    ev = LidEvent(Phase.ONSET, Kind.BLINK, Eyes.BOTH, 5 * S, 200 * MS, 5 * S + 60 * MS, publish=True)
    msg = blink_message(ev, 7)
    assert msg == BlinkEvent(start_ns=5 * S, duration_ns=200 * MS, eyes=Eyes.BOTH, blink_count=7)
    long = LidEvent(Phase.END, Kind.BLINK, Eyes.LEFT, 0, 2 * MAX_BLINK_NS, 0, publish=True)
    assert blink_message(long, 1).duration_ns == MAX_BLINK_NS
    with pytest.raises(ValueError):
        blink_message(LidEvent(Phase.END, Kind.GLITCH, Eyes.BOTH, 0, 1, 0, publish=False), 1)


def test_bad_params_are_refused():
    with pytest.raises(ValueError):
        BlinkParams(close_threshold=0.7, open_threshold=0.6)
    with pytest.raises(ValueError):
        BlinkParams(max_duration_ns=MAX_BLINK_NS + 1)
    with pytest.raises(ValueError):
        BlinkParams(confirm_samples=0)
    with pytest.raises(ValueError):
        BlinkParams(together_step=0.3, together_drop=0.2)
    with pytest.raises(ValueError):
        BlinkParams(together_partner=0.7)
