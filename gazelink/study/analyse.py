"""`gazelink study analyse CSV…`: mean ratings, eye-contact width and bias, and the paper's plots.

- Mean rating per condition and offset across participants: each participant's repetitions are
  averaged first, so every participant weighs the same.
- Eye-contact range: the run of offsets around the best-rated one where the mean is ≥ 4
  ("I slightly feel it" or better), its ends interpolated linearly between the last offset at or
  above 4 and the first below it. Width = its length; bias = its centre (positive = the viewer's
  right). A range that reaches the end of the offsets is reported as open (a lower bound).
- Visual angle of an offset: the angle at the avatar's eyes between the viewer's eyes and the
  target, atan(offset / D).
- References: the paper's real person (width about 8 cm whatever the distance and the face
  direction) and a constant-angle gaze cone of 5.2° (whose width in cm grows with distance).

Writes into the output folder: rating_vs_offset_cm.png, rating_vs_angle_deg.png,
width_summary.png, means.csv and summary.json.
"""

from __future__ import annotations

import csv
import json
import math
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TypedDict

import numpy as np

from gazelink.study.design import CONDITIONS, condition_named
from gazelink.study.ratings import Rating

CONTACT_LEVEL = 4.0
REAL_PERSON_WIDTH_CM = 8.0
GAZE_CONE_DEG = 5.2


@dataclass(frozen=True)
class ContactRange:
    low_cm: float
    high_cm: float
    open_low: bool = False  # the range runs off the smallest offset tested
    open_high: bool = False

    @property
    def width_cm(self) -> float:
        return self.high_cm - self.low_cm

    @property
    def bias_cm(self) -> float:
        return (self.low_cm + self.high_cm) / 2


@dataclass(frozen=True)
class ConditionResult:
    condition: str
    distance_m: float
    head_yaw_deg: float
    participants: int
    trials: int
    offsets_cm: tuple[float, ...]
    mean: tuple[float, ...]  # across participants
    sd: tuple[float, ...]  # across participants (0 with one)
    contact: ContactRange | None

    @property
    def width_cm(self) -> float:
        return self.contact.width_cm if self.contact else 0.0

    @property
    def bias_cm(self) -> float:
        return self.contact.bias_cm if self.contact else math.nan

    @property
    def width_deg(self) -> float:
        if self.contact is None:
            return 0.0
        return float(visual_angle_deg(self.contact.high_cm, self.distance_m)
                     - visual_angle_deg(self.contact.low_cm, self.distance_m))


def visual_angle_deg(offset_cm: float | np.ndarray, distance_m: float) -> float | np.ndarray:
    return np.degrees(np.arctan(np.asarray(offset_cm) / 100.0 / distance_m))


def cone_width_cm(distance_m: float, cone_deg: float = GAZE_CONE_DEG) -> float:
    """The width on the viewer's face plane of a constant-angle gaze cone."""
    return 2.0 * distance_m * math.tan(math.radians(cone_deg / 2)) * 100.0


def _crossing(x0: float, y0: float, x1: float, y1: float, level: float) -> float:
    """Where the line from (x0, y0) (at or above level) to (x1, y1) (below) meets `level`."""
    if y0 == y1:
        return x0
    return x0 + (level - y0) / (y1 - y0) * (x1 - x0)


