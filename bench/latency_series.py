"""`gazelink bench latency` several times in a row: the figure with its spread (issue 17).

    .venv/bin/python bench/latency_series.py [--runs 5] [--duration 30] [--out bench/results/latency/series]
        [--compare NAME="BENCH ARGS" ...] [-- more bench latency args for every run]

Each run is a whole `gazelink bench latency` (its own sender and receiver processes, a fresh
clip), written into OUT/NAME-rK/; with `--compare` the variants run interleaved, round by round
(the order turned each round), so a machine whose load drifts disturbs them alike. The machine's
load average is taken before and after each run: the figure means what it says only where the
load stays below the CPU count (other jobs take the cores the two processes share).
OUT/series.json holds every run's per-stage p50/p99 and, per variant, the runs' median and range;
OUT/series.png draws each run's end to end p50 and p99 against the 15 ms goal.

The default (5 runs × 30 s, one variant) takes about 4 minutes on VM B.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

from bench_io import prepare, write_result

HERE, ROOT = prepare()

import numpy as np  # noqa: E402  (after prepare: one thread per numeric library)

from gazelink import machine  # noqa: E402

GOAL_P99_MS = 15.0
STAGES = ("estimate", "transport", "animate", "render", "end_to_end")


def variants(compare: list[str]) -> dict[str, list[str]]:
    """NAME="ARGS" pairs → {NAME: [args]}; none → the product's defaults alone."""
    out: dict[str, list[str]] = {}
    for item in compare or ["default="]:
        name, sep, args = item.partition("=")
        if not sep or not name or name in out or "/" in name:
            raise SystemExit(f"--compare {item!r}: expected NAME=\"ARGS\" with a new NAME (no '/')")
        out[name] = shlex.split(args)
    return out


def order(names: list[str], round_index: int) -> list[str]:
    """The variants' order in a round: turned by one each round, so none always runs first."""
    k = round_index % len(names)
    return names[k:] + names[:k]


def one_run(out: Path, duration: float, args: list[str]) -> dict:
    """One `gazelink bench latency` into `out`; its per-stage figures and the load around it."""
    load_before = os.getloadavg()[0]
    t0 = time.monotonic()
    cmd = [sys.executable, "-m", "gazelink", "bench", "latency", "--duration", f"{duration:g}", "--out", str(out),
           *args]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if done.returncode != 0:
        print(done.stdout[-2000:], done.stderr[-2000:], sep="\n")
        raise SystemExit(f"bench latency failed ({done.returncode}): {shlex.join(cmd)}")
    result = json.loads((out / "latency.json").read_text())
    stages = result["stages"]
    return {"out": str(out.relative_to(ROOT) if out.is_relative_to(ROOT) else out),
            "load_before": round(load_before, 2), "load_after": round(os.getloadavg()[0], 2),
            "wall_s": round(time.monotonic() - t0, 1), "settings": result["settings"],
            "rendered": result["samples_rendered"], "sent": result["samples_sent"],
            "cpu_fraction": result["cpu_fraction"], "over_15ms": result.get("end_to_end_over_15ms"),
            "tail_excess_ms": result.get("overlaps", {}).get("tail_excess_ms"),
            **{stage: {q: stages[stage].get(q) for q in ("p50", "p99")} for stage in STAGES},
            "render_split": result.get("overlaps", {}).get("render_ms")}


def spread(runs: list[dict]) -> dict:
    """Per stage and quantile: the runs' median, min and max."""
    out: dict[str, dict] = {}
    for stage in STAGES:
        for q in ("p50", "p99"):
            values = np.asarray([r[stage][q] for r in runs], float)
            out[f"{stage}_{q}"] = {"median": round(float(np.median(values)), 2),
                                   "min": round(float(values.min()), 2), "max": round(float(values.max()), 2)}
    over = np.asarray([r["over_15ms"] for r in runs], float)
    out["over_15ms"] = {"median": round(float(np.median(over)), 4), "min": round(float(over.min()), 4),
                        "max": round(float(over.max()), 4)}
    return out | {"runs_meeting_goal": sum(r["end_to_end"]["p99"] <= GOAL_P99_MS for r in runs), "runs": len(runs)}


