"""`--ready-file PATH`: the endpoints a command listens on, written once they are bound.

Given port 0 (`--bind tcp://127.0.0.1:0`), a command binds wherever the OS chooses, and a
script, a test or a Compose health check reads the real endpoints here, instead of guessing a
free port beforehand (which another process may take before the command binds it). The file is
one JSON object, written atomically (a reader never sees half of it) once every listening socket
is bound, and removed when the command ends:

    {"command": "send", "pid": 4242, "publish": "tcp://127.0.0.1:40213", "clock": "tcp://127.0.0.1:40214"}

Its keys: `command`, `pid`, and one per bound socket, named as the command's options name it
(send, replay, join: `publish`, `clock`; hub: `xsub`, `xpub`, `clock`; bridge: `pupil_remote`).
The same endpoints are logged as one line: `listening: publish=tcp://... clock=tcp://...`.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
from pathlib import Path

from gazelink.commands.common import Fatal, env_default
from gazelink.commands.options import check_output

log = logging.getLogger("gazelink")

HELP = ("once every listening socket is bound, write here one JSON object: command, pid, and each bound "
        "endpoint by name (e.g. publish, clock); with port 0 it says which port the OS chose; removed at exit "
        "(env GAZELINK_READY_FILE)")


def add_ready_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ready-file", metavar="PATH", default=env_default("READY_FILE", None), help=HELP)


class ReadyFile:
    """The `--ready-file` of one run of `command` (None: log the endpoints only)."""

    def __init__(self, path: str | None, command: str) -> None:
        # checked before anything binds: a place it can be written, and no file a killed run
        # left there, which a reader would take for this run's
        check_output(path, True, "--ready-file")
        if path and Path(path).exists():
            raise Fatal(f"--ready-file {path} exists (a run that did not end cleanly leaves it); remove it first")
        self.path = Path(path) if path else None
        self.command = command
        self._written = False

    def announce(self, endpoints: dict[str, str]) -> None:
        """Log the bound endpoints, and write them to the file (to a temporary name first, then
        renamed: a reader sees no file or the whole of it)."""
        log.info("listening: %s", " ".join(f"{k}={v}" for k, v in endpoints.items()) or "(no sockets)")
        if self.path is None:
            return
        text = json.dumps({"command": self.command, "pid": os.getpid()} | endpoints)
        partial = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            partial.write_text(text + "\n")
            os.replace(partial, self.path)
        except OSError as exc:
            partial.unlink(missing_ok=True)
            raise Fatal(f"--ready-file {self.path}: cannot write ({exc.strerror})") from None
        self._written = True

    def close(self) -> None:
        """Remove the file: the command no longer listens."""
        if self.path is not None and self._written:
            self.path.unlink(missing_ok=True)
            self._written = False

    def __enter__(self) -> ReadyFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
