"""Mutation scores of bench/mutation.sh: records one module's mutmut run, prints the table.

    mutation_report.py record --label after --module codec --source protocol/codec.py \
        --tests tests/protocol/test_codec.py --seconds 60 --cache .mutmut-cache --mutmut mutmut --out FILE
    mutation_report.py table --out FILE
    mutation_report.py explain --out FILE      (marks the equivalent survivors again, as below)

A survivor that no test can kill (an equivalent mutant: the program behaves the same) is listed
with the reason in bench/mutation_equivalent.json, by module and diff; `record` and `explain`
copy the reason into the survivor's entry ("equivalent").

The score is the share of mutants the module's own tests detect: killed (a test failed) or timed
out (a test hung). A "suspicious" mutant (the tests passed, only slower) counts as surviving.
"""

from __future__ import annotations

import argparse
import json
import os
import sqlite3
import subprocess
import sys
from datetime import UTC, datetime
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from gazelink.machine import describe  # noqa: E402

DETECTED = {"ok_killed", "bad_timeout"}
EQUIVALENT = Path(__file__).resolve().parent / "mutation_equivalent.json"
MISSED = {"bad_survived", "ok_suspicious"}


def mutants(cache: Path) -> list[tuple[int, int, str, str]]:
    """(mutant id, line number, source line, status) of every mutant in a mutmut 2 cache."""
    with sqlite3.connect(cache) as con:
        rows = con.execute(
            'SELECT m.id, l.line_number, l.line, m.status FROM Mutant m JOIN Line l ON m.line = l.id ORDER BY m.id'
        ).fetchall()
    return [(int(i), int(n) + 1, str(text), str(status)) for i, n, text, status in rows]


def diff_of(mutmut: str, mutant_id: int) -> str:
    """The mutant's diff as mutmut shows it (run where the cache is)."""
    out = subprocess.run([mutmut, "show", str(mutant_id)], capture_output=True, text=True, check=False).stdout
    return "\n".join(line for line in out.splitlines()
                     if line.startswith(("-", "+")) and not line.startswith(("---", "+++")))


def mark_equivalent(name: str, module: dict) -> None:
    """Copies the reasons of bench/mutation_equivalent.json into the module's survivors."""
    listed = json.loads(EQUIVALENT.read_text()).get(name, []) if EQUIVALENT.exists() else []
    reasons = {e["diff"]: e["why"] for e in listed}
    for label in ("before", "after"):
        for survivor in module.get(label, {}).get("survivors", []):
            survivor.pop("equivalent", None)
            if survivor["diff"] in reasons:
                survivor["equivalent"] = reasons[survivor["diff"]]


def explain(args: argparse.Namespace) -> None:
    out = Path(args.out)
    data = json.loads(out.read_text())
    for name, module in data["modules"].items():
        if not args.module or name in args.module:
            mark_equivalent(name, module)
    out.write_text(json.dumps(data, indent=1) + "\n")


def record(args: argparse.Namespace) -> None:
    rows = mutants(Path(args.cache))
    machine = describe()
    counts: dict[str, int] = {}
    for *_, status in rows:
        counts[status] = counts.get(status, 0) + 1
    untested = sum(n for s, n in counts.items() if s not in DETECTED | MISSED)
    if untested and not args.partial:
        raise SystemExit(f"mutation_report: {untested} mutants of {args.module} were not tested ({counts})")
    detected = sum(counts.get(s, 0) for s in DETECTED)
    total = len(rows) - untested  # a run stopped early (--partial) scores the mutants it tested
    entry = {
        "when": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "mutants": total,
        "killed": counts.get("ok_killed", 0),
        "timeout": counts.get("bad_timeout", 0),
        "survived": counts.get("bad_survived", 0),
        "suspicious": counts.get("ok_suspicious", 0),
        "score": round(detected / total, 4) if total else None,
        "untested": untested,  # > 0 only for a run stopped early: its score covers the tested ones
        "seconds": args.seconds,
        # the machine is shared: what it ran beside, and on which CPU (VM B and A differ ×1.3-2)
        "load_average_at_end": [round(x, 1) for x in os.getloadavg()],
        "cpu": f"{machine['cpu']}, {machine['cpus']} CPUs, {'/'.join(machine['vector'])}",
        "survivors": [
            {"id": i, "line": n, "source": text.strip(), "diff": diff_of(args.mutmut, i)}
            for i, n, text, status in rows if status in MISSED
        ],
    }
    out = Path(args.out)
    data = json.loads(out.read_text()) if out.exists() else {}
    data["tool"] = "mutmut 2.5.1, one module against its own unit tests (bench/mutation.sh)"
    data["machine"] = machine
    data["load_note"] = os.environ.get("MUTATION_LOAD_NOTE", data.get("load_note", ""))
    module = data.setdefault("modules", {}).setdefault(args.module, {})
    entry["tests"] = args.tests
    module["source"] = args.source
    if args.label == "after" or "tests" not in module:
        module["tests"] = args.tests
    module[args.label] = entry
    mark_equivalent(args.module, module)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(data, indent=1) + "\n")
    print(f"{args.module}: {detected}/{total} detected ({entry['score']:.1%}), {len(entry['survivors'])} survive")


def table(args: argparse.Namespace) -> None:
    data = json.loads(Path(args.out).read_text())

    def cell(entry: dict | None) -> str:
        if not entry:
            return "—"
        partial = f", {entry['untested']} untested" if entry.get("untested") else ""
        return f"{entry['score']:.0%} ({entry['killed'] + entry['timeout']}/{entry['mutants']}{partial})"

    def run(entry: dict | None) -> str:
        if not entry:
            return "—"
        done = f"partial ({entry['untested']} untested)" if entry.get("untested") else "complete"
        where = f", {entry['cpu']}" if entry.get("cpu") else ""
        load = f", load {entry['load_average_at_end'][1]:g}" if entry.get("load_average_at_end") else ""
        return f"{done}, {entry['when'][:10]}{where}{load}"

    print("| module | before | after | after run | same mutants, before → after | survivors left |")
    print("|---|---|---|---|---|---|")
    for name, m in data["modules"].items():
        after = m.get("after")
        left: object = "—"
        if after:
            equivalent = sum("equivalent" in s for s in after["survivors"])
            left = len(after["survivors"]) if not equivalent else f"{len(after['survivors'])} ({equivalent} equivalent)"
        same = m.get("same_mutants")
        same_cell = f"first {same['first']}: {same['before_detected']} → {same['after_detected']}" if same else "all"
        print(f"| {name} (`{m['source']}`) | {cell(m.get('before'))} | {cell(after)} | {run(after)} | {same_cell}"
              f" | {left} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="cmd", required=True)
    rec = sub.add_parser("record")
    for opt in ("--label", "--module", "--source", "--tests", "--cache", "--mutmut", "--out"):
        rec.add_argument(opt, required=True)
    rec.add_argument("--seconds", type=int, required=True)
    rec.add_argument("--partial", action="store_true", help="record a run stopped before every mutant was tested")
    tab = sub.add_parser("table")
    tab.add_argument("--out", required=True)
    exp = sub.add_parser("explain")
    exp.add_argument("--out", required=True)
    exp.add_argument("--module", action="append", help="only these modules (default: all)")
    args = parser.parse_args()
    {"record": record, "table": table, "explain": explain}[args.cmd](args)


if __name__ == "__main__":
    main()
