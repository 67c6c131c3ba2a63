"""`gazelink study`: the paper's eye-contact experiment, with people or with a model observer.

    gazelink study run      --participant P1 [--out ratings.csv] [--stereo MODE] ...   (a window; keys 1–5)
    gazelink study observe  [--out DIR] ...        (the model observer, headless; CSV + analysis + plots)
    gazelink study analyse  CSV [CSV ...] [--out DIR]
    gazelink study trials   [--seed N] ...         (print the trial order)

See docs/study.md.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

from gazelink.commands.common import Fatal, configure_logging, output_folder, run_command
from gazelink.study.options import add_design_arguments, design

log = logging.getLogger("gazelink.study")

USAGE = """usage: gazelink study {run,observe,analyse,trials} [options]

  run       present the avatar in a window; the participant rates each trial with keys 1-5
  observe   the model observer: renders every trial headless, judges it from the pixels,
            writes the same CSV, then analyses it (widths, biases, PNG plots)
  analyse   mean ratings, eye-contact width and bias, PNG plots, from one or more CSVs
  trials    print the seeded, balanced trial order

gazelink study SUBCOMMAND --help tells more."""


# ---------------------------------------------------------------- subcommands

def _trials(argv: Sequence[str]) -> int:
    p = argparse.ArgumentParser(prog="gazelink study trials", description="Print the trial order.")
    add_design_arguments(p)
    args = p.parse_args(argv)
    print("index,condition,offset_cm,repetition")
    for t in design(args):
        print(f"{t.index},{t.condition.name},{t.offset_cm:g},{t.repetition}")
    return 0


def _analyse(argv: Sequence[str]) -> int:
    from gazelink import report_pages
    from gazelink.study.analyse import analyse, describe, plot, write_tables
    from gazelink.study.ratings import read_ratings

    p = argparse.ArgumentParser(prog="gazelink study analyse",
                                description="Mean ratings, eye-contact width and bias, and PNG plots.")
    p.add_argument("csv", nargs="+", help="trials CSV files (one or more participants)")
    p.add_argument("--out", default="gazelink-out/study", help="folder for the plots and tables")
    p.add_argument("--title", default="", help="added to the plots' titles")
    args = p.parse_args(argv)
    ratings = []
    seen: dict[tuple[str, str, float, int], str] = {}
    for path in args.csv:
        for r in read_ratings(path):
            key = (r.participant, r.condition, r.offset_cm, r.repetition)
            if key in seen:  # the same participant's trial in two files is a mistake, not more data
                raise Fatal(f"{path}: participant {r.participant}, {r.condition}, offset {r.offset_cm:g} cm, "
                            f"repetition {r.repetition} is also in {seen[key]}")
            seen[key] = path
            ratings.append(r)
    results = analyse(ratings)
    out = output_folder(args.out)
    print(f"study: writing means.csv, summary.json, the plots and index.html into {out}/", flush=True)
    write_tables(results, out)
    paths = plot(results, out, args.title)
    for result in results:
        print(describe(result))
    print(f"plots: {', '.join(str(x) for x in paths)}")
    print(f"report: {report_pages.study_page(out)}")
    return 0


def _run(argv: Sequence[str]) -> int:
    from gazelink.study.present import run

    configure_logging(False)
    return run(argv)


def _observe(argv: Sequence[str]) -> int:
    from gazelink.study.observer import run

    configure_logging(False)
    return run(argv)


SUBCOMMANDS = {"run": _run, "observe": _observe, "analyse": _analyse, "analyze": _analyse, "trials": _trials}


def _main(argv: Sequence[str] | None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help", "help"):
        print(USAGE)
        return 0 if args else 2
    sub = SUBCOMMANDS.get(args[0])
    if sub is None:
        raise Fatal(f"unknown study subcommand {args[0]!r} (run, observe, analyse, trials)")
    return sub(args[1:])


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(_main, argv)

