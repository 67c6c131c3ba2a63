"""The `gazelink` command: one subcommand per job."""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence

USAGE = """usage: gazelink COMMAND [options]

commands:
  demo      a two-site session on loopback; writes videos, a contact sheet and a summary
  send      publish a participant's gaze and blinks (scripted, or replayed from a recording)
  receive   show the remote participants from this viewer's viewpoint (MP4/PNG)
  record    write every message of a live session to a recording file
  replay    republish a recording's frames, byte for byte, with their original timing
  export    write a recording's gaze, blink and head samples to a CSV file
  import    turn such a CSV file (e.g. from another eye tracker) into a recording

gazelink COMMAND --help tells more."""


def _commands() -> dict[str, Callable[[Sequence[str] | None], int]]:
    # imported lazily: `gazelink send` must not pay for (or need) the GL stack
    def demo(argv: Sequence[str] | None) -> int:
        from gazelink.demo import main as run
        return run(argv)

    def send(argv: Sequence[str] | None) -> int:
        from sender.cli import main as run
        return run(argv)

    def receive(argv: Sequence[str] | None) -> int:
        from receiver.cli import main as run
        return run(argv)

    def record(argv: Sequence[str] | None) -> int:
        from gazelink.record import main as run
        return run(argv)

    def replay(argv: Sequence[str] | None) -> int:
        from gazelink.replay import main as run
        return run(argv)

    def export(argv: Sequence[str] | None) -> int:
        from gazelink.csv_export import main as run
        return run(argv)

    def import_(argv: Sequence[str] | None) -> int:
        from gazelink.csv_import import main as run
        return run(argv)

    return {"demo": demo, "send": send, "receive": receive, "record": record, "replay": replay,
            "export": export, "import": import_}


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help", "help"):
        print(USAGE)
        return 0 if args else 2
    commands = _commands()
    if args[0] not in commands:
        print(f"gazelink: error: unknown command {args[0]!r}\n\n{USAGE}", file=sys.stderr)
        return 2
    return commands[args[0]](args[1:])
