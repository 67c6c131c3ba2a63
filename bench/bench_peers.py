"""gazelink's sender beside the best peer, MediaPipe 0.10.14's face mesh with irises
(refine_landmarks), on the same clips, each pinned to the same CPU, interleaved in one run.

    .venv/bin/python bench/bench_peers.py [--rounds 3] [--frames 600] [--avatar-frames 300] [--cpu N]
        [--precisions int8,f32] [--landmarks mesh,attention] [--limbus on,off] [--out bench/results/peers.json]

MediaPipe is a benchmark-only peer, never a product dependency: on first use this installs
`mediapipe==0.10.14` into its own virtual environment, bench/.venv-peers (git-ignored), and runs it
there in a worker process (bench/peers/mediapipe_worker.py); gazelink runs in its own worker
(bench/peers/gazelink_worker.py) set up as `gazelink send` sets itself up. Each worker gets every
frame decoded up front, runs the clip twice and is timed on the second pass.

Clips, 640×480 BGR: the moving astronaut (skimage's photo drifting, scaling and rolling, as
bench/bench_landmarks.py makes it — a real face) and our avatar rendered with its head turning and
swaying while it looks about and blinks (bench/bench_estimator.py's moving clip).

Reported per tool and clip: fps (1 / mean frame time), p50/p99, the spread over rounds, the ratio of
gazelink's fps to MediaPipe's, and the same from process CPU time a frame (cpu_fps: on a VM shared
with other jobs the steadier figure), gazelink once per `--precisions` entry; iris agreement
(median distance between the two tools' iris centres); and on the photo, stability: each tool's
iris centres mapped back into the photo (the clip's known affine) and their RMS scatter there,
which motion-induced jitter raises. JSON and a PNG.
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

import numpy as np  # noqa: E402

from gazelink import machine  # noqa: E402

PEERS_VENV = HERE / ".venv-peers"
MEDIAPIPE = "mediapipe==0.10.14"


def peers_python() -> Path:
    """bench/.venv-peers/bin/python with MediaPipe 0.10.14, made on first use."""
    python = PEERS_VENV / "bin" / "python"
    probe = [str(python), "-c", "import mediapipe, sys; sys.exit(mediapipe.__version__ != '0.10.14')"]
    if python.exists() and subprocess.run(probe, capture_output=True).returncode == 0:
        return python
    print(f"installing {MEDIAPIPE} into {PEERS_VENV} (bench only; once) ...", flush=True)
    subprocess.run([sys.executable, "-m", "venv", "--clear", str(PEERS_VENV)], check=True)
    # MediaPipe 0.10.14 was built against numpy 1.x
    subprocess.run([str(python), "-m", "pip", "install", "-q", MEDIAPIPE, "numpy<2"], check=True)
    return python


def astronaut_clip(n: int) -> tuple[np.ndarray, np.ndarray]:
    import bench_landmarks

    frames, transforms = bench_landmarks.make_clip(n)
    return np.stack(frames), np.stack(transforms)


def avatar_clip(n: int) -> np.ndarray:
    import bench_estimator
    import make_test_clips as sets
    from tests.support import clips

    layout, sim = sets.layout_and_sim()
    frames = np.stack([f for f, _ in clips.render(sim, bench_estimator.moving_clip(layout, n))])
    sim.release()
    return frames


def run_worker(python: Path, script: str, frames: Path, out: Path, cpu: int, extra: list[str]) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("GAZELINK_")}
    subprocess.run([str(python), str(HERE / "peers" / script), str(frames), str(out), "--cpu", str(cpu), *extra],
                   check=True, env=env, cwd=ROOT)
    return json.loads(out.read_text())


def timing(ns: list[int], cpu_ns: list[int]) -> dict[str, float]:
    """Wall-clock fps, p50, p99 and mean; and the mean process CPU time a frame and the fps it
    gives (what a loaded VM disturbs least: time spent waiting for the core is not in it)."""
    v = np.asarray(ns, np.float64) / 1e6
    c = np.asarray(cpu_ns, np.float64) / 1e6
    return {"fps": round(1000.0 / float(v.mean()), 1), "p50_ms": round(float(np.median(v)), 2),
            "p99_ms": round(float(np.percentile(v, 99)), 2), "mean_ms": round(float(v.mean()), 3),
            "cpu_mean_ms": round(float(c.mean()), 3), "cpu_fps": round(1000.0 / float(c.mean()), 1)}


def to_photo(points: np.ndarray, transforms: np.ndarray) -> np.ndarray:
    """Frame pixels (n, 2, 2) → photo pixels, through each frame's inverse photo→frame affine."""
    out = np.empty_like(points)
    for i, m in enumerate(transforms):
        a, t = m[:, :2], m[:, 2]
        out[i] = (points[i] - t) @ np.linalg.inv(a).T
    return out


