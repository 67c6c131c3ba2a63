"""`gazelink import IN.csv OUT.gzr`: a CSV of gaze, blink and head samples (docs/csv.md; e.g. from
another eye tracker) as a recording that `gazelink replay` and `gazelink send --replay` can play.
The whole CSV is checked before the recording is created."""

from __future__ import annotations

import argparse
import csv
import logging
import time
from collections.abc import Sequence

from gazelink.csv_io import IMPORT_EPOCH_NS, CsvError, frames_from_rows
from gazelink.protocol.layout import load_layout
from gazelink.protocol.recording import RecordingWriter
from gazelink.commands.common import Fatal, add_verbosity, configure_logging, run_command

log = logging.getLogger("gazelink.import")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gazelink import", description=__doc__)
    p.add_argument("csv", help="CSV file to read")
    p.add_argument("output", help="recording to create (.gzr)")
    p.add_argument("--layout", default=None, help="session layout the sites sit in (default: bundled)")
    p.add_argument("--force", action="store_true", help="overwrite an existing recording")
    add_verbosity(p)
    return p


def _run(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args.verbose, args.quiet)
    layout = load_layout(args.layout)
    layout_text = layout.text
    log.info("import: %s -> %s", args.csv, args.output)
    try:
        with open(args.csv, newline="", encoding="utf-8") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            if header is None:
                raise CsvError(args.csv, 1, "empty file (no header row; see docs/csv.md)")
            rows = ((reader.line_num, values) for values in reader)
            frames = list(frames_from_rows(args.csv, header, rows, layout))
    except UnicodeDecodeError:
        raise Fatal(f"{args.csv} is not UTF-8 text") from None
    except csv.Error as exc:
        raise Fatal(f"{args.csv}: not a readable CSV file ({exc})") from None
    except OSError as exc:
        raise Fatal(f"{args.csv}: cannot read ({exc.strerror})") from None
    meta = {"tool": "gazelink import", "created_unix": time.time(), "source_csv": args.csv,
            "layout_source": layout.source, "layout_toml": layout_text, "endpoints": [],
            "clock": f"imported: recv_ns = {IMPORT_EPOCH_NS} + time_s in ns; capture_ns = recv_ns"}
    writer = RecordingWriter(args.output, meta, force=args.force)
    try:
        for recv_ns, frame in frames:
            writer.write(frame, recv_ns)
    finally:
        writer.close()
    log.info("wrote %d frames (hello included) to %s", len(frames), args.output)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(_run, argv)
