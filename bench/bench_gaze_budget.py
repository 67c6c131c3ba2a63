"""Where the gaze error comes from: each eye's ray split into its two measurements, on ground truth.

    .venv/bin/python bench/bench_gaze_budget.py [--quick] [--out bench/results/gaze_budget.json]

A gaze ray runs from the eyeball centre through the iris centre (sender.gaze). On frames our
receiver renders of our avatar (bench/make_test_clips.py: the accuracy set, head yaw −35..35°,
0.5–1.5 m, three lightings; and the rest set: the calibration pose, 16 targets per lighting), the
truth of both is known: the eyeball centres from the head pose the frame was rendered with, the
iris centre (the centre of the limbus) from the eye's true direction. So for each eye and frame:

- **estimate**: the estimator's ray (estimated centre, estimated iris) against the true direction;
- **iris only**: the true centre with the estimated iris pixel — what a perfect head/eye model
  would leave;
- **centre only**: the estimated centre with the true iris pixel — what perfect iris landmarks
  would leave;
- the iris pixel error and the centre's error across the image (pixels).

The iris centre is the estimator's (the iris model's, refined from the pixels as configured:
sender.limbus by default); `--no-limbus` shows the iris model's own.

All uncalibrated, per eye (a calibration removes part of a bias shared by all targets, not these
per-frame errors). Also writes a PNG of the medians per condition next to the JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import make_test_clips as sets  # noqa: E402

from gazelink import machine  # noqa: E402
from tests.support import clips  # noqa: E402
from gazelink.camera_sim import head_rotation  # noqa: E402
from gazelink.sender.estimator import EstimatorConfig, GazeEstimator  # noqa: E402
from gazelink.sender.gaze import eyeball_centres, pixel_rays, sphere_point  # noqa: E402
from gazelink.sender.landmarks import load_landmarker  # noqa: E402


def ray_angle_deg(direction: np.ndarray, centre: np.ndarray, depth: float, truth: np.ndarray) -> float:
    """The angle between the truth and the ray from `centre` through the iris pixel's camera ray
    (`direction`) met on the sphere of radius `depth` around it."""
    point, _ = sphere_point(direction, centre, depth)
    v = point - centre
    v = v / np.linalg.norm(v)
    return math.degrees(math.acos(min(1.0, max(-1.0, float(v @ truth)))))


def measure(quick: bool, backend: str, limbus: bool = True) -> list[dict[str, object]]:
    layout, sim = sets.layout_and_sim()
    site = layout.site(sets.SITE)
    landmarker = load_landmarker(backend)
    config = EstimatorConfig(limbus_refinement=limbus)
    model = sim.model
    limbus = model.eye.radius * math.cos(math.radians(model.eye.iris_angle_deg))
    fx, _ = sets.CAMERA.focal_px()
    rows: list[dict[str, object]] = []
    clip_list = sets.rest_clips(layout) + sets.accuracy_clips(layout, quick)
    for n, clip in enumerate(clip_list):
        print(f"\r{n + 1}/{len(clip_list)} {clip.name:40s}", end="", file=sys.stderr, flush=True)
        estimator = GazeEstimator(landmarker, sets.CAMERA, layout, sets.SITE, None, config)
        for i, (frame, shot) in enumerate(clips.render(sim, clip.shots)):
            result = estimator.process(frame, int(i * 1e9 / sets.FPS))
            face, head = result.landmarks.face, result.head_estimate
            if face is None or head is None or face.left_eye is None or face.right_eye is None:
                continue
            eye_room = clips.to_room(site, shot.eye_display)
            rot = head_rotation(site, shot.yaw_deg, shot.pitch_deg)
            true_centres_room = eye_room + model.eye_centres @ rot.T
            est_centres = eyeball_centres(head.camera, sets.CAMERA, config.eye,
                                          face.left_eye.lid_contour[:, :2], face.right_eye.lid_contour[:, :2])
            irises = estimator.iris_centres(frame, face)  # the model's, refined as the estimator does
            for k, eye in enumerate((face.left_eye, face.right_eye)):
                c_room = true_centres_room[k]
                c = sim.cam_rotation.T @ (c_room - sim.cam_position)
                g = sim.cam_rotation.T @ (np.asarray(shot.fixation) - c_room)
                g = g / np.linalg.norm(g)
                true_iris = sim.project(c_room + limbus * (sim.cam_rotation @ g))
                est_iris = np.asarray(irises[k] if irises[k] is not None else eye.iris_center[:2], np.float64)
                d_est, d_true = pixel_rays(sets.CAMERA, np.stack([est_iris, true_iris]))
                depth = config.eye.iris_depth
                proj = lambda p: fx * p[:2] / p[2]  # noqa: E731
                rows.append({
                    "kind": clip.kind, "yaw": float(shot.yaw_deg), "distance": round(float(shot.eye_display[2]), 2),
                    "lighting": clip.meta["lighting"], "eye": "left" if k == 0 else "right",
                    "estimate_deg": ray_angle_deg(d_est, est_centres[k], depth, g),
                    "iris_only_deg": ray_angle_deg(d_est, c, depth, g),
                    "centre_only_deg": ray_angle_deg(d_true, est_centres[k], depth, g),
                    "iris_error_px": (est_iris - true_iris).tolist(),
                    "centre_error_px": (proj(est_centres[k]) - proj(c)).tolist(),
                })
    print(file=sys.stderr)
    sim.release()
    return rows


def summarise(rows: list[dict[str, object]]) -> dict[str, dict[str, float]]:
    groups: dict[str, list[dict[str, object]]] = defaultdict(list)
    for r in rows:
        if r["kind"] == "rest":
            groups["at the calibration pose"].append(r)
            continue
        groups["all (accuracy set)"].append(r)
        groups[f"yaw {r['yaw']:+.1f}"].append(r)
        groups[f"distance {r['distance']:.2f}"].append(r)
    out = {}
    for key, rs in groups.items():
        iris = np.array([r["iris_error_px"] for r in rs])
        centre = np.array([r["centre_error_px"] for r in rs])
        out[key] = {
            "eyes": len(rs),
            **{f"{name}_median_deg": float(np.median([r[f"{name}_deg"] for r in rs]))
               for name in ("estimate", "iris_only", "centre_only")},
            "iris_error_px_median": float(np.median(np.linalg.norm(iris, axis=1))),
            "centre_error_px_median": float(np.median(np.linalg.norm(centre, axis=1))),
        }
    return out


def plot(summary: dict[str, dict[str, float]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = ["at the calibration pose", "all (accuracy set)"] + sorted(k for k in summary if k.startswith("yaw")) \
        + sorted(k for k in summary if k.startswith("distance"))
    keys = [k for k in keys if k in summary]
    x = np.arange(len(keys))
    fig, ax = plt.subplots(figsize=(11, 4.2))
    for j, (name, label) in enumerate((("estimate", "estimate"), ("iris_only", "true centre, estimated iris"),
                                       ("centre_only", "estimated centre, true iris"))):
        ax.bar(x + (j - 1) * 0.27, [summary[k][f"{name}_median_deg"] for k in keys], 0.27, label=label)
    ax.axhline(3.0, color="k", lw=0.8, ls="--", label="goal after calibration: 3°")
    ax.set_xticks(x, keys, rotation=25, ha="right", fontsize=8)
    ax.set_ylabel("median gaze error per eye, degrees (uncalibrated)")
    ax.set_title("Where the gaze error comes from (our avatar rendered as the webcam sees it)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="a smaller accuracy set")
    ap.add_argument("--backend", default="auto")
    ap.add_argument("--no-limbus", action="store_true", help="the iris model's iris centres, unrefined")
    ap.add_argument("--out", type=Path, default=Path("bench/results/gaze_budget.json"))
    args = ap.parse_args(argv)
    t0 = time.time()
    rows = measure(args.quick, args.backend, not args.no_limbus)
    summary = summarise(rows)
    doc = {"machine": machine.describe(),
           "quick": args.quick, "limbus_refinement": not args.no_limbus, "seconds": time.time() - t0,
           "summary": summary}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2))
    plot(summary, args.out.with_suffix(".png"))
    print(f"{'condition':26s} {'eyes':>5s} {'estimate':>9s} {'iris only':>10s} {'centre only':>12s} "
          f"{'iris px':>8s} {'centre px':>10s}")
    for key, s in summary.items():
        print(f"{key:26s} {s['eyes']:5d} {s['estimate_median_deg']:8.2f}° {s['iris_only_median_deg']:9.2f}° "
              f"{s['centre_only_median_deg']:11.2f}° {s['iris_error_px_median']:8.2f} "
              f"{s['centre_error_px_median']:10.2f}")
    print(f"wrote {args.out} and {args.out.with_suffix('.png')} ({doc['seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
