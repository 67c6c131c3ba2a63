"""Ratings: the paper's five levels and the trials CSV that people and the model observer write.

CSV (UTF-8, comma-separated, one header line, one trial per line), exactly these columns:

    participant,condition,offset_cm,repetition,rating,response_time_s

`condition` is a condition name (70cm, 150cm, 70cm-35deg, or any <D>cm[-<yaw>deg]), `offset_cm`
the target's offset on the viewer's face plane (positive = the viewer's right), `repetition` from
1, `rating` 1..5, `response_time_s` seconds from the cue to the key press.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from gazelink.errors import UserError
from gazelink.study.design import condition_named

COLUMNS = ("participant", "condition", "offset_cm", "repetition", "rating", "response_time_s")

#: The paper's five levels.
LEVELS: dict[int, str] = {
    5: "I feel the gaze",
    4: "I slightly feel it",
    3: "I can't tell",
    2: "slightly off me",
    1: "off me",
}


class RatingsError(UserError, ValueError):
    """A trials CSV that cannot be used; the message names the file and the row."""


@dataclass(frozen=True)
class Rating:
    participant: str
    condition: str
    offset_cm: float
    repetition: int
    rating: int
    response_time_s: float

    def row(self) -> list[str]:
        return [self.participant, self.condition, f"{self.offset_cm:g}", str(self.repetition), str(self.rating),
                f"{self.response_time_s:.3f}"]


class RatingsWriter:
    """Writes the header at once and each trial as it comes (flushed: a crash loses nothing)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file: TextIO = open(self.path, "w", encoding="utf-8", newline="")  # noqa: SIM115
        except OSError as exc:
            raise RatingsError(f"{self.path}: cannot write ({exc.strerror})") from None
        self._csv = csv.writer(self._file, lineterminator="\n")
        self._csv.writerow(COLUMNS)
        self._file.flush()
        self.count = 0

    def write(self, rating: Rating) -> None:
        self._csv.writerow(rating.row())
        self._file.flush()
        self.count += 1

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> RatingsWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_ratings(path: str | Path, ratings: Iterable[Rating]) -> Path:
    with RatingsWriter(path) as w:
        for r in ratings:
            w.write(r)
    return Path(path)


def _number(text: str, what: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise RatingsError(f"{where}: {what} {text!r} is not a number") from None
    if not math.isfinite(value):
        raise RatingsError(f"{where}: {what} {text!r} is not finite")
    return value


def _integer(text: str, what: str, where: str) -> int:
    try:
        return int(text.strip())
    except ValueError:
        raise RatingsError(f"{where}: {what} {text!r} is not a whole number") from None


def parse_row(fields: dict[str, str], where: str) -> Rating:
    participant = fields["participant"].strip()
    if not participant:
        raise RatingsError(f"{where}: empty participant")
    condition = fields["condition"].strip()
    if not condition:
        raise RatingsError(f"{where}: empty condition")
    try:
        condition_named(condition)
    except ValueError as exc:
        raise RatingsError(f"{where}: {exc}") from None
    offset = _number(fields["offset_cm"], "offset_cm", where)
    if abs(offset) > 100:
        raise RatingsError(f"{where}: offset_cm {offset:g} is outside ±100 cm")
    repetition = _integer(fields["repetition"], "repetition", where)
    if repetition < 1:
        raise RatingsError(f"{where}: repetition {repetition} must be 1 or more")
    rating = _integer(fields["rating"], "rating", where)
    if rating not in LEVELS:
        raise RatingsError(f"{where}: rating {rating} is outside 1..5")
    rt = _number(fields["response_time_s"], "response_time_s", where)
    if rt < 0:
        raise RatingsError(f"{where}: response_time_s {rt:g} is negative")
    return Rating(participant, condition, offset, repetition, rating, rt)


def read_ratings(path: str | Path) -> list[Rating]:
    """Every trial in `path`, checked; raises RatingsError naming the file and the row (its line
    number in the file, the header being line 1)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise RatingsError(f"{p}: cannot read: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise RatingsError(f"{p}: not UTF-8 text") from None
    rows = list(csv.reader(text.splitlines()))
    if not rows or not any(c.strip() for c in rows[0]):
        raise RatingsError(f"{p}: empty file (expected the header {','.join(COLUMNS)})")
    header = [c.strip() for c in rows[0]]
    missing = [c for c in COLUMNS if c not in header]
    extra = [c for c in header if c not in COLUMNS]
    if missing:
        raise RatingsError(f"{p} row 1 (header): missing column(s) {', '.join(missing)}")
    if extra:
        raise RatingsError(f"{p} row 1 (header): unexpected column(s) {', '.join(repr(c) for c in extra)}")
    if len(set(header)) != len(header):
        raise RatingsError(f"{p} row 1 (header): a column appears twice")
    out: list[Rating] = []
    seen: dict[tuple[str, str, float, int], int] = {}
    for line, fields in enumerate(rows[1:], start=2):
        where = f"{p} row {line}"
        if not any(f.strip() for f in fields):
            continue  # a blank line
        if len(fields) != len(header):
            raise RatingsError(f"{where}: {len(fields)} fields, expected {len(header)} ({','.join(header)})")
        r = parse_row(dict(zip(header, fields, strict=True)), where)
        key = (r.participant, r.condition, r.offset_cm, r.repetition)
        if key in seen:
            raise RatingsError(f"{where}: the same trial as row {seen[key]} (participant {r.participant}, "
                               f"{r.condition}, offset {r.offset_cm:g} cm, repetition {r.repetition})")
        seen[key] = line
        out.append(r)
    if not out:
        raise RatingsError(f"{p}: no trials after the header")
    return out
