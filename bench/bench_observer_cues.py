"""Which part of the default avatar moves the model observer's reading: the observer (gazelink study
observe's `eyes` estimator) calibrated and judged on variants of the default avatar that differ
in one cue each — the torso, the neck, the lids' shading — as tests/gazelink/test_study_observer.py
runs it (1920×1080 on a 0.60 × 0.34 m display, two looks, seed 5).

    .venv/bin/python bench/bench_observer_cues.py [--variants old,new,...] [--out FILE]

Per variant: each eye's fit residual, how many calibration frames saw it at each head turn, the
trust the observer gives it at each turn (σ, degrees: lower = trusted more) and at 35°, and per trial
the judgement's error (estimate − truth, cm) with each look's per-eye face-plane points. The older
shapes (`old_torso`, `old_neck`, radial lid normals) are those of the avatar before session 8.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_io import write_result  # noqa: E402

import gazelink.models.avatar as avatar  # noqa: E402
import gazelink.study.eyes as eyes  # noqa: E402
from gazelink.models.geometry import Mesh, ellipsoid, grid_indices, smooth_normals  # noqa: E402
from gazelink.models.gltf import avatar_to_glb  # noqa: E402
from gazelink.study.design import Trial, condition_named  # noqa: E402
from gazelink.study.observer import CALIBRATION_YAWS_DEG, ModelObserver, ObserverConfig  # noqa: E402
from gazelink.study.scene import StudyDisplay  # noqa: E402

TRIALS = (("70cm-35deg", -4.0), ("70cm-35deg", 0.0), ("70cm-35deg", 2.0), ("70cm-35deg", 4.0),
          ("70cm-35deg", 8.0), ("70cm", 0.0), ("70cm", 12.0), ("150cm", -4.0))


def old_torso() -> Mesh:
    """The torso before session 8: an ellipsoid under the head."""
    return ellipsoid((0.0, -0.340, -0.090), (0.210, 0.160, 0.110), avatar.SHIRT, 10, 16)


def old_neck() -> Mesh:
    """The neck before session 8: longer and wider, into the ellipsoid."""
    rows, cols = 6, 24
    y = np.linspace(-0.04, -0.26, rows + 1)[:, None]
    phi = np.linspace(-math.pi, math.pi, cols + 1)[None, :]
    r = 1.0 + 0.10 * ((y + 0.04) / -0.22) ** 2
    pts = np.stack(np.broadcast_arrays(0.054 * r * np.sin(phi), y + 0 * phi, -0.074 + 0.050 * r * np.cos(phi)), -1)
    idx = grid_indices(rows, cols)
    return Mesh.build(pts.reshape(-1, 3), smooth_normals(pts.reshape(-1, 3), idx), avatar.SKIN, idx)


@dataclass(frozen=True)
class Variant:
    torso: Callable[[], Mesh]
    neck: Callable[[], Mesh]
    lash_lift: float  # 0: the lash line shaded as the lid's shell (before session 8)
    lower_lid_lift: float  # 0: the lower lid shaded as the underside of a sphere


NEW = Variant(avatar.torso, avatar.neck, avatar.LASH_LIFT, avatar.LOWER_LID_LIFT)
OLD = Variant(old_torso, old_neck, 0.0, 0.0)
VARIANTS = {
    "old": OLD,
    "new": NEW,
    "new_body_old_lids": replace(NEW, lash_lift=0.0, lower_lid_lift=0.0),
    "old_body_new_lids": replace(OLD, lash_lift=NEW.lash_lift, lower_lid_lift=NEW.lower_lid_lift),
    "new_lash_only": replace(OLD, lash_lift=NEW.lash_lift),
    "new_lower_lid_only": replace(OLD, lower_lid_lift=NEW.lower_lid_lift),
}


@contextmanager
def parts(v: Variant) -> Iterator[None]:
    """The generator's parts swapped for this variant's while the avatar is built (a bench only)."""
    saved = (avatar.torso, avatar.neck, avatar.LASH_LIFT, avatar.LOWER_LID_LIFT)
    avatar.torso, avatar.neck, avatar.LASH_LIFT, avatar.LOWER_LID_LIFT = v.torso, v.neck, v.lash_lift, v.lower_lid_lift
    try:
        yield
    finally:
        avatar.torso, avatar.neck, avatar.LASH_LIFT, avatar.LOWER_LID_LIFT = saved


def _cm(p: np.ndarray | None) -> list[float] | None:
    return None if p is None else [round(float(x) * 100, 2) for x in p]


def measure(name: str, path: Path) -> dict[str, Any]:
    obs = ModelObserver(StudyDisplay(0.60, 0.34, 1920, 1080), ObserverConfig(looks=2), seed=5, avatar=str(path))
    looks: list[list[list[float] | None]] = []
    seen = {yaw: [0, 0] for yaw in CALIBRATION_YAWS_DEG}
    real_hit, real_calibrate = eyes.gaze_hit, eyes.calibrate

    def gaze_hit(look: eyes.Look, model: eyes.FaceModel,
                 k: np.ndarray) -> tuple[np.ndarray | None, list[np.ndarray | None]]:
        point, hits = real_hit(look, model, k)
        looks.append([_cm(h) for h in hits])
        return point, hits

    def calibrate(samples: Sequence[eyes.CalibrationSample]) -> eyes.FaceModel:
        for s in samples:  # each frame's head turn: the calibration's turn nearest its true one
            turn = math.degrees(eyes.horizontal_angle(s.head_forward))
            yaw = min(CALIBRATION_YAWS_DEG, key=lambda y: abs(y - turn))
            for i in range(2):
                seen[yaw][i] += s.look.eyes[i] is not None
        return real_calibrate(samples)

    eyes.gaze_hit, eyes.calibrate = gaze_hit, calibrate
    try:
        start = time.monotonic()
        fm = obs.calibrate()
        calib_s = time.monotonic() - start
        trials = []
        for cond, offset in TRIALS:
            looks.clear()
            j = obs.judge(Trial(0, condition_named(cond), offset, 1), blinks_s=())
            err = None if j.estimate is None else [round((j.estimate[0] - j.truth[0]) * 100, 2),
                                                   round((j.estimate[1] - j.truth[1]) * 100, 2)]
            trials.append({"condition": cond, "offset_cm": offset, "error_cm": err, "looks_per_eye_cm": list(looks)})
            print(f"{name:>20} {cond:>10} {offset:+5.1f} cm: error {err} cm; per look (right, left eye): {looks}",
                  flush=True)
    finally:
        eyes.gaze_hit, eyes.calibrate = real_hit, real_calibrate
        obs.close()
    assert fm is not None
    out = {"calibration_s": round(calib_s, 1), "residual_deg": [round(r, 3) for r in fm.residual_deg],
           "kept": list(fm.kept),
           "seen_per_turn": {f"{yaw:g}": v for yaw, v in seen.items()},
           "sigma_deg": [dict(zip((f"{t:g}" for t in e.sigma_theta_deg), (round(s, 2) for s in e.sigma_deg),
                                  strict=True)) for e in fm.eyes],
           "sigma_at_35_deg": [round(e.sigma_at(math.radians(35)), 2) for e in fm.eyes],
           "trials": trials}
    print(f"{name:>20}: σ at 35° {out['sigma_at_35_deg']} (right, left eye); left eye seen per turn "
          f"{[v[1] for v in seen.values()]}", flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--variants", default=",".join(VARIANTS), help=f"comma-separated, of {', '.join(VARIANTS)}")
    p.add_argument("--out", type=Path, default=Path("bench/results/observer_cues.json"))
    p.add_argument("--keep", type=Path, default=None, help="a folder to keep each variant's .glb in")
    args = p.parse_args(argv)
    import tempfile

    results: dict[str, Any] = {"trials": [list(t) for t in TRIALS], "variants": {}}
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        for name in args.variants.split(","):
            path = folder / f"{name}.glb"
            with parts(VARIANTS[name]):
                path.write_bytes(avatar_to_glb(avatar.build_default_avatar()))
            results["variants"][name] = measure(name, path)
    write_result(args.out, results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
