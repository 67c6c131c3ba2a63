"""The options `study run` and `study observe` share: the design (conditions, offsets,
repetitions, seed), the display, the participant id, and the outputs' --force rule.

It lives in the study package, below the command layer, so the two subcommands and
`gazelink.commands.study` all import it and nothing imports upwards. Bad values raise a
`UserError` naming the option.
"""

from __future__ import annotations

import argparse
import logging
import re
from pathlib import Path
from typing import TYPE_CHECKING

from gazelink.errors import OutputExists, UserError
from gazelink.study.design import (CONDITIONS, Condition, Trial, condition_named, default_offsets_cm, parse_offsets,
                                   trial_list)

if TYPE_CHECKING:
    from gazelink.study.scene import StudyDisplay

log = logging.getLogger("gazelink.study")

#: a participant id as the CSV and the file names take it
PARTICIPANT = re.compile(r"[A-Za-z0-9_-]{1,32}")  # used with fullmatch: the whole name


def conditions(text: str | None) -> tuple[Condition, ...]:
    """`--conditions`: comma-separated condition names, all of them when not given."""
    if not text:
        return CONDITIONS
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names or len(set(names)) != len(names):
        raise UserError(f"--conditions {text!r}: expected distinct names such as 70cm,150cm,70cm-35deg")
    try:
        return tuple(condition_named(n) for n in names)
    except ValueError as exc:
        raise UserError(f"--conditions: {exc}") from None


def offsets(text: str | None) -> tuple[float, ...]:
    """`--offsets`: START:STOP:STEP or a list of cm, the paper's when not given."""
    if text is None:
        return default_offsets_cm()
    try:
        return parse_offsets(text)
    except ValueError as exc:
        raise UserError(f"--offsets: {exc}") from None


def add_design_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--conditions", default=None,
                   help="comma-separated condition names (default: 70cm,150cm,70cm-35deg)")
    p.add_argument("--offsets", default=None, help="target offsets in cm: START:STOP:STEP or a list (default -20:20:2)")
    p.add_argument("--repetitions", type=int, default=2, help="times each offset is shown per condition (default 2)")
    p.add_argument("--seed", type=int, default=1, help="trial order seed (default 1)")


def add_display_arguments(p: argparse.ArgumentParser, width: int, height: int) -> None:
    p.add_argument("--layout", default=None, help="session layout TOML whose display size is used (default: bundled)")
    p.add_argument("--site", default="a", help="the layout site whose display shows the avatar (default a)")
    p.add_argument("--display-width", type=float, default=None,
                   help="physical display width in metres (overrides the layout)")
    p.add_argument("--display-height", type=float, default=None, help="physical display height in metres")
    p.add_argument("--width", type=int, default=width, help=f"pixels across the display (default {width})")
    p.add_argument("--height", type=int, default=height, help=f"pixels down the display (default {height})")


def study_display(args: argparse.Namespace) -> StudyDisplay:
    """The display of the options: the layout site's, with the sizes the options override."""
    from gazelink.protocol.layout import load_layout
    from gazelink.study.scene import StudyDisplay  # here: `study trials` needs neither the avatar nor the scene

    d = load_layout(args.layout).site(args.site).display
    width = args.display_width if args.display_width is not None else d.width
    height = args.display_height if args.display_height is not None else d.height
    try:
        return StudyDisplay(width, height, args.width, args.height)
    except ValueError as exc:
        raise UserError(str(exc)) from None


def design(args: argparse.Namespace) -> list[Trial]:
    """The trial order the design options ask for."""
    if not 1 <= args.repetitions <= 20:
        raise UserError("--repetitions must be 1..20")
    return trial_list(conditions(args.conditions), offsets(args.offsets), args.repetitions, args.seed)


def output_folder(path: Path) -> Path:
    """`path` made as the outputs' folder before any work is done; one line if it cannot be."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{path}: cannot make an output folder here ({exc.strerror})") from None
    return path


def check_new(path: Path, force: bool) -> None:
    """An output that exists is kept unless the user passed --force."""
    if path.exists() and not force:
        raise OutputExists(path)


def log_settings(command: str, settings: dict[str, object]) -> None:
    """One line of what a study command will do, as every gazelink command logs it."""
    log.info("%s: %s", command, " ".join(f"{k}={v}" for k, v in settings.items()))
