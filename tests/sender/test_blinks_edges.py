"""Blink detection's settings and helpers at their edges: the tuned parameters, every validation
on both sides of its bound with its own words, the threshold crossing, the protocol message and
the stateless trust (mutants the behavioural blink tests let through, bench/mutation.sh)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gazelink.protocol.messages import MAX_BLINK_NS, BlinkEvent, Eyes
from gazelink.sender import blinks as bl

MS = 1_000_000


def test_the_tuned_parameters():
    assert dataclasses.asdict(bl.BlinkParams()) == {
        "close_threshold": 0.4, "open_threshold": 0.6, "confirm_samples": 2, "min_duration_ns": 50 * MS,
        "max_duration_ns": 1000 * MS, "wink_confirm_ns": 100 * MS, "together_window_ns": 150 * MS,
        "together_step": 0.08, "together_drop": 0.3, "together_partner": 0.55, "dip_drop": 0.38,
        "dip_level": 0.6, "shut_margin": 0.12, "dip_max_duration_ns": 500 * MS, "wink_other_open": 0.6,
        "nominal_duration_ns": 200 * MS, "duration_history": 9, "trust_threshold": 0.6,
        "reopen_guard_ns": 40 * MS, "drop_margin": 0.2, "drop_window_ns": 70 * MS, "asymmetry_margin": 0.15,
    }
    assert bl.BlinkParams.__dataclass_params__.frozen and bl.LidEvent.__dataclass_params__.frozen


REFUSALS = [
    ({"close_threshold": 0.0}, "need 0 < close_threshold < open_threshold <= 1"),
    ({"close_threshold": 0.6}, "need 0 < close_threshold < open_threshold <= 1"),
    ({"open_threshold": 1.01, "dip_level": 0.6}, "need 0 < close_threshold < open_threshold <= 1"),
    ({"confirm_samples": 0}, "confirm_samples and duration_history must be at least 1"),
    ({"duration_history": 0}, "confirm_samples and duration_history must be at least 1"),
    ({"min_duration_ns": -1}, f"need 0 <= min_duration_ns < max_duration_ns <= {MAX_BLINK_NS}"),
    ({"min_duration_ns": 1000 * MS, "nominal_duration_ns": 1000 * MS, "dip_max_duration_ns": 1000 * MS},
     f"need 0 <= min_duration_ns < max_duration_ns <= {MAX_BLINK_NS}"),
    ({"max_duration_ns": MAX_BLINK_NS + 1}, f"need 0 <= min_duration_ns < max_duration_ns <= {MAX_BLINK_NS}"),
    ({"nominal_duration_ns": 49 * MS}, "nominal_duration_ns must be within min .. max duration"),
    ({"nominal_duration_ns": 1001 * MS}, "nominal_duration_ns must be within min .. max duration"),
    ({"wink_confirm_ns": -1}, "wink_confirm_ns, reopen_guard_ns and drop_window_ns must not be negative"),
    ({"reopen_guard_ns": -1}, "wink_confirm_ns, reopen_guard_ns and drop_window_ns must not be negative"),
    ({"drop_window_ns": -1}, "wink_confirm_ns, reopen_guard_ns and drop_window_ns must not be negative"),
    ({"drop_margin": 0.0}, "drop_margin and asymmetry_margin must be positive"),
    ({"asymmetry_margin": 0.0}, "drop_margin and asymmetry_margin must be positive"),
    ({"shut_margin": 0.0}, "need 0 < shut_margin < 1 and min_duration_ns <= dip_max_duration_ns <= max_duration_ns"),
    ({"shut_margin": 1.0}, "need 0 < shut_margin < 1 and min_duration_ns <= dip_max_duration_ns <= max_duration_ns"),
    ({"dip_max_duration_ns": 49 * MS},
     "need 0 < shut_margin < 1 and min_duration_ns <= dip_max_duration_ns <= max_duration_ns"),
    ({"dip_max_duration_ns": 1001 * MS},
     "need 0 < shut_margin < 1 and min_duration_ns <= dip_max_duration_ns <= max_duration_ns"),
    ({"together_window_ns": 0}, "need together_window_ns > 0 and 0 < together_step < together_drop < 1"),
    ({"together_step": 0.0}, "need together_window_ns > 0 and 0 < together_step < together_drop < 1"),
    ({"together_step": 0.3}, "need together_window_ns > 0 and 0 < together_step < together_drop < 1"),
    ({"together_drop": 1.0}, "need together_window_ns > 0 and 0 < together_step < together_drop < 1"),
    ({"dip_level": 0.39}, "need close_threshold <= dip_level <= open_threshold and 0 < dip_drop < 1"),
    ({"dip_level": 0.61}, "need close_threshold <= dip_level <= open_threshold and 0 < dip_drop < 1"),
    ({"dip_drop": 0.0}, "need close_threshold <= dip_level <= open_threshold and 0 < dip_drop < 1"),
    ({"dip_drop": 1.0}, "need close_threshold <= dip_level <= open_threshold and 0 < dip_drop < 1"),
    ({"together_partner": 0.39}, "together_partner must be within close_threshold .. open_threshold"),
    ({"together_partner": 0.61}, "together_partner must be within close_threshold .. open_threshold"),
]


@pytest.mark.parametrize("kw,words", REFUSALS)
def test_each_bad_setting_is_refused_in_its_own_words(kw, words):
    with pytest.raises(ValueError) as err:
        bl.BlinkParams(**kw)
    assert str(err.value) == words


ACCEPTED = [
    {"open_threshold": 1.0}, {"confirm_samples": 1, "duration_history": 1},
    {"min_duration_ns": 0, "wink_confirm_ns": 0, "reopen_guard_ns": 0, "drop_window_ns": 0},
    {"max_duration_ns": MAX_BLINK_NS}, {"nominal_duration_ns": 50 * MS}, {"nominal_duration_ns": 1000 * MS},
    {"dip_max_duration_ns": 50 * MS}, {"dip_max_duration_ns": 1000 * MS}, {"together_window_ns": 1},
    {"dip_level": 0.4}, {"dip_level": 0.6, "together_partner": 0.4}, {"together_partner": 0.6},
    {"close_threshold": 0.3, "dip_level": 0.3, "together_partner": 0.3},
]


@pytest.mark.parametrize("kw", ACCEPTED)
def test_settings_on_their_bounds_are_accepted(kw):
    assert all(getattr(bl.BlinkParams(**kw), k) == v for k, v in kw.items())


def test_a_crossing_is_interpolated_and_clamped_to_its_interval():
    assert bl._crossing(0, 1.0, 100, 0.0, 0.6) == 40
    assert bl._crossing(0, 0.0, 100, 1.0, 0.6) == 60  # on the way up
    assert bl._crossing(0, 0.5, 100, 0.0, 0.6) == 0 and bl._crossing(0, 1.0, 100, 0.8, 0.6) == 100
    assert bl._crossing(10, 0.5, 20, 0.5, 0.6) == 20  # flat: the later sample
    assert bl._crossing(0, 1.0, 3, 0.0, 0.5) == 2  # 1.5 ns: rounded half to even
    assert bl._crossing(0, 1.0, 5, 0.0, 0.5) == 2  # 2.5 ns: rounded half to even


def test_only_a_published_event_becomes_a_protocol_message():
    ev = bl.LidEvent(bl.Phase.ONSET, bl.Kind.WINK, Eyes.LEFT, -5, MAX_BLINK_NS + 10, 30, publish=True)
    assert bl.blink_message(ev, 4) == BlinkEvent(0, MAX_BLINK_NS, Eyes.LEFT, 4)  # clamped into the protocol
    ok = dataclasses.replace(ev, start_ns=7, duration_ns=180 * MS)
    assert bl.blink_message(ok, 5) == BlinkEvent(7, 180 * MS, Eyes.LEFT, 5)
    quiet = dataclasses.replace(ev, phase=bl.Phase.END, kind=bl.Kind.GLITCH, publish=False)
    with pytest.raises(ValueError) as err:
        bl.blink_message(quiet, 5)
    assert str(err.value) == "a glitch end event is not published"


def test_stateless_trust_is_finite_and_at_least_the_threshold():
    assert bl.trusted_eyes(0.6, 0.59) == (True, False)
    assert bl.trusted_eyes(0.59, 0.6) == (False, True)
    assert bl.trusted_eyes(math.nan, math.inf) == (False, False)
    assert bl.trusted_eyes(0.5, 0.7, threshold=0.5) == (True, True)
    assert bl.trusted_eyes(-math.inf, 1.0) == (False, True)


def test_combine_eyes_averages_only_finite_trusted_eyes():
    a, b = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    assert np.allclose(bl.combine_eyes(a, b, (True, False)), a)
    assert np.allclose(bl.combine_eyes(a, np.array([np.inf, 0, 0]), (True, True)), a)
    assert bl.combine_eyes(np.array([np.nan, 0, 0]), None, (True, True)) is None


def feed(detector: bl.BlinkDetector, rows) -> list[bl.BlinkStep]:
    """(t ms, left, right) samples in; the detector's steps out."""
    return [detector.update(int(t * MS), left, right) for t, left, right in rows]


