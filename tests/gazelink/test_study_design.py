"""The study's trial order: seeded, balanced, conditions in counterbalanced blocks."""

from collections import Counter

import pytest

from gazelink.study.design import CONDITIONS, condition_named, default_offsets_cm, parse_offsets, trial_list


def test_default_design_is_the_papers():
    offsets = default_offsets_cm()
    assert offsets == tuple(float(x) for x in range(-20, 21, 2))
    assert [(c.name, c.distance_m, c.head_yaw_deg) for c in CONDITIONS] == [
        ("70cm", 0.70, 0.0), ("150cm", 1.50, 0.0), ("70cm-35deg", 0.70, 35.0)]
    trials = trial_list()
    assert len(trials) == 3 * 21 * 2
    assert [t.index for t in trials] == list(range(len(trials)))


def test_same_seed_same_order_other_seed_other_order():
    key = lambda ts: [(t.condition.name, t.offset_cm, t.repetition) for t in ts]  # noqa: E731
    assert key(trial_list(seed=7)) == key(trial_list(seed=7))
    assert key(trial_list(seed=7)) != key(trial_list(seed=8))
    # not just a rotation of the blocks: the order inside a block changes too
    a = [t.offset_cm for t in trial_list(seed=7) if t.condition.name == "70cm"]
    b = [t.offset_cm for t in trial_list(seed=10) if t.condition.name == "70cm"]  # same block position (10 % 3 == 1)
    assert a != b


@pytest.mark.parametrize("seed", [0, 1, 2, 5, 123])
def test_every_condition_and_offset_exactly_repetitions_times(seed):
    trials = trial_list(repetitions=3, seed=seed)
    counts = Counter((t.condition.name, t.offset_cm) for t in trials)
    assert set(counts.values()) == {3}
    assert len(counts) == 3 * 21
    reps = Counter((t.condition.name, t.offset_cm, t.repetition) for t in trials)
    assert set(reps.values()) == {1}


@pytest.mark.parametrize("seed", [0, 1, 4])
def test_blocks_and_sub_blocks(seed):
    offsets = default_offsets_cm()
    trials = trial_list(repetitions=2, seed=seed)
    n = len(offsets)
    names = [t.condition.name for t in trials]
    # each condition is one contiguous block (a viewer cannot change distance between trials)
    blocks = [names[i] for i in range(0, len(names), 2 * n)]
    assert sorted(blocks) == sorted(c.name for c in CONDITIONS)
    for b in range(3):
        assert len(set(names[b * 2 * n:(b + 1) * 2 * n])) == 1
    # inside a block, repetition r is a sub-block holding every offset once, shuffled
    for start in range(0, len(trials), n):
        sub = trials[start:start + n]
        assert sorted(t.offset_cm for t in sub) == sorted(offsets)
        assert len({t.repetition for t in sub}) == 1
        assert [t.offset_cm for t in sub] != sorted(offsets)


def test_block_order_is_counterbalanced_over_consecutive_seeds():
    firsts = []
    positions = {c.name: set() for c in CONDITIONS}
    for seed in range(3):
        order = list(dict.fromkeys(t.condition.name for t in trial_list(seed=seed)))
        firsts.append(order[0])
        for i, name in enumerate(order):
            positions[name].add(i)
    assert sorted(firsts) == sorted(c.name for c in CONDITIONS)
    assert all(p == {0, 1, 2} for p in positions.values())


def test_offsets_and_conditions_parse_or_say_why():
    assert parse_offsets("-4:4:2") == (-4.0, -2.0, 0.0, 2.0, 4.0)
    assert parse_offsets("-3,0,5") == (-3.0, 0.0, 5.0)
    for bad in ("", "a,b", "4:-4:2", "0:4:0", "1,1", "0,500"):
        with pytest.raises(ValueError, match="offsets"):
            parse_offsets(bad)
    assert condition_named("100cm").distance_m == 1.0
    assert condition_named("70cm-20deg").head_yaw_deg == 20.0
    with pytest.raises(ValueError, match="unknown condition"):
        condition_named("far")
    with pytest.raises(ValueError, match="no offsets"):
        trial_list(offsets_cm=())
