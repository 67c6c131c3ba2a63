"""The `gazelink` command: one subcommand per job."""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Callable, Sequence

from gazelink import __version__

USAGE = """usage: gazelink COMMAND [options]

commands:
  join      run this site of a meeting: its camera out, the others in a window (one process)
  demo      a two-site session on loopback; writes videos, a summary and a report page (index.html)
  send      publish a participant's gaze and blinks, estimated from a webcam, a video file or an HID
            eye tracker, or scripted, or replayed from a recording
  receive   show the remote participants from this viewer's viewpoint (window, WebM/MKV/MP4, PNG)
  record    write every message of a live session to a recording file
  replay    republish a recording's frames, byte for byte, with their original timing
  export    write a recording's gaze, blink and head samples to a CSV file
  import    turn such a CSV file (e.g. from another eye tracker) into a recording
  calibrate fit a per-user gaze correction (targets in a window, or a recorded video)
  hub       where N sites meet: forwards only trusted sites, each under its own id; clock service
  proxy     the former name of hub
  keys      this site's key, invitations and trusted peers (like SSH's)
  bridge    re-emit a site's gaze as LSL, Pupil Network API, VMC or VRChat OSC
  bench     benchmarks: `gazelink bench latency` (per-stage latency across processes)
  study     the paper's eye-contact experiment: people in a window, or the model observer
  avatar    `gazelink avatar check FILE`: what a VRM / glTF avatar holds, and its contact sheet

gazelink COMMAND --help tells more; gazelink --version prints the version."""


#: command -> the module whose main(argv) runs it; imported lazily, so `gazelink send` neither
#: pays for nor needs the GL stack. Add a command here and to USAGE.
COMMANDS: dict[str, str] = {
    "join": "gazelink.commands.join",
    "demo": "gazelink.commands.demo",
    "send": "gazelink.commands.send",
    "receive": "gazelink.commands.receive",
    "record": "gazelink.commands.record",
    "replay": "gazelink.commands.replay",
    "export": "gazelink.commands.export",
    "import": "gazelink.commands.import_csv",
    "calibrate": "gazelink.commands.calibrate",
    "bench": "gazelink.commands.bench",
    "hub": "gazelink.commands.hub",
    "proxy": "gazelink.commands.hub",
    "keys": "gazelink.commands.keys",
    "bridge": "gazelink.commands.bridge",
    "study": "gazelink.commands.study",
    "avatar": "gazelink.commands.avatar",
}


def _command(name: str) -> Callable[[Sequence[str] | None], int]:
    return importlib.import_module(COMMANDS[name]).main


def main(argv: Sequence[str] | None = None) -> int:
    try:
        try:
            return _dispatch(argv)
        finally:
            sys.stdout.flush()  # here, not at exit, so a closed pipe is seen while it can be handled
    except BrokenPipeError:
        # the reader went away (`gazelink --help | head -1`): no traceback; stdout goes to
        # /dev/null so the interpreter's own flush at exit finds nothing to complain about
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # what a shell reports for a process ended by SIGPIPE (128 + 13)


def _dispatch(argv: Sequence[str] | None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if args[:1] in (["--version"], ["-V"]):
        print(f"gazelink {__version__}")
        return 0
    if not args or args[0] in ("-h", "--help", "help"):
        print(USAGE)
        return 0 if args else 2
    if args[0] not in COMMANDS:
        print(f"gazelink: error: unknown command {args[0]!r}\n\n{USAGE}", file=sys.stderr)
        return 2
    return _command(args[0])(args[1:])
