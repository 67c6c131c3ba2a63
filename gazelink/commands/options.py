"""Validated option and environment types: every value is checked where it enters.

- `number(...)`, `whole(...)`: argparse `type=` converters that refuse non-finite and out-of-range
  values at parse time (a `--duration nan` would otherwise run forever).
- `endpoint`, `site_endpoint`: ZeroMQ endpoints with their port range checked.
- `env(name, convert, fallback)`: a `GAZELINK_<NAME>` default, converted by the same type; a bad
  value is one line that names the variable (exit 2).
- `check_outputs(...)`: every output path checked before a session starts, refused without
  `--force` when it would overwrite something, so nothing is found unwritable only at exit.
"""

from __future__ import annotations

import argparse
import math
import os
import re
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TypeVar

from gazelink.commands.common import Fatal

T = TypeVar("T")
Converter = Callable[[str], T]

#: The longest run a duration-like option accepts: about 115 days (longer is a typo).
MAX_SECONDS = 1e7


def number(lo: float | None = None, hi: float | None = None, *, above: float | None = None) -> Converter[float]:
    """A finite float in [lo, hi] (or > `above`)."""

    def convert(text: str) -> float:
        try:
            value = float(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
        if above is not None and not value > above:
            raise argparse.ArgumentTypeError(f"{text} must be more than {above:g}")
        if lo is not None and value < lo:
            raise argparse.ArgumentTypeError(f"{text} must be at least {lo:g}")
        if hi is not None and value > hi:
            raise argparse.ArgumentTypeError(f"{text} must be at most {hi:g}")
        return value

    convert.__name__ = "number"
    return convert


def whole(lo: int | None = None, hi: int | None = None, *, choices: Iterable[int] | None = None) -> Converter[int]:
    """An integer in [lo, hi] (or one of `choices`)."""
    allowed = None if choices is None else tuple(choices)

    def convert(text: str) -> int:
        try:
            value = int(text.strip(), 10)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if allowed is not None and value not in allowed:
            raise argparse.ArgumentTypeError(f"{value} is not one of {', '.join(map(str, allowed))}")
        if lo is not None and value < lo:
            raise argparse.ArgumentTypeError(f"{value} must be at least {lo}")
        if hi is not None and value > hi:
            raise argparse.ArgumentTypeError(f"{value} must be at most {hi}")
        return value

    convert.__name__ = "whole number"
    return convert


def choice(values: Iterable[str]) -> Converter[str]:
    """One of `values` (argparse checks `choices` on the command line, not on a default)."""
    allowed = tuple(values)

    def convert(text: str) -> str:
        if text not in allowed:
            raise argparse.ArgumentTypeError(f"{text!r} is not one of {', '.join(allowed)}")
        return text

    convert.__name__ = "choice"
    return convert


#: Seconds to run for; 0 means until stopped.
seconds = number(0.0, MAX_SECONDS)
#: A replay speed factor.
speed = number(above=0.0, hi=1000.0)

_TCP = re.compile(r"tcp://(?P<host>\[[0-9A-Fa-f:.]+\]|[^:/\s\[\]]+):(?P<port>[^:/\s]+)\Z")
_IPC = re.compile(r"(ipc|inproc)://\S+\Z")


def endpoint(text: str) -> str:
    """A ZeroMQ endpoint: tcp://HOST:PORT (PORT 0..65535 or *), ipc://PATH or inproc://NAME."""
    value = text
    if _IPC.match(value):
        return value
    m = _TCP.match(value)
    if not m:
        raise argparse.ArgumentTypeError(f"{text!r} is not an endpoint (tcp://HOST:PORT, ipc://PATH)")
    port = m.group("port")
    # port 0 binds wherever the OS chooses (tests and ad-hoc runs use it)
    if port != "*" and not (port.isdigit() and 0 <= int(port) <= 65535):
        raise argparse.ArgumentTypeError(f"{text!r}: port {port} is not in 0..65535")
    return value


def site_endpoint(text: str) -> str:
    """SITE=ENDPOINT (several comma-separated), each endpoint checked; returned as given."""
    for part in text.split(","):
        site, sep, ep = part.partition("=")
        if not sep or not site.strip() or not ep.strip():
            raise argparse.ArgumentTypeError(f"expected SITE=ENDPOINT, got {part!r}")
        endpoint(ep)
    return text


def env(name: str, convert: Converter[T], fallback: T) -> T:
    """GAZELINK_<NAME> converted by `convert`, else `fallback`; a bad value is a Fatal naming it."""
    key = f"GAZELINK_{name}"
    raw = os.environ.get(key)
    if raw is None:
        return fallback
    try:
        return convert(raw)
    except (argparse.ArgumentTypeError, ValueError) as exc:
        raise Fatal(f"environment variable {key}={raw!r}: {exc}") from None


def _writable_place(path: Path) -> str | None:
    """Why a file cannot be created at `path`, or None. Missing folders may be created later."""
    if path.is_dir():
        return "is a folder"
    parent = path.parent
    while not parent.exists():
        if parent == parent.parent:
            break
        parent = parent.parent
    if not parent.is_dir():
        return f"{parent} is not a folder"
    if not os.access(parent, os.W_OK | os.X_OK):
        return f"cannot write in {parent}"
    return None


def check_output(path: str | None, force: bool, option: str) -> None:
    """A file a command will write: refused now if it exists (without --force) or cannot be made."""
    if not path:
        return
    p = Path(path)
    why = _writable_place(p)
    if why is not None:
        raise Fatal(f"{option} {path}: {why}")
    if p.exists() and not force:
        raise Fatal(f"{path} exists; pass --force to overwrite it")


def check_output_folder(path: str | None, force: bool, option: str, pattern: str) -> None:
    """A folder a command fills with files named like `pattern` (a glob): refused now when it
    already holds such files (without --force), or is a file, or cannot be made."""
    if not path:
        return
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise Fatal(f"{option} {path}: is not a folder")
    if p.is_dir():
        if not os.access(p, os.W_OK | os.X_OK):
            raise Fatal(f"{option} {path}: cannot write in it")
        if not force and any(p.glob(pattern)):
            raise Fatal(f"{option} {path} already holds {pattern} files; pass --force to overwrite them")
        return
    why = _writable_place(p)
    if why is not None:
        raise Fatal(f"{option} {path}: {why}")


def check_outputs(paths: dict[str, str | None], force: bool) -> None:
    """Each of {option: path}; and no two options naming the same file."""
    seen: dict[Path, str] = {}
    for option, path in paths.items():
        if not path:
            continue
        resolved = Path(path).resolve()
        if resolved in seen:
            raise Fatal(f"{option} and {seen[resolved]} name the same file {path}")
        seen[resolved] = option
        check_output(path, force, option)
