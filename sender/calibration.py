"""Per-user gaze calibration: fit a correction from (estimated, true) points on the screen plane.

All points are in the display frame (metres, origin at the screen centre, x right, y up), on the
screen plane. The correction maps an estimated gaze point to a corrected one:
corrected = estimated + F(estimated)·C, where F are the features of one of three models —
`offset` (1), `affine` (1, u, v) or `poly2` (1, u, v, u², uv, v²), with u, v the point divided by
the display's half width and half height. C is fitted by ridge regression (the constant term is not
penalised, so regularisation shrinks towards a pure offset). The model and the ridge weight are
chosen by leave-one-out error, computed exactly from the hat matrix; a more complex model must beat
a simpler one by `SIMPLER_MARGIN` to be taken, so nine noisy points don't buy a wobbly quadratic.

Files (TOML, read with `tomllib`):

- a **target list** — where the calibration targets are and when each is shown (for a recorded
  calibration video, seconds from its first frame):

      format = "gazelink-targets"
      version = 1
      display_width = 0.6      # metres
      display_height = 0.34
      settle_s = 0.6           # after a target appears, ignore this long (saccade, settling)
      [[target]]
      x = -0.24                # display frame, metres
      y = 0.136
      start_s = 0.0
      end_s = 2.0
      pose = "left"            # optional: the head pose held for this target ("" the rest pose)

- a **profile** — one user's fitted correction (`format = "gazelink-calibration"`, `version`,
  `user`, display size, viewer distance and head yaw, `[correction]` with model, scale, ridge,
  coefficients and its fit and leave-one-out errors), and (version 2) one `[[pose]]` table per
  further head pose calibrated (`label`, `distance`, `yaw_deg`, `[pose.correction]`); the
  estimator blends the corrections by how near the current pose is to each (`Profile.apply_at`).
  Version 1 files (no pose tables) are read too.

A missing, unreadable or damaged file raises `ProfileError` / `TargetListError`, whose message
starts with the file name.
"""

from __future__ import annotations

import enum
import json
import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gazelink.errors import UserError

PROFILE_FORMAT = "gazelink-calibration"
PROFILE_VERSION = 2
#: Version 1 has no head pose of its own (facing the screen) and no [[pose]] corrections.
READABLE_PROFILE_VERSIONS = (1, 2)
TARGETS_FORMAT = "gazelink-targets"
TARGETS_VERSION = 1
#: A more complex model is chosen only if its leave-one-out RMS is below this fraction of the
#: best simpler model's.
SIMPLER_MARGIN = 0.8
DEFAULT_RIDGES = (0.0, 1e-4, 1e-3, 1e-2, 1e-1)
USER_PATTERN = re.compile(r"[^\x00-\x1f\x7f]{1,64}")
#: A correction is fitted at one head pose (the viewer's distance and facing the screen) and
#: does not carry to others: the estimator's errors depend on the pose (at ±35° yaw or twice the
#: distance its gains differ by up to 2×), and a correction applied there made the gaze ~50 %
#: worse (bench/bench_accuracy.py). So it is applied in full at the calibration pose and fades
#: with a Gaussian in the distance change (this many metres) and the head's turn away from
#: facing the screen (this many degrees).
POSE_FADE_DISTANCE_M = 0.3
POSE_FADE_TURN_DEG = 20.0
#: Keeps the inverse-square interpolation between calibrated poses finite at a pose (q² units).
POSE_BLEND_SOFTENING = 0.05


class CalibrationError(UserError, ValueError):
    """The points cannot give a correction (too few, not finite, degenerate)."""


class CalibrationFileError(UserError, ValueError):
    pass


class ProfileError(CalibrationFileError):
    pass


class TargetListError(CalibrationFileError):
    pass


class Model(enum.Enum):
    OFFSET = "offset"
    AFFINE = "affine"
    POLY2 = "poly2"


N_FEATURES = {Model.OFFSET: 1, Model.AFFINE: 3, Model.POLY2: 6}


def features(model: Model, uv: np.ndarray) -> np.ndarray:
    """The model's design matrix for normalised points (N, 2)."""
    u, v = uv[:, 0], uv[:, 1]
    one = np.ones_like(u)
    if model is Model.OFFSET:
        return one[:, None]
    if model is Model.AFFINE:
        return np.column_stack([one, u, v])
    return np.column_stack([one, u, v, u * u, u * v, v * v])


