"""Lid openness per eye, 0 (closed) .. 1 (this user's normal open eye), from eye-contour landmarks.

The raw measure is an eye aspect ratio: the mean gap between matching upper- and lower-lid points,
measured across the corner-to-corner axis, divided by the eye's width (corner to corner). Dividing
by the width makes it independent of the face's distance from the camera.

People's eyes differ in shape, so the raw ratio is normalised per user: 1.0 is a running robust
estimate of this user's fully-open ratio (a high percentile of the recent ratios while the eye
was open), 0.0 is `closed_ratio` (upper and lower lid meet).

Inputs are pixel coordinates in the image (x right, y down). Which landmarks to use:

- MediaPipe face mesh (468 points), per eye of the participant (not of the image):
  `FACE_MESH_EYES["right"]` = outer corner 33, inner corner 133, upper lid 246 161 160 159 158 157
  173, lower lid 7 163 144 145 153 154 155 (the two lists pair up point by point, outer to inner);
  `FACE_MESH_EYES["left"]` = corners 263 / 362, upper 466 388 387 386 385 384 398, lower 249 390
  373 374 380 381 382.
- MediaPipe iris landmark model (71 eye-contour points + 5 iris points per eye crop): its first
  16 points are those same face-mesh points in the order 33 7 163 144 145 153 154 155 133 246 161
  160 159 158 157 173, so corners = points 0 and 8, lower lid = 1..7, upper lid = 9..15
  (`IRIS_CONTOUR`). The model is run on a mirrored crop for one eye; un-mirror the points first.

The width divided by is at least `width_floor` of the eye's recent open width (`OpenWidth`): on a
shut eye turned from the camera the iris model pulls the corners together, which made a shut lid
look two-thirds open.

Known limits: head yaw shortens the eye's width in the image while its height stays, so the raw
ratio grows with yaw (about 1/cos(yaw)); the per-user reference adapts slowly over its window. On
our rendered avatar a shut lid still measures about 0.2–0.33 of open depending on pose and light
(the iris model keeps its upper and lower lid points on either side of the lash line, 1–2 px apart;
0.3–0.56 before the avatar's lower lid was shaded as skin): sender/blinks.py handles that with its
fast-dip rule and this user's learned shut level rather than a fixed threshold.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Literal

import numpy as np

EyeSide = Literal["left", "right"]


@dataclass(frozen=True)
class EyeIndices:
    """Landmark indices of one eye: corners and the paired upper/lower lid points."""

    outer: int
    inner: int
    upper: tuple[int, ...]
    lower: tuple[int, ...]


FACE_MESH_EYES: dict[EyeSide, EyeIndices] = {
    "right": EyeIndices(33, 133, (246, 161, 160, 159, 158, 157, 173), (7, 163, 144, 145, 153, 154, 155)),
    "left": EyeIndices(263, 362, (466, 388, 387, 386, 385, 384, 398), (249, 390, 373, 374, 380, 381, 382)),
}

#: Indices into the iris model's 71 eye-contour points (the same for both eyes once un-mirrored).
IRIS_CONTOUR = EyeIndices(0, 8, (9, 10, 11, 12, 13, 14, 15), (1, 2, 3, 4, 5, 6, 7))


@dataclass(frozen=True)
class EyeContour:
    """One eye's landmarks in pixels: `upper` and `lower` are (N, 2) arrays of lid points that pair
    up row by row; `outer` and `inner` are the corners (2,)."""

    upper: np.ndarray
    lower: np.ndarray
    outer: np.ndarray
    inner: np.ndarray


def contour_from_landmarks(points: np.ndarray, indices: EyeIndices) -> EyeContour:
    """Pick one eye's contour out of a landmark array (K, 2 or 3); a third column (depth) is dropped."""
    pts = np.asarray(points, np.float64)[:, :2]
    return EyeContour(upper=pts[list(indices.upper)], lower=pts[list(indices.lower)],
                      outer=pts[indices.outer], inner=pts[indices.inner])


