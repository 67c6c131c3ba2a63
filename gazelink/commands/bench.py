"""`gazelink bench KIND`: the benchmarks that ship with the product."""

from __future__ import annotations

import sys
from collections.abc import Sequence

KINDS = {"latency": "per-stage latency, sender process → ZeroMQ → receiver process (render + read-back)"}


def main(argv: Sequence[str] | None = None) -> int:
    args = list(argv or [])
    if not args or args[0] not in KINDS:
        lines = "\n".join(f"  {k:8s} {v}" for k, v in KINDS.items())
        usage = f"usage: gazelink bench KIND [options]\n\nkinds:\n{lines}\n\ngazelink bench KIND --help tells more."
        asked = not args or args[0] in ("-h", "--help", "help")
        if not asked:
            usage = f"gazelink: error: unknown benchmark {args[0]!r}\n\n{usage}"
        print(usage, file=sys.stdout if asked else sys.stderr)
        return 0 if asked else 2
    from gazelink.commands.bench_latency import main as latency

    return latency(args[1:])
