"""Both eyes through the iris model, three ways, back to back and at a camera's pacing.

    .venv/bin/python bench/bench_iris_lanes.py [--runs 300] [--out bench/results/iris_lanes.json]

The sender runs the iris model on two 64×64 eye crops a frame. This measures, per backend, the
wall time of both eyes:

- "1 request, 1 thread": one after the other on one thread (the one-core throughput setting);
- "1 request, 2 threads": one after the other, each split over two threads (intra-op);
- "2 lanes": each eye on its own request and thread, at once (`load_model(..., lanes=2)`,
  what `gazelink send --iris-threads 2` does).

"back to back" runs them in a tight loop; "30 Hz" sleeps 33 ms between frames as a camera's
frames arrive — caches and worker threads go cold in between, and that is what the sender sees.
Needs two CPUs for the two-thread modes to mean anything.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from gazelink import machine  # noqa: E402
from gazelink.models import registry  # noqa: E402
from gazelink.sender import inference  # noqa: E402

GAPS_S = {"back to back": 0.0, "30 Hz": 1 / 30}


def time_both_eyes(run, runs: int, gap_s: float) -> dict[str, float]:
    times = []
    for _ in range(runs):
        if gap_s:
            time.sleep(gap_s)
        t = time.perf_counter_ns()
        run()
        times.append((time.perf_counter_ns() - t) / 1e6)
    ms = np.asarray(times[runs // 10:])  # the first tenth warms up
    return {"p50_ms": round(float(np.median(ms)), 3), "p90_ms": round(float(np.percentile(ms, 90)), 3),
            "p99_ms": round(float(np.percentile(ms, 99)), 3)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", type=int, default=300)
    p.add_argument("--out", default=str(ROOT / "bench/results/iris_lanes.json"))
    args = p.parse_args(argv)
    path = registry.model_path(registry.IRIS_LANDMARKS)
    rng = np.random.default_rng(1)
    eyes = [rng.uniform(0, 1, (1, 3, 64, 64)).astype(np.float32) for _ in range(2)]
    results: dict[str, dict[str, dict[str, float]]] = {}
    for backend in inference.available_backends():
        one = inference.load_model(path, backend, threads=1)
        two = inference.load_model(path, backend, threads=2)
        lanes = inference.load_model(path, backend, lanes=2)
        modes = {"1 request, 1 thread": lambda m=one: [m(x) for x in eyes],
                 "1 request, 2 threads": lambda m=two: [m(x) for x in eyes],
                 "2 lanes": lambda m=lanes: m.run_many(eyes)}
        results[backend] = {}
        for mode, run in modes.items():
            for gap_name, gap in GAPS_S.items():
                r = time_both_eyes(run, args.runs, gap)
                results[backend][f"{mode}, {gap_name}"] = r
                print(f"{backend:12s} {mode:22s} {gap_name:12s} both eyes p50 {r['p50_ms']:5.2f}  "
                      f"p90 {r['p90_ms']:5.2f}  p99 {r['p99_ms']:5.2f} ms", flush=True)
        lanes.close()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        "machine": machine.describe(),
        "runs": args.runs, "results": results}, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