def contact_range(offsets_cm: Sequence[float], means: Sequence[float],
                  level: float = CONTACT_LEVEL) -> ContactRange | None:
    """The interpolated range of offsets with mean ≥ `level` around the best-rated offset (ties:
    the one nearest 0); None when no offset reaches `level`."""
    x = np.asarray(offsets_cm, np.float64)
    y = np.asarray(means, np.float64)
    if len(x) == 0 or len(x) != len(y):
        raise ValueError("need one mean per offset")
    order = np.argsort(x)
    x, y = x[order], y[order]
    best = float(np.max(y))
    if best < level:
        return None
    peak = min(np.flatnonzero(y == best), key=lambda i: (abs(x[i]), i))
    lo = peak
    while lo > 0 and y[lo - 1] >= level:
        lo -= 1
    hi = peak
    while hi < len(x) - 1 and y[hi + 1] >= level:
        hi += 1
    low = x[0] if lo == 0 else _crossing(x[lo], y[lo], x[lo - 1], y[lo - 1], level)
    high = x[-1] if hi == len(x) - 1 else _crossing(x[hi], y[hi], x[hi + 1], y[hi + 1], level)
    return ContactRange(float(low), float(high), open_low=bool(lo == 0), open_high=bool(hi == len(x) - 1))


def condition_order(name: str) -> tuple[int, str]:
    names = [c.name for c in CONDITIONS]
    return (names.index(name) if name in names else len(names), name)


def analyse(ratings: Sequence[Rating]) -> list[ConditionResult]:
    """Per condition (in the paper's order, then others by name): means, spread and range."""
    per: dict[str, dict[float, dict[str, list[int]]]] = defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
    for r in ratings:
        per[r.condition][r.offset_cm][r.participant].append(r.rating)
    out = []
    for name in sorted(per, key=condition_order):
        cond = condition_named(name)
        offsets = tuple(sorted(per[name]))
        means, sds = [], []
        people: set[str] = set()
        trials = 0
        for off in offsets:
            by_person = per[name][off]
            people |= set(by_person)
            trials += sum(len(v) for v in by_person.values())
            person_means = np.array([np.mean(v) for v in by_person.values()])
            means.append(float(person_means.mean()))
            sds.append(float(person_means.std(ddof=1)) if len(person_means) > 1 else 0.0)
        out.append(ConditionResult(name, cond.distance_m, cond.head_yaw_deg, len(people), trials, offsets,
                                   tuple(means), tuple(sds), contact_range(offsets, means)))
    return out


def describe(result: ConditionResult) -> str:
    """One line: width, bias and how they compare with the paper's references."""
    if result.contact is None:
        return (f"{result.condition:>11}: no eye contact (no mean rating reaches {CONTACT_LEVEL:g})  "
                f"[{result.participants} participant(s), {result.trials} trials]")
    c = result.contact
    lower = ">=" if (c.open_low or c.open_high) else ""
    return (f"{result.condition:>11}: eye-contact width {lower}{c.width_cm:.1f} cm ({result.width_deg:.1f}°), "
            f"bias {c.bias_cm:+.1f} cm  (range {c.low_cm:+.1f} .. {c.high_cm:+.1f} cm; real person ~"
            f"{REAL_PERSON_WIDTH_CM:g} cm, {GAZE_CONE_DEG:g}° cone = {cone_width_cm(result.distance_m):.1f} cm)  "
            f"[{result.participants} participant(s), {result.trials} trials]")


def write_tables(results: Sequence[ConditionResult], out: Path) -> tuple[Path, Path]:
    out.mkdir(parents=True, exist_ok=True)
    means = out / "means.csv"
    with open(means, "w", encoding="utf-8", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["condition", "offset_cm", "visual_angle_deg", "mean_rating", "sd_across_participants"])
        for r in results:
            for off, m, s in zip(r.offsets_cm, r.mean, r.sd, strict=True):
                w.writerow([r.condition, f"{off:g}", f"{visual_angle_deg(off, r.distance_m):.3f}", f"{m:.4f}",
                            f"{s:.4f}"])
    summary = out / "summary.json"
    conditions: list[dict[str, object]] = []
    doc = {"contact_level": CONTACT_LEVEL, "real_person_width_cm": REAL_PERSON_WIDTH_CM,
           "gaze_cone_deg": GAZE_CONE_DEG, "conditions": conditions}
    for r in results:
        conditions.append({
            "condition": r.condition, "distance_m": r.distance_m, "head_yaw_deg": r.head_yaw_deg,
            "participants": r.participants, "trials": r.trials,
            "contact": None if r.contact is None else asdict(r.contact),
            "width_cm": round(r.width_cm, 3), "width_deg": round(r.width_deg, 3),
            "bias_cm": None if r.contact is None else round(r.bias_cm, 3),
            "cone_width_cm": round(cone_width_cm(r.distance_m), 3)})
    summary.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    return means, summary


