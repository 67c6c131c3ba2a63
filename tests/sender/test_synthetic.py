from itertools import pairwise

import numpy as np

from gazelink.protocol.layout import load_layout
from gazelink.sender.sources import SyntheticSource
from gazelink.sender.synthetic import S, ScriptedParticipant

LAYOUT = load_layout()


def test_blinks_about_every_three_seconds_for_a_fifth_of_a_second():
    p = ScriptedParticipant(LAYOUT, "a", seed=3)
    blinks = p.blinks_between(0, 120 * S)
    starts = np.array([b[1] for b in blinks]) / S
    durations = np.array([b[2] for b in blinks]) / S
    assert 2.6 < np.mean(np.diff(starts)) < 3.4 and np.std(np.diff(starts)) > 0.1  # jittered
    assert np.all((durations > 0.16) & (durations < 0.24))
    assert [b[0] for b in blinks] == list(range(1, len(blinks) + 1))


def test_looks_at_the_others_eyes_and_elsewhere():
    p = ScriptedParticipant(LAYOUT, "a", seed=3)
    eyes_b = LAYOUT.site("b").seat.eyes
    samples = [p.gaze(t * S // 10) for t in range(600)]
    at_b = [g for g in samples if g.target == "b"]
    away = [g for g in samples if g.target == ""]
    assert 0.45 < len(at_b) / len(samples) < 0.8 and away
    assert all(np.allclose(g.fixation, eyes_b) for g in at_b)
    assert all(np.linalg.norm(np.subtract(g.fixation, eyes_b)) > 0.2 for g in away)


def test_with_three_sites_each_other_is_looked_at_in_turn_never_twice_in_a_row():
    three = load_layout("three-sites")
    for seed in range(20):
        p = ScriptedParticipant(three, "a", seed=seed)
        looks = [p.segment_at(t * S // 20) for t in range(60 * 20)]
        targets = [seg.target for seg in dict.fromkeys(looks) if seg.target]
        assert all(x != y for x, y in pairwise(targets)), (seed, targets)
        for other in ("b", "c"):  # the longest stretch without a look at `other`: 7.5 s
            at = np.array([seg.target == other for seg in looks])
            gaps = np.diff(np.flatnonzero(at)) / 20
            assert at[: 8 * 20].any() and gaps.max() <= 7.5 + 0.1, (seed, other, gaps.max())


def test_openness_dips_to_closed_during_a_blink_and_counts():
    p = ScriptedParticipant(LAYOUT, "a", seed=3)
    _, start, dur = p.blinks_between(0, 10 * S)[0]
    assert p.openness(start - 1) == 1.0
    assert p.openness(start + int(dur * 0.4)) < 0.05
    assert p.blink_count(start - 1) == 0 and p.blink_count(start) == 1


def test_same_seed_same_script():
    a, b = ScriptedParticipant(LAYOUT, "a", seed=9), ScriptedParticipant(LAYOUT, "a", seed=9)
    assert [a.gaze(t * S) for t in range(30)] == [b.gaze(t * S) for t in range(30)]


def test_source_ticks_at_its_rate_and_emits_each_blink_once():
    p = ScriptedParticipant(LAYOUT, "a", seed=3)
    src = SyntheticSource(p, start_ns=1_000, rate_hz=60)
    kinds = []
    for _ in range(60 * 10):
        now = src.next_time()
        kinds += [type(b).__name__ for b in src.take(now)]
    assert kinds.count("GazeState") == 600 and kinds.count("HeadPose") == 600
    assert kinds.count("BlinkEvent") == len(p.blinks_between(0, 10 * S))