def iris_summary(gz: np.ndarray, mp: np.ndarray, transforms: np.ndarray | None) -> dict[str, object]:
    both = np.isfinite(gz).all(axis=(1, 2)) & np.isfinite(mp).all(axis=(1, 2))
    d = np.linalg.norm(gz[both] - mp[both], axis=2)
    out: dict[str, object] = {"frames_both_found": int(both.sum()), "frames": int(len(gz)),
                              "median_px": round(float(np.median(d)), 3) if d.size else None,
                              "p90_px": round(float(np.percentile(d, 90)), 3) if d.size else None}
    if transforms is not None and both.any():
        for name, pts in (("gazelink", gz), ("mediapipe", mp)):
            photo = to_photo(pts[both], transforms[both])
            scatter = photo - photo.mean(axis=0)
            out[f"{name}_photo_rms_px"] = round(float(np.sqrt((scatter ** 2).sum(axis=2).mean())), 3)
    return out


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    clips_ = list(result["clips"])
    tools = result["tools"]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), dpi=110)
    width = 0.8 / len(tools)
    for k, tool in enumerate(tools):
        fps = [[r["fps"] for r in result["clips"][c][tool]["rounds"]] for c in clips_]
        x = np.arange(len(clips_)) + (k - (len(tools) - 1) / 2) * width
        axes[0].bar(x, [np.median(f) for f in fps], width, label=tool,
                    yerr=[[np.median(f) - min(f) for f in fps], [max(f) - np.median(f) for f in fps]], capsize=4)
        p50 = [np.median([r["p50_ms"] for r in result["clips"][c][tool]["rounds"]]) for c in clips_]
        p99 = [np.median([r["p99_ms"] for r in result["clips"][c][tool]["rounds"]]) for c in clips_]
        axes[1].bar(x, p99, width, alpha=0.45, color=f"C{k}")
        axes[1].bar(x, p50, width, color=f"C{k}", label=f"{tool} p50 (light: p99)")
    for ax, title in ((axes[0], "throughput, one CPU (fps, range over rounds)"), (axes[1], "frame time (ms)")):
        ax.set_xticks(range(len(clips_)), clips_)
        ax.set_title(title, fontsize=10)
        ax.legend(fontsize=8)
    fig.suptitle(f"gazelink vs MediaPipe 0.10.14 — {result['machine']['cpu']}, "
                 f"{'/'.join(result['machine']['vector'][:3])}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--frames", type=int, default=600, help="astronaut clip length")
    ap.add_argument("--avatar-frames", type=int, default=300, help="avatar clip length (0: skip)")
    ap.add_argument("--cpu", type=int, default=None, help="the CPU both tools are pinned to (default: the last)")
    ap.add_argument("--precisions", default="int8",
                    help="gazelink's --precision for each gazelink run, comma-separated (e.g. int8,f32: both, "
                         "interleaved); the first is reported as \"gazelink\"")
    ap.add_argument("--landmarks", default=None,
                    help="gazelink's --landmarks for each run, comma-separated (mesh, attention; default: the "
                         "sender's own), each with every --precisions entry, interleaved")
    ap.add_argument("--limbus", default="on",
                    help="the iris centres' limbus refinement for each run, comma-separated (on, off; off: what "
                         "the refinement costs beside MediaPipe), each with every other variant, interleaved")
    ap.add_argument("--out", type=Path, default=ROOT / "bench/results/peers.json")
    args = ap.parse_args(argv)
    precisions = [p for p in args.precisions.split(",") if p]
    if not precisions or any(p not in ("int8", "f32", "bf16") for p in precisions):
        ap.error("--precisions: a comma-separated list of int8, f32, bf16")
    landmarks = [m for m in args.landmarks.split(",") if m] if args.landmarks else [None]
    if not landmarks or any(m not in (None, "mesh", "attention") for m in landmarks):
        ap.error("--landmarks: a comma-separated list of mesh, attention")
    limbus = [x for x in args.limbus.split(",") if x]
    if not limbus or any(x not in ("on", "off") for x in limbus):
        ap.error("--limbus: a comma-separated list of on, off")
    # the first variant is "gazelink", the others "gazelink <precision>" (or "<landmarks> <precision>"),
    # "... no-limbus" where the refinement is off
    variants = [(m, p, x == "on") for x in limbus for m in landmarks for p in precisions]
    gazelinks = {("gazelink" if i == 0 else "gazelink " + (p if m is None else f"{m} {p}")
                  + ("" if on else " no-limbus")): (m, p, on)
                 for i, (m, p, on) in enumerate(variants)}
    tools = ["mediapipe", *gazelinks]
    if args.rounds < 1 or args.frames < 10 or args.avatar_frames < 0:
        ap.error("--rounds ≥ 1, --frames ≥ 10, --avatar-frames ≥ 0")
    cpu = args.cpu if args.cpu is not None else max(os.sched_getaffinity(0))
    python = peers_python()
    with tempfile.TemporaryDirectory(prefix="gazelink-peers-") as tmp:
        work = Path(tmp)
        print(f"making the clips ({args.frames} + {args.avatar_frames} frames) ...", flush=True)
        astronaut, transforms = astronaut_clip(args.frames)
        np.save(work / "astronaut.npy", astronaut)
        clip_files = {"astronaut": (work / "astronaut.npy", transforms)}
        if args.avatar_frames:
            np.save(work / "avatar.npy", avatar_clip(args.avatar_frames))
            clip_files["avatar"] = (work / "avatar.npy", None)
        del astronaut
        runs: dict[str, dict[str, list[dict]]] = {c: {t: [] for t in tools} for c in clip_files}
        workers = [("mediapipe", python, "mediapipe_worker.py", [])] + [
            (name, Path(sys.executable), "gazelink_worker.py",
             ["--precision", p, *(["--landmarks", m] if m is not None else []), *([] if on else ["--no-limbus"])])
            for name, (m, p, on) in gazelinks.items()]
        for r in range(args.rounds):
            for clip, (frames, _) in clip_files.items():
                for tool, py, script, extra in workers:
                    print(f"round {r + 1}/{args.rounds}: {tool} on {clip} ...", flush=True)
                    out = work / f"{tool.replace(' ', '-')}-{clip}-{r}.json"
                    runs[clip][tool].append(run_worker(py, script, frames, out, cpu, extra))
    result: dict = {"machine": machine.describe(), "pinned_cpu": cpu, "rounds": args.rounds,
                    "load_average_1_5_15_at_end": [round(x, 2) for x in os.getloadavg()],
                    "tools": tools, "clips": {},
                    "gazelink_variants": {k: {"landmarks": m or "default", "precision": p, "limbus_refinement": on}
                                          for k, (m, p, on) in gazelinks.items()}}
    for clip, (_, tf) in clip_files.items():
        entry: dict = {}
        for tool in tools:
            rounds = [timing(x["times_ns"], x["cpu_ns"]) for x in runs[clip][tool]]
            entry[tool] = {"what": runs[clip][tool][0]["tool"], "rounds": rounds,
                           "fps_median": float(np.median([x["fps"] for x in rounds]))}
        for tool in gazelinks:
            suffix = tool.removeprefix("gazelink")  # "" for the first, " f32" ...
            for kind in ("fps", "cpu_fps"):
                entry[kind + "_ratio_gazelink" + suffix.replace(" ", "_") + "_over_mediapipe"] = [
                    round(g[kind] / m[kind], 3)
                    for g, m in zip(entry[tool]["rounds"], entry["mediapipe"]["rounds"], strict=True)]
            entry["iris" + suffix.replace(" ", "_")] = iris_summary(
                np.asarray(runs[clip][tool][0]["irises"], np.float64),
                np.asarray(runs[clip]["mediapipe"][0]["irises"], np.float64), tf)
        result["clips"][clip] = entry
        mp = entry["mediapipe"]
        print(f"{clip}: mediapipe {[x['fps'] for x in mp['rounds']]} fps p99 {[x['p99_ms'] for x in mp['rounds']]}"
              f" cpu fps {[x['cpu_fps'] for x in mp['rounds']]}", flush=True)
        for tool in gazelinks:
            suffix = tool.removeprefix("gazelink").replace(" ", "_")
            gz = entry[tool]
            print(f"  {tool}: {[x['fps'] for x in gz['rounds']]} fps p99 {[x['p99_ms'] for x in gz['rounds']]}"
                  f" cpu fps {[x['cpu_fps'] for x in gz['rounds']]}"
                  f" | ratio {entry['fps_ratio_gazelink' + suffix + '_over_mediapipe']}"
                  f" (cpu {entry['cpu_fps_ratio_gazelink' + suffix + '_over_mediapipe']})"
                  f" | iris {entry['iris' + suffix]}", flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    plot(result, args.out.with_suffix(".png"))
    print(f"wrote {args.out} and {args.out.with_suffix('.png')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
