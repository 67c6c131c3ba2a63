"""How published blink events are scored against rendered blinks (bench_accuracy, bench_blinks).

A rendered blink is (first frame below open, last frame); its onset is the first frame whose lid
weight (the lower of the two eyes) is under 0.5 — half shut. An event matches the first unmatched
blink it falls in (up to 2 frames after its last frame); the onset delay is event frame − onset.
Unmatched events are false positives, unmatched blinks misses.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def match_blinks(events: Sequence[int], truth: Sequence[tuple[int, int]],
                 lid_weight: Sequence[Sequence[float]]) -> tuple[int, int, int, list[int]]:
    """(true positives, false positives, misses, onset delays in frames) for one clip: `events`
    the frame index of each published blink event, `lid_weight` each frame's (left, right) lids."""
    onsets = []
    for first, last in truth:
        below = [i for i in range(first, last + 1) if min(lid_weight[i]) < 0.5]
        onsets.append(below[0] if below else first)
    used: set[int] = set()
    tp = fn = 0
    delays = []
    for (first, last), onset in zip(truth, onsets, strict=True):
        match = next((e for e in events if e not in used and first <= e <= last + 2), None)
        if match is None:
            fn += 1
            continue
        used.add(match)
        tp += 1
        delays.append(match - onset)
    return tp, len([e for e in events if e not in used]), fn, delays


def summary(tp: int, fp: int, fn: int, delays: list[int]) -> dict[str, object]:
    """Precision, recall, F1 and the onset-delay distribution of the counts over a set of clips."""
    precision = tp / (tp + fp) if tp + fp else math.nan
    recall = tp / (tp + fn) if tp + fn else math.nan
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else math.nan
    return {"true": tp + fn, "events": tp + fp, "tp": tp, "fp": fp, "fn": fn, "precision": precision,
            "recall": recall, "f1": f1, "onset_delay_frames": {
                "median": float(np.median(delays)) if delays else math.nan,
                "max": int(max(delays)) if delays else None,
                "histogram": {str(k): delays.count(k) for k in sorted(set(delays))}}}
