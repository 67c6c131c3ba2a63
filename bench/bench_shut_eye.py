"""How shut our avatar's shut eye reads to the sender: the iris model's lid ratio on a shut eye
over the same eye open, per eye, as site a's webcam sees the avatar (gazelink/camera_sim.py).

    .venv/bin/python bench/bench_shut_eye.py [AVATAR.glb ...] [--out bench/results/shut_eye.json]

For each file (default: models/default_avatar.glb): three head yaws, three gaze points and four
noise seeds; the eye crop where a fresh face mesh puts it, and moved by sub-pixel steps and by up
to 4 px down and ±4 % in size (a face mesh kept from an open-eye frame puts the crop ~4 px lower on
a shut eye than a fresh one: sender/landmarks mesh reuse). Ratio = mean upper-to-lower lid gap over
the corner distance (sender/lids.py's raw measure, contour points 9..15 against 1..7); each shut
ratio is divided by the median open ratio of that eye. Also counts shut eyes in which
sender.pupil finds a "pupil" (there should be none). The sender's close threshold is 0.35.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gazelink.camera_sim import Lighting, WebcamSimulator  # noqa: E402
from gazelink.models.gltf import default_avatar_path, load_avatar  # noqa: E402
from gazelink.protocol.layout import load_layout  # noqa: E402
from gazelink.sender.camera_config import CameraConfig  # noqa: E402
from gazelink.sender.landmarks import LEFT_EYE_CORNERS, RIGHT_EYE_CORNERS, load_landmarker  # noqa: E402
from gazelink.sender.landmarks.roi import Roi, eye_roi  # noqa: E402
from gazelink.sender.pupil import refine_pupil  # noqa: E402
from tests.support import clips  # noqa: E402

#: As tests/sender/closed_loop.py: camera 12° down at the seated viewer's eyes.
CAMERA = CameraConfig(pitch_deg=12.0)
REST = (0.0, 0.03, 0.65)
YAWS = (0.0, 15.0, -15.0)
POINTS = ((0.05, 0.02), (0.0, 0.0), (-0.12, 0.06))
SEEDS = (0, 1, 2, 3)
#: Crop moves (px across, px down, size factor); (0, 0, 1) is the fresh mesh's crop.
MOVES = tuple(itertools.product((-1.0, 0.0, 1.0), (-2.0, 0.0, 2.0, 4.0), (0.96, 1.0, 1.04)))


def lid_ratio(contour: np.ndarray) -> float:
    c = contour[:16, :2]
    return float(np.abs(c[9:16, 1] - c[1:8, 1]).mean() / np.linalg.norm(c[8] - c[0]))


def measure(path: Path, layout, landmarker) -> dict:
    sim = WebcamSimulator(layout, "a", load_avatar(path), CAMERA, samples=0)
    sides = ((LEFT_EYE_CORNERS, True), (RIGHT_EYE_CORNERS, False))  # the iris model runs mirrored on the left
    rows: dict[float, list[tuple[int, float, float, float]]] = {1.0: [], 0.0: []}
    pupils = shut_eyes = 0
    try:
        for yaw, point, seed in itertools.product(YAWS, POINTS, SEEDS):
            for lids in (1.0, 0.0):
                shot = clips.look_at_screen(sim.site, REST, point, yaw_deg=yaw, openness=(lids, lids),
                                            lighting=Lighting(noise=1.0, seed=seed))
                frame, _ = next(iter(clips.render(sim, [shot])))
                mesh = landmarker.estimate(frame).face.landmarks
                for side, (corners, mirror) in enumerate(sides):
                    base = eye_roi(mesh, corners, landmarker.config.eye_roi_scale)
                    if lids == 0.0:
                        c = mesh[list(corners), :2]
                        shut_eyes += 1
                        pupils += refine_pupil(frame, c, c.mean(axis=0)) is not None
                    for dx, dy, scale in MOVES:
                        roi = Roi((base.center[0] + dx, base.center[1] + dy), base.size * scale, base.angle)
                        eye = landmarker.iris.eye(frame, roi, mirror)
                        rows[lids].append((side, dy, scale, lid_ratio(eye.contour)))
    finally:
        sim.release()
    out: dict = {"pupils_found_in_shut_eyes": pupils, "shut_eyes": shut_eyes}
    for side, name in ((0, "left"), (1, "right")):
        opened = np.median([r for s, _, _, r in rows[1.0] if s == side])
        shut = np.array([(dy, scale, r / opened) for s, dy, scale, r in rows[0.0] if s == side])
        fresh = shut[(shut[:, 0] == 0.0) & (shut[:, 1] == 1.0), 2]
        out[name] = {"open_ratio": round(float(opened), 4),
                     "shut_over_open_fresh_crop": {"mean": round(float(fresh.mean()), 3),
                                                   "max": round(float(fresh.max()), 3)},
                     "shut_over_open_moved_crops": {"mean": round(float(shut[:, 2].mean()), 3),
                                                    "p90": round(float(np.percentile(shut[:, 2], 90)), 3),
                                                    "max": round(float(shut[:, 2].max()), 3)},
                     "mean_by_crop_down_px": {f"{dy:+.0f}": round(float(shut[shut[:, 0] == dy, 2].mean()), 3)
                                              for dy in sorted(set(shut[:, 0]))}}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("avatars", nargs="*", type=Path, help="avatar files (default: the bundled one)")
    ap.add_argument("--out", type=Path, help="write the figures as JSON")
    args = ap.parse_args(argv)
    layout, landmarker = load_layout(), load_landmarker()
    results = {}
    for path in args.avatars or [default_avatar_path()]:
        r = results[str(path)] = measure(path, layout, landmarker)
        print(f"{path}: pupils in shut eyes {r['pupils_found_in_shut_eyes']}/{r['shut_eyes']}")
        for name in ("left", "right"):
            e = r[name]
            f, m = e["shut_over_open_fresh_crop"], e["shut_over_open_moved_crops"]
            print(f"  {name:5} shut/open fresh crop mean {f['mean']:.2f} max {f['max']:.2f}; moved crops mean "
                  f"{m['mean']:.2f} p90 {m['p90']:.2f} max {m['max']:.2f}; by crop down {e['mean_by_crop_down_px']}")
    if args.out:
        args.out.write_text(json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
