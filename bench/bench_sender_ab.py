"""Versions of the sender's pipeline side by side: each git revision given (exported with `git
archive` into a scratch folder) and the working tree, on the same clip, one process each pinned to
the same CPU, interleaved round by round (A B C A B C ...), so the machine's load moves them alike.

    .venv/bin/python bench/bench_sender_ab.py --rev BASE [--rev REV ...] [--rounds 5] [--frames 600]
        [--clip astronaut|avatar] [--cpu N] [--out bench/results/sender_ab.json]

Each process is bench/peers/ab_worker.py (this tree's) with that version's `gazelink` on its import
path: the sender set up as the one-core peers bench sets it up (bench/bench_peers.py), two passes
over frames decoded up front, the second timed. Reported per version: fps (1 / mean wall time),
wall p50/p99, each stage's CPU p50 (the landmark stage split into the networks and the rest),
process-CPU p50/mean per frame (preemption by other jobs left out: the figure to compare on a
loaded VM), each round's figures, the paired ratio of each version's mean CPU per frame to the
first's in each round, and how far each version's outputs are from the first's (screen point, head
pose, fixation, lids, iris model centres: the largest difference). JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT))

from bench_io import write_result  # noqa: E402
import numpy as np  # noqa: E402

from gazelink import machine  # noqa: E402

#: The product's top-level folders and the names they are imported under (pyproject's package-dir).
PACKAGES = {"sender": "sender", "protocol": "protocol", "receiver": "receiver", "models": "models"}


def export(rev: str, into: Path) -> Path:
    """`rev`'s tree in `into`, laid out so that `gazelink` imports from it (PYTHONPATH=the result)."""
    tree = into / "tree"
    tree.mkdir(parents=True)
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
    for name, folder in PACKAGES.items():
        (tree / "gazelink" / name).symlink_to(tree / folder, target_is_directory=True)
    return tree


def working_tree(into: Path) -> Path:
    """The working tree as an import root, the same way (symlinks to its folders)."""
    root = into / "work"
    (root / "gazelink").mkdir(parents=True)
    for entry in (ROOT / "gazelink").iterdir():
        (root / "gazelink" / entry.name).symlink_to(entry, target_is_directory=entry.is_dir())
    for name, folder in PACKAGES.items():
        (root / "gazelink" / name).symlink_to(ROOT / folder, target_is_directory=True)
    return root


def clip(name: str, n: int) -> np.ndarray:
    if name == "astronaut":
        import bench_landmarks

        return np.stack(bench_landmarks.make_clip(n)[0])
    import bench_estimator
    import make_test_clips as sets
    from tests.support import clips

    layout, sim = sets.layout_and_sim()
    frames = np.stack([f for f, _ in clips.render(sim, bench_estimator.moving_clip(layout, n))])
    sim.release()
    return frames


def run(root: Path, frames: Path, out: Path, cpu: int) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("GAZELINK_")}
    env["PYTHONPATH"] = f"{root}{os.pathsep}{ROOT}"  # its gazelink first; this tree's tests.support for the clips
    subprocess.run([sys.executable, str(HERE / "peers" / "ab_worker.py"), str(frames), str(out), "--cpu", str(cpu)],
                   check=True, env=env, cwd=ROOT)
    return json.loads(out.read_text())


def stage_medians(r: dict) -> dict[str, float]:
    """Per stage, the median process-CPU ms per frame; and the landmark stage split into the networks
    and the rest (crops, blobs, the motion check, landmark transforms)."""
    ns = np.asarray(r["stage_ns"], np.float64) / 1e6
    out = {name: round(float(np.median(ns[:, k])), 3) for k, name in enumerate(r["stages"])}
    models = np.asarray(r["models_ns"], np.float64) / 1e6
    out["landmarks: in the networks"] = round(float(np.median(models)), 3)
    out["landmarks: the rest"] = round(float(np.median(ns[:, 0] - models)), 3)
    out["landmarks: in the networks, mean"] = round(float(models.mean()), 3)
    out["landmarks: the rest, mean"] = round(float((ns[:, 0] - models).mean()), 3)
    out["after the landmarks"] = round(float(np.median(ns[:, 1:].sum(axis=1))), 3)
    return out


