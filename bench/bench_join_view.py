"""What each `gazelink join`'s headless view costs, and whether a lighter one keeps pace: two joins
on loopback, both scripted (`--synthetic`: no estimator, so the view is what differs), each drawing
the other into an MP4, one view setting per pair of runs, the settings interleaved `--reps` times
so other users' load hits each alike.

    .venv/bin/python bench/bench_join_view.py [--reps 3] [--seconds 12] [--out bench/results/join-view.json]

Per join, from its `--stats` and wait4: CPU (user + system, its GL threads included) over its wall
time, frames drawn against the ticks its duration holds (a loop behind its ticks writes one frame
for several), render time per frame (animate → read back, written), and the one-way latency of
the other's gaze samples (capture there → arrival here: a receive loop that is behind its ticks
takes them late).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gazelink import machine  # noqa: E402

VIEWS = {
    "default": ["--width", "640", "--height", "360", "--samples", "4", "--fps", "30"],  # join's defaults
    "light": ["--width", "320", "--height", "180", "--samples", "0", "--fps", "15"],
}


def free_port() -> int:
    """A free port whose successor (the clock) is free too, on loopback."""
    while True:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port + 1))
            except OSError:
                continue
        return port


def run_pair(view: list[str], seconds: float, folder: Path) -> list[dict[str, object]]:
    """Sites a and b, each dialling the other, for `seconds`; one row per site."""
    ports = {"a": free_port(), "b": free_port()}
    started = time.monotonic()
    procs = {site: subprocess.Popen(
        [sys.executable, "-m", "gazelink", "join", "--site", site, "--listen", f"tcp://127.0.0.1:{ports[site]}",
         "--peer", f"{other}=tcp://127.0.0.1:{ports[other]}", "--synthetic", *view, "--duration", str(seconds),
         "--out-video", str(folder / f"{site}.mp4"), "--stats", str(folder / f"{site}.json")],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for site, other in (("a", "b"), ("b", "a"))}
    rows = []
    for site, proc in procs.items():
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.monotonic() - started
        if status != 0:
            raise SystemExit(f"join --site {site} exited with status {status}")
        got = json.loads((folder / f"{site}.json").read_text())["receiver"]
        cpu = usage.ru_utime + usage.ru_stime
        rows.append({"site": site, "cpu_s": round(cpu, 3), "wall_s": round(wall, 3), "cores": round(cpu / wall, 3),
                     "ticks": got["frames"], "drawn": got["rendered"], "late_frames": got["late_frames"],
                     "render_ms": got["render_ms"], "one_way_latency_ms": got["one_way_latency_ms"]})
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--reps", type=int, default=3)
    p.add_argument("--seconds", type=float, default=12.0)
    p.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "join-view.json")
    args = p.parse_args(argv)
    load_start = os.getloadavg()
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(args.reps):
            for name, view in VIEWS.items():
                folder = Path(tmp) / f"{rep}-{name}"
                folder.mkdir()
                for row in run_pair(view, args.seconds, folder):
                    runs.append({"rep": rep, "view": name} | row)
                    r = runs[-1]
                    lat = r["one_way_latency_ms"] or {}
                    print(f"rep {rep} {name:7s} {r['site']}: {r['cores']:.2f} cores, drew {r['drawn']}/{r['ticks']} "
                          f"ticks, render p50 {(r['render_ms'] or {}).get('p50', float('nan')):.1f} ms, one-way "
                          f"p50 {lat.get('p50', float('nan')):.1f} p99 {lat.get('p99', float('nan')):.1f} ms",
                          flush=True)
    doc = {"bench": "bench/bench_join_view.py", "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
           "machine": machine.describe(), "load_average_at_start": load_start, "load_average": os.getloadavg(),
           "settings": f"{args.reps} reps x {args.seconds:g} s, views interleaved; two joins on loopback, both "
                       "--synthetic, headless MP4", "views": {k: " ".join(v) for k, v in VIEWS.items()}, "runs": runs}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