COLORS = {"70cm": "#1f77b4", "150cm": "#d62728", "70cm-35deg": "#2ca02c"}
STYLES = [("o", "-"), ("s", "--"), ("^", ":"), ("D", "-.")]


def condition_color(name: str, i: int) -> str:
    return COLORS.get(name, ["#9467bd", "#8c564b", "#e377c2", "#7f7f7f"][i % 4])


class _Style(TypedDict):
    """The matplotlib line keywords that tell one condition from another."""

    marker: str
    ls: str
    ms: int
    lw: float
    alpha: float


def _style(i: int) -> _Style:
    marker, ls = STYLES[i % len(STYLES)]
    return {"marker": marker, "ls": ls, "ms": 5 - i % 2, "lw": 1.6, "alpha": 0.9}


def plot(results: Sequence[ConditionResult], out: Path, title: str = "") -> list[Path]:
    """The three PNGs (see the module docstring)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    suffix = f" — {title}" if title else ""

    # 1: rating vs offset (cm)
    fig, ax = plt.subplots(figsize=(8.5, 5.0), dpi=110)
    h = REAL_PERSON_WIDTH_CM / 2
    ax.axvspan(-h, h, color="#f2c14e", alpha=0.25, lw=0, label=f"real person (paper): {REAL_PERSON_WIDTH_CM:g} cm")
    ax.axhline(CONTACT_LEVEL, color="0.4", lw=0.8, ls=":")
    for i, r in enumerate(results):
        col = condition_color(r.condition, i)
        lbl = f"{r.condition}: " + (f"width {r.width_cm:.1f} cm, bias {r.bias_cm:+.1f}" if r.contact else "no contact")
        ax.errorbar(r.offsets_cm, r.mean, yerr=r.sd if r.participants > 1 else None, color=col, capsize=2,
                    label=lbl, **_style(i))
        cone = cone_width_cm(r.distance_m) / 2
        for s in (-1, 1):
            ax.axvline(s * cone, color=col, lw=0.9, ls="--", alpha=0.7)
        if r.contact:
            ax.plot([r.contact.low_cm, r.contact.high_cm], [CONTACT_LEVEL, CONTACT_LEVEL], color=col, lw=5,
                    alpha=0.45, solid_capstyle="butt")
    ax.plot([], [], color="0.3", ls="--", lw=0.9, label=f"{GAZE_CONE_DEG:g}° gaze cone at each distance")
    ax.set_xlabel("target offset on the viewer's face plane (cm, + = viewer's right)")
    ax.set_ylabel("mean rating (5 = I feel the gaze … 1 = off me)")
    ax.set_ylim(0.8, 5.2)
    ax.set_title("Eye contact vs. gaze offset" + suffix)
    ax.grid(alpha=0.25)
    ax.legend(fontsize=8, loc="upper left", framealpha=0.9)
    fig.tight_layout()
    paths.append(out / "rating_vs_offset_cm.png")
    fig.savefig(paths[-1])
    plt.close(fig)

    # 2: rating vs visual angle (deg)
    fig, ax = plt.subplots(figsize=(8.5, 5.0), dpi=110)
    c = GAZE_CONE_DEG / 2
    ax.axvspan(-c, c, color="#9ecae1", alpha=0.3, lw=0, label=f"constant-angle gaze cone: {GAZE_CONE_DEG:g}°")
    ax.axhline(CONTACT_LEVEL, color="0.4", lw=0.8, ls=":")
    for i, r in enumerate(results):
        col = condition_color(r.condition, i)
        ang = visual_angle_deg(np.asarray(r.offsets_cm), r.distance_m)
        lbl = f"{r.condition}: " + (f"width {r.width_deg:.1f}°" if r.contact else "no contact")
        ax.plot(ang, r.mean, color=col, label=lbl, **_style(i))
        real = float(visual_angle_deg(REAL_PERSON_WIDTH_CM / 2, r.distance_m))
        for s in (-1, 1):
            ax.axvline(s * real, color=col, lw=0.9, ls="--", alpha=0.7)
    ax.plot([], [], color="0.3", ls="--", lw=0.9, label=f"real person's {REAL_PERSON_WIDTH_CM:g} cm at each distance")
    ax.set_xlabel("visual angle of the target from the viewer's eyes, seen from the avatar (°)")
    ax.set_ylabel("mean rating")
    ax.set_ylim(0.8, 5.2)
    ax.set_title("Eye contact vs. gaze angle" + suffix)
    ax.grid(alpha=0.25)
    ax.legend(fontsize=8, loc="upper left", framealpha=0.9)
    fig.tight_layout()
    paths.append(out / "rating_vs_angle_deg.png")
    fig.savefig(paths[-1])
    plt.close(fig)

    # 3: widths and biases against the references
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9.0, 4.0), dpi=110)
    names = [r.condition for r in results]
    xs = np.arange(len(results))
    a1.axhspan(REAL_PERSON_WIDTH_CM - 1, REAL_PERSON_WIDTH_CM + 1, color="#f2c14e", alpha=0.25, lw=0,
               label="aim: 8 ± 1 cm", zorder=0)
    colors = [condition_color(n, i) for i, n in enumerate(names)]
    bars = a1.bar(xs - 0.2, [r.width_cm for r in results], 0.4, color=colors,
                  label="measured", zorder=2)
    a1.bar(xs + 0.2, [cone_width_cm(r.distance_m) for r in results], 0.4, color="#9ecae1",
           label=f"{GAZE_CONE_DEG:g}° cone", zorder=2)
    a1.axhline(REAL_PERSON_WIDTH_CM, color="#e0a000", lw=2, label=f"real person {REAL_PERSON_WIDTH_CM:g} cm", zorder=3)
    for b, r in zip(bars, results, strict=True):
        a1.annotate(f"{r.width_cm:.1f}", (b.get_x() + b.get_width() / 2, b.get_height()), ha="center",
                    va="bottom", fontsize=8, xytext=(0, 2), textcoords="offset points")
    a1.set_xticks(xs, names)
    a1.set_ylabel("eye-contact width (cm)")
    a1.legend(fontsize=8)
    a1.grid(axis="y", alpha=0.25)
    biases = [r.bias_cm if r.contact else 0.0 for r in results]
    a2.bar(xs, biases, 0.5, color=[condition_color(n, i) for i, n in enumerate(names)], zorder=2)
    for x, b in zip(xs, biases, strict=True):
        a2.annotate(f"{b:+.1f}", (x, b), ha="center", va="bottom" if b >= 0 else "top", fontsize=8,
                    xytext=(0, 2 if b >= 0 else -2), textcoords="offset points")
    lim = max(2.0, max((abs(b) for b in biases), default=0.0) * 1.3)
    a2.set_ylim(-lim, lim)
    a2.axhspan(-1, 1, color="#f2c14e", alpha=0.25, lw=0, label="aim |bias| ≤ 1 cm")
    a2.axhline(0, color="0.3", lw=0.8)
    a2.set_xticks(xs, names)
    a2.set_ylabel("bias (cm, + = viewer's right)")
    a2.legend(fontsize=8)
    a2.grid(axis="y", alpha=0.25)
    fig.suptitle("Eye-contact width and bias" + suffix, fontsize=11)
    fig.tight_layout()
    paths.append(out / "width_summary.png")
    fig.savefig(paths[-1])
    plt.close(fig)
    return paths
