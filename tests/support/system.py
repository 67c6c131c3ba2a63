"""The system parts some tests need (EGL, Xvfb, ...), and the one way a test skips for want of one.

A skip is only ever "this machine lacks part X": `require(part)` or `skip_unless(part)`. The
reason names the part in a fixed form, so tests/conftest.py can check every skip of a run against
this machine and fail the run where the part is present after all (an error hidden as a skip).
"""

from __future__ import annotations

import ctypes
import importlib.util
import shutil
from collections.abc import Callable

import pytest

PREFIX = "missing system part: "


def _library(name: str) -> bool:
    try:
        ctypes.CDLL(name)
    except OSError:
        return False
    return True


def _network_namespace() -> bool:
    """`unshare --net` works here (root, or user namespaces) and `ip` can bring its lo up."""
    import subprocess

    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return False
    run = subprocess.run(["unshare", "--net", "ip", "link", "set", "lo", "up"], capture_output=True, timeout=30)
    return run.returncode == 0


def _no_hid_eye_tracker() -> bool:
    import hid

    return not any(d.get("usage_page") == 0x12 for d in hid.enumerate())


#: part -> (is it on this machine?, how to get it)
PARTS: dict[str, tuple[Callable[[], bool], str]] = {
    "EGL": (lambda: _library("libEGL.so.1"), "apt-get install libegl1 libgl1-mesa-dri"),
    "Xvfb": (lambda: shutil.which("Xvfb") is not None, "apt-get install xvfb"),
    "xwd": (lambda: shutil.which("xwd") is not None, "apt-get install x11-apps"),
    "xdotool": (lambda: shutil.which("xdotool") is not None, "apt-get install xdotool"),
    "openvino": (lambda: importlib.util.find_spec("openvino") is not None, "pip install -e '.[fast]'"),
    "onnxruntime": (lambda: importlib.util.find_spec("onnxruntime") is not None, "pip install onnxruntime"),
    "a HID bus without an eye tracker": (_no_hid_eye_tracker, "unplug the eye tracker"),
    "a network namespace": (_network_namespace, "run as root, or enable unprivileged user namespaces"),
}


def present(part: str) -> bool:
    return PARTS[part][0]()


def reason(part: str) -> str:
    if part not in PARTS:
        raise KeyError(f"unknown system part {part!r}; known: {', '.join(PARTS)}")
    return f"{PREFIX}{part} ({PARTS[part][1]})"


def part_of(skip_reason: str) -> str | None:
    """The part a skip's reason names, or None where it names none of ours."""
    text = skip_reason.removeprefix("Skipped: ")
    if not text.startswith(PREFIX):
        return None
    rest = text[len(PREFIX):]
    return next((p for p in PARTS if rest == p or rest.startswith(p + " (")), None)


def require(*parts: str) -> None:
    """Skip the calling test (or fixture) unless every part is on this machine."""
    for part in parts:
        if not present(part):
            pytest.skip(reason(part))


def skip_unless(*parts: str) -> pytest.MarkDecorator:
    """A skipif mark for the first of `parts` this machine lacks."""
    missing = next((p for p in parts if not present(p)), None)
    return pytest.mark.skipif(missing is not None, reason=reason(missing) if missing else "")