def gap_and_width(eye: EyeContour) -> tuple[float, float]:
    """(mean lid gap across the corner axis, corner-to-corner width), pixels; the gap is 0 when
    the lids meet (or cross). Both NaN when the contour is degenerate (corners on top of each
    other, non-finite points)."""
    upper = np.asarray(eye.upper, np.float64).reshape(-1, 2)
    lower = np.asarray(eye.lower, np.float64).reshape(-1, 2)
    axis = np.asarray(eye.inner, np.float64) - np.asarray(eye.outer, np.float64)
    width = float(np.hypot(*axis))
    if upper.shape != lower.shape or len(upper) == 0 or not np.isfinite(width) or width < 1e-9:
        return float("nan"), float("nan")
    normal = np.array([axis[1], -axis[0]]) / width
    if normal[1] > 0:  # point the normal up the image (y grows downwards) whichever corner is left
        normal = -normal
    gap = float(np.mean((upper - lower) @ normal))
    if not np.isfinite(gap):
        return float("nan"), float("nan")
    return max(gap, 0.0), width


def aspect_ratio(eye: EyeContour) -> float:
    """Mean lid gap across the corner axis / eye width; 0 when the lids meet (or cross).

    NaN when the contour is degenerate (corners on top of each other, non-finite points)."""
    gap, width = gap_and_width(eye)
    return gap / width


@dataclass(frozen=True)
class LidParams:
    #: Window of the running open-eye estimate.
    window_ns: int = 10_000_000_000
    #: Which percentile of the window's ratios counts as "fully open" (robust to blinks, which
    #: take well under 10 % of the time).
    open_percentile: float = 90.0
    #: Until this many samples are in the window, `prior_open_ratio` is the reference.
    min_samples: int = 15
    #: A typical open-eye ratio for the contour above, used before the user's own is known.
    prior_open_ratio: float = 0.25
    #: The ratio of a closed eye (the lids meet).
    closed_ratio: float = 0.0
    #: After warm-up a sample enters the window only if it is at least this fraction of the current
    #: reference, so a long closure (eyes shut for seconds) cannot drag "open" down to "closed".
    accept_fraction: float = 0.5
    #: The reference never drops below this (keeps openness defined on a degenerate stream).
    min_open_ratio: float = 0.05
    #: The percentile is recomputed every this many accepted samples (it moves slowly; this
    #: keeps the cost per frame to a few microseconds).
    refresh_samples: int = 10
    #: The width a ratio divides by is at least `width_floor` × the eye's recent open width (the
    #: median width over `width_window_ns` of samples at least `width_open` open): on a shut
    #: eye turned from the camera the iris model pulls the corners together (35 deg yaw: 12 -> 6 px),
    #: which inflated the ratio of a shut lid to 0.7 of open. A head turning or moving away shrinks
    #: the width by far less than 15 % in that time, and a growing width is taken at once.
    width_floor: float = 0.85
    width_window_ns: int = 500_000_000
    width_open: float = 0.7

    def __post_init__(self) -> None:
        if self.window_ns <= 0 or self.min_samples < 1 or self.refresh_samples < 1:
            raise ValueError("window_ns, min_samples and refresh_samples must be positive")
        if not 50.0 <= self.open_percentile <= 100.0:
            raise ValueError("open_percentile must be within 50 .. 100")
        if not 0.0 <= self.closed_ratio < self.min_open_ratio <= self.prior_open_ratio:
            raise ValueError("need 0 <= closed_ratio < min_open_ratio <= prior_open_ratio")
        if not 0.0 <= self.accept_fraction < 1.0:
            raise ValueError("accept_fraction must be within 0 .. 1")
        if not 0.0 <= self.width_floor <= 1.0 or not 0.0 <= self.width_open <= 1.0 or self.width_window_ns <= 0:
            raise ValueError("need width_floor and width_open within 0 .. 1 and width_window_ns > 0")


