"""The site's webcam: its intrinsics and its pose relative to the display, as a frozen config.

Read from the session layout's TOML file, from an optional `[camera]` table (for every site) and
`[camera.<site id>]` (for one site; its keys win), each decoded into a typed schema that names a
misspelt key or a wrong type (protocol/layout.py leaves these tables to this module). A layout
without them is the default camera. Every key is optional:

    [camera]
    width = 640          # the resolution asked of the camera, pixels
    height = 480
    fps = 30.0
    hfov_deg = 60.0      # horizontal field of view: the intrinsics when no calibration is given
    # from a camera calibration (pixels, at width × height); they replace hfov_deg
    # fx = 520.0
    # fy = 520.0
    # cx = 319.5
    # cy = 239.5
    # distortion = [k1, k2, p1, p2, k3]
    above_top_m = 0.01   # the lens this far above the display's top edge, centred ...
    # position = [0.0, 0.18, 0.0]   # ... or anywhere: display frame, metres
    pitch_deg = 0.0      # tilted down towards the viewer (positive)
    yaw_deg = 0.0        # panned towards the display's +x (the viewer's right)
    roll_deg = 0.0
    mirrored = false     # the camera delivers mirror images: un-mirror them

    [camera.a]
    pitch_deg = 8.0

Frames: a camera's image of pixel size (W, H); pixel (i, j) has its centre at x = i, y = j
(OpenCV). Without calibration the principal point is the image centre ((W−1)/2, (H−1)/2) and
the focal length (W/2) / tan(hfov/2) in both axes.

The camera frame is OpenCV's: x right in the image, y down, z along the optical axis. At rest
(no pitch, yaw, roll) the camera looks at the viewer, along the display's +z, so its x is the
display's −x and its y the display's −y (an unmirrored image: the viewer's right eye is on the
image's left).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from gazelink.errors import UserError
from gazelink.protocol.layout import BUNDLED_LAYOUTS, Display, Site, bundled_layout_text
from gazelink.toml_schema import decode


class CameraConfigError(UserError, ValueError):
    pass


@dataclass(frozen=True)
class CameraConfig:
    width: int = 640
    height: int = 480
    fps: float = 30.0
    hfov_deg: float = 60.0
    fx: float | None = None
    fy: float | None = None
    cx: float | None = None
    cy: float | None = None
    distortion: tuple[float, ...] = ()
    above_top_m: float = 0.01
    position: tuple[float, float, float] | None = None
    pitch_deg: float = 0.0
    yaw_deg: float = 0.0
    roll_deg: float = 0.0
    mirrored: bool = False

    def __post_init__(self) -> None:
        if not (16 <= self.width <= 8192 and 16 <= self.height <= 8192):
            raise ValueError(f"camera size {self.width}×{self.height} is not plausible")
        if not 1.0 <= self.fps <= 1000.0:
            raise ValueError("camera fps must be within 1 .. 1000")
        if not 10.0 <= self.hfov_deg <= 170.0:
            raise ValueError("camera hfov_deg must be within 10 .. 170")
        given = [v is not None for v in (self.fx, self.fy, self.cx, self.cy)]
        if any(given) and not all(given):
            raise ValueError("give all of fx, fy, cx, cy (a calibration) or none of them")
        if len(self.distortion) not in (0, 4, 5, 8):
            raise ValueError("distortion: expected 4, 5 or 8 coefficients")

    @property
    def calibrated(self) -> bool:
        return self.fx is not None

    def focal_px(self) -> tuple[float, float]:
        if self.fx is not None and self.fy is not None:
            return (self.fx, self.fy)
        f = (self.width / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)
        return (f, f)

    def principal_point(self) -> tuple[float, float]:
        if self.cx is not None and self.cy is not None:
            return (self.cx, self.cy)
        return ((self.width - 1) / 2.0, (self.height - 1) / 2.0)

    def matrix(self) -> np.ndarray:
        """The 3×3 intrinsic matrix K."""
        (fx, fy), (cx, cy) = self.focal_px(), self.principal_point()
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])

    def dist_coeffs(self) -> np.ndarray:
        return np.asarray(self.distortion, np.float64) if self.distortion else np.zeros(4)

    def for_frame(self, width: int, height: int) -> CameraConfig:
        """The same camera delivering `width` × `height` frames (a camera may not give the size
        asked for): a calibration is scaled, a field of view kept."""
        if (width, height) == (self.width, self.height):
            return self
        if self.calibrated:
            sx, sy = width / self.width, height / self.height
            assert self.fx is not None and self.fy is not None and self.cx is not None and self.cy is not None
            return replace(self, width=width, height=height, fx=self.fx * sx, fy=self.fy * sy,
                           cx=(self.cx + 0.5) * sx - 0.5, cy=(self.cy + 0.5) * sy - 0.5)
        return replace(self, width=width, height=height)


def _rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def camera_pose_in_display(camera: CameraConfig, display: Display) -> tuple[np.ndarray, np.ndarray]:
    """(position, rotation): the camera's optical centre in the display frame, and the rotation
    whose columns are the camera's x, y, z axes in the display frame (camera → display)."""
    if camera.position is not None:
        position = np.asarray(camera.position, np.float64)
    else:
        position = np.array([0.0, display.height / 2.0 + camera.above_top_m, 0.0])
    at_rest = np.diag([-1.0, -1.0, 1.0])
    # pitch about the display's x (positive tips the optical axis down), yaw about its y
    # (positive towards +x), roll about the optical axis
    rotation = (_rot_y(math.radians(camera.yaw_deg)) @ _rot_x(math.radians(camera.pitch_deg))
                @ at_rest @ _rot_z(math.radians(camera.roll_deg)))
    return position, rotation