def events(steps: list[bl.BlinkStep]) -> list[tuple]:
    return [(e.phase, e.kind, e.eyes, e.start_ns, e.duration_ns, e.at_ns, e.publish) for s in steps for e in s.events]


def test_a_step_closure_by_hand():
    """Open, shut on three samples, open: the onset on the second firm sample, the span from the
    crossings of open_threshold on the way down (47.67 ms) and up (105 ms)."""
    steps = feed(bl.BlinkDetector(), [(0, 1.0, 1.0), (33, 1.0, 1.0), (66, 0.1, 0.1), (100, 0.2, 0.2), (110, 1.0, 1.0)])
    B, ON, END = bl.Kind.BLINK, bl.Phase.ONSET, bl.Phase.END
    assert events(steps) == [(ON, B, Eyes.BOTH, 47_666_667, 200 * MS, 100 * MS, True),
                             (END, B, Eyes.BOTH, 47_666_667, 57_333_333, 110 * MS, False)]
    assert [s.closed for s in steps] == [(False, False)] * 2 + [(True, True)] * 2 + [(False, False)]


@pytest.mark.parametrize("at,trusted", [(144, False), (145, True)])
def test_an_eye_is_trusted_again_40_ms_after_it_reopened(at, trusted):
    rows = [(0, 1.0, 1.0), (33, 1.0, 1.0), (66, 0.1, 0.1), (100, 0.2, 0.2), (110, 1.0, 1.0), (at, 1.0, 1.0)]
    steps = feed(bl.BlinkDetector(), rows)  # reopened at 105 ms (the crossing of 0.6)
    assert steps[-1].trusted == (trusted, trusted) and steps[-1].closed == (False, False)
    assert steps[-2].trusted == (False, False)