@dataclass(frozen=True)
class Correction:
    model: Model
    #: One row per feature, columns (dx, dy), metres.
    coefficients: tuple[tuple[float, float], ...]
    #: Points are divided by this (half the display's width and height) before the features.
    scale: tuple[float, float]
    ridge: float = 0.0
    fit_rms_m: float = 0.0
    loo_rms_m: float = 0.0
    n_points: int = 0

    def __post_init__(self) -> None:
        if len(self.coefficients) != N_FEATURES[self.model] or any(len(r) != 2 for r in self.coefficients):
            raise ValueError(f"a {self.model.value} correction has {N_FEATURES[self.model]} rows of 2 coefficients")
        if not all(s > 0 and math.isfinite(s) for s in self.scale):
            raise ValueError("scale must be positive")

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Corrected point(s): (2,) → (2,), (N, 2) → (N, 2)."""
        p = np.asarray(points, np.float64)
        flat = p.reshape(-1, 2)
        uv = flat / np.asarray(self.scale)
        out = flat + features(self.model, uv) @ np.asarray(self.coefficients, np.float64)
        return out.reshape(p.shape)


def identity(scale: tuple[float, float] = (0.3, 0.17)) -> Correction:
    return Correction(Model.OFFSET, ((0.0, 0.0),), scale)


def _ridge_fit(f: np.ndarray, d: np.ndarray, ridge: float) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients and leave-one-out residuals of a ridge fit (constant column unpenalised)."""
    penalty = np.eye(f.shape[1]) * ridge
    penalty[0, 0] = 0.0
    a = f.T @ f + penalty * len(f)
    inv = np.linalg.pinv(a)
    coef = inv @ f.T @ d
    h = np.einsum("ij,jk,ik->i", f, inv, f)
    resid = d - f @ coef
    with np.errstate(divide="ignore", invalid="ignore"):
        loo = resid / (1.0 - h)[:, None]
    return coef, loo


def fit_correction(estimated: np.ndarray, true: np.ndarray, scale: tuple[float, float],
                   models: tuple[Model, ...] = (Model.OFFSET, Model.AFFINE, Model.POLY2),
                   ridges: tuple[float, ...] = DEFAULT_RIDGES) -> Correction:
    """Fit the correction estimated → true; model and ridge chosen by leave-one-out RMS error.

    `scale` is half the display's (width, height). A model is only tried with more points than
    it has coefficients per axis."""
    est = np.asarray(estimated, np.float64).reshape(-1, 2)
    tru = np.asarray(true, np.float64).reshape(-1, 2)
    if est.shape != tru.shape:
        raise CalibrationError(f"{len(est)} estimated points but {len(tru)} targets")
    if not (np.all(np.isfinite(est)) and np.all(np.isfinite(tru))):
        raise CalibrationError("calibration points must be finite")
    if len(est) < 2:
        raise CalibrationError(f"need at least 2 calibration points, got {len(est)}")
    uv = est / np.asarray(scale, np.float64)
    d = tru - est
    best: tuple[float, Model, float, np.ndarray, float] | None = None
    best_simpler_loo = math.inf
    for model in sorted(models, key=lambda m: N_FEATURES[m]):
        if len(est) <= N_FEATURES[model]:
            continue
        f = features(model, uv)
        model_best: tuple[float, float, np.ndarray, float] | None = None
        for ridge in ridges:
            coef, loo = _ridge_fit(f, d, ridge)
            if not np.all(np.isfinite(loo)):
                continue  # a point the model interpolates exactly: its LOO error is unknown
            loo_rms = float(np.sqrt(np.mean(np.sum(loo * loo, axis=1))))
            fit_rms = float(np.sqrt(np.mean(np.sum((d - f @ coef) ** 2, axis=1))))
            if model_best is None or loo_rms < model_best[0]:
                model_best = (loo_rms, ridge, coef, fit_rms)
        if model_best is None:
            continue
        loo_rms, ridge, coef, fit_rms = model_best
        if best is None or loo_rms < SIMPLER_MARGIN * best_simpler_loo:
            best = (loo_rms, model, ridge, coef, fit_rms)
        best_simpler_loo = min(best_simpler_loo, loo_rms)
    if best is None:
        raise CalibrationError(f"{len(est)} points are too few for the models {[m.value for m in models]}")
    loo_rms, model, ridge, coef, fit_rms = best
    return Correction(model, tuple((float(a), float(b)) for a, b in coef), (float(scale[0]), float(scale[1])),
                      ridge=float(ridge), fit_rms_m=fit_rms, loo_rms_m=loo_rms, n_points=len(est))