def camera_pose_in_room(camera: CameraConfig, site: Site) -> tuple[np.ndarray, np.ndarray]:
    """(position, rotation camera → room) of `site`'s camera."""
    centre, d_rot = site.display_pose()
    pos, rot = camera_pose_in_display(camera, site.display)
    return centre + d_rot @ pos, d_rot @ rot


# --- TOML ---------------------------------------------------------------------------------------

class _CameraDoc(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """A [camera] or [camera.<site id>] table: every key optional, none unknown (a typo is named)."""

    width: int | None = None
    height: int | None = None
    fps: float | None = None
    hfov_deg: float | None = None
    fx: float | None = None
    fy: float | None = None
    cx: float | None = None
    cy: float | None = None
    distortion: list[float] | None = None
    above_top_m: float | None = None
    position: tuple[float, float, float] | None = None
    pitch_deg: float | None = None
    yaw_deg: float | None = None
    roll_deg: float | None = None
    mirrored: bool | None = None


_NUMBERS: dict[str, tuple[float, float]] = {
    "fps": (1.0, 1000.0), "hfov_deg": (10.0, 170.0), "fx": (1.0, 1e5), "fy": (1.0, 1e5),
    "cx": (-1e4, 1e5), "cy": (-1e4, 1e5), "above_top_m": (-1.0, 1.0),
    "pitch_deg": (-90.0, 90.0), "yaw_deg": (-90.0, 90.0), "roll_deg": (-180.0, 180.0),
}
_INTS: dict[str, tuple[int, int]] = {"width": (16, 8192), "height": (16, 8192)}
KEYS = tuple(f.name for f in fields(CameraConfig))


def _number(v: float, lo: float, hi: float, key: str) -> float:
    if not math.isfinite(v):
        raise CameraConfigError(f"{key}: expected a finite number, got {v!r}")
    if not lo <= v <= hi:
        raise CameraConfigError(f"{key}: {v} is outside {lo} .. {hi}")
    return float(v)


def _values(table: _CameraDoc, where: str) -> dict[str, Any]:
    """The keys the table gives, range-checked (its types the schema has checked)."""
    out: dict[str, Any] = {}
    for key in KEYS:
        value = getattr(table, key)
        if value is None:
            continue
        if key in _INTS:
            lo, hi = _INTS[key]
            if not lo <= value <= hi:
                raise CameraConfigError(f"{where}.{key}: expected a whole number {lo} .. {hi}, got {value!r}")
            out[key] = value
        elif key in _NUMBERS:
            out[key] = _number(value, *_NUMBERS[key], f"{where}.{key}")
        elif key == "position":
            out[key] = tuple(_number(v, -5.0, 5.0, f"{where}.position") for v in value)
        elif key == "distortion":
            if len(value) not in (4, 5, 8):
                raise CameraConfigError(f"{where}.distortion: expected 4, 5 or 8 numbers, got {value!r}")
            out[key] = tuple(_number(v, -1e3, 1e3, f"{where}.distortion") for v in value)
        else:
            out[key] = value
    return out


def camera_from_doc(doc: dict[str, Any], site_id: str, source: str) -> CameraConfig:
    """The camera of `site_id` from a parsed layout document (defaults without a [camera] table).

    Every site's [camera.<id>] table is decoded, not only this site's, so a typo in another
    site's table is found at any site."""
    table = doc.get("camera", {})
    if not isinstance(table, dict):
        raise CameraConfigError(f"{source}: camera: expected a table")
    try:
        shared = decode({k: v for k, v in table.items() if not isinstance(v, dict)}, _CameraDoc, source,
                        CameraConfigError, at="camera")
        sites = {k: decode(v, _CameraDoc, source, CameraConfigError, at=f"camera.{k}")
                 for k, v in table.items() if isinstance(v, dict)}
        values = _values(shared, "camera")
        if site_id in sites:
            values |= _values(sites[site_id], f"camera.{site_id}")
    except CameraConfigError as exc:
        msg = str(exc)
        raise CameraConfigError(msg if msg.startswith(source) else f"{source}: {msg}") from None
    try:
        return CameraConfig(**values)
    except ValueError as exc:  # the checks across keys (a partial calibration)
        raise CameraConfigError(f"{source}: camera: {exc}") from None


def load_camera_config(layout_path: str | Path | None, site_id: str) -> CameraConfig:
    """The camera of `site_id` from the layout file (the bundled layout has no [camera] table:
    the defaults). Errors name the file and the key."""
    if layout_path is None:
        return CameraConfig()
    p = Path(layout_path)
    if str(layout_path) in BUNDLED_LAYOUTS and not p.exists():  # a bundled layout by name
        return camera_from_doc(tomllib.loads(bundled_layout_text(str(layout_path))), site_id,
                               BUNDLED_LAYOUTS[str(layout_path)])
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise CameraConfigError(f"{p}: cannot read layout: {exc.strerror}") from None
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise CameraConfigError(f"{p}: not a valid TOML layout ({exc})") from None
    try:
        return camera_from_doc(doc, site_id, str(p))
    except CameraConfigError as exc:
        msg = str(exc)
        raise CameraConfigError(msg if msg.startswith(str(p)) else f"{p}: {msg}") from None
