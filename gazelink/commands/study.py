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
from pathlib import Path

from gazelink.study.design import CONDITIONS, Condition, condition_named, default_offsets_cm, parse_offsets, trial_list
from gazelink.commands.common import Fatal, run_command

log = logging.getLogger("gazelink.study")

USAGE = """usage: gazelink study {run,observe,analyse,trials} [options]

  run       present the avatar in a window; the participant rates each trial with keys 1-5
  observe   the model observer: renders every trial headless, judges it from the pixels,
            writes the same CSV, then analyses it (widths, biases, PNG plots)
  analyse   mean ratings, eye-contact width and bias, PNG plots, from one or more CSVs
  trials    print the seeded, balanced trial order

gazelink study SUBCOMMAND --help tells more."""


def _conditions(text: str | None) -> tuple[Condition, ...]:
    if not text:
        return CONDITIONS
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names or len(set(names)) != len(names):
        raise Fatal(f"--conditions {text!r}: expected distinct names such as 70cm,150cm,70cm-35deg")
    try:
        return tuple(condition_named(n) for n in names)
    except ValueError as exc:
        raise Fatal(f"--conditions: {exc}") from None


def _offsets(text: str | None) -> tuple[float, ...]:
    if text is None:
        return default_offsets_cm()
    try:
        return parse_offsets(text)
    except ValueError as exc:
        raise Fatal(f"--offsets: {exc}") from None


def add_design_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--conditions", default=None,
                   help="comma-separated condition names (default: 70cm,150cm,70cm-35deg)")
    p.add_argument("--offsets", default=None, help="target offsets in cm: START:STOP:STEP or a list (default -20:20:2)")
    p.add_argument("--repetitions", type=int, default=2, help="times each offset is shown per condition (default 2)")
    p.add_argument("--seed", type=int, default=1, help="trial order seed (default 1)")


def add_display_arguments(p: argparse.ArgumentParser, width: int, height: int) -> None:
    p.add_argument("--layout", default=None, help="session layout TOML whose display size is used (default: bundled)")
    p.add_argument("--site", default="a", help="the layout site whose display shows the avatar (default a)")
    p.add_argument("--display-width", type=float, default=None,
                   help="physical display width in metres (overrides the layout)")
    p.add_argument("--display-height", type=float, default=None, help="physical display height in metres")
    p.add_argument("--width", type=int, default=width, help=f"pixels across the display (default {width})")
    p.add_argument("--height", type=int, default=height, help=f"pixels down the display (default {height})")


def study_display(args: argparse.Namespace):  # -> StudyDisplay (imported lazily: numpy only)
    from gazelink.study.scene import StudyDisplay
    from gazelink.protocol.layout import load_layout

    d = load_layout(args.layout).site(args.site).display
    width = args.display_width if args.display_width is not None else d.width
    height = args.display_height if args.display_height is not None else d.height
    try:
        return StudyDisplay(width, height, args.width, args.height)
    except ValueError as exc:
        raise Fatal(str(exc)) from None


def design(args: argparse.Namespace):
    if not 1 <= args.repetitions <= 20:
        raise Fatal("--repetitions must be 1..20")
    return trial_list(_conditions(args.conditions), _offsets(args.offsets), args.repetitions, args.seed)


def _check_new(path: Path, force: bool) -> None:
    if path.exists() and not force:
        raise Fatal(f"{path} exists; pass --force to overwrite it")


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
    out = Path(args.out)
    print(f"study: writing means.csv, summary.json, the plots and index.html into {out}/", flush=True)
    results = analyse(ratings)
    write_tables(results, out)
    paths = plot(results, out, args.title)
    for r in results:
        print(describe(r))
    print(f"plots: {', '.join(str(x) for x in paths)}")
    print(f"report: {report_pages.study_page(out)}")
    return 0


def _run(argv: Sequence[str]) -> int:
    from gazelink.study.present import main as run

    return run(argv)


def _observe(argv: Sequence[str]) -> int:
    from gazelink.study.observer import main as run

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
    from gazelink.study.ratings import RatingsError
    from gazelink.protocol.layout import LayoutError

    return run_command(_main, argv, (RatingsError, LayoutError))

