"""The session layout that every site shares: the room, the seats, each site's display.

Read from TOML into a typed schema (msgspec Structs that forbid unknown keys, see
gazelink.toml_schema), then every value is range-checked; a typo, a wrong type or a bad value
raises `LayoutError` naming the file and the key.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from gazelink.errors import UserError
from gazelink.protocol.messages import SITE_ID_PATTERN
from gazelink.toml_schema import decode, parse_toml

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


# ---------------------------------------------------------------- the file's schema

class _Doc(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """The base of the file's tables. msgspec passes `frozen` on to subclasses, but mypy reads
    it per class, so each subclass says it again."""


class _RoomDoc(_Doc, frozen=True):
    width: float
    depth: float
    height: float
    table_height: float


class _SeatDoc(_Doc, frozen=True):
    name: str
    eyes: tuple[float, float, float]
    yaw_deg: float


class _DisplayDoc(_Doc, frozen=True):
    width: float
    height: float
    distance: float
    drop: float


class _SiteDoc(_Doc, frozen=True):
    id: str
    seat: str
    display: _DisplayDoc
    display_name: str | None = None


class _LayoutDoc(_Doc, frozen=True):
    room: _RoomDoc
    seat: list[_SeatDoc] = []
    site: list[_SiteDoc] = []
    #: the sending site's webcam, `[camera]` and `[camera.<site id>]`: the sender's own table,
    #: checked key by key where it is read (sender/camera_config.py), so only its kind here
    camera: dict[str, Any] = {}


def _number(value: float, key: str, lo: float, hi: float) -> float:
    if not math.isfinite(value):
        raise LayoutError(f"{key}: expected a finite number, got {value!r}")
    if not lo <= value <= hi:
        raise LayoutError(f"{key}: {value} is outside {lo} .. {hi}")
    return float(value)


def parse_layout(text: str, source: str = "<layout>") -> SessionLayout:
    doc = decode(parse_toml(text, source, LayoutError), _LayoutDoc, source, LayoutError)
    try:
        return replace(_layout_from(doc, source), text=text)
    except LayoutError as exc:
        raise LayoutError(f"{source}: {exc}") from None


def _layout_from(doc: _LayoutDoc, source: str) -> SessionLayout:
    r = doc.room
    room = Room(
        width=_number(r.width, "room.width", 1.0, 100.0),
        depth=_number(r.depth, "room.depth", 1.0, 100.0),
        height=_number(r.height, "room.height", 1.8, 20.0),
        table_height=_number(r.table_height, "room.table_height", 0.0, 2.0),
    )
    seats: dict[str, Seat] = {}
    for i, seat_d in enumerate(doc.seat):
        where = f"seat[{i}]"
        if not re.fullmatch(r"[A-Za-z0-9_-]{1,32}", seat_d.name):
            raise LayoutError(f"{where}.name: expected a short name, got {seat_d.name!r}")
        if seat_d.name in seats:
            raise LayoutError(f"{where}.name: duplicate seat name {seat_d.name!r}")
        x, y, z = (_number(v, f"{where}.eyes[{k}]", -50.0, 50.0) for k, v in enumerate(seat_d.eyes))
        seats[seat_d.name] = Seat(seat_d.name, (x, y, z), _number(seat_d.yaw_deg, f"{where}.yaw_deg", -360.0, 360.0))
    sites: list[Site] = []
    for i, site_d in enumerate(doc.site):
        where = f"site[{i}]"
        if not re.fullmatch(SITE_ID_PATTERN, site_d.id):
            raise LayoutError(f"{where}.id: expected a site id (a-z, 0-9, _ -), got {site_d.id!r}")
        if site_d.id in {s.id for s in sites}:
            raise LayoutError(f"{where}.id: duplicate site id {site_d.id!r}")
        if site_d.seat not in seats:
            raise LayoutError(f"{where}.seat: no seat named {site_d.seat!r}")
        if site_d.seat in {s.seat.name for s in sites}:
            raise LayoutError(f"{where}.seat: seat {site_d.seat!r} is taken")
        d = site_d.display
        display = Display(
            width=_number(d.width, f"{where}.display.width", 0.05, 10.0),
            height=_number(d.height, f"{where}.display.height", 0.05, 10.0),
            distance=_number(d.distance, f"{where}.display.distance", 0.1, 10.0),
            drop=_number(d.drop, f"{where}.display.drop", -2.0, 2.0),
        )
        name = site_d.id if site_d.display_name is None else site_d.display_name
        if len(name) > 64:
            raise LayoutError(f"{where}.display_name: expected text of at most 64 characters")
        sites.append(Site(site_d.id, name, seats[site_d.seat], display))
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