def plot(series: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    names = list(series["variants"])
    for i, name in enumerate(names):
        runs = series["runs"][name]
        x = [i + (k - (len(runs) - 1) / 2) * 0.08 for k in range(len(runs))]
        ax.scatter(x, [r["end_to_end"]["p99"] for r in runs], color="#c0392b", label="p99" if i == 0 else None)
        ax.scatter(x, [r["end_to_end"]["p50"] for r in runs], color="#3b6ea5", label="p50" if i == 0 else None)
        for xx, r in zip(x, runs, strict=True):
            ax.annotate(f"{r['load_before']:.1f}", (xx, r["end_to_end"]["p99"]), fontsize=6,
                        textcoords="offset points", xytext=(3, 3))
    ax.axhline(GOAL_P99_MS, color="k", linestyle=":", label=f"goal p99 {GOAL_P99_MS:g} ms")
    ax.set_xticks(range(len(names)), names)
    ax.set_ylabel("camera frame → rendered frame (ms)")
    ax.set_yscale("log")
    m = series["machine"]
    vector = "AVX-512" if "avx512f" in m["vector"] else "AVX2" if "avx2" in m["vector"] else "no AVX2"
    ax.set_title(f"gazelink bench latency × {series['runs_per_variant']} (labels: load average before each run)\n"
                 f"{m['cpu']}, {m['cpus']} CPUs, {vector}", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=5, help="runs of each variant")
    ap.add_argument("--duration", type=float, default=30.0, help="seconds a run")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "latency" / "series"))
    ap.add_argument("--compare", action="append", metavar='NAME="ARGS"',
                    help="a variant: its name and the bench latency arguments it adds (repeatable)")
    ap.add_argument("rest", nargs=argparse.REMAINDER, help="-- then arguments for every run")
    a = ap.parse_args()
    if a.runs < 1 or not 1 <= a.duration <= 600:
        raise SystemExit("--runs at least 1, --duration 1..600 s")
    common = a.rest[1:] if a.rest[:1] == ["--"] else a.rest
    chosen = variants(a.compare)
    out = Path(a.out).resolve()
    runs: dict[str, list[dict]] = {name: [] for name in chosen}
    for k in range(a.runs):
        for name in order(list(chosen), k):
            run = one_run(out / f"{name}-r{k + 1}", a.duration, chosen[name] + common)
            runs[name].append(run)
            print(f"{name} run {k + 1}: end to end p50 {run['end_to_end']['p50']:.2f} p99 "
                  f"{run['end_to_end']['p99']:.2f} ms (estimate p99 {run['estimate']['p99']:.2f}, render p99 "
                  f"{run['render']['p99']:.2f}), over 15 ms {run['over_15ms']:.1%}; "
                  f"load {run['load_before']:.1f} → {run['load_after']:.1f}", flush=True)
    series = {"machine": machine.describe(), "runs_per_variant": a.runs, "duration_s": a.duration,
              "variants": {name: shlex.join(chosen[name] + common) for name in chosen},
              "spread": {name: spread(r) for name, r in runs.items()}, "runs": runs}
    write_result(out / "series.json", series)
    plot(series, out / "series.png")
    for name, sp in series["spread"].items():
        e50, e99 = sp["end_to_end_p50"], sp["end_to_end_p99"]
        print(f"{name}: end to end p50 {e50['median']:.2f} ({e50['min']:.2f}–{e50['max']:.2f}), "
              f"p99 {e99['median']:.2f} ({e99['min']:.2f}–{e99['max']:.2f}) ms; "
              f"p99 ≤ {GOAL_P99_MS:g} ms in {sp['runs_meeting_goal']} of {sp['runs']} runs; "
              f"over 15 ms {sp['over_15ms']['median']:.1%} of samples (median run)")
    print(f"wrote {out / 'series.png'}")


if __name__ == "__main__":
    main()