def metres_to_degrees(error_m: float | np.ndarray, viewer_distance_m: float) -> float | np.ndarray:
    """An error on the screen plane as the angle it subtends from the viewer (straight on)."""
    return np.degrees(np.arctan2(error_m, viewer_distance_m))


# --- targets -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class CalibrationTarget:
    x: float
    y: float
    start_s: float = 0.0
    end_s: float = 0.0
    #: Which head pose the user holds for this target ("" the rest pose; others, e.g. "left",
    #: each get their own correction, applied near the pose measured while they were shown).
    pose: str = ""


@dataclass(frozen=True)
class TargetList:
    display_width: float
    display_height: float
    targets: tuple[CalibrationTarget, ...]
    settle_s: float = 0.6

    @property
    def scale(self) -> tuple[float, float]:
        return (self.display_width / 2.0, self.display_height / 2.0)

    def points(self) -> np.ndarray:
        return np.array([(t.x, t.y) for t in self.targets], np.float64).reshape(-1, 2)

    def poses(self) -> tuple[str, ...]:
        """The pose labels, in order of first appearance (the rest pose, "", first if present)."""
        seen = list(dict.fromkeys(t.pose for t in self.targets))
        return tuple(sorted(seen, key=lambda p: p != ""))

    def subset(self, pose: str) -> TargetList:
        return TargetList(self.display_width, self.display_height,
                          tuple(t for t in self.targets if t.pose == pose), self.settle_s)


def standard_grid(display_width: float, display_height: float, margin: float = 0.1,
                  dwell_s: float = 2.0, settle_s: float = 0.6) -> TargetList:
    """The usual 9-point grid: 3 × 3 at `margin` (fraction of the size) in from each edge, shown
    one after another for `dwell_s` each in reading order (top left first, the centre fifth).

    `display_width` and `display_height` are protocol.layout.Display's width and height."""
    if not (display_width > 0 and display_height > 0 and 0 <= margin < 0.5 and dwell_s > settle_s >= 0):
        raise ValueError("need a positive display size, 0 <= margin < 0.5 and dwell_s > settle_s >= 0")
    xs = np.array([-1.0, 0.0, 1.0]) * display_width * (0.5 - margin)
    ys = np.array([1.0, 0.0, -1.0]) * display_height * (0.5 - margin)
    targets = []
    for y in ys:
        for x in xs:
            k = len(targets)
            targets.append(CalibrationTarget(float(x), float(y), k * dwell_s, (k + 1) * dwell_s))
    return TargetList(display_width, display_height, tuple(targets), settle_s)


#: The head poses `with_poses` adds after the grid, and what the user is asked to do for each.
POSE_INSTRUCTIONS = {
    "left": "turn your head to your left (about 25°) and keep following the dots with your eyes",
    "right": "turn your head to your right (about 25°) and keep following the dots with your eyes",
    "near": "lean in, closer to the screen (about 50 cm)",
    "far": "lean back, farther from the screen (about 1 m)",
}


def with_poses(grid: TargetList, poses: tuple[str, ...], pause_s: float = 2.0,
               dwell_s: float | None = None) -> TargetList:
    """`grid` followed, for each pose label, by a pause of `pause_s` (to take the pose) and five
    targets — the centre and the grid's four corners — held in that pose."""
    targets = list(grid.targets)
    if not targets:
        raise ValueError("the grid has no targets")
    dwell = dwell_s if dwell_s is not None else targets[0].end_s - targets[0].start_s
    xs = [t.x for t in grid.targets]
    ys = [t.y for t in grid.targets]
    points = [(0.0, 0.0), (min(xs), max(ys)), (max(xs), max(ys)), (min(xs), min(ys)), (max(xs), min(ys))]
    t = max(tg.end_s for tg in targets)
    for pose in poses:
        if not pose or pose != pose.strip() or len(pose) > 32:
            raise ValueError(f"pose label {pose!r}: 1 to 32 characters, no surrounding spaces")
        t += pause_s
        for x, y in points:
            targets.append(CalibrationTarget(float(x), float(y), t, t + dwell, pose))
            t += dwell
    return TargetList(grid.display_width, grid.display_height, tuple(targets), grid.settle_s)


