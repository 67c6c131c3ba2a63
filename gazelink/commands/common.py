"""What every command shares: settings from defaults ← environment ← command line, logging,
and the error contract: what the user got wrong (`UserError`) is one line and exit 2; anything
else is a bug, shown with its traceback and a line asking to report it, exit 1."""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from gazelink.errors import UserError

log = logging.getLogger("gazelink")


#: printed after the traceback of an error that is not the user's
REPORT_LINE = ("gazelink: internal error: this is a bug in gazelink, not in your input; please report it "
               "with the traceback above and the command you ran")


class Fatal(UserError):
    """A user error found by a command itself (a bad option, an output that exists); one line, exit `code`."""

    def __init__(self, message: str, code: int = 2) -> None:
        super().__init__(message)
        self.exit_code = code


def env_default(name: str, fallback: Any, convert: Callable[[str], Any] | None = None) -> Any:
    """The environment's GAZELINK_<NAME>, else `fallback` (argparse then lets argv override).

    With `convert` (int, float) the variable's value is converted here, and one that does not
    convert is a UserError naming the variable, not a bug.
    """
    key = f"GAZELINK_{name}"
    if key not in os.environ:
        return fallback
    text = os.environ[key]
    if convert is None:
        return text
    try:
        return convert(text)
    except ValueError:
        kinds: dict[Callable[[str], Any], str] = {int: "a whole number", float: "a number"}
        kind = kinds.get(convert, convert.__name__)
        raise Fatal(f"{key}={text!r}: expected {kind}") from None


def output_folder(path: str | Path) -> Path:
    """`path` as a folder for a command's outputs, made if needed; one line if it cannot be."""
    folder = Path(path)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise Fatal(f"{folder}: cannot make an output folder here ({exc.strerror})") from None
    return folder


def add_verbosity(parser: argparse.ArgumentParser) -> None:
    """-v (debug messages too) or -q (warnings and errors only), never both."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("-v", "--verbose", action="store_true", help="log debug messages too")
    group.add_argument("-q", "--quiet", action="store_true", help="log only warnings and errors")


def configure_logging(verbose: bool = False, quiet: bool = False) -> None:
    level = logging.DEBUG if verbose else logging.WARNING if quiet else logging.INFO
    logging.basicConfig(level=level, stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s", datefmt="%H:%M:%S")


def log_effective(command: str, settings: dict[str, Any]) -> None:
    log.info("%s: %s", command, " ".join(f"{k}={v}" for k, v in settings.items()))


class StopFlag:
    """Set by SIGINT/SIGTERM so loops end cleanly and write their outputs."""

    def __init__(self) -> None:
        self.stopped = False

    def install(self) -> StopFlag:
        def handler(signum: int, frame: object) -> None:
            self.stopped = True

        signal.signal(signal.SIGINT, handler)
        signal.signal(signal.SIGTERM, handler)
        return self


def run_command(fn: Callable[[Sequence[str] | None], int], argv: Sequence[str] | None,
                user_errors: tuple[type[BaseException], ...] = ()) -> int:
    """Run a command's body under the error contract.

    A `UserError` (and any type in `user_errors`, for a library error that is not one yet) is
    one line on stderr and its exit code; every other exception is a bug: its traceback, the
    report line, exit 1. `ValueError` and `OSError` are not caught as such, so a bug never
    passes for bad input: turn a user's case into a UserError where it is known.
    """
    try:
        return fn(argv)
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        raise  # the reader went away; the dispatcher (gazelink.cli) ends quietly
    except UserError as exc:
        print(f"gazelink: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except user_errors as exc:
        print(f"gazelink: error: {exc}", file=sys.stderr)
        return 2
    except Exception:
        traceback.print_exc()
        print(REPORT_LINE, file=sys.stderr)
        return 1
