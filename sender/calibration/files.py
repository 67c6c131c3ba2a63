"""The calibration files, TOML, each read into a typed schema (msgspec Structs that forbid
unknown keys, gazelink.toml_schema) and then range-checked:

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
  further head pose calibrated (`label`, `distance`, `yaw_deg`, `[pose.correction]`).
  Version 1 files (no head yaw, no pose tables) are read too.

A missing, unreadable or damaged file, a typo in a key or a value of the wrong type raises
`ProfileError` / `TargetListError`, whose message starts with the file name and names the key.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import msgspec

from gazelink.errors import UserError
from gazelink.sender.calibration.fit import N_FEATURES, Correction, Model
from gazelink.sender.calibration.profile import USER_PATTERN, PoseCorrection, Profile
from gazelink.sender.calibration.targets import CalibrationTarget, TargetList
from gazelink.toml_schema import decode, parse_toml

PROFILE_FORMAT = "gazelink-calibration"
PROFILE_VERSION = 2
#: Version 1 has no head pose of its own (facing the screen) and no [[pose]] corrections.
READABLE_PROFILE_VERSIONS = (1, 2)
TARGETS_FORMAT = "gazelink-targets"
TARGETS_VERSION = 1


class CalibrationFileError(UserError, ValueError):
    pass


class ProfileError(CalibrationFileError):
    pass


class TargetListError(CalibrationFileError):
    pass


class _Bad(Exception):
    """A value the schema lets through and the format does not (out of range, inconsistent);
    re-raised as the file's error with the file's name in front."""


# ---------------------------------------------------------------- the schemas

class _Doc(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """The schemas' base; msgspec passes its options on, and each subclass repeats frozen=True
    because mypy's dataclass view of a Struct does not inherit it."""


class _TargetDoc(_Doc, frozen=True):
    x: float
    y: float
    start_s: float
    end_s: float
    pose: str = ""


class _TargetListDoc(_Doc, frozen=True):
    format: str
    version: int
    display_width: float
    display_height: float
    settle_s: float = 0.6
    target: list[_TargetDoc] = []


class _CorrectionDoc(_Doc, frozen=True):
    model: str
    scale: tuple[float, float]
    coefficients: list[tuple[float, float]]
    ridge: float = 0.0
    fit_rms_m: float = 0.0
    loo_rms_m: float = 0.0
    n_points: int = 0


class _PoseDoc(_Doc, frozen=True):
    label: str
    distance: float
    yaw_deg: float
    correction: _CorrectionDoc


class _ProfileV1Doc(_Doc, frozen=True):
    format: str
    version: int
    user: str
    display_width: float
    display_height: float
    correction: _CorrectionDoc
    viewer_distance: float = 0.65


class _ProfileDoc(_ProfileV1Doc, frozen=True):
    yaw_deg: float = 0.0
    pose: list[_PoseDoc] = []


# ---------------------------------------------------------------- reading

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


def _num(value: float, key: str, lo: float, hi: float) -> float:
    if not math.isfinite(value):
        raise _Bad(f"{key}: expected a finite number, got {value!r}")
    if not lo <= value <= hi:
        raise _Bad(f"{key}: {value} is outside {lo} .. {hi}")
    return float(value)


def _header(doc: dict[str, Any], fmt: str, versions: tuple[int, ...]) -> int:
    """The file's version, checked before the schema: a newer file's new keys are no typo."""
    if doc.get("format") != fmt:
        raise _Bad(f"format: expected {fmt!r}, got {doc.get('format')!r}")
    v = doc.get("version")
    if isinstance(v, bool) or not isinstance(v, int):
        raise _Bad(f"version: expected an integer, got {v!r}")
    if v not in versions:
        raise _Bad(f"version {v} is not supported (this gazelink reads version {versions[-1]})")
    return v


def parse_targets(text: str, source: str = "<targets>") -> TargetList:
    doc = parse_toml(text, source, TargetListError)
    try:
        _header(doc, TARGETS_FORMAT, (TARGETS_VERSION,))
        d = decode(doc, _TargetListDoc, source, TargetListError)
        width = _num(d.display_width, "display_width", 0.05, 10.0)
        height = _num(d.display_height, "display_height", 0.05, 10.0)
        settle = _num(d.settle_s, "settle_s", 0.0, 60.0)
        if not d.target:
            raise _Bad("target: expected at least one [[target]] table")
        targets = []
        for i, t in enumerate(d.target):
            x = _num(t.x, f"target[{i}].x", -width / 2, width / 2)
            y = _num(t.y, f"target[{i}].y", -height / 2, height / 2)
            start = _num(t.start_s, f"target[{i}].start_s", 0.0, 1e6)
            end = _num(t.end_s, f"target[{i}].end_s", start, 1e6)
            if len(t.pose) > 32 or not (t.pose == "" or USER_PATTERN.fullmatch(t.pose)):
                raise _Bad(f"target[{i}].pose: expected a label of up to 32 characters, got {t.pose!r}")
            targets.append(CalibrationTarget(x, y, start, end, t.pose))
    except _Bad as exc:
        raise TargetListError(f"{source}: {exc}") from None
    return TargetList(width, height, tuple(targets), settle)