class LidNormaliser:
    """One eye's per-user normalisation: raw aspect ratio in, openness 0..1 out."""

    def __init__(self, params: LidParams | None = None) -> None:
        self.params = params or LidParams()
        self._window: deque[tuple[int, float]] = deque()
        self._seen = 0
        self._reference = self.params.prior_open_ratio

    @property
    def open_ratio(self) -> float:
        """The current estimate of this user's fully-open raw ratio."""
        return self._reference

    def update(self, t_ns: int, ratio: float) -> float:
        """Openness for a raw ratio measured at `t_ns`; NaN in gives NaN out and changes nothing."""
        p = self.params
        if not np.isfinite(ratio):
            return float("nan")
        while self._window and self._window[0][0] <= t_ns - p.window_ns:
            self._window.popleft()
        warming = self._seen < p.min_samples
        if warming or ratio >= p.accept_fraction * self._reference:
            self._window.append((t_ns, ratio))
            self._seen += 1
            due = self._seen == p.min_samples or (self._seen - p.min_samples) % p.refresh_samples == 0
            if self._seen >= p.min_samples and due:
                values = np.fromiter((r for _, r in self._window), np.float64, len(self._window))
                self._reference = max(float(np.percentile(values, p.open_percentile)), p.min_open_ratio)
        span = self._reference - p.closed_ratio
        return min(max((ratio - p.closed_ratio) / span, 0.0), 1.0)


@dataclass(frozen=True)
class LidSample:
    """Openness per eye (NaN where that eye's landmarks were missing) and the raw ratios."""

    openness_left: float
    openness_right: float
    ratio_left: float
    ratio_right: float


class OpenWidth:
    """One eye's recent open width (`LidParams.width_floor`): widths in, the width to divide by out."""

    def __init__(self, params: LidParams | None = None) -> None:
        self.params = params or LidParams()
        self._widths: deque[tuple[int, float]] = deque()

    @property
    def reference(self) -> float:
        """The median of the recent open widths; NaN while there are none."""
        if not self._widths:
            return float("nan")
        # the median of these few (≤ 15 at 30 Hz) by a plain sort: what np.median gives, bit for
        # bit ((a + b) / 2 for an even count), without its ~15 µs of array set-up per call
        widths = sorted(w for _, w in self._widths)
        mid = len(widths) // 2
        return widths[mid] if len(widths) % 2 else (widths[mid - 1] + widths[mid]) / 2

    def divisor(self, t_ns: int, width: float) -> float:
        """The width a ratio measured at `t_ns` divides by: `width`, or the floor under it."""
        while self._widths and self._widths[0][0] <= t_ns - self.params.width_window_ns:
            self._widths.popleft()
        ref = self.reference
        return max(width, self.params.width_floor * ref) if np.isfinite(ref) else width

    def record(self, t_ns: int, width: float, openness: float) -> None:
        """Keep `width` when the eye measured at least `width_open` open."""
        if np.isfinite(width) and np.isfinite(openness) and openness >= self.params.width_open:
            self._widths.append((t_ns, width))


class LidEstimator:
    """Both eyes: contours in, normalised openness out. Left/right are the participant's own."""

    def __init__(self, params: LidParams | None = None) -> None:
        self.params = params or LidParams()
        self.left = LidNormaliser(self.params)
        self.right = LidNormaliser(self.params)
        self._widths = (OpenWidth(self.params), OpenWidth(self.params))

    def update(self, t_ns: int, left: EyeContour | None, right: EyeContour | None) -> LidSample:
        out = []
        for contour, norm, widths in zip((left, right), (self.left, self.right), self._widths, strict=True):
            gap, width = gap_and_width(contour) if contour is not None else (float("nan"), float("nan"))
            ratio = gap / widths.divisor(t_ns, width) if np.isfinite(width) else float("nan")
            openness = norm.update(t_ns, ratio)
            widths.record(t_ns, width, openness)
            out.append((openness, ratio))
        return LidSample(out[0][0], out[1][0], out[0][1], out[1][1])
