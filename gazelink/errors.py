"""What the user got wrong: the one base class the command line turns into one line and exit 2.

Raise a subclass of `UserError` where the cause is known to be outside the code: a bad option,
a file that is missing or malformed, a port that is taken, a device that is absent. Anything
else that escapes a command is a bug; the command line prints its traceback and exits 1.

This module imports nothing, so every package (the wire contract `protocol` included) can
derive its errors from `UserError` without depending on anything above it.
"""

from __future__ import annotations


class UserError(Exception):
    """A problem the user can fix; its message is one line that says what and where.

    `exit_code` is what the command exits with (2: bad input, the Unix convention for usage errors).
    """

    exit_code: int = 2


class OutputExists(UserError, FileExistsError):
    """An output file is there already; nothing the user recorded is replaced without `--force`."""

    def __init__(self, path: object) -> None:
        super().__init__(f"{path} exists; pass --force to overwrite it")
        self.path = path
