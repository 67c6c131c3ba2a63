"""The closed-loop test set: clips of our own avatar rendered by the receiver as site a's webcam sees
it, with known head poses, fixations and blinks (gazelink/clips.py, gazelink/camera_sim.py).

    .venv/bin/python bench/make_test_clips.py --out DIR [--quick]

writes lossless FFV1 .mkv clips, each with a .json truth file, and the calibration target list.
bench/bench_accuracy.py renders the same sets on the fly when given no directory. Sets:

- accuracy: head yaw −35..35°, eye distance from the screen 0.5–1.5 m, three lightings (the
  default key light; dim, warm and from the left; bright, cool and from the right, with sensor
  noise); 8 on-screen targets per condition, a few frames each;
- calibration: the standard nine targets at the rest pose (yaw 0, 0.65 m); and the multi-pose
  calibration: those nine, then five each with the head turned 25° left and right and at 0.5 m
  and 1.0 m (CALIBRATION_POSES);
- rest: 16 other targets at that same pose, per lighting (a calibrated user sitting still);
- blinks: blinks (0.15–0.35 s, 1–2.5 s apart) while the gaze wanders, at three poses;
- snapping: looking at the remote participant's eyes as drawn on this screen, and at points
  10–15 cm away from them, alternating, at five poses.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tests.support import clips
from gazelink.camera_sim import Lighting, WebcamSimulator
from gazelink.protocol.layout import SessionLayout, load_layout
from gazelink.sender.calibration import TargetList, save_targets, standard_grid, with_poses
from gazelink.sender.camera_config import CameraConfig

FPS = 30.0
SITE = "a"
REMOTE = "b"
#: The simulated webcam: 640×480, 60° HFOV, 1 cm above the display's top edge, tilted 12° down
#: towards the seated viewer (whose eyes are ~15 cm below it at 65 cm).
CAMERA = CameraConfig(width=640, height=480, fps=FPS, hfov_deg=60.0, pitch_deg=12.0)
LIGHTINGS = {
    "default": Lighting(noise=1.0),
    "dim-warm-left": Lighting(light_offset=(-0.6, 0.5, 0.2), gain=0.7, gamma=1.15, tint=(0.8, 0.95, 1.1), noise=2.0),
    "bright-cool-right": Lighting(light_offset=(0.8, 0.3, 0.3), gain=1.25, gamma=0.9, tint=(1.1, 1.0, 0.9), noise=3.0),
}
YAWS = (-35.0, -17.5, 0.0, 17.5, 35.0)
DISTANCES = (0.5, 0.75, 1.0, 1.25, 1.5)
REST = (0.0, 0.03, 0.65)  # the seated viewer's eyes, display frame (the layout's default)


@dataclass(frozen=True)
class Clip:
    name: str
    kind: str  # "accuracy", "calibration", "blinks", "snapping"
    shots: list[clips.Shot]
    meta: dict[str, object]


def layout_and_sim(samples: int = 4, layout_name: str | None = None) -> tuple[SessionLayout, WebcamSimulator]:
    from gazelink.models.gltf import load_default_avatar

    layout = load_layout(layout_name)
    return layout, WebcamSimulator(layout, SITE, load_default_avatar(), CAMERA, samples=samples)


#: The head poses of the multi-pose calibration (`gazelink calibrate --poses left,right,near,far`):
#: the eyes' position (display frame) and the head's yaw (positive: turned to the person's left).
CALIBRATION_POSES: dict[str, tuple[tuple[float, float, float], float]] = {
    "left": (REST, 25.0), "right": (REST, -25.0), "near": ((0.0, 0.03, 0.5), 0.0), "far": ((0.0, 0.03, 1.0), 0.0)}


def calibration_targets(poses: tuple[str, ...] = ()) -> TargetList:
    return with_poses(standard_grid(0.60, 0.34, dwell_s=0.8, settle_s=0.3), poses, pause_s=0.5)


def accuracy_clips(layout: SessionLayout, quick: bool = False, frames_each: int = 3) -> list[Clip]:
    site = layout.site(SITE)
    rng = np.random.default_rng(7)
    out = []
    yaws = (-35.0, 0.0, 35.0) if quick else YAWS
    dists = (0.5, 1.0, 1.5) if quick else DISTANCES
    lights = ("default", "bright-cool-right") if quick else tuple(LIGHTINGS)
    for light in lights:
        for yaw in yaws:
            for dist in dists:
                points = np.column_stack([rng.uniform(-0.27, 0.27, 8), rng.uniform(-0.15, 0.15, 8)])
                eye = (rng.uniform(-0.04, 0.04), 0.03 + rng.uniform(-0.03, 0.03), dist)
                shots = clips.fixations(site, eye, points, frames_each, yaw_deg=yaw, lighting=LIGHTINGS[light],
                                        label=light, noise_seed=int(rng.integers(1 << 30)))
                out.append(Clip(f"acc_{light}_yaw{yaw:+.0f}_d{dist:.2f}", "accuracy", shots,
                                {"yaw": yaw, "distance": dist, "lighting": light, "frames_each": frames_each}))
    return out


def rest_clips(layout: SessionLayout) -> list[Clip]:
    """At the pose the user calibrated in (the seated rest pose), 16 new targets per lighting:
    the accuracy a calibrated user has while sitting as they sat for the calibration."""
    site = layout.site(SITE)
    rng = np.random.default_rng(17)
    out = []
    for light in LIGHTINGS:
        points = np.column_stack([rng.uniform(-0.27, 0.27, 16), rng.uniform(-0.15, 0.15, 16)])
        shots = clips.fixations(site, REST, points, 3, lighting=LIGHTINGS[light], label=light,
                                noise_seed=int(rng.integers(1 << 30)))
        out.append(Clip(f"rest_{light}", "rest", shots, {"yaw": 0.0, "distance": REST[2], "lighting": light,
                                                         "frames_each": 3}))
    return out


def calibration_clip(layout: SessionLayout, poses: tuple[str, ...] = ()) -> Clip:
    """The calibration at the rest pose, then five targets in each of `poses` (CALIBRATION_POSES)."""
    site = layout.site(SITE)
    shots = clips.calibration_clip(site, calibration_targets(poses), FPS, REST, lighting=LIGHTINGS["default"],
                                   poses={p: CALIBRATION_POSES[p] for p in poses})
    name = "calibration" + "".join(f"_{p}" for p in poses)
    return Clip(name, "calibration", shots, {"yaw": 0.0, "distance": REST[2], "poses": list(poses)})


def blink_clips(layout: SessionLayout, quick: bool = False) -> list[Clip]:
    site = layout.site(SITE)
    out = []
    poses = ((0.0, 0.65), (25.0, 0.9), (-25.0, 1.2))
    for k, (yaw, dist) in enumerate(poses[:2] if quick else poses):
        rng = np.random.default_rng(100 + k)
        shots, truth = clips.blink_clip(site, (0.0, 0.03, dist), 150 if quick else 300, FPS, rng, yaw_deg=yaw,
                                        lighting=LIGHTINGS["default"])
        out.append(Clip(f"blinks_yaw{yaw:+.0f}_d{dist:.2f}", "blinks", shots,
                        {"yaw": yaw, "distance": dist, "blinks": truth}))
    return out


def remote_on_screen(layout: SessionLayout, eye_display: tuple[float, float, float],
                     remote: str = REMOTE) -> np.ndarray:
    """Where the remote participant's eye midpoint is drawn on site a's screen for this viewer."""
    from gazelink.sender.room_hit import on_screen_point, to_display

    p = to_display(layout.site(SITE), np.asarray(layout.site(remote).seat.eyes))
    s = on_screen_point(np.asarray(eye_display), p)
    assert s is not None
    return np.asarray(s)


def snapping_clips(layout: SessionLayout, quick: bool = False, frames_each: int = 15) -> list[Clip]:
    site = layout.site(SITE)
    remote_eyes = tuple(float(v) for v in layout.site(REMOTE).seat.eyes)
    rng = np.random.default_rng(11)
    poses = ((0.0, 0.65), (20.0, 0.7), (-20.0, 0.6), (30.0, 0.9), (-10.0, 1.1))
    out = []
    for yaw, dist in poses[:2] if quick else poses:
        eye = (rng.uniform(-0.03, 0.03), 0.03 + rng.uniform(-0.02, 0.02), dist)
        drawn = remote_on_screen(layout, eye)
        shots: list[clips.Shot] = []
        for _ in range(3 if quick else 4):
            for _ in range(frames_each):  # at the remote participant's eyes
                shots.append(clips.Shot(eye, yaw_deg=yaw, fixation=remote_eyes,  # type: ignore[arg-type]
                                        screen_target=(float(drawn[0]), float(drawn[1])), target=REMOTE,
                                        lighting=Lighting(noise=1.0, seed=len(shots)), label="at"))
            ang = rng.uniform(0, 2 * math.pi)
            r = rng.uniform(0.10, 0.15)
            away = drawn + r * np.array([math.cos(ang), math.sin(ang)])
            away = np.clip(away, (-0.28, -0.16), (0.28, 0.16))
            if np.linalg.norm(away - drawn) < 0.10:  # clipped at the screen's edge: go the other way
                away = drawn - r * np.array([math.cos(ang), math.sin(ang)])
            for _ in range(frames_each):
                shots.append(clips.look_at_screen(site, eye, away, yaw_deg=yaw, label="away",
                                                  lighting=Lighting(noise=1.0, seed=len(shots))))
        out.append(Clip(f"snap_yaw{yaw:+.0f}_d{dist:.2f}", "snapping", shots,
                        {"yaw": yaw, "distance": dist, "drawn": drawn.tolist(), "frames_each": frames_each}))
    return out


def head_turn_deg(eye_display: tuple[float, float, float], point: np.ndarray) -> tuple[float, float]:
    """(yaw, pitch) that turn a head at `eye_display` to face the on-screen `point` (yaw positive
    towards the person's left, i.e. the display's -x; pitch positive chin up)."""
    dx, dy, dz = point[0] - eye_display[0], point[1] - eye_display[1], eye_display[2]
    return math.degrees(math.atan2(-dx, dz)), math.degrees(math.atan2(dy, math.hypot(dx, dz)))


def away_point(drawn: np.ndarray, rng: np.random.Generator, half: tuple[float, float]) -> np.ndarray:
    """A point 10–15 cm from `drawn`, on a screen of half-size `half` (1 cm in from its edge)."""
    lim = np.asarray(half) - 0.01
    for _ in range(100):
        ang, r = rng.uniform(0, 2 * math.pi), rng.uniform(0.10, 0.15)
        away = drawn + r * np.array([math.cos(ang), math.sin(ang)])
        if np.all(np.abs(away) <= lim):
            return away
    raise ValueError(f"no point 10-15 cm from {drawn} on the screen")


def turn_snapping_clips(layout: SessionLayout, frames_each: int = 15, cycles: int = 4,
                        shares: tuple[float, ...] = (1.0, 0.5, 0.0)) -> list[Clip]:
    """Snapping at the head turns the layout implies: for each remote site, the seated viewer
    turns their head by each share of the turn that faces that remote's eyes as drawn on this
    screen (1: the head faces them; 0.5: half, the eyes do the rest; 0: the eyes alone), then
    looks at those eyes and at points 10–15 cm from them, alternating."""
    site = layout.site(SITE)
    eye = (0.0, site.display.drop, site.display.distance)  # the seated viewer (the layout's default)
    half = (site.display.width / 2, site.display.height / 2)
    rng = np.random.default_rng(13)
    out = []
    for remote in [s for s in layout.site_ids() if s != SITE]:
        drawn = remote_on_screen(layout, eye, remote)
        remote_eyes = tuple(float(v) for v in layout.site(remote).seat.eyes)
        full_yaw, full_pitch = head_turn_deg(eye, drawn)
        for share in shares:
            yaw, pitch = full_yaw * share + 0.0, full_pitch * share + 0.0  # + 0.0: no -0
            shots: list[clips.Shot] = []
            for _ in range(cycles):
                for _ in range(frames_each):
                    shots.append(clips.Shot(eye, yaw_deg=yaw, pitch_deg=pitch, fixation=remote_eyes,  # type: ignore[arg-type]
                                            screen_target=(float(drawn[0]), float(drawn[1])), target=remote,
                                            lighting=Lighting(noise=1.0, seed=len(shots)), label="at"))
                away = away_point(drawn, rng, half)
                for _ in range(frames_each):
                    shots.append(clips.look_at_screen(site, eye, away, yaw_deg=yaw, pitch_deg=pitch, label="away",
                                                      lighting=Lighting(noise=1.0, seed=len(shots))))
            out.append(Clip(f"turn_{remote}_{share:.1f}", "snapping", shots,
                            {"remote": remote, "turn_share": share, "yaw": round(yaw, 2), "pitch": round(pitch, 2),
                             "full_turn_deg": [round(full_yaw, 2), round(full_pitch, 2)],
                             "drawn": drawn.tolist(), "frames_each": frames_each}))
    return out


def all_clips(layout: SessionLayout, quick: bool = False) -> list[Clip]:
    return ([calibration_clip(layout), calibration_clip(layout, tuple(CALIBRATION_POSES))] + rest_clips(layout)
            + accuracy_clips(layout, quick) + blink_clips(layout, quick) + snapping_clips(layout, quick))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--quick", action="store_true", help="a smaller set")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    layout, sim = layout_and_sim()
    save_targets(args.out / "calibration_targets.toml", calibration_targets())
    save_targets(args.out / "calibration_poses_targets.toml", calibration_targets(tuple(CALIBRATION_POSES)))
    for clip in all_clips(layout, args.quick):
        path = clips.write_clip(args.out / f"{clip.name}.mkv", sim, clip.shots, FPS)
        print(f"{path} ({len(clip.shots)} frames)")
    sim.release()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
