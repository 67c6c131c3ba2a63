"""Where the calibration's leave-one-out error (the snapping radius's source) comes from: the
nine-target rest calibration (make_test_clips.calibration_clip) fitted by gazelink calibrate's
own code, per eye model, and each target's leave-one-out residual — the chosen correction (same
model and ridge) refitted on the other eight and applied to it.

    .venv/bin/python bench/bench_calibration_loo.py [--layout three-sites] [--out FILE.json]

Reports per model: the chosen correction, its LOO RMS (degrees at the viewer's distance), and per
target (display x, y in metres) the raw error and the LOO residual (cm, display x right, y up).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import bench_accuracy  # noqa: E402
import bench_io  # noqa: E402
import make_test_clips as sets  # noqa: E402

from gazelink import machine  # noqa: E402
from gazelink.sender.calibration import Model  # noqa: E402
from gazelink.sender.calibration.fit import fit_correction, metres_to_degrees  # noqa: E402
from gazelink.sender.estimator import EstimatorConfig, GazeEstimator  # noqa: E402
from gazelink.sender.gaze import LID_MODEL, EyeModel  # noqa: E402
from gazelink.sender.landmarks import LandmarkConfig, load_landmarker  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--layout", default="three-sites")
    ap.add_argument("--out", type=Path, default=Path("bench/results/calibration_loo.json"))
    args = ap.parse_args(argv)
    layout, sim = sets.layout_and_sim(layout_name=args.layout)
    landmarker = load_landmarker("auto", LandmarkConfig(), precision="int8")
    doc: dict[str, object] = {"machine": machine.describe(), "layout": layout.source, "how": __doc__}
    for name, eye in (("default", EyeModel()), ("lid", LID_MODEL)):
        def estimator(profile=None, eye=eye) -> GazeEstimator:
            return GazeEstimator(landmarker, sets.CAMERA, layout, sets.SITE, profile, EstimatorConfig(eye=eye))

        profile, report = bench_accuracy.calibrate(layout, sim, estimator, (), "offset,affine,poly2")
        c = profile.correction
        est, true = np.asarray(report["estimated"]), np.asarray(report["true"])
        rows = []
        for i in range(len(est)):
            keep = np.arange(len(est)) != i
            # the same model and ridge, fitted without this target
            alone = fit_correction(est[keep], true[keep], c.scale, (Model(c.model),), (c.ridge,))
            rows.append({"target": true[i].round(3).tolist(),
                         "raw_error_cm": ((est[i] - true[i]) * 100).round(1).tolist(),
                         "loo_residual_cm": ((alone.apply(est[i]) - true[i]) * 100).round(1).tolist()})
            print(f"  {name:8s} target ({true[i][0]:+.2f}, {true[i][1]:+.2f}): raw {rows[-1]['raw_error_cm']} cm, "
                  f"LOO residual {rows[-1]['loo_residual_cm']} cm", flush=True)
        doc[name] = {"model": c.model.value, "ridge": c.ridge,
                     "loo_rms_deg": float(metres_to_degrees(c.loo_rms_m, profile.viewer_distance)), "targets": rows}
    sim.release()
    bench_io.write_result(args.out, doc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
