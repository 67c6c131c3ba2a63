"""How far a better head pose could take the eyeball centre: the ceilings, on ground truth.

    .venv/bin/python bench/bench_head_pose_limits.py [--quick] [--out bench/results/head_pose_limits.json]

(and a PNG of the same next to the JSON)

The gaze error is mostly the eyeball centre's (bench/bench_gaze_budget.py). That centre comes from
the head pose (solvePnP of ten face-mesh points against sender.head_pose.FACE_MODEL) anchored on
the eye's lid aperture (sender.gaze). Two remedies suggest themselves, and this bench measures
what each could give at best, on frames our receiver renders of our avatar (bench/make_test_clips.py:
the multi-pose calibration clip, the rest set and the accuracy set, default settings):

1. **A per-user rigid face model and PnP on many points.** Its upper bound: each face-mesh
   landmark triangulated in the head frame from the *true* head poses of the calibration clip
   (its targets at the rest pose and with the head turned ±25° and at 0.5 / 1.0 m) — the model a
   perfect structure-from-motion fit would reach — then PnP (SQPnP + Levenberg-Marquardt) of the
   steadiest 30 / 50 / 80 % of the landmarks against it on every frame of the other sets. How
   rigid the mesh's output is at all: each landmark's RMS reprojection residual under the true
   poses.
2. **Averaging the landmark nets over jittered crops** (test-time augmentation): on one frame per
   fixation of the default-lighting accuracy clips, the mesh and iris models rerun on 7 more crops
   (moved by up to 2 % / 3 % of their side, scaled ±4 / 5 %, turned ±3 / 4°); the centre from the
   averaged landmarks against the centre from the tracked crop alone.

Reported per set: the rotation error of the head pose, the eyeball centre's error across the
image (pixels, per eye) and the per-eye gaze error (the estimator's refined iris centre with that
centre; uncalibrated) — for the true pose, our ten-point pose with the model's centres, our
estimator's anchored centres, and the ceilings above.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import make_test_clips as sets  # noqa: E402

from gazelink import machine  # noqa: E402
from tests.support import clips  # noqa: E402
from gazelink.camera_sim import head_rotation  # noqa: E402
from gazelink.sender.estimator import EstimatorConfig, GazeEstimator  # noqa: E402
from gazelink.sender.gaze import EyeModel, eyeball_centres, pixel_rays, sphere_point  # noqa: E402
from gazelink.sender.head_pose import CameraPose, HeadPoseEstimator, rotation_angle_deg  # noqa: E402
from gazelink.sender.landmarks import LEFT_EYE_CORNERS, RIGHT_EYE_CORNERS, Roi, eye_roi, load_landmarker  # noqa: E402

JITTERS = 8  # crops per frame for the augmentation test, the tracked one included


def _jittered(roi: Roi, rng: np.random.Generator, move: float, scale: float, turn_deg: float) -> Roi:
    return Roi((roi.center[0] + rng.uniform(-move, move) * roi.size,
                roi.center[1] + rng.uniform(-move, move) * roi.size),
               roi.size * rng.uniform(1 - scale, 1 + scale), roi.angle + math.radians(rng.uniform(-turn_deg, turn_deg)))


def collect(quick: bool, backend: str) -> dict[str, np.ndarray]:
    """Per frame with a face and both eyes: the set, the mesh landmarks, the estimator's pose,
    lid contours and refined irises, the true pose, eyeball centres and fixation (camera frame);
    and, for the augmentation test, the centres from the tracked and the averaged crops."""
    layout, sim = sets.layout_and_sim()
    site = layout.site(sets.SITE)
    landmarker = load_landmarker(backend)
    poser = HeadPoseEstimator(sets.CAMERA, site)
    eye_model = EyeModel()
    rng = np.random.default_rng(3)
    clip_list = ([sets.calibration_clip(layout, ("left", "right", "near", "far"))] + sets.rest_clips(layout)
                 + sets.accuracy_clips(layout, quick))
    rows: dict[str, list] = {k: [] for k in ("kind", "mesh", "lids", "irises", "R_est", "t_est", "R_true", "t_true",
                                             "centres_true", "fixation", "tta_single", "tta_mean")}
    for n, clip in enumerate(clip_list):
        print(f"\r{n + 1}/{len(clip_list)} {clip.name:40s}", end="", file=sys.stderr, flush=True)
        estimator = GazeEstimator(landmarker, sets.CAMERA, layout, sets.SITE, None, EstimatorConfig())
        augment = clip.kind == "accuracy" and clip.meta["lighting"] == "default"
        for i, (frame, shot) in enumerate(clips.render(sim, clip.shots)):
            result = estimator.process(frame, int(i * 1e9 / sets.FPS))
            face, head = result.landmarks.face, result.head_estimate
            if face is None or head is None or face.left_eye is None or face.right_eye is None:
                continue
            eye_room = clips.to_room(site, shot.eye_display)
            rot = head_rotation(site, shot.yaw_deg, shot.pitch_deg)
            to_cam = sim.cam_rotation.T
            centres = (eye_room + sim.model.eye_centres @ rot.T - sim.cam_position) @ to_cam.T
            irises = estimator.iris_centres(frame, face)
            rows["kind"].append(clip.kind)
            rows["mesh"].append(face.landmarks[:, :2])
            rows["lids"].append(np.stack([face.left_eye.lid_contour[:, :2], face.right_eye.lid_contour[:, :2]]))
            rows["irises"].append(np.stack([np.asarray(irises[k] if irises[k] is not None else e.iris_center[:2])
                                            for k, e in enumerate((face.left_eye, face.right_eye))]))
            rows["R_est"].append(head.camera.rotation)
            rows["t_est"].append(head.camera.translation)
            rows["R_true"].append(to_cam @ rot)
            rows["t_true"].append(to_cam @ (eye_room - sim.cam_position))
            rows["centres_true"].append(centres)
            rows["fixation"].append(to_cam @ (np.asarray(shot.fixation) - sim.cam_position))
            tta = (np.full((2, 3), np.nan), np.full((2, 3), np.nan))
            if augment and i % 3 == 2:  # the last frame of each fixation
                tta = _augmented_centres(frame, face, landmarker, poser, eye_model, rng)
            rows["tta_single"].append(tta[0])
            rows["tta_mean"].append(tta[1])
    print(file=sys.stderr)
    sim.release()
    return {k: np.asarray(v) for k, v in rows.items()}


def _augmented_centres(frame, face, landmarker, poser, eye_model, rng) -> tuple[np.ndarray, np.ndarray]:
    """(the tracked crop's centres, the centres from landmarks averaged over JITTERS crops)."""
    meshes, lids = [], []
    for j in range(JITTERS):
        roi = face.roi if j == 0 else _jittered(face.roi, rng, 0.02, 0.04, 3.0)
        mesh = face.landmarks if j == 0 else landmarker.mesh.landmarks(frame, roi)[0]
        pair = []
        for corners, mirror in ((LEFT_EYE_CORNERS, True), (RIGHT_EYE_CORNERS, False)):
            er = eye_roi(mesh, corners, landmarker.config.eye_roi_scale)
            if j > 0:
                er = _jittered(er, rng, 0.03, 0.05, 4.0)
            pair.append(landmarker.iris.eye(frame, er, mirror).lid_contour[:, :2])
        meshes.append(mesh)
        lids.append(pair)
    out = []
    for mesh, lid in ((meshes[0], lids[0]), (np.mean(meshes, axis=0), np.mean(lids, axis=0))):
        pose = poser.camera_pose(mesh)
        out.append(np.full((2, 3), np.nan) if pose is None
                   else eyeball_centres(pose, sets.CAMERA, eye_model, lid[0], lid[1]))
    return out[0], out[1]


def triangulate(rotations: np.ndarray, translations: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """(M, 3) head-frame points closest (least squares) to each landmark's camera rays over the
    frames, the head frame placed by the given poses (X_cam = R X + t)."""
    a = np.zeros((pixels.shape[1], 3, 3))
    b = np.zeros((pixels.shape[1], 3))
    for r, t, px in zip(rotations, translations, pixels, strict=True):
        origin = -r.T @ t
        d = pixel_rays(sets.CAMERA, px) @ r  # the rays in the head frame
        p = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
        a += p
        b += p @ origin
    return np.linalg.solve(a, b[..., None])[..., 0]


def reprojection_rms(points: np.ndarray, rotations, translations, pixels) -> np.ndarray:
    """Per landmark, the RMS distance (pixels) between its projection and the mesh's output."""
    k = sets.CAMERA.matrix()
    sq = np.zeros(len(points))
    for r, t, px in zip(rotations, translations, pixels, strict=True):
        q = (points @ r.T + t) @ k.T
        sq += np.sum((q[:, :2] / q[:, 2:] - px) ** 2, axis=1)
    return np.sqrt(sq / len(pixels))


def pnp(points: np.ndarray, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    k, dist = sets.CAMERA.matrix(), np.zeros(5)
    obj, img = np.ascontiguousarray(points, np.float64), np.ascontiguousarray(pixels, np.float64)
    _, rvec, tvec = cv2.solvePnP(obj, img, k, dist, flags=cv2.SOLVEPNP_SQPNP)
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, k, dist, rvec, tvec)
    return cv2.Rodrigues(rvec)[0], tvec.reshape(3)


def errors(d: dict[str, np.ndarray], frames: np.ndarray, centres: np.ndarray,
           rotations: np.ndarray | None) -> dict[str, float]:
    """Median rotation error (deg), centre error across the image (px, per eye) and per-eye gaze
    error (deg) of `centres` ((F, 2, 3), camera frame) on `frames`."""
    k = sets.CAMERA.matrix()
    proj = lambda p: (p @ k.T)[..., :2] / (p @ k.T)[..., 2:]  # noqa: E731
    depth = EyeModel().iris_depth
    px, gaze = [], []
    for n, f in enumerate(frames):
        if not np.all(np.isfinite(centres[n])):
            continue
        px += list(np.linalg.norm(proj(centres[n]) - proj(d["centres_true"][f]), axis=1))
        rays = pixel_rays(sets.CAMERA, d["irises"][f])
        for e in range(2):
            point, _ = sphere_point(rays[e], centres[n][e], depth)
            v = point - centres[n][e]
            g = d["fixation"][f] - d["centres_true"][f][e]
            cos = float(v @ g) / float(np.linalg.norm(v) * np.linalg.norm(g))
            gaze.append(math.degrees(math.acos(min(1.0, max(-1.0, cos)))))
    out = {"eyes": len(px), "centre_px_median": float(np.median(px)),
           "gaze_per_eye_median_deg": float(np.median(gaze)), "gaze_per_eye_p90_deg": float(np.percentile(gaze, 90))}
    if rotations is not None:
        out["rotation_median_deg"] = float(np.median([rotation_angle_deg(rotations[n], d["R_true"][f])
                                                      for n, f in enumerate(frames)]))
    return out


def analyse(d: dict[str, np.ndarray]) -> dict[str, object]:
    eye_model = EyeModel()
    model_centres = eye_model.centres_array()
    cal = np.flatnonzero(d["kind"] == "calibration")
    fitted = triangulate(d["R_true"][cal], d["t_true"][cal], d["mesh"][cal])
    rms = reprojection_rms(fitted, d["R_true"][cal], d["t_true"][cal], d["mesh"][cal])
    out: dict[str, object] = {"landmark_rigidity_rms_px": {q: float(np.percentile(rms, p)) for q, p in
                                                           (("p10", 10), ("median", 50), ("p90", 90))}}
    for name in ("rest", "accuracy"):
        frames = np.flatnonzero(d["kind"] == name)
        rows: dict[str, dict[str, float]] = {}
        rows["true pose, model centres"] = errors(
            d, frames, _place(d["R_true"][frames], d["t_true"][frames], model_centres), d["R_true"][frames])
        rows["our 10-point pose, model centres"] = errors(
            d, frames, _place(d["R_est"][frames], d["t_est"][frames], model_centres), d["R_est"][frames])
        anchored = np.stack([eyeball_centres(CameraPose(d["R_est"][f], d["t_est"][f], 0.0), sets.CAMERA, eye_model,
                                             d["lids"][f][0], d["lids"][f][1]) for f in frames])
        rows["our estimator (pose + aperture anchor)"] = errors(d, frames, anchored, None)
        for share in (30, 50, 80):
            keep = np.flatnonzero(rms <= np.percentile(rms, share))
            poses = [pnp(fitted[keep], d["mesh"][f][keep]) for f in frames]
            rot = np.stack([p[0] for p in poses])
            rows[f"PnP on the steadiest {len(keep)} landmarks of a true-pose model"] = errors(
                d, frames, _place(rot, np.stack([p[1] for p in poses]), model_centres), rot)
        tta = frames[np.all(np.isfinite(d["tta_mean"][frames]), axis=(1, 2))]
        if len(tta):
            rows["augmentation: the tracked crop"] = errors(d, tta, d["tta_single"][tta], None)
            rows[f"augmentation: landmarks averaged over {JITTERS} crops"] = errors(d, tta, d["tta_mean"][tta], None)
        out[name] = rows
    return out


def _place(rotations: np.ndarray, translations: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(F, P, 3): head-frame `points` in the camera frame for each pose."""
    return np.einsum("fij,pj->fpi", rotations, points) + translations[:, None, :]


def plot(result: dict[str, object], path: Path) -> None:
    """Per-eye gaze error (bars) and the centre's error across the image (dots), per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(13, 5.2), sharey=True)
    for ax, name in zip(axes, ("rest", "accuracy"), strict=True):
        rows = result[name]
        keys = list(rows)
        y = np.arange(len(keys))
        ax.barh(y, [rows[k]["gaze_per_eye_median_deg"] for k in keys], color="tab:blue",
                label="gaze per eye, median (°)")
        ax.scatter([rows[k]["centre_px_median"] * 10 for k in keys], y, color="tab:red", zorder=3,
                   label="centre error across the image, median (px × 10)")
        ax.set_yticks(y, [k.replace(" of a true-pose model", "\nof a true-pose model") for k in keys], fontsize=7)
        ax.invert_yaxis()
        ax.set_title("rest pose" if name == "rest" else "whole accuracy set (yaw ±35°, 0.5–1.5 m)")
        ax.axvline(3.0, color="k", lw=0.8, ls="--")
    axes[0].legend(fontsize=7, loc="lower right")
    fig.suptitle("Eyeball centre: what a better head pose or averaged crops could give (uncalibrated)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="a smaller accuracy set")
    ap.add_argument("--backend", default="auto")
    ap.add_argument("--out", type=Path, default=Path("bench/results/head_pose_limits.json"))
    args = ap.parse_args(argv)
    t0 = time.time()
    result = analyse(collect(args.quick, args.backend))
    doc = {"machine": machine.describe(),
           "quick": args.quick, "seconds": time.time() - t0, **result}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2))
    plot(result, args.out.with_suffix(".png"))
    r = result["landmark_rigidity_rms_px"]
    print(f"face-mesh landmarks under the true poses: RMS residual p10 {r['p10']:.2f}, median {r['median']:.2f}, "
          f"p90 {r['p90']:.2f} px")
    for name in ("rest", "accuracy"):
        print(f"{name} set:")
        for key, s in result[name].items():
            rot = f"rotation {s['rotation_median_deg']:5.2f}°" if "rotation_median_deg" in s else " " * 15
            print(f"  {key:58s} {rot}  centre {s['centre_px_median']:.2f} px  "
                  f"gaze/eye {s['gaze_per_eye_median_deg']:5.2f}° "
                  f"(p90 {s['gaze_per_eye_p90_deg']:5.2f}°)")
    print(f"wrote {args.out} and {args.out.with_suffix('.png')} ({doc['seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
