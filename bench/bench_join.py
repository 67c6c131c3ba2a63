"""Two `gazelink join` sites across network namespaces: one-way latency, render time and CPU.

    sudo .venv/bin/python bench/bench_join.py [--reps 2] [--seconds 8] [--out FILE.json]

Sites a and b (scripted participants, 60 Hz; the view 320x180 at 20 fps, headless MP4) each in
a namespace of their own on a private Ethernet (tests/support/netns.py), each listening and
dialling the other. CURVE on and off (`--insecure`) are interleaved `--reps` times, so load from
other users hits both alike. Latency is each receiver's own figure (a gaze sample's capture at
the other site to its arrival here); render time is the receive loop's draw; CPU is each join
process's user+system time (from wait4) over its wall time, start-up (GL, models) included.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gazelink.keys import KeyStore, TrustedPeer
from tests.support.netns import Lan


def introduce(tmp: Path, sites: dict[str, str]) -> dict[str, str]:
    stores = {s: KeyStore(tmp / f"config-{s}") for s in sites}
    for site in sites:
        for other, address in sites.items():
            if other != site:
                stores[site].trust(TrustedPeer(other, stores[other].keys().public, address))
    return {s: str(store.directory) for s, store in stores.items()}


def one_run(machines: dict, cfg: dict[str, str], tmp: Path, *, curve: bool, seconds: float, tag: str) -> dict:
    outs, t0 = {}, time.monotonic()
    for site, other in (("a", "b"), ("b", "a")):
        m, o = machines[site], machines[other]
        outs[site] = m.gazelink("join", "--site", site, "--listen", m.endpoint(5551), "--peer",
                                f"{other}={o.endpoint(5551)}", "--config-dir", cfg[site],
                                *([] if curve else ["--insecure"]), "--synthetic", "--width", "320", "--height",
                                "180", "--fps", "20", "--samples", "0", "--duration", str(seconds),
                                "--out-video", str(tmp / f"{tag}-{site}.mp4"),
                                "--stats", str(tmp / f"{tag}-{site}.json"))
    result: dict[str, object] = {"curve": curve}
    for site, out in outs.items():
        _, status, usage = os.wait4(out.proc.pid, 0)
        out.proc.returncode = os.waitstatus_to_exitcode(status)
        wall = time.monotonic() - t0
        out.finish()
        if out.proc.returncode != 0:
            raise SystemExit(f"join {site} failed:\n{out.text}")
        stats = json.loads((tmp / f"{tag}-{site}.json").read_text())
        rec = stats["receiver"]
        result[site] = {"one_way_latency_ms": rec["one_way_latency_ms"], "render_ms": rec["render_ms"],
                        "received_gaze": rec["received"].get("gaze", 0), "blink_events": rec["blink_events"],
                        "missed_blinks": rec["missed_blinks"],
                        "cpu_fraction": round((usage.ru_utime + usage.ru_stime) / wall, 3)}
    return result


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--reps", type=int, default=2)
    p.add_argument("--seconds", type=float, default=8.0)
    p.add_argument("--out", default=None)
    args = p.parse_args()
    why = Lan.unavailable()
    if why:
        raise SystemExit(f"cannot run: {why}")
    runs = []
    with tempfile.TemporaryDirectory(prefix="gazelink-bench-join-") as tmp_name:
        tmp = Path(tmp_name)
        lan = Lan("bjoin")
        try:
            machines = {"a": lan.machine("a"), "b": lan.machine("b")}
            cfg = introduce(tmp, {s: m.endpoint(5551) for s, m in machines.items()})
            for rep in range(args.reps):
                for curve in (False, True):
                    runs.append(one_run(machines, cfg, tmp, curve=curve, seconds=args.seconds,
                                        tag=f"{rep}-{int(curve)}"))
                    print(json.dumps(runs[-1]), flush=True)
        finally:
            lan.close()
    report = {"machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
              "load_average": os.getloadavg(), "seconds": args.seconds, "runs": runs}
    if args.out:
        Path(args.out).write_text(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