def test_an_eye_whose_lid_fell_more_than_the_margin_in_70_ms_is_not_trusted():
    p = bl.BlinkParams(drop_margin=0.25)
    assert feed(bl.BlinkDetector(p), [(0, 1.0, 1.0), (70, 0.75, 0.74)])[-1].trusted == (True, False)
    # a sample just over 70 ms old no longer counts
    assert feed(bl.BlinkDetector(p), [(0, 1.0, 1.0), (71, 0.74, 0.74)])[-1].trusted == (True, True)


def test_an_eye_much_less_open_than_the_other_is_not_trusted():
    p = bl.BlinkParams(asymmetry_margin=0.125)
    assert feed(bl.BlinkDetector(p), [(0, 1.0, 0.875)])[-1].trusted == (True, True)
    assert feed(bl.BlinkDetector(p), [(0, 1.0, 0.87)])[-1].trusted == (True, False)
    assert feed(bl.BlinkDetector(p), [(0, 0.87, 1.0)])[-1].trusted == (False, True)
    assert feed(bl.BlinkDetector(), [(0, 1.0, math.nan)])[-1].trusted == (True, False)  # nothing to compare with


def test_trust_starts_at_the_threshold():
    assert feed(bl.BlinkDetector(), [(0, 0.6, 0.5999)])[-1].trusted == (True, False)
    assert feed(bl.BlinkDetector(bl.BlinkParams(trust_threshold=0.5, asymmetry_margin=0.5)),
                [(0, 0.5, 0.4999)])[-1].trusted == (True, False)


