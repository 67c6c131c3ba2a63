"""`gazelink bench KIND`: the benchmarks that ship with the product."""

from __future__ import annotations

import sys
from collections.abc import Sequence

KINDS = {"latency": "per-stage latency, sender process → ZeroMQ → receiver process (render + read-back)"}


def main(argv: Sequence[str] | None = None) -> int:
    args = list(argv or [])
    if not args or args[0] not in KINDS:
        lines = "\n".join(f"  {k:8s} {v}" for k, v in KINDS.items())
        print(f"usage: gazelink bench KIND [options]\n\nkinds:\n{lines}", file=sys.stderr if args else sys.stdout)
        return 2 if args else 0
    from gazelink.commands.bench_latency import main as latency

    return latency(args[1:])