def figures(r: dict) -> dict[str, float]:
    wall = np.asarray(r["wall_ns"], np.float64) / 1e6
    cpu = np.asarray(r["cpu_ns"], np.float64) / 1e6
    return {"fps": round(1000.0 / float(wall.mean()), 1), "p50_ms": round(float(np.median(wall)), 3),
            "p99_ms": round(float(np.percentile(wall, 99)), 3), "cpu_p50_ms": round(float(np.median(cpu)), 3),
            "cpu_mean_ms": round(float(cpu.mean()), 3), "cpu_p99_ms": round(float(np.percentile(cpu, 99)), 3),
            "load_average_1min": round(os.getloadavg()[0], 2)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rev", action="append", default=[], help="a git revision to compare (repeatable)")
    ap.add_argument("--no-work", action="store_true", help="leave the working tree out")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--clip", choices=("astronaut", "avatar"), default="astronaut")
    ap.add_argument("--cpu", type=int, default=None, help="the CPU every version is pinned to (default: the last)")
    ap.add_argument("--out", type=Path, default=ROOT / "bench/results/sender_ab.json")
    args = ap.parse_args(argv)
    if args.rounds < 1 or args.frames < 10 or (not args.rev and args.no_work):
        ap.error("--rounds ≥ 1, --frames ≥ 10, and something to run")
    cpu = args.cpu if args.cpu is not None else max(os.sched_getaffinity(0))
    with tempfile.TemporaryDirectory(prefix="gazelink-ab-") as tmp:
        work = Path(tmp)
        versions: dict[str, Path] = {}
        for k, rev in enumerate(args.rev):
            sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", rev], check=True,
                                 capture_output=True, text=True).stdout.strip()
            versions[f"{rev} ({sha})" if sha != rev else rev] = export(rev, work / f"rev{k}")
        if not args.no_work:
            versions["working tree"] = working_tree(work)
        print(f"making the {args.clip} clip ({args.frames} frames) ...", flush=True)
        np.save(work / "frames.npy", clip(args.clip, args.frames))
        runs: dict[str, list[dict]] = {v: [] for v in versions}
        for r in range(args.rounds):
            for name, root in versions.items():
                res = run(root, work / "frames.npy", work / "out.json", cpu)
                res["figures"] = figures(res)
                res["stage_ms"] = stage_medians(res) if "stage_ns" in res else {}
                runs[name].append(res)
                f = res["figures"]
                print(f"round {r + 1}/{args.rounds} {name}: {f['fps']} fps, p50 {f['p50_ms']} p99 {f['p99_ms']} ms, "
                      f"CPU p50 {f['cpu_p50_ms']} mean {f['cpu_mean_ms']} ms (load {f['load_average_1min']})",
                      flush=True)
    first = next(iter(runs))
    base_out = np.asarray(runs[first][0]["outputs"], np.float64)
    result: dict = {"machine": machine.describe(), "pinned_cpu": cpu, "clip": args.clip, "frames": args.frames,
                    "rounds": args.rounds, "versions": {}}
    for name, rs in runs.items():
        out = np.asarray(rs[0]["outputs"], np.float64)
        same_nan = bool(np.array_equal(np.isnan(out), np.isnan(base_out)))
        diff = np.abs(out - base_out)
        ratios = [round(x["figures"]["cpu_mean_ms"] / b["figures"]["cpu_mean_ms"], 3)
                  for x, b in zip(rs, runs[first], strict=True)]
        fig = [x["figures"] for x in rs]
        result["versions"][name] = {
            "rounds": fig,
            "median": {k: float(np.median([f[k] for f in fig])) for k in fig[0]},
            "stage_p50_ms_median_of_rounds": {k: float(np.median([x["stage_ms"][k] for x in rs]))
                                              for k in rs[0]["stage_ms"]},
            "cpu_mean_ratio_to_first_per_round": ratios,
            "outputs_identical_to_first": bool(same_nan and np.array_equal(out[~np.isnan(out)],
                                                                           base_out[~np.isnan(base_out)])),
            "outputs_max_abs_diff_to_first": float(np.nanmax(diff)) if same_nan and np.isfinite(diff).any() else None,
            "outputs_columns_max_abs_diff": {
                col: float(np.nanmax(diff[:, a:b])) if same_nan and np.isfinite(diff[:, a:b]).any() else None
                for col, a, b in (("screen_raw_m", 0, 2), ("head_position_m", 2, 5), ("head_orientation", 5, 9),
                                  ("fixation_m", 9, 12), ("openness", 12, 14), ("iris_model_px", 14, 18))},
            "detector_frames": rs[0]["detector_frames"], "mesh_reused_frames": rs[0]["mesh_reused_frames"]}
        v = result["versions"][name]
        print(f"{name}: median {v['median']['fps']} fps, p99 {v['median']['p99_ms']} ms, CPU mean "
              f"{v['median']['cpu_mean_ms']} ms; CPU ratio to first {ratios}; outputs identical "
              f"{v['outputs_identical_to_first']} (max diff {v['outputs_max_abs_diff_to_first']})", flush=True)
    write_result(args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