@pytest.mark.parametrize("last,reported_at", [(1004, 1014), (1005, 1005)])
def test_eyes_closed_is_reported_once_the_closure_outlasts_a_second(last, reported_at):
    steps = feed(bl.BlinkDetector(), [(0, 1.0, 1.0), (10, 0.0, 0.0), (20, 0.0, 0.0), (last, 0.0, 0.0),
                                      (last + 10, 1.0, 1.0)])  # down at 4 ms
    closed = [e for s in steps for e in s.events if e.kind is bl.Kind.CLOSED]
    assert [(e.phase, e.start_ns, e.duration_ns, e.at_ns, e.publish) for e in closed] == [
        (bl.Phase.ONSET, 4 * MS, (reported_at - 4) * MS, reported_at * MS, False),
        (bl.Phase.END, 4 * MS, (last + 6 - 4) * MS, (last + 10) * MS, False)]


@pytest.mark.parametrize("shut_until,kind", [(47, bl.Kind.GLITCH), (48, bl.Kind.BLINK)])
def test_a_blink_lasts_at_least_50_ms(shut_until, kind):
    steps = feed(bl.BlinkDetector(), [(0, 1.0, 1.0), (10, 0.0, 0.0), (shut_until, 0.0, 0.0),
                                      (shut_until + 10, 1.0, 1.0)])  # 4 ms .. shut_until + 6 ms
    end = steps[-1].events[-1]
    assert (end.phase, end.kind, end.eyes, end.duration_ns) == (bl.Phase.END, kind, Eyes.BOTH, (shut_until + 2) * MS)


@pytest.mark.parametrize("shut_until,kind", [(97, bl.Kind.GLITCH), (98, bl.Kind.WINK)])
def test_a_wink_lasts_at_least_its_confirmation_time(shut_until, kind):
    steps = feed(bl.BlinkDetector(), [(0, 1.0, 1.0), (10, 0.0, 1.0), (20, 0.0, 1.0), (shut_until, 0.0, 1.0),
                                      (shut_until + 10, 1.0, 1.0)])
    assert events(steps) == [(bl.Phase.END, kind, Eyes.LEFT, 4 * MS, (shut_until + 2) * MS, (shut_until + 10) * MS,
                              kind is bl.Kind.WINK)]
    right = feed(bl.BlinkDetector(), [(0, 1.0, 1.0), (10, 1.0, 0.0), (20, 1.0, 0.0), (shut_until, 1.0, 0.0),
                                      (shut_until + 10, 1.0, 1.0)])
    assert events(right)[0][1:3] == (kind, Eyes.RIGHT)


def test_a_held_wink_fires_its_onset_after_100_ms():
    steps = feed(bl.BlinkDetector(), [(0, 1.0, 1.0), (10, 0.0, 1.0), (109, 0.0, 1.0), (110, 0.0, 1.0)])
    assert events(steps) == [(bl.Phase.ONSET, bl.Kind.WINK, Eyes.LEFT, 4 * MS, 200 * MS, 110 * MS, True)]


def test_the_expected_duration_is_the_median_of_the_measured_blinks_and_survives_a_reset():
    detector, t, onsets, ends = bl.BlinkDetector(), 0, [], []
    assert detector.expected_duration_ns == 200 * MS and detector.shut_level(0) is None
    for dur, (lo_left, lo_right) in zip((60, 100, 300), ((0.1, 0.3), (0.2, 0.1), (0.05, 0.2)), strict=True):
        steps = feed(detector, [(t, 1.0, 1.0), (t + 10, lo_left, lo_right), (t + 10 + dur - 8, lo_left, lo_right),
                                (t + 10 + dur, 1.0, 1.0)])
        onsets += [e for s in steps for e in s.events if e.phase is bl.Phase.ONSET]
        ends += [e for s in steps for e in s.events if e.phase is bl.Phase.END]
        t += 1000
    assert [e.kind for e in onsets + ends] == [bl.Kind.BLINK] * 6
    # each onset announces the expected duration, or the time already shut if that is longer
    assert onsets[0].duration_ns == 200 * MS
    assert [e.duration_ns for e in onsets[1:]] == [e.at_ns - e.start_ns for e in onsets[1:]]
    assert onsets[1].duration_ns > ends[0].duration_ns
    # the median of the measured blinks, not their mean
    measured = sorted(e.duration_ns for e in ends)
    assert detector.expected_duration_ns == measured[1] != sum(measured) // 3
    assert detector.shut_level(0) == 0.1 and detector.shut_level(1) == 0.2
    detector.reset()
    assert detector.expected_duration_ns == measured[1] and detector.shut_level(0) == 0.1


