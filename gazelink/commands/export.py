"""`gazelink export FILE.gzr OUT.csv`: a recording's gaze, blink and head samples as CSV, one row
per sample (columns in docs/csv.md)."""

from __future__ import annotations

import argparse
import csv
import logging
from collections.abc import Sequence

from gazelink.csv_io import COLUMNS, ExportCounts, rows_from_records
from gazelink.protocol.recording import RecordingError, RecordingReader
from gazelink.commands.common import Fatal, add_verbosity, configure_logging, run_command

log = logging.getLogger("gazelink.export")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gazelink export", description=__doc__)
    p.add_argument("recording", help="recording to read (.gzr)")
    p.add_argument("output", help="CSV file to create")
    p.add_argument("--force", action="store_true", help="overwrite an existing CSV file")
    add_verbosity(p)
    return p


def _run(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args.verbose, args.quiet)
    reader = RecordingReader(args.recording)
    log.info("export: %s -> %s", args.recording, args.output)
    try:
        out = open(args.output, "w" if args.force else "x", newline="", encoding="utf-8")  # noqa: SIM115
    except FileExistsError:
        raise Fatal(f"{args.output} exists; pass --force to overwrite it") from None
    except OSError as exc:
        raise Fatal(f"{args.output}: cannot write ({exc.strerror})") from None
    counts = ExportCounts()
    stopped: RecordingError | None = None
    with out:
        writer = csv.DictWriter(out, fieldnames=COLUMNS, lineterminator="\n")
        writer.writeheader()
        try:
            for row in rows_from_records(reader, counts):
                writer.writerow(row)
        except RecordingError as exc:
            stopped = exc
    rows = sum(counts.rows.values())
    log.info("wrote %d rows (%s) to %s; left out %d hello and %d undecodable frames", rows,
             ", ".join(f"{n} {k}" for k, n in counts.rows.items()) or "none", args.output,
             counts.hellos, counts.undecodable)
    if stopped is not None:
        raise Fatal(f"wrote {rows} rows to {args.output} up to the last good record, then stopped: {stopped}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(_run, argv)
