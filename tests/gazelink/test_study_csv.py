"""Bad trials CSVs: one clear line naming the file and the row, exit code 2, no traceback."""

import subprocess
import sys

import pytest

from gazelink.commands.study import main

HEADER = "participant,condition,offset_cm,repetition,rating,response_time_s"
GOOD = ["P1,70cm,-2,1,4,0.91", "P1,70cm,0,1,5,0.80", "P1,70cm,2,1,4,1.02"]


def _csv(tmp_path, lines, name="t.csv"):
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return p


CASES = [
    ("missing column", ["participant,condition,offset_cm,repetition,response_time_s", "P1,70cm,0,1,0.8"],
     "row 1 (header): missing column(s) rating"),
    ("extra column", [HEADER + ",mood", "P1,70cm,0,1,5,0.8,happy"], "row 1 (header): unexpected column(s) 'mood'"),
    ("rating too high", [HEADER, *GOOD, "P1,70cm,4,1,6,0.9"], "row 5: rating 6 is outside 1..5"),
    ("rating zero", [HEADER, "P1,70cm,4,1,0,0.9", *GOOD], "row 2: rating 0 is outside 1..5"),
    ("rating not a number", [HEADER, *GOOD, "P1,70cm,4,1,five,0.9"], "row 5: rating 'five' is not a whole number"),
    ("empty condition", [HEADER, GOOD[0], "P1,,0,2,5,0.8"], "row 3: empty condition"),
    ("unknown condition", [HEADER, "P1,far,0,1,5,0.8"], "row 2: unknown condition 'far'"),
    ("too many fields", [HEADER, GOOD[0], "P1,70cm,0,1,5,0.8,extra"], "row 3: 7 fields, expected 6"),
    ("too few fields", [HEADER, "P1,70cm,0,1"], "row 2: 4 fields, expected 6"),
    ("offset not a number", [HEADER, "P1,70cm,left,1,5,0.8"], "row 2: offset_cm 'left' is not a number"),
    ("negative response time", [HEADER, "P1,70cm,0,1,5,-1"], "row 2: response_time_s -1 is negative"),
    ("duplicate trial", [HEADER, *GOOD, GOOD[1]], "row 5: the same trial as row 3"),
    ("header only", [HEADER], "no trials after the header"),
    ("empty file", [""], "empty file"),
]


@pytest.mark.parametrize("what,lines,message", CASES, ids=[c[0] for c in CASES])
def test_bad_csv_is_one_line_naming_the_row(tmp_path, capsys, what, lines, message):
    path = _csv(tmp_path, lines)
    assert main(["analyse", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert err.startswith("gazelink: error: ") and str(path) in err and message in err, err
    assert not (tmp_path / "out").exists()  # nothing written from bad input


def test_the_same_trial_in_two_files_is_refused(tmp_path, capsys):
    a = _csv(tmp_path, [HEADER, *GOOD], "a.csv")
    b = _csv(tmp_path, [HEADER, GOOD[1]], "b.csv")
    assert main(["analyse", str(a), str(b), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "b.csv" in err and "is also in" in err and str(a) in err


def test_the_real_command_prints_no_traceback(tmp_path):
    path = _csv(tmp_path, [HEADER, *GOOD, "P1,70cm,4,1,9,0.9"])
    run = subprocess.run([sys.executable, "-m", "gazelink", "study", "analyse", str(path), "--out",
                          str(tmp_path / "out")], capture_output=True, text=True, timeout=60)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [f"gazelink: error: {path} row 5: rating 9 is outside 1..5"]
    missing = subprocess.run([sys.executable, "-m", "gazelink", "study", "analyse", str(tmp_path / "nope.csv")],
                             capture_output=True, text=True, timeout=60)
    assert missing.returncode == 2 and "nope.csv: cannot read" in missing.stderr and "Traceback" not in missing.stderr


def test_run_without_a_display_says_so_in_one_line(tmp_path):
    import os

    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    run = subprocess.run([sys.executable, "-m", "gazelink", "study", "run", "--participant", "P1", "--out",
                          str(tmp_path / "p.csv")], capture_output=True, text=True, timeout=60, env=env)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [
        "gazelink: error: study run needs a window and there is no display (DISPLAY / WAYLAND_DISPLAY); "
        "for a run without people: gazelink study observe"]
    assert not (tmp_path / "p.csv").exists()