def test_the_event_labels():
    assert [k.value for k in bl.Kind] == ["blink", "wink", "closed", "glitch"]
    assert [p.value for p in bl.Phase] == ["onset", "end"]
    assert bl.BlinkStep.__dataclass_params__.frozen


def onset_at(steps: list[bl.BlinkStep]) -> list[int]:
    """When blink onsets fired (ms)."""
    return [e.at_ns // MS for s in steps for e in s.events if e.phase is bl.Phase.ONSET and e.kind is bl.Kind.BLINK]


# Closing together (module docstring): the left eye crosses close_threshold while the right one,
# still above it, fell fast; both had begun to fall on the sample before.
FALLING, CROSSING = (0.85, 0.85), (0.3, 0.5)


def test_closing_together_fires_on_a_fresh_detectors_third_sample():
    # the open level needs one sample before the previous one: the open sample, the fall begun, the crossing
    steps = feed(bl.BlinkDetector(), [(0, 1.0, 1.0), (33, *FALLING), (66, *CROSSING)])
    assert onset_at(steps) == [66]


def test_the_open_level_is_the_highest_sample_in_the_window_whenever_it_came():
    steps = feed(bl.BlinkDetector(), [(0, 0.7, 0.7), (33, 0.7, 0.7), (66, 1.0, 1.0), (100, *FALLING), (133, *CROSSING)])
    assert onset_at(steps) == [133]


def test_a_sample_150_ms_before_the_previous_one_is_still_in_the_window():
    steps = feed(bl.BlinkDetector(), [(0, 1.0, 1.0), (75, 0.8, 0.8), (150, 0.9, 0.9), (183, *CROSSING)])
    assert onset_at(steps) == [183]


@pytest.mark.parametrize("rows", [
    [(0, 1.0, 1.0), (100, 0.8, 0.8), (200, 0.9, 0.9), (233, *CROSSING)],
    [(0, 1.0, 1.0), (200, 0.9, 0.9), (233, *CROSSING)],  # a gap: nothing else in the window
])
def test_a_sample_older_than_the_window_is_not_the_open_level(rows):
    # more than 150 ms before the previous sample: the eyes were not falling from it just now
    steps = feed(bl.BlinkDetector(), rows)
    assert onset_at(steps) == [] and steps[-1].closed == (True, False)


def test_a_fall_of_exactly_dip_drop_is_a_dip():
    steps = feed(bl.BlinkDetector(bl.BlinkParams(dip_drop=0.5)), [(0, 1.0, 1.0), (33, 1.0, 1.0), (66, 0.5, 1.0)])
    assert steps[-1].closed == (True, False)  # 0.5 is above close_threshold: closed by the dip


def test_a_closure_under_way_at_the_first_sample_starts_there():
    steps = feed(bl.BlinkDetector(), [(0, 0.1, 0.1), (33, 0.1, 0.1), (66, 1.0, 1.0)])
    (end,) = [e for s in steps for e in s.events if e.phase is bl.Phase.END]
    assert (end.kind, end.start_ns) == (bl.Kind.BLINK, 0)


def the_end(steps: list[bl.BlinkStep]) -> bl.LidEvent:
    (end,) = [e for s in steps for e in s.events if e.phase is bl.Phase.END]
    return end


def test_a_closure_after_a_sample_exactly_at_open_threshold_starts_at_that_sample():
    # it came down through the threshold from there: the crossing is that sample itself
    steps = feed(bl.BlinkDetector(), [(0, 1.0, 1.0), (33, 0.6, 0.6), (66, 0.1, 0.1), (100, 0.1, 0.1), (133, 1.0, 1.0)])
    assert the_end(steps).start_ns == 33 * MS


def test_a_closure_from_eyes_already_below_open_at_the_first_sample_starts_at_that_sample():
    steps = feed(bl.BlinkDetector(), [(0, 0.5, 0.5), (33, 0.5, 0.5), (66, 0.1, 0.1), (100, 0.1, 0.1), (133, 1.0, 1.0)])
    assert the_end(steps).start_ns == 0


def test_an_eye_exactly_at_close_threshold_is_not_closed_and_reopens_exactly_at_open_threshold():
    slow = bl.BlinkParams(dip_drop=0.99)  # no dip: only the thresholds decide
    assert feed(bl.BlinkDetector(slow), [(0, 1.0, 1.0), (33, 1.0, 1.0), (66, 0.4, 0.4)])[-1].closed == (False, False)
    steps = feed(bl.BlinkDetector(), [(0, 1.0, 1.0), (33, 1.0, 1.0), (66, 0.1, 0.1), (100, 0.6, 0.6)])
    assert steps[-2].closed == (True, True) and steps[-1].closed == (False, False)


def test_a_dip_to_exactly_close_threshold_is_shallow_and_fires_no_onset():
    steps = feed(bl.BlinkDetector(), [(0, 1.0, 1.0), (33, 1.0, 1.0), (66, 0.4, 0.4), (100, 0.4, 0.4), (133, 1.0, 1.0)])
    assert steps[2].closed == (True, True) and onset_at(steps) == []
    assert the_end(steps).kind is bl.Kind.BLINK and the_end(steps).publish  # published at its end instead


def test_a_dip_exactly_shut_margin_above_this_users_shut_level_is_firm():
    detector = bl.BlinkDetector(bl.BlinkParams(shut_margin=0.125))
    first = feed(detector, [(0, 1.0, 1.0), (33, 1.0, 1.0), (66, 0.375, 0.375), (100, 0.375, 0.375), (133, 1.0, 1.0)])
    assert detector.shut_level(0) == detector.shut_level(1) == 0.375
    second = feed(detector, [(400, 1.0, 1.0), (433, 1.0, 1.0), (466, 0.5, 0.5), (500, 0.5, 0.5), (533, 1.0, 1.0)])
    assert onset_at(first) == [100] and onset_at(second) == [500]  # 0.5 = 0.375 + 0.125: firm on two samples


def test_one_eye_shut_on_a_single_sample_while_the_other_is_half_way_is_a_glitch():
    # the left lid: one sample shut, then low but neither shut nor a fast dip; the right stays half-way
    rows = [(0, 0.75, 0.55), (33, 0.75, 0.55), (66, 0.1, 0.55), (100, 0.45, 0.55), (133, 0.45, 0.55), (166, 0.75, 0.55)]
    steps = feed(bl.BlinkDetector(), rows)
    assert [s.closed for s in steps[2:]] == [(True, False)] * 3 + [(False, False)]
    assert the_end(steps).kind is bl.Kind.GLITCH and the_end(steps).duration_ns > 50 * MS


def test_an_eye_back_exactly_at_open_threshold_has_come_up():
    # the fall that began at 26.4 ms ended at 66 ms: the next closure starts from its own fall
    rows = [(0, 1.0, 1.0), (33, 0.5, 0.5), (66, 0.6, 0.6), (100, 0.1, 0.1), (133, 0.1, 0.1), (166, 1.0, 1.0)]
    assert the_end(feed(bl.BlinkDetector(), rows)).start_ns == 66 * MS


def test_the_shut_level_is_of_the_last_duration_history_blinks_only():
    detector = bl.BlinkDetector(bl.BlinkParams(duration_history=1))
    for t, low in ((0, 0.1), (1000, 0.3)):
        feed(detector, [(t, 1.0, 1.0), (t + 33, 1.0, 1.0), (t + 66, low, low), (t + 100, low, low),
                        (t + 133, 1.0, 1.0)])
    assert detector.shut_level(0) == detector.shut_level(1) == 0.3


def test_a_reset_forgets_a_closure_under_way():
    detector = bl.BlinkDetector()
    assert feed(detector, [(0, 1.0, 1.0), (33, 1.0, 1.0), (66, 0.1, 0.1)])[-1].closed == (True, True)
    detector.reset()
    (step,) = feed(detector, [(100, 1.0, 1.0)])
    assert step.closed == (False, False) and step.events == () and step.trusted == (True, True)


def test_an_episode_in_which_both_eyes_closed_is_a_blink_though_one_reopened_first():
    # both shut on one sample (no onset yet), the left open again while the right lingers half-way
    rows = [(0, 0.75, 0.75), (33, 0.75, 0.75), (66, 0.35, 0.3), (100, 0.75, 0.45), (133, 0.75, 0.75)]
    steps = feed(bl.BlinkDetector(), rows)
    assert [s.closed for s in steps[2:]] == [(True, True), (False, True), (False, False)] and onset_at(steps) == []
    assert (the_end(steps).kind, the_end(steps).eyes) == (bl.Kind.BLINK, Eyes.BOTH)


def lingering(t0: int, t1: int, left: float, right: float) -> list[tuple]:
    """Samples every 33 ms from t0 to t1 (ms) at the given openness."""
    return [(t, left, right) for t in range(t0, t1 + 1, 33)]


def test_a_closure_that_fired_its_onset_is_firm_however_long_its_lids_then_linger_half_way():
    # closing together at 66 ms (the left eye firmly shut on that one sample), then both lids
    # half-way for longer than dip_max_duration_ns: still a blink, not a squint
    rows = [(0, 1.0, 1.0), (33, *FALLING), (66, *CROSSING), *lingering(100, 700, 0.5, 0.5), (733, 1.0, 1.0)]
    steps = feed(bl.BlinkDetector(), rows)
    assert onset_at(steps) == [66]
    end = the_end(steps)
    assert end.kind is bl.Kind.BLINK and bl.BlinkParams().dip_max_duration_ns < end.duration_ns < 1000 * MS


def test_one_eye_firmly_shut_on_confirm_samples_makes_a_long_asymmetric_closure_a_blink():
    # the left lid shut on exactly two samples (no onset: the right stays half-way), then low
    # but not shut for longer than dip_max_duration_ns
    rows = [(0, 0.75, 0.55), (33, 0.75, 0.55), (66, 0.1, 0.55), (100, 0.1, 0.55), *lingering(133, 700, 0.45, 0.55),
            (733, 0.75, 0.55)]
    steps = feed(bl.BlinkDetector(), rows)
    assert onset_at(steps) == [] and all(s.closed == (True, False) for s in steps[2:-1])
    end = the_end(steps)
    assert end.kind is bl.Kind.BLINK and bl.BlinkParams().dip_max_duration_ns < end.duration_ns < 1000 * MS


def test_a_closure_handed_from_one_eye_to_the_other_is_of_both_eyes():
    # the left shut, then the right shut as the left reopened, for over a second: eyes closed, both
    rows = [(0, 1.0, 1.0), (33, 0.1, 1.0), (66, 1.0, 0.1), *lingering(99, 1200, 1.0, 0.1), (1233, 1.0, 1.0)]
    steps = feed(bl.BlinkDetector(), rows)
    assert steps[1].closed == (True, False) and steps[2].closed == (False, True)
    closed = [e for s in steps for e in s.events if e.kind is bl.Kind.CLOSED]
    assert [(e.phase, e.eyes) for e in closed] == [(bl.Phase.ONSET, Eyes.BOTH), (bl.Phase.END, Eyes.BOTH)]


def test_a_wink_fires_on_its_second_firm_sample_once_held_100_ms():
    steps = feed(bl.BlinkDetector(), [(0, 1.0, 1.0), (10, 0.0, 1.0), (110, 0.0, 1.0)])
    assert [(e.phase, e.kind, e.at_ns) for e in steps[-1].events] == [(bl.Phase.ONSET, bl.Kind.WINK, 110 * MS)]


def test_a_wink_beside_an_eye_exactly_at_wink_other_open_is_a_wink():
    rows = [(0, 1.0, 0.6), (10, 0.0, 0.6), (20, 0.0, 0.6), (200, 0.0, 0.6), (210, 1.0, 0.6)]
    kinds = [(e.phase, e.kind) for s in feed(bl.BlinkDetector(), rows) for e in s.events]
    assert kinds == [(bl.Phase.ONSET, bl.Kind.WINK), (bl.Phase.END, bl.Kind.WINK)]


@pytest.mark.parametrize("params,rows", [
    # the previous sample exactly together_step below the open level
    ({"together_step": 0.125}, [(0, 1.0, 1.0), (33, 0.875, 0.875), (66, *CROSSING)]),
    # the partner eye exactly together_drop below it
    ({"together_drop": 0.5}, [(0, 1.0, 1.0), (33, *FALLING), (66, 0.3, 0.5)]),
])
def test_closing_together_holds_on_its_bounds(params, rows):
    assert onset_at(feed(bl.BlinkDetector(bl.BlinkParams(**params)), rows)) == [66]


@pytest.mark.parametrize("params,rows", [
    # the partner fell less than together_drop (0.28 from 0.8)
    ({}, [(0, 0.8, 0.8), (33, 0.7, 0.7), (66, 0.3, 0.52)]),
    # the partner exactly at together_partner
    ({"together_partner": 0.5}, [(0, 1.0, 1.0), (33, *FALLING), (66, 0.3, 0.5)]),
])
def test_a_partner_eye_short_of_its_bounds_is_not_closing_together(params, rows):
    assert onset_at(feed(bl.BlinkDetector(bl.BlinkParams(**params)), rows)) == []


def test_a_closure_of_exactly_max_duration_is_a_blink_and_one_of_exactly_min_duration_too():
    # samples exactly at open_threshold: the closure runs from the one before to the one after
    held = [(0, 1.0, 1.0), (10, 0.6, 0.6), *lingering(30, 1000, 0.1, 0.1), (1010, 0.6, 0.6)]
    end = the_end(feed(bl.BlinkDetector(), held))
    assert (end.kind, end.duration_ns) == (bl.Kind.BLINK, 1000 * MS)
    # one eye shut on two samples while the other stayed half-way: an asymmetric blink of 50 ms
    short = [(0, 0.75, 0.55), (10, 0.6, 0.55), (30, 0.1, 0.55), (45, 0.1, 0.55), (60, 0.6, 0.55)]
    end = the_end(feed(bl.BlinkDetector(), short))
    assert (end.kind, end.duration_ns) == (bl.Kind.BLINK, 50 * MS)


def test_a_clock_stepping_back_gives_a_closure_of_no_time_never_a_negative_one():
    rows = [(100, 1.0, 1.0), (133, 0.1, 0.1), (166, 0.1, 0.1), (50, 1.0, 1.0)]  # the last sample stamped earlier
    end = the_end(feed(bl.BlinkDetector(), rows))
    assert (end.kind, end.duration_ns) == (bl.Kind.GLITCH, 0)


def test_a_shallow_closure_of_exactly_dip_max_duration_is_still_a_blink():
    # a fast dip to 0.5 (never below close_threshold, so never firm), from and back to exactly open_threshold
    rows = [(0, 1.0, 1.0), (10, 0.6, 0.6), *lingering(30, 492, 0.5, 0.5), (510, 0.6, 0.6)]
    steps = feed(bl.BlinkDetector(), rows)
    end = the_end(steps)
    assert onset_at(steps) == [] and (end.kind, end.duration_ns) == (bl.Kind.BLINK, 500 * MS)


def test_a_wink_is_not_confirmed_while_the_winking_eye_is_unseen():
    # firmly shut on two samples, then lost: nothing before the gap counts for its onset
    rows = [(0, 1.0, 1.0), (10, 0.0, 1.0), (20, 0.0, 1.0), (50, math.nan, 1.0), (110, math.nan, 1.0)]
    assert [e for s in feed(bl.BlinkDetector(), rows) for e in s.events] == []
