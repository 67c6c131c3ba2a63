"""Eye-contact width and bias from ratings whose answer is known, and the analyse command."""

import json
import math

import pytest

from gazelink.commands.study import main
from gazelink.study.analyse import (analyse, cone_width_cm, contact_range, plot, visual_angle_deg,
                                    write_tables)
from gazelink.study.observer import rating_for
from gazelink.study.ratings import Rating, read_ratings, write_ratings


def _ratings(condition, per_participant, offsets):
    """per_participant: {name: [[rep1 ratings by offset], [rep2 ...]]}."""
    out = []
    for who, reps in per_participant.items():
        for rep, ratings in enumerate(reps, 1):
            for off, r in zip(offsets, ratings, strict=True):
                out.append(Rating(who, condition, off, rep, r, 1.0))
    return out


def test_interpolated_width_and_bias_across_participants_and_repetitions():
    offsets = [-6, -4, -2, 0, 2, 4, 6]
    # means per offset: 1, 2, 4, 5, 4.5, 3, 1 — P1's repetitions average first, then the people
    ratings = _ratings("70cm", {
        "P1": [[1, 2, 4, 5, 4, 3, 1], [1, 2, 4, 5, 4, 3, 1]],
        "P2": [[1, 2, 4, 5, 5, 3, 1], [1, 2, 4, 5, 5, 3, 1]],
    }, offsets)
    (res,) = analyse(ratings)
    assert res.mean == (1, 2, 4, 5, 4.5, 3, 1)
    assert res.participants == 2 and res.trials == 28
    # left end: 4 is reached exactly at -2; right end: 4.5 at +2 falls to 3 at +4 → 2 + 2·(0.5/1.5)
    assert res.contact.low_cm == pytest.approx(-2.0)
    assert res.contact.high_cm == pytest.approx(2 + 2 / 3)
    assert res.width_cm == pytest.approx(4 + 2 / 3)
    assert res.bias_cm == pytest.approx(1 / 3)
    assert res.width_deg == pytest.approx(math.degrees(math.atan(0.02667 / 0.7) + math.atan(0.02 / 0.7)), abs=0.01)


def test_participants_weigh_the_same_whatever_their_repetitions():
    ratings = _ratings("150cm", {"A": [[5], [5], [5], [5]], "B": [[1]]}, [0])
    (res,) = analyse(ratings)
    assert res.mean == (3.0,)
    assert res.sd[0] == pytest.approx(math.sqrt(8))


def test_the_perfect_observer_on_the_papers_grid_finds_the_real_persons_width():
    offsets = [float(x) for x in range(-20, 21, 2)]
    for shift, width, bias in ((0.0, 8.0, 0.0), (1.0, 6.0, 1.0), (-2.0, 8.0, -2.0), (-3.0, 6.0, -3.0)):
        ratings = [Rating("m", "70cm", o, 1, rating_for(abs(o - shift)), 1.0) for o in offsets]
        (res,) = analyse(ratings)
        assert res.width_cm == pytest.approx(width), shift
        assert res.bias_cm == pytest.approx(bias), shift


def test_no_contact_open_ranges_and_plateaus():
    assert contact_range([-2, 0, 2], [3, 3.9, 2]) is None
    r = contact_range([-2, 0, 2], [4, 5, 4])
    assert (r.low_cm, r.high_cm, r.open_low, r.open_high) == (-2, 2, True, True)
    # the range is the run around the best offset, not every offset above 4
    r = contact_range([-10, -8, -6, -4, -2, 0, 2], [4, 4, 1, 1, 4, 5, 3])
    assert r.low_cm == pytest.approx(-2.0) and r.high_cm == pytest.approx(1.0) and not r.open_low
    # several best offsets: the one nearest 0
    r = contact_range([-8, -6, -4, 0, 2, 4], [5, 5, 1, 5, 4, 1])
    assert r.low_cm == pytest.approx(-1.0) and r.high_cm == pytest.approx(2.0)
    # unsorted input is sorted first
    assert contact_range([2, -2, 0], [4, 4, 5]).width_cm == 4


def test_references():
    assert cone_width_cm(0.7) == pytest.approx(6.36, abs=0.01)
    assert cone_width_cm(1.5) == pytest.approx(13.62, abs=0.01)
    assert visual_angle_deg(4.0, 0.7) == pytest.approx(3.27, abs=0.01)
    assert [rating_for(d) for d in (0, 2.9, 3, 4.9, 5, 6.9, 7, 9.9, 10, 50, None)] == [5, 5, 4, 4, 3, 3, 2, 2, 1, 1, 3]


def test_tables_and_plots_are_written(tmp_path):
    offsets = [float(x) for x in range(-20, 21, 2)]
    ratings = []
    for cond, shift in (("70cm", 0.0), ("150cm", 2.0), ("70cm-35deg", -1.0)):
        ratings += [Rating("m", cond, o, 1, rating_for(abs(o - shift)), 1.0) for o in offsets]
    results = analyse(ratings)
    assert [r.condition for r in results] == ["70cm", "150cm", "70cm-35deg"]
    means, summary = write_tables(results, tmp_path)
    doc = json.loads(summary.read_text())
    assert [c["condition"] for c in doc["conditions"]] == ["70cm", "150cm", "70cm-35deg"]
    assert doc["conditions"][1]["bias_cm"] == pytest.approx(2.0)
    assert len(means.read_text().splitlines()) == 1 + 3 * 21
    for p in plot(results, tmp_path, "test"):
        data = p.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000, p


def test_analyse_command_over_several_participants(tmp_path, capsys):
    offsets = [float(x) for x in range(-20, 21, 2)]
    files = []
    for who, shift in (("P1", 0.0), ("P2", 2.0)):
        rows = [Rating(who, "70cm", o, rep, rating_for(abs(o - shift)), 0.8) for o in offsets for rep in (1, 2)]
        files.append(str(write_ratings(tmp_path / f"{who}.csv", rows)))
    assert read_ratings(files[0])[0].response_time_s == pytest.approx(0.8)
    assert main(["analyse", *files, "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert "70cm: eye-contact width" in out
    (res,) = analyse([r for f in files for r in read_ratings(f)])
    assert res.participants == 2
    assert (res.width_cm, res.bias_cm) == (pytest.approx(8.0), pytest.approx(1.0))  # means 3.5, 4.5 | 4.5, 3.5
    assert f"width {res.width_cm:.1f} cm" in out and f"bias {res.bias_cm:+.1f} cm" in out
    assert (tmp_path / "out" / "rating_vs_offset_cm.png").exists()
    assert (tmp_path / "out" / "rating_vs_angle_deg.png").exists()
    assert (tmp_path / "out" / "width_summary.png").exists()