def pairs_from_samples(targets: TargetList, t_ns: np.ndarray, points: np.ndarray,
                       origin_ns: int = 0, min_samples: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """(estimated, true) pairs from a stream of estimated gaze points: for each target, the median
    of the finite points sampled from start + settle to end (times relative to `origin_ns`).
    Targets with fewer than `min_samples` usable samples (the user blinked through it, no face)
    are left out."""
    t = (np.asarray(t_ns, np.int64) - origin_ns) / 1e9
    pts = np.asarray(points, np.float64).reshape(-1, 2)
    if len(t) != len(pts):
        raise ValueError(f"{len(t)} timestamps but {len(pts)} points")
    finite = np.all(np.isfinite(pts), axis=1)
    est, tru = [], []
    for target in targets.targets:
        sel = finite & (t >= target.start_s + targets.settle_s) & (t < target.end_s)
        if np.count_nonzero(sel) >= min_samples:
            est.append(np.median(pts[sel], axis=0))
            tru.append((target.x, target.y))
    return np.array(est, np.float64).reshape(-1, 2), np.array(tru, np.float64).reshape(-1, 2)


# --- files -------------------------------------------------------------------------------------


def _toml_float(x: float) -> str:
    if not math.isfinite(x):
        raise ValueError(f"cannot write {x} to TOML")
    return repr(float(x))


def _toml_str(s: str) -> str:
    # JSON's escapes for these characters (no control characters or DEL: see USER_PATTERN)
    # are also TOML basic-string escapes.
    return json.dumps(s, ensure_ascii=False)


def _read_text(path: str | Path, error: type[CalibrationFileError]) -> str:
    p = Path(path)
    try:
        return p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(f"{p}: no such file") from None
    except IsADirectoryError:
        raise error(f"{p}: is a directory, not a file") from None
    except OSError as exc:
        raise error(f"{p}: cannot read: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise error(f"{p}: not UTF-8 text") from None


def _parse_toml(text: str, source: str, error: type[CalibrationFileError]) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{source}: not valid TOML: {exc}") from None


def _num(table: dict[str, Any], key: str, lo: float, hi: float) -> float:
    value = table.get(key)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{key}: expected a number, got {value!r}")
    if not lo <= value <= hi:
        raise ValueError(f"{key}: {value} is outside {lo} .. {hi}")
    return float(value)


def _header(doc: dict[str, Any], fmt: str, version: int) -> None:
    if doc.get("format") != fmt:
        raise ValueError(f"format: expected {fmt!r}, got {doc.get('format')!r}")
    v = doc.get("version")
    if isinstance(v, bool) or not isinstance(v, int):
        raise ValueError(f"version: expected an integer, got {v!r}")
    if v != version:
        raise ValueError(f"version {v} is not supported (this gazelink reads version {version})")


def targets_to_text(targets: TargetList) -> str:
    lines = [f"format = {_toml_str(TARGETS_FORMAT)}", f"version = {TARGETS_VERSION}",
             f"display_width = {_toml_float(targets.display_width)}",
             f"display_height = {_toml_float(targets.display_height)}",
             f"settle_s = {_toml_float(targets.settle_s)}"]
    for t in targets.targets:
        lines += ["", "[[target]]", f"x = {_toml_float(t.x)}", f"y = {_toml_float(t.y)}",
                  f"start_s = {_toml_float(t.start_s)}", f"end_s = {_toml_float(t.end_s)}"]
        if t.pose:
            lines.append(f"pose = {_toml_str(t.pose)}")
    return "\n".join(lines) + "\n"


def parse_targets(text: str, source: str = "<targets>") -> TargetList:
    doc = _parse_toml(text, source, TargetListError)
    try:
        _header(doc, TARGETS_FORMAT, TARGETS_VERSION)
        width = _num(doc, "display_width", 0.05, 10.0)
        height = _num(doc, "display_height", 0.05, 10.0)
        settle = _num(doc, "settle_s", 0.0, 60.0) if "settle_s" in doc else 0.6
        items = doc.get("target")
        if not isinstance(items, list) or not items:
            raise ValueError("target: expected at least one [[target]] table")
        targets = []
        for i, item in enumerate(items):
            if not isinstance(item, dict):
                raise ValueError(f"target[{i}]: expected a table")
            try:
                x = _num(item, "x", -width / 2, width / 2)
                y = _num(item, "y", -height / 2, height / 2)
                start = _num(item, "start_s", 0.0, 1e6)
                end = _num(item, "end_s", start, 1e6)
            except ValueError as exc:
                raise ValueError(f"target[{i}].{exc}") from None
            pose = item.get("pose", "")
            if not isinstance(pose, str) or len(pose) > 32 or not (pose == "" or USER_PATTERN.fullmatch(pose)):
                raise ValueError(f"target[{i}].pose: expected a label of up to 32 characters, got {pose!r}")
            targets.append(CalibrationTarget(x, y, start, end, pose))
    except ValueError as exc:
        raise TargetListError(f"{source}: {exc}") from None
    return TargetList(width, height, tuple(targets), settle)


def load_targets(path: str | Path) -> TargetList:
    return parse_targets(_read_text(path, TargetListError), str(path))


def save_targets(path: str | Path, targets: TargetList) -> None:
    Path(path).write_text(targets_to_text(targets), encoding="utf-8")


@dataclass(frozen=True)
class PoseCorrection:
    """A correction fitted with the head held in another pose (`CalibrationTarget.pose`)."""

    label: str
    #: The eyes' distance from the screen and the head's signed turn from facing it (degrees,
    #: sender.estimator.head_yaw_deg), medians over that pose's targets.
    distance: float
    yaw_deg: float
    correction: Correction


@dataclass(frozen=True)
class Profile:
    user: str
    correction: Correction
    display_width: float
    display_height: float
    #: The viewer's distance from the screen when calibrated (for errors in degrees).
    viewer_distance: float = 0.65
    #: The head's signed turn from facing the screen when `correction` was fitted.
    yaw_deg: float = 0.0
    #: Corrections fitted in other head poses.
    poses: tuple[PoseCorrection, ...] = ()

    def __post_init__(self) -> None:
        if not USER_PATTERN.fullmatch(self.user):
            raise ValueError("user: 1 to 64 characters, no control characters")

    def apply(self, points: np.ndarray) -> np.ndarray:
        return self.correction.apply(points)

    def _entries(self) -> list[tuple[float, float, Correction]]:
        return [(self.viewer_distance, self.yaw_deg, self.correction)] + \
            [(p.distance, p.yaw_deg, p.correction) for p in self.poses]

    @staticmethod
    def _q2(d0: float, y0: float, distance_m: float, yaw_deg: float) -> float:
        dd = (distance_m - d0) / POSE_FADE_DISTANCE_M
        dt = (yaw_deg - y0) / POSE_FADE_TURN_DEG
        return dd * dd + dt * dt

    def pose_weight(self, distance_m: float, yaw_deg: float) -> float:
        """How much of the main correction applies with the eyes `distance_m` from the screen and
        the head turned `yaw_deg` from facing it, were it the only one: 1 at its calibration pose,
        fading away (a Gaussian of POSE_FADE_DISTANCE_M and POSE_FADE_TURN_DEG)."""
        return math.exp(-self._q2(self.viewer_distance, self.yaw_deg, distance_m, yaw_deg))

    def apply_at(self, points: np.ndarray, distance_m: float, yaw_deg: float) -> np.ndarray:
        """Corrected point(s) in this pose. With one calibrated pose, its correction times
        `pose_weight`. With several, their corrections are interpolated — inverse-square
        weights in the pose distance q (POSE_FADE units), so at a calibrated pose its own
        correction rules and half-way between two they share — and the result fades like a
        Gaussian in the distance to the nearest calibrated pose."""
        p = np.asarray(points, np.float64)
        entries = self._entries()
        q2 = [self._q2(d0, y0, distance_m, yaw_deg) for d0, y0, _ in entries]
        strength = math.exp(-min(q2))
        if strength <= 1e-9:
            return p
        weights = [1.0 / (q + POSE_BLEND_SOFTENING) ** 2 for q in q2]
        total = sum(w * (c.apply(p) - p) for w, (_, _, c) in zip(weights, entries, strict=True))
        return p + strength * total / sum(weights)


def _correction_to_lines(c: Correction, table: str) -> list[str]:
    coef = ", ".join(f"[{_toml_float(a)}, {_toml_float(b)}]" for a, b in c.coefficients)
    return [
        f"[{table}]",
        f"model = {_toml_str(c.model.value)}",
        f"scale = [{_toml_float(c.scale[0])}, {_toml_float(c.scale[1])}]",
        f"ridge = {_toml_float(c.ridge)}",
        f"coefficients = [{coef}]",
        f"fit_rms_m = {_toml_float(c.fit_rms_m)}",
        f"loo_rms_m = {_toml_float(c.loo_rms_m)}",
        f"n_points = {int(c.n_points)}",
    ]


def profile_to_text(profile: Profile) -> str:
    lines = [
        f"format = {_toml_str(PROFILE_FORMAT)}",
        f"version = {PROFILE_VERSION}",
        f"user = {_toml_str(profile.user)}",
        f"display_width = {_toml_float(profile.display_width)}",
        f"display_height = {_toml_float(profile.display_height)}",
        f"viewer_distance = {_toml_float(profile.viewer_distance)}",
        f"yaw_deg = {_toml_float(profile.yaw_deg)}",
        "",
    ] + _correction_to_lines(profile.correction, "correction")
    for pose in profile.poses:
        lines += ["", "[[pose]]", f"label = {_toml_str(pose.label)}", f"distance = {_toml_float(pose.distance)}",
                  f"yaw_deg = {_toml_float(pose.yaw_deg)}"] + _correction_to_lines(pose.correction, "pose.correction")
    return "\n".join(lines) + "\n"


def _correction_from(table: Any) -> Correction:
    if not isinstance(table, dict):
        raise ValueError("correction: missing table")
    try:
        model = Model(table.get("model"))
    except ValueError:
        raise ValueError(f"correction.model: expected one of {[m.value for m in Model]}, "
                         f"got {table.get('model')!r}") from None
    scale = table.get("scale")
    if not isinstance(scale, list) or len(scale) != 2:
        raise ValueError(f"correction.scale: expected [sx, sy], got {scale!r}")
    sx, sy = (_num({"scale": s}, "scale", 1e-3, 10.0) for s in scale)
    coef = table.get("coefficients")
    k = N_FEATURES[model]
    if not isinstance(coef, list) or len(coef) != k or not all(isinstance(r, list) and len(r) == 2 for r in coef):
        raise ValueError(f"correction.coefficients: a {model.value} correction needs {k} rows [dx, dy]")
    rows = tuple(tuple(_num({"coefficient": v}, "coefficient", -10.0, 10.0) for v in r) for r in coef)
    n_points = table.get("n_points", 0)
    if isinstance(n_points, bool) or not isinstance(n_points, int) or n_points < 0:
        raise ValueError(f"correction.n_points: expected a count, got {n_points!r}")
    extra = {key: _num(table, key, 0.0, 10.0) for key in ("fit_rms_m", "loo_rms_m") if key in table}
    return Correction(model, rows, (sx, sy), ridge=_num(table, "ridge", 0.0, 1e6) if "ridge" in table else 0.0,
                      n_points=n_points, **extra)


def _poses_from(items: Any) -> tuple[PoseCorrection, ...]:
    if items is None:
        return ()
    if not isinstance(items, list):
        raise ValueError("pose: expected [[pose]] tables")
    out = []
    for i, item in enumerate(items):
        if not isinstance(item, dict):
            raise ValueError(f"pose[{i}]: expected a table")
        label = item.get("label")
        if not isinstance(label, str) or not 1 <= len(label) <= 32 or not USER_PATTERN.fullmatch(label):
            raise ValueError(f"pose[{i}].label: expected a label of 1 to 32 characters, got {label!r}")
        try:
            out.append(PoseCorrection(label, _num(item, "distance", 0.1, 10.0), _num(item, "yaw_deg", -90.0, 90.0),
                                      _correction_from(item.get("correction"))))
        except ValueError as exc:
            raise ValueError(f"pose[{i}].{exc}") from None
    return tuple(out)


def parse_profile(text: str, source: str = "<profile>") -> Profile:
    doc = _parse_toml(text, source, ProfileError)
    try:
        version = doc.get("version")
        _header(doc, PROFILE_FORMAT, version if version in READABLE_PROFILE_VERSIONS else PROFILE_VERSION)
        user = doc.get("user")
        if not isinstance(user, str) or not USER_PATTERN.fullmatch(user):
            raise ValueError(f"user: expected a name of 1 to 64 characters, got {user!r}")
        return Profile(user, _correction_from(doc.get("correction")),
                       _num(doc, "display_width", 0.05, 10.0), _num(doc, "display_height", 0.05, 10.0),
                       _num(doc, "viewer_distance", 0.1, 10.0) if "viewer_distance" in doc else 0.65,
                       _num(doc, "yaw_deg", -90.0, 90.0) if "yaw_deg" in doc else 0.0,
                       _poses_from(doc.get("pose")))
    except ValueError as exc:
        raise ProfileError(f"{source}: {exc}") from None


def load_profile(path: str | Path) -> Profile:
    return parse_profile(_read_text(path, ProfileError), str(path))


def save_profile(path: str | Path, profile: Profile) -> None:
    Path(path).write_text(profile_to_text(profile), encoding="utf-8")