def _correction(d: _CorrectionDoc, key: str) -> Correction:
    try:
        model = Model(d.model)
    except ValueError:
        raise _Bad(f"{key}.model: expected one of {[m.value for m in Model]}, got {d.model!r}") from None
    sx, sy = (_num(s, f"{key}.scale", 1e-3, 10.0) for s in d.scale)
    k = N_FEATURES[model]
    if len(d.coefficients) != k:
        raise _Bad(f"{key}.coefficients: a {model.value} correction needs {k} rows [dx, dy]")
    rows = tuple((_num(a, f"{key}.coefficients", -10.0, 10.0), _num(b, f"{key}.coefficients", -10.0, 10.0))
                 for a, b in d.coefficients)
    if d.n_points < 0:
        raise _Bad(f"{key}.n_points: expected a count, got {d.n_points!r}")
    return Correction(model, rows, (sx, sy), ridge=_num(d.ridge, f"{key}.ridge", 0.0, 1e6),
                      fit_rms_m=_num(d.fit_rms_m, f"{key}.fit_rms_m", 0.0, 10.0),
                      loo_rms_m=_num(d.loo_rms_m, f"{key}.loo_rms_m", 0.0, 10.0), n_points=d.n_points)


def _pose(d: _PoseDoc, key: str) -> PoseCorrection:
    if not 1 <= len(d.label) <= 32 or not USER_PATTERN.fullmatch(d.label):
        raise _Bad(f"{key}.label: expected a label of 1 to 32 characters, got {d.label!r}")
    return PoseCorrection(d.label, _num(d.distance, f"{key}.distance", 0.1, 10.0),
                          _num(d.yaw_deg, f"{key}.yaw_deg", -90.0, 90.0),
                          _correction(d.correction, f"{key}.correction"))


def parse_profile(text: str, source: str = "<profile>") -> Profile:
    doc = parse_toml(text, source, ProfileError)
    try:
        version = _header(doc, PROFILE_FORMAT, READABLE_PROFILE_VERSIONS)
        d = decode(doc, _ProfileV1Doc if version == 1 else _ProfileDoc, source, ProfileError)
        if not USER_PATTERN.fullmatch(d.user):
            raise _Bad(f"user: expected a name of 1 to 64 characters, got {d.user!r}")
        yaw, poses = (d.yaw_deg, d.pose) if isinstance(d, _ProfileDoc) else (0.0, [])
        return Profile(d.user, _correction(d.correction, "correction"),
                       _num(d.display_width, "display_width", 0.05, 10.0),
                       _num(d.display_height, "display_height", 0.05, 10.0),
                       _num(d.viewer_distance, "viewer_distance", 0.1, 10.0), _num(yaw, "yaw_deg", -90.0, 90.0),
                       tuple(_pose(p, f"pose[{i}]") for i, p in enumerate(poses)))
    except _Bad as exc:
        raise ProfileError(f"{source}: {exc}") from None


def load_targets(path: str | Path) -> TargetList:
    return parse_targets(_read_text(path, TargetListError), str(path))


def load_profile(path: str | Path) -> Profile:
    return parse_profile(_read_text(path, ProfileError), str(path))


# ---------------------------------------------------------------- writing

def _toml_float(x: float) -> str:
    if not math.isfinite(x):
        raise ValueError(f"cannot write {x} to TOML")
    return repr(float(x))


def _toml_str(s: str) -> str:
    # JSON's escapes for these characters (no control characters or DEL: see USER_PATTERN)
    # are also TOML basic-string escapes.
    return json.dumps(s, ensure_ascii=False)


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



def save_targets(path: str | Path, targets: TargetList) -> None:
    _write_text(path, targets_to_text(targets), TargetListError)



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



def save_profile(path: str | Path, profile: Profile) -> None:
    _write_text(path, profile_to_text(profile), ProfileError)


def _write_text(path: str | Path, text: str, error: type[CalibrationFileError]) -> None:
    try:
        Path(path).write_text(text, encoding="utf-8")
    except OSError as exc:
        raise error(f"{path}: cannot write ({exc.strerror})") from None
