"""The iris centre refined from the frame's own pixels: the limbus (where the dark iris meets the
white sclera) found along rays from the iris model's guess, and a circle fitted to it. Pure.

The iris model sees the eye through a 64×64 crop and is good to a few tenths of a pixel of the
frame at the calibration pose, about a pixel at 50 cm or a 35° head turn (bench/bench_gaze_budget.py),
and a pixel of the iris is 3–6° of gaze. The limbus is the strongest edge in the eye — a dark-to-
bright step going outwards, whatever the iris colour or the lighting — so it can be located to a
fraction of a pixel directly in the frame:

1. rays from the current centre to both sides (within `SIDE_DEG` of horizontal); along each, the grey
   level sampled (bilinear) from 0.5 to 1.5 × the expected radius every `STEP_PX`;
2. on each ray, the strongest outward dark-to-bright step, located to sub-pixel by a parabola
   through the derivative's peak; rays whose edge lies outside the eye opening (the lids cover the
   iris top and often its bottom: there the step is lid, not limbus), or is weak against the
   strongest, are dropped;
3. a circle fitted to the edge points by least squares (centre and radius), the worst points
   dropped and the circle fitted again; the rays are cast again from the new centre; finally,
   with enough points, an ellipse (a turned eye's limbus is one) gives the centre.

No absolute thresholds: everything is relative to the eye's own contrast. The result is refused
(None: keep the model's centre) when too few rays found the edge, the fitted radius is far from the
expected one, or the centre moved more than half a radius from the guess.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

RAYS = 64
#: Rays within this many degrees of horizontal, on both sides.
SIDE_DEG = 60.0
STEP_PX = 0.25
#: An edge weaker than this share of the eye's strongest edge is not taken.
MIN_RELATIVE_EDGE = 0.35
#: At least this many rays must find the limbus.
MIN_POINTS = 8
ITERATIONS = 2
#: With this many edge points or more the centre is an ellipse's.
ELLIPSE_POINTS = 10


@dataclass(frozen=True)
class Limbus:
    centre: np.ndarray  # (2,) image pixels (pixel centres at integers)
    radius: float       # pixels
    points: int         # edge points the final circle was fitted to
    rms_px: float       # their RMS distance from the circle


def fit_circle(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares circle (centre, radius) through (N, 2) points: the algebraic (Kåsa) fit —
    linear in the centre once the points are centred on their mean."""
    p = np.asarray(points, np.float64)
    # sum / n is what ndarray.mean computes, bit for bit, without its Python-level overhead
    # (which on these 2-point-per-ray arrays costs more than the arithmetic)
    mean = p.sum(axis=0) / len(p)
    u, v = (p - mean).T
    suu, svv, suv = float(u @ u), float(v @ v), float(u @ v)
    squares = u * u + v * v
    bu = 0.5 * float(u @ squares)
    bv = 0.5 * float(v @ squares)
    det = suu * svv - suv * suv
    if abs(det) < 1e-12:
        raise np.linalg.LinAlgError("points on a line")
    uc = (bu * svv - bv * suv) / det
    vc = (bv * suu - bu * suv) / det
    radius = math.sqrt(uc * uc + vc * vc + (suu + svv) / len(p))
    return mean + (uc, vc), radius


@lru_cache(maxsize=1)
def _directions() -> np.ndarray:
    """(n, 2) unit ray directions: `RAYS` around the circle, the sides only — the lids cover the
    iris' top and often its bottom, and a lid's edge on an up or down ray looks just like the
    limbus."""
    theta = np.arange(RAYS) * (2 * math.pi / RAYS)
    theta = theta[np.abs(np.sin(theta)) <= math.sin(math.radians(SIDE_DEG))]
    return np.column_stack([np.cos(theta), np.sin(theta)]).astype(np.float32)


