"""The session layout that every site shares: the room, the seats, each site's display.

Read from TOML (`tomllib`); every value is checked, and a bad one raises `LayoutError`
naming the key and the file.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from gazelink.errors import UserError
from gazelink.protocol.messages import SITE_ID_PATTERN

UP = np.array([0.0, 1.0, 0.0])


class LayoutError(UserError, ValueError):
    pass


@dataclass(frozen=True)
class Room:
    width: float
    depth: float
    height: float
    table_height: float


@dataclass(frozen=True)
class Seat:
    name: str
    eyes: tuple[float, float, float]
    yaw_deg: float

    @property
    def facing(self) -> np.ndarray:
        """Unit vector the seated participant faces (horizontal)."""
        yaw = math.radians(self.yaw_deg)
        return np.array([math.sin(yaw), 0.0, math.cos(yaw)])

    @property
    def head_rotation(self) -> np.ndarray:
        """Rotation of the head frame (x = the person's left, y up, z forward) into the room."""
        yaw = math.radians(self.yaw_deg)
        c, s = math.cos(yaw), math.sin(yaw)
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


@dataclass(frozen=True)
class Display:
    width: float
    height: float
    distance: float
    drop: float


@dataclass(frozen=True)
class Site:
    id: str
    display_name: str
    seat: Seat
    display: Display

    def display_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(centre, rotation) of the display frame in the room: columns are x right, y up, z to viewer."""
        f = self.seat.facing
        right = np.cross(f, UP)
        centre = np.asarray(self.seat.eyes) + f * self.display.distance - UP * self.display.drop
        return centre, np.column_stack([right, UP, -f])

    def default_viewer_eye(self) -> np.ndarray:
        """The seated eye midpoint in the display frame."""
        return np.array([0.0, self.display.drop, self.display.distance])


@dataclass(frozen=True)
class SessionLayout:
    room: Room
    seats: tuple[Seat, ...]
    sites: tuple[Site, ...]
    source: str
    text: str = ""  # the TOML it was read from (recordings store it)

    def site(self, site_id: str) -> Site:
        for site in self.sites:
            if site.id == site_id:
                return site
        raise LayoutError(f"{self.source}: no site {site_id!r} (sites: {', '.join(s.id for s in self.sites)})")

    def site_ids(self) -> list[str]:
        return [s.id for s in self.sites]


def _number(table: dict[str, Any], key: str, where: str, lo: float, hi: float) -> float:
    if key not in table:
        raise LayoutError(f"{where}.{key}: missing")
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise LayoutError(f"{where}.{key}: expected a number, got {value!r}")
    if not lo <= value <= hi:
        raise LayoutError(f"{where}.{key}: {value} is outside {lo} .. {hi}")
    return float(value)


def _vec3(table: dict[str, Any], key: str, where: str, limit: float) -> tuple[float, float, float]:
    value = table.get(key)
    if not isinstance(value, list) or len(value) != 3:
        raise LayoutError(f"{where}.{key}: expected [x, y, z], got {value!r}")
    items = {str(i): v for i, v in enumerate(value)}
    x, y, z = (_number(items, str(i), f"{where}.{key}", -limit, limit) for i in range(3))
    return (x, y, z)


def _table(doc: dict[str, Any], key: str, where: str) -> dict[str, Any]:
    value = doc.get(key)
    if not isinstance(value, dict):
        raise LayoutError(f"{where}{key}: missing table")
    return value


def parse_layout(text: str, source: str = "<layout>") -> SessionLayout:
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise LayoutError(f"{source}: not valid TOML: {exc}") from None
    try:
        return replace(_layout_from(doc, source), text=text)
    except LayoutError as exc:
        raise LayoutError(f"{source}: {exc}") from None


def _layout_from(doc: dict[str, Any], source: str) -> SessionLayout:
    room_t = _table(doc, "room", "")
    room = Room(
        width=_number(room_t, "width", "room", 1.0, 100.0),
        depth=_number(room_t, "depth", "room", 1.0, 100.0),
        height=_number(room_t, "height", "room", 1.8, 20.0),
        table_height=_number(room_t, "table_height", "room", 0.0, 2.0),
    )
    seats: dict[str, Seat] = {}
    for i, seat_t in enumerate(doc.get("seat", [])):
        where = f"seat[{i}]"
        name = seat_t.get("name")
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_-]{1,32}", name):
            raise LayoutError(f"{where}.name: expected a short name, got {name!r}")
        seats[name] = Seat(name, _vec3(seat_t, "eyes", where, 50.0),
                           _number(seat_t, "yaw_deg", where, -360.0, 360.0))
    sites: list[Site] = []
    for i, site_t in enumerate(doc.get("site", [])):
        where = f"site[{i}]"
        site_id = site_t.get("id")
        if not isinstance(site_id, str) or not re.fullmatch(SITE_ID_PATTERN, site_id):
            raise LayoutError(f"{where}.id: expected a site id (a-z, 0-9, _ -), got {site_id!r}")
        if site_id in {s.id for s in sites}:
            raise LayoutError(f"{where}.id: duplicate site id {site_id!r}")
        seat_name = site_t.get("seat")
        if seat_name not in seats:
            raise LayoutError(f"{where}.seat: no seat named {seat_name!r}")
        if seat_name in {s.seat.name for s in sites}:
            raise LayoutError(f"{where}.seat: seat {seat_name!r} is taken")
        d = _table(site_t, "display", f"{where}.")
        display = Display(
            width=_number(d, "width", f"{where}.display", 0.05, 10.0),
            height=_number(d, "height", f"{where}.display", 0.05, 10.0),
            distance=_number(d, "distance", f"{where}.display", 0.1, 10.0),
            drop=_number(d, "drop", f"{where}.display", -2.0, 2.0),
        )
        name = site_t.get("display_name", site_id)
        if not isinstance(name, str) or len(name) > 64:
            raise LayoutError(f"{where}.display_name: expected text of at most 64 characters")
        sites.append(Site(site_id, name, seats[seat_name], display))
    if len(sites) < 2:
        raise LayoutError(f"a session needs at least two [[site]] entries, found {len(sites)}")
    return SessionLayout(room=room, seats=tuple(seats.values()), sites=tuple(sites), source=source)


def default_layout_text() -> str:
    return bundled_layout_text("default")


#: Layouts that ship with gazelink, by the name `--layout` accepts instead of a path.
BUNDLED_LAYOUTS = {"default": "default_session.toml", "three-sites": "three_sites.toml"}


def bundled_layout_text(name: str) -> str:
    return resources.files("gazelink.protocol").joinpath(BUNDLED_LAYOUTS[name]).read_text(encoding="utf-8")


def load_layout(path: str | Path | None = None) -> SessionLayout:
    """The layout from `path`, a bundled one by name (see BUNDLED_LAYOUTS), or the default."""
    if path is None:
        return parse_layout(default_layout_text(), "default_session.toml")
    if str(path) in BUNDLED_LAYOUTS and not Path(path).exists():
        return parse_layout(bundled_layout_text(str(path)), BUNDLED_LAYOUTS[str(path)])
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise LayoutError(f"{p}: cannot read layout: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise LayoutError(f"{p}: layout is not UTF-8 text") from None
    return parse_layout(text, str(p))
