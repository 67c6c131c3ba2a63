"""What every command shares: settings from defaults ← environment ← command line, logging,
and one clear line (never a traceback) for the errors a user can cause."""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
from collections.abc import Callable, Sequence
from typing import Any

log = logging.getLogger("gazelink")


class Fatal(Exception):
    """An error for the user: printed as one line, exit code `code`."""

    def __init__(self, message: str, code: int = 2) -> None:
        super().__init__(message)
        self.code = code


def env_default(name: str, fallback: Any) -> Any:
    """The environment's GAZELINK_<NAME>, else `fallback` (argparse then lets argv override)."""
    return os.environ.get(f"GAZELINK_{name}", fallback)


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
    """Run a command's body; user-caused errors become one line on stderr and exit code 2."""
    try:
        return fn(argv)
    except Fatal as exc:
        print(f"gazelink: error: {exc}", file=sys.stderr)
        return exc.code
    except (*user_errors, OSError, ValueError) as exc:
        print(f"gazelink: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
