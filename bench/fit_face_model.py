"""How `sender.head_pose.MESH_FACE` was made: the ten landmarks where the face mesh puts them on
our default avatar, triangulated from frames rendered at known head poses.

    .venv/bin/python bench/fit_face_model.py [--every 2] [--out bench/results/face_model_fit.json]

The multi-pose calibration clip (make_test_clips.calibration_clip with left, right, near, far:
rest, ±25° yaw, 0.5 m and 1 m) goes through the estimator; every `--every`-th frame with a face
gives, for each landmark, its camera ray and the frame's true head pose (R, t). Each point X (head
frame) is the least-squares solution of Q (R X + t) = 0 over the frames (Q = I − m mᵀ: off the
ray m; the object-space error the head pose itself minimises). The fit is then made left-right
symmetric (the mirrored pairs averaged, the midline points at x = 0), moved as a whole so that the
four eye corners' centroid is FACE_MODEL's (the gaze's eyeball centres keep their place against
the corners; a rigid move of the table never changes the solved rotation), and printed beside
MESH_FACE's rows (rounded to 0.25 mm there). Fitting only the truth's geometry on one face over-fits that face:
bench_head_pose.py (--turns, and the photo clip) and bench_accuracy.py are its held-out checks.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import make_test_clips as sets  # noqa: E402

from gazelink import machine  # noqa: E402
from gazelink.camera_sim import head_rotation  # noqa: E402
from gazelink.sender.estimator import GazeEstimator  # noqa: E402
from gazelink.sender.head_pose import FACE_MODEL, MESH_FACE  # noqa: E402
from gazelink.sender.landmarks import LandmarkConfig, load_landmarker  # noqa: E402
from tests.support import clips  # noqa: E402

#: FACE_MODEL's mirrored pairs (row numbers) and its midline rows.
PAIRS = ((0, 3), (1, 2), (8, 9))
MIDLINE = (4, 5, 6, 7)


def triangulate(rays: np.ndarray, rotations: np.ndarray, translations: np.ndarray) -> np.ndarray:
    """(3,) the point X minimising Σ |Q_f (R_f X + t_f)|² for unit rays (f, 3)."""
    q = np.eye(3)[None] - rays[:, :, None] * rays[:, None, :]
    a = (q @ rotations).reshape(-1, 3)
    b = -(q @ translations[:, :, None]).reshape(-1)
    return np.linalg.lstsq(a, b, rcond=None)[0]


def symmetric(points: np.ndarray) -> np.ndarray:
    """The fit made left-right symmetric: each pair's mean |x| and mean y, z; midline x = 0."""
    out = points.copy()
    for right, left in PAIRS:
        x = (points[left, 0] - points[right, 0]) / 2
        yz = (points[right, 1:] + points[left, 1:]) / 2
        out[right], out[left] = (-x, *yz), (x, *yz)
    out[list(MIDLINE), 0] = 0.0
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--every", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("bench/results/face_model_fit.json"))
    args = ap.parse_args(argv)
    layout, sim = sets.layout_and_sim()
    site = layout.site(sets.SITE)
    _, d_rot = site.display_pose()
    landmarker = load_landmarker("auto", LandmarkConfig(), precision="int8")
    est = GazeEstimator(landmarker, sets.CAMERA, layout, sets.SITE)
    c_pos, c_rot = est.pose.cam_in_display
    k_inv = np.linalg.inv(sets.CAMERA.matrix())
    indices = [row[0] for row in FACE_MODEL]
    clip = sets.calibration_clip(layout, tuple(sets.CALIBRATION_POSES))
    rays, rots, trans = [], [], []
    for i, (frame, shot) in enumerate(clips.render(sim, clip.shots[::args.every])):
        face = est.process(frame, int(i * args.every * 1e9 / sets.FPS)).landmarks.face
        if face is None:
            continue
        px = np.column_stack([face.landmarks[indices, :2], np.ones(len(indices))])
        m = px @ k_inv.T
        rays.append(m / np.linalg.norm(m, axis=1)[:, None])
        rots.append(c_rot.T @ d_rot.T @ head_rotation(site, shot.yaw_deg, shot.pitch_deg))
        trans.append(c_rot.T @ (np.asarray(shot.eye_display) - c_pos))
    sim.release()
    r, rot, t = np.asarray(rays), np.asarray(rots), np.asarray(trans)
    fit = np.array([triangulate(r[:, j], rot, t) for j in range(len(indices))]) * 1000.0
    sym = symmetric(fit)
    average = np.array([row[1:] for row in FACE_MODEL])
    moved = sym + (average[:4].mean(axis=0) - sym[:4].mean(axis=0))
    print(f"{len(r)} frames; landmark: fitted (mm) / symmetric / moved / MESH_FACE / FACE_MODEL")
    for j, row in enumerate(MESH_FACE):
        print(f"{row[0]:4d}  {np.round(fit[j], 1)}  {np.round(sym[j], 1)}  {np.round(moved[j], 2)}  {row[1:]}"
              f"  {FACE_MODEL[j][1:]}")
    doc = {"machine": machine.describe(), "how": __doc__, "frames": len(r), "indices": indices,
           "fitted_mm": fit.round(2).tolist(), "symmetric_mm": sym.round(2).tolist(),
           "moved_mm": moved.round(2).tolist(), "mesh_face_mm": [list(row[1:]) for row in MESH_FACE],
           "face_model_mm": average.tolist()}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