def _edges(grey: np.ndarray, centre: np.ndarray, radius: float, inside: np.ndarray | None) -> np.ndarray:
    """Per ray, the sub-pixel limbus point (rays that found none dropped)."""
    # a few whole-array operations rather than one per axis or per neighbour: on these ~45 rays
    # numpy's per-call overhead is most of the cost (the values are those of the per-axis form)
    dirs = _directions()
    n = len(dirs)
    r = np.arange(0.5 * radius, 1.5 * radius + STEP_PX, STEP_PX, dtype=np.float32)
    maps = dirs.T[:, :, None] * r + np.asarray(centre, np.float32)[:, None, None]  # (2, rays, samples)
    profile = cv2.remap(grey, maps[0], maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    # smooth along the ray over about a pixel, then the outward derivative
    k = max(int(round(1.0 / STEP_PX)), 1)
    smooth = cv2.blur(profile, (k, 1), borderType=cv2.BORDER_REPLICATE)
    d = np.empty_like(smooth)
    np.subtract(smooth[:, 2:], smooth[:, :-2], out=d[:, 1:-1])
    d[:, :k] = 0.0  # k >= 1: the first and last columns, which have no central difference
    d[:, -k:] = 0.0
    best = d.argmax(axis=1)  # the method: np.argmax wraps it in Python
    np.minimum(np.maximum(best, 1, out=best), len(r) - 2, out=best)  # np.clip, without its overhead
    y0, y1, y2 = d.take(best + _neighbours(n, d.shape[1]))  # each ray's peak and its two neighbours
    denom = y0 - 2 * y1 + y2
    denom[denom > -1e-9] = -1.0  # at a true peak the curvature is negative; elsewhere no step
    radii = r.take(best) + np.minimum(np.maximum(0.5 * (y0 - y2) / denom, -1.0), 1.0) * STEP_PX
    pts = centre + dirs * radii[:, None]
    return _kept(pts, y1 > 0, y1, centre, inside, float(r[-1]))


def _kept(pts: np.ndarray, ok: np.ndarray, y1: np.ndarray, centre: np.ndarray,
          inside: np.ndarray | None, longest_ray: float) -> np.ndarray:
    """The edge points `ok` that lie in the eye opening `inside` (a mask of the patch) and are
    strong enough against the eye's strongest."""
    if inside is not None:
        h, w = inside.shape
        idx = (pts + 0.5).astype(np.int32)
        # every point lies within the longest ray of the centre: where that circle is inside the
        # patch (nearly always: the patch is twice the radius), no point needs its own check
        reach = longest_ray + STEP_PX + 0.01
        cx, cy = float(centre[0]), float(centre[1])
        if cx - reach >= 0.0 and cy - reach >= 0.0 and cx + reach + 0.5 < w and cy + reach + 0.5 < h:
            ok &= inside[idx[:, 1], idx[:, 0]]
        else:
            ok &= ((idx >= 0) & (idx < (w, h))).all(axis=1)
            ok[ok] = inside[idx[ok, 1], idx[ok, 0]]
    if ok.any():
        ok &= y1 >= MIN_RELATIVE_EDGE * y1[ok].max()
    return pts[ok]


@lru_cache(maxsize=64)
def _neighbours(rays: int, samples: int) -> np.ndarray:
    """(3, rays) flat offsets into a (rays, samples) array: each row's start less one, the start,
    and the start plus one (with each row's peak column added: its left neighbour, itself, its
    right neighbour)."""
    start = np.arange(rays) * samples
    return np.stack([start - 1, start, start + 1])


def _edges_pair(grey_a: np.ndarray, centre_a: np.ndarray, radius_a: float, inside_a: np.ndarray | None,
                grey_b: np.ndarray, centre_b: np.ndarray, radius_b: float,
                inside_b: np.ndarray | None) -> list[np.ndarray]:
    """`_edges` of two eyes, each value exactly its own: both eyes' rays as the rows of one
    (2 × rays, samples) array, the shorter eye's rows running on past its own samples. What lies
    there is never read: the derivative is zeroed from each eye's last `k` columns on, as `_edges`
    zeroes them, and a column before those sees only the eye's own samples through the blur (it
    reaches one sample on, the central difference one more)."""
    dirs = _directions()
    n = len(dirs)
    ra = np.arange(0.5 * radius_a, 1.5 * radius_a + STEP_PX, STEP_PX, dtype=np.float32)
    rb = np.arange(0.5 * radius_b, 1.5 * radius_b + STEP_PX, STEP_PX, dtype=np.float32)
    la, lb = len(ra), len(rb)
    width = max(la, lb)
    r = np.empty((2, width), np.float32)  # each eye's sample radii, the shorter one's last repeated after it
    r[0, :la], r[0, la:] = ra, ra[-1]
    r[1, :lb], r[1, lb:] = rb, rb[-1]
    rows = r.repeat(n, axis=0)  # (2n, width)
    both = _pair_directions(n)  # (2n, 2): the rays twice
    centres = np.empty((2 * n, 2))
    centres[:n], centres[n:] = centre_a, centre_b
    maps = both.T[:, :, None] * rows + centres.T.astype(np.float32)[:, :, None]  # (2, 2n, width)
    profile = np.empty((2 * n, width), np.float32)
    cv2.remap(grey_a, maps[0, :n], maps[1, :n], cv2.INTER_LINEAR, dst=profile[:n], borderMode=cv2.BORDER_REPLICATE)
    cv2.remap(grey_b, maps[0, n:], maps[1, n:], cv2.INTER_LINEAR, dst=profile[n:], borderMode=cv2.BORDER_REPLICATE)
    k = max(int(round(1.0 / STEP_PX)), 1)
    smooth = cv2.blur(profile, (k, 1), borderType=cv2.BORDER_REPLICATE)
    d = np.empty_like(smooth)
    np.subtract(smooth[:, 2:], smooth[:, :-2], out=d[:, 1:-1])
    d[:, :k] = 0.0
    d[:n, la - k:] = 0.0  # each eye's last k columns, and its padding
    d[n:, lb - k:] = 0.0
    best = d.argmax(axis=1)  # the method: np.argmax wraps it in Python
    # np.maximum alone: the peak is always before the zeroed tail (the zeroed head comes first)
    np.maximum(best, 1, out=best)
    y0, y1, y2 = d.take(best + _neighbours(2 * n, width))
    denom = y0 - 2 * y1 + y2
    denom[denom > -1e-9] = -1.0
    radii = rows.take(best + _neighbours(2 * n, width)[1]) + \
        np.minimum(np.maximum(0.5 * (y0 - y2) / denom, -1.0), 1.0) * STEP_PX
    pts = centres + both * radii[:, None]
    ok = y1 > 0
    out = []
    for lo, centre, inside, reach in ((0, centre_a, inside_a, float(ra[-1])), (n, centre_b, inside_b, float(rb[-1]))):
        out.append(_kept(pts[lo:lo + n], ok[lo:lo + n], y1[lo:lo + n], centre, inside, reach))
    return out


@lru_cache(maxsize=1)
def _pair_directions(n: int) -> np.ndarray:
    """(2n, 2): `_directions` for two eyes, one after the other."""
    return np.concatenate([_directions(), _directions()])


def refine_iris(frame: np.ndarray, guess_px: np.ndarray, radius_px: float,
                opening_px: np.ndarray | None = None) -> Limbus | None:
    """The limbus circle of one eye in a BGR (or grey) frame, starting from the iris model's
    centre `guess_px` and iris radius `radius_px`; `opening_px` (N, 2) is the eye's lid contour
    (edge points outside it are not limbus). None when it is not found well enough."""
    return refine_irises(frame, [(guess_px, radius_px, opening_px)])[0]


def refine_irises(frame: np.ndarray,
                  eyes: Sequence[tuple[np.ndarray, float, np.ndarray | None]]) -> list[Limbus | None]:
    """`refine_iris` of each (guess, radius, opening) in one frame, each result exactly its own;
    two eyes' rays are cast in one pass where both are still being refined (`_edges_pair`: on
    these ~45-ray arrays numpy's per-call overhead is most of the cost, so one pass for both
    nearly halves it)."""
    out: list[Limbus | None] = [None] * len(eyes)
    fits: list[tuple[int, _Fit]] = []
    for i, (guess_px, radius_px, opening_px) in enumerate(eyes):
        fit = _Fit.start(frame, guess_px, radius_px, opening_px)
        if fit is not None:
            fits.append((i, fit))
    for _ in range(ITERATIONS):
        active = [(i, f) for i, f in fits if not f.done]
        if not active:
            break
        if len(active) == 2:
            a, b = active[0][1], active[1][1]
            edges = _edges_pair(a.grey, a.centre, a.radius, a.inside, b.grey, b.centre, b.radius, b.inside)
        else:
            edges = [_edges(f.grey, f.centre, f.radius, f.inside) for _, f in active]
        for (_, f), pts in zip(active, edges, strict=True):
            f.step(pts)
    for i, f in fits:
        out[i] = f.result()
    return out


class _Fit:
    """One eye's refinement under way: its grey patch, the eye opening as a mask of it, and the
    current circle (patch pixels); `done` once it has settled or was refused."""

    def __init__(self, grey: np.ndarray, origin: np.ndarray, inside: np.ndarray | None,
                 guess: np.ndarray, radius_px: float) -> None:
        self.grey, self.origin, self.inside = grey, origin, inside
        self.guess, self.radius_px = guess, radius_px
        self.centre, self.radius = guess - origin, float(radius_px)
        self.pts = np.empty((0, 2))
        self.done = False
        self.refused = False

    @classmethod
    def start(cls, frame: np.ndarray, guess_px: np.ndarray, radius_px: float,
              opening_px: np.ndarray | None) -> _Fit | None:
        """The eye's patch set up, or None where there is nothing to refine (a bad guess, or a
        patch off the frame)."""
        guess = np.asarray(guess_px, np.float64).reshape(2)
        if not (radius_px >= 1.5 and math.isfinite(guess[0]) and math.isfinite(guess[1])):
            return None
        # work on a patch around the eye: grey, float
        half = int(math.ceil(2.0 * radius_px)) + 2
        x0, y0 = int(round(guess[0])) - half, int(round(guess[1])) - half
        h, w = frame.shape[:2]
        if x0 < 0 or y0 < 0 or x0 + 2 * half + 1 > w or y0 + 2 * half + 1 > h:
            return None
        patch = frame[y0:y0 + 2 * half + 1, x0:x0 + 2 * half + 1]
        grey = (cv2.cvtColor(patch, cv2.COLOR_BGR2GRAY) if patch.ndim == 3 else patch).astype(np.float32)
        origin = np.array([x0, y0], np.float64)
        inside = None
        if opening_px is not None:
            contour = np.asarray(opening_px, np.float64)[:, :2] - origin
            mask = np.zeros(grey.shape, np.uint8)
            cv2.fillPoly(mask, [np.rint(contour * 16).astype(np.int32).reshape(-1, 1, 2)], 1, cv2.LINE_8, shift=4)
            inside = mask.view(bool)  # 0/1 bytes: a bool view, no copy
        return cls(grey, origin, inside, guess, float(radius_px))

    def step(self, pts: np.ndarray) -> None:
        """One iteration on the edge points cast from the current circle: fit, drop the worst,
        refit; done when refused or when the centre moved less than 0.2 px."""
        self.pts = pts
        try:
            moved = self._fit(pts)
        except np.linalg.LinAlgError:
            moved = None
        if moved is None:
            self.refused = self.done = True
            return
        step = float(np.hypot(*(moved[0] - self.centre)))
        self.centre, self.radius = moved
        self.done = step < 0.2  # the rays were cast from (nearly) here already

    def _fit(self, pts: np.ndarray) -> tuple[np.ndarray, float] | None:
        """The circle through the edge points, refitted without the worst of them (kept in
        `pts`); None with too few points."""
        if len(pts) < MIN_POINTS:
            return None
        c, rad = fit_circle(pts)
        resid = np.abs(np.hypot(pts[:, 0] - c[0], pts[:, 1] - c[1]) - rad)
        mid = len(resid) // 2
        median = resid.copy()
        median.partition(mid)  # the method: np.partition's wrapper costs more than the work here
        keep = resid <= max(2.5 * float(median[mid]), 0.3)
        kept = int(np.count_nonzero(keep))
        if kept < MIN_POINTS:
            return None
        if kept == len(pts):  # no outlier: the refit would be the same fit on the same points
            return c, rad
        self.pts = pts[keep]
        return fit_circle(self.pts)

    def result(self) -> Limbus | None:
        """The limbus found, or None where it was refused or is not a plausible iris."""
        if self.refused:
            return None
        pts, centre, radius, radius_px = self.pts, self.centre, self.radius, self.radius_px
        if len(pts) >= ELLIPSE_POINTS:
            (ex, ey), (ea, eb), _ = cv2.fitEllipseDirect(pts.astype(np.float32).reshape(-1, 1, 2))
            if 0.4 * radius_px <= min(ea, eb) / 2 and max(ea, eb) / 2 <= 1.6 * radius_px:
                centre = np.array([ex, ey], np.float64)
        resid = np.hypot(pts[:, 0] - centre[0], pts[:, 1] - centre[1]) - radius
        if not (0.6 * radius_px <= radius <= 1.5 * radius_px):
            return None
        if math.hypot(*(centre + self.origin - self.guess)) > 0.5 * radius_px:
            return None
        # sum / n: np.mean's value, bit for bit, without its Python-level overhead
        return Limbus(centre + self.origin, float(radius), int(len(pts)),
                      math.sqrt(float((resid * resid).sum()) / len(resid)))
