"""A meeting across network namespaces: one-way latency and CPU with CURVE on and off.

    sudo .venv/bin/python bench/bench_meeting.py [--reps 3] [--seconds 6] [--relay] [--out FILE.json]

Site a's `gazelink send` (scripted participant, 60 Hz) in one namespace, site b's `gazelink
receive` (320x180 at 20 fps, headless) in another, joined by a veth pair through a bridge
(tests/support/netns.py). Latency is the receiver's own figure: a gaze sample's capture time at
the sender to its arrival at the receiver (both namespaces share CLOCK_MONOTONIC, and the clock
offset is estimated over the clock channel anyway). CURVE off (`--insecure`) and on are
interleaved, `--reps` times each, so load from other users hits both alike; each process's CPU
is its user+system time (from wait4) over its run. `--relay` adds runs through gazelink.relay
(100 ms, ±10 ms, 5 % stalls) in b's namespace.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gazelink.keys import KeyStore, TrustedPeer  # noqa: E402
from tests.support.netns import Lan, Output  # noqa: E402


def finish(out: Output, *, terminate: bool) -> tuple[int, float]:
    """Wait for the process (SIGTERM first if asked); its exit code and CPU seconds."""
    if terminate:
        out.proc.send_signal(signal.SIGTERM)
    _, status, usage = os.wait4(out.proc.pid, 0)
    out.proc.returncode = os.waitstatus_to_exitcode(status)
    out.finish()
    return out.proc.returncode, usage.ru_utime + usage.ru_stime


def one_run(lan_machines, cfg: dict[str, str], tmp: Path, *, curve: bool, relay: bool, seconds: float,
            tag: str) -> dict[str, object]:
    a, b = lan_machines
    security = [] if curve else ["--insecure"]
    t0 = time.monotonic()
    sender = a.gazelink("send", "--site", "a", "--bind", a.endpoint(5551), "--config-dir", cfg["a"], *security)
    sender.wait_for("send: site=")
    target, relays = a.endpoint(5551), []
    if relay:
        relays = [b.python("-m", "gazelink.relay", "--listen", f"{b.address}:{port + 1000}", "--to",
                           f"{a.address}:{port}", "--delay-ms", "100", "--jitter-ms", "10", "--loss", "0.05")
                  for port in (5551, 5552)]
        for r in relays:
            r.wait_for("relay .* -> ")
        target = b.endpoint(6551)
    stats_path = tmp / f"receive-{tag}.json"
    t1 = time.monotonic()
    receiver = b.gazelink("receive", "--site", "b", "--peer", f"a={target}", "--config-dir", cfg["b"], *security,
                          "--clock", f"a={target.rsplit(':', 1)[0]}:{int(target.rsplit(':', 1)[1]) + 1}",
                          "--width", "320", "--height", "180", "--fps", "20", "--samples", "0",
                          "--duration", str(seconds), "--video", str(tmp / f"{tag}.mp4"), "--force",
                          "--stats", str(stats_path))
    rc_r, cpu_r = finish(receiver, terminate=False)
    wall_r = time.monotonic() - t1
    for r in relays:
        finish(r, terminate=True)
    rc_s, cpu_s = finish(sender, terminate=True)
    wall_s = time.monotonic() - t0
    if rc_r or rc_s:
        raise SystemExit(f"run {tag} failed:\n{receiver.text}\n{sender.text}")
    stats = json.loads(stats_path.read_text())
    return {"curve": curve, "relay": relay, "latency_ms": stats["one_way_latency_ms"],
            "gaze_received": stats["received"].get("gaze", 0),
            "cpu_fraction": {"send": round(cpu_s / wall_s, 3), "receive": round(cpu_r / wall_r, 3)}}


def cpu_model() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            flags = Path("/proc/cpuinfo").read_text()
            return line.split(":", 1)[1].strip() + (" (AVX-512)" if "avx512f" in flags else " (AVX2 only)")
    return platform.machine()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--reps", type=int, default=3)
    p.add_argument("--seconds", type=float, default=6.0)
    p.add_argument("--relay", action="store_true")
    p.add_argument("--out", default=str(ROOT / "bench" / "results" / "meeting.json"))
    args = p.parse_args()
    why = Lan.unavailable()
    if why:
        raise SystemExit(f"cannot run: {why}")
    lan = Lan("bench")
    runs: list[dict[str, object]] = []
    try:
        with tempfile.TemporaryDirectory(prefix="gazelink-bench-meeting-") as tmp_name:
            tmp = Path(tmp_name)
            a, b = lan.machine("a"), lan.machine("b")
            stores = {s: KeyStore(tmp / f"config-{s}") for s in ("a", "b")}
            for me, other, m in (("a", "b", b), ("b", "a", a)):
                inv = stores[other].invitation(other, m.endpoint(5551))
                stores[me].trust(TrustedPeer(inv.site_id, inv.public, inv.address))
            cfg = {s: str(st.directory) for s, st in stores.items()}
            plan = [(curve, False) for _ in range(args.reps) for curve in (False, True)]
            if args.relay:
                plan += [(False, True), (True, True)]
            for i, (curve, relay) in enumerate(plan):
                run = one_run((a, b), cfg, tmp, curve=curve, relay=relay, seconds=args.seconds, tag=f"run{i}")
                lat = run["latency_ms"]
                print(f"curve={'on ' if curve else 'off'} relay={'yes' if relay else 'no '} "
                      f"p50 {lat['p50']:.3f} ms p99 {lat['p99']:.3f} ms (n={lat['n']}) cpu {run['cpu_fraction']}",
                      flush=True)
                runs.append(run)
    finally:
        lan.close()
    summary: dict[str, object] = {}
    for curve in (False, True):
        for relay in (False, True):
            sel = [r for r in runs if r["curve"] == curve and r["relay"] == relay]
            if sel:
                key = f"curve_{'on' if curve else 'off'}{'_relay' if relay else ''}"
                summary[key] = {m: [round(r["latency_ms"][m], 3) for r in sel] for m in ("p50", "p99")}
    result = {"bench": "bench/bench_meeting.py", "date": time.strftime("%Y-%m-%d"),
              "cpu": cpu_model(), "cpus": os.cpu_count(),
              "load_avg_at_end": os.getloadavg(), "seconds_per_run": args.seconds,
              "path": "send (scripted, 60 Hz) in netns a -> veth/bridge -> receive in netns b; "
                      "latency = capture at a to arrival at b",
              "summary_per_run": summary, "runs": runs}
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
