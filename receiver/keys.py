"""A live window's keys: which key does what, as a pure table that tests and `--help` read.

Keys are named as the window reports them (receiver.window): a letter ("q"), a digit ("0"–"9"),
" " for space, "escape", "f11". The window acts on QUIT and FULLSCREEN itself; the others go
to whoever runs the session (the receive loop: stereo and overlay; a site: calibrate too)."""

from __future__ import annotations

import enum
from collections.abc import Iterable


class Action(enum.Enum):
    QUIT = "quit"
    FULLSCREEN = "full screen"
    CALIBRATE = "calibrate"
    STEREO = "stereo mode"
    OVERLAY = "status overlay"


#: key name -> action, in the order the help lists them.
KEYS: dict[str, Action] = {
    "escape": Action.QUIT,
    "q": Action.QUIT,
    "f11": Action.FULLSCREEN,
    "f": Action.FULLSCREEN,
    "c": Action.CALIBRATE,
    "s": Action.STEREO,
    "o": Action.OVERLAY,
}

_LABELS = {"escape": "Esc", "f11": "F11"}


def action_for(key: str) -> Action | None:
    """What a key press does (None: nothing of the session's; it may still be a study's key)."""
    return KEYS.get(key)


def keys_of(action: Action) -> list[str]:
    return [_LABELS.get(k, k) for k, a in KEYS.items() if a is action]


def hint(actions: Iterable[Action] = tuple(Action)) -> str:
    """One line naming each action's letter key, for the overlay: "q quit, f full screen, ..."."""
    return ", ".join(f"{keys_of(a)[-1]} {a.value}" for a in actions)  # ASCII: the overlay font has no "·"


def help_text(actions: Iterable[Action] = tuple(Action)) -> str:
    """The keys for a command's --help, one action a line."""
    return "\n".join(f"  {'/'.join(keys_of(a)):<8} {a.value}" for a in actions)
