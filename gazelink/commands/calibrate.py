"""`gazelink calibrate`: fit a per-user gaze correction and save it as a profile for `send --profile`.

Two ways to get the samples, one fit (sender.calibration):

- live: `gazelink calibrate --camera 0 --out me.toml` opens a window on the sender's screen
  (make it cover the screen: `--window-size`), shows the nine targets one after another and
  estimates the gaze from the camera while they are shown; `--poses left,right,near,far` then
  asks (in the terminal) for each of those head poses in turn and shows five targets in each;
- recorded: `gazelink calibrate --video calib.mkv --targets targets.toml --out me.toml` runs the
  estimator over a recorded calibration video whose target list says where each target was and
  when (seconds from the video's first frame) — what the tests use. `--write-targets FILE`
  writes the standard nine-point list (for recording such a video with another tool).

Per target, the uncalibrated on-screen gaze points from `settle` after it appeared until it went
are reduced to their median; the (estimated, true) pairs fit the correction (model and ridge by
leave-one-out error). The profile records the viewer's median distance from the screen and head
turn, so its errors read in degrees; each further pose gets its own correction at the pose
measured while its targets were shown, and the estimator blends them by how near it is to each.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gazelink.protocol.layout import SessionLayout, Site, load_layout
from gazelink.commands.common import Fatal, add_verbosity, configure_logging, env_default, log_effective, run_command
from gazelink.sender.calibration import (
    POSE_INSTRUCTIONS,
    Collector,
    TargetList,
    fit_profile,
    load_targets,
    save_profile,
    save_targets,
    standard_grid,
    with_poses,
)
from gazelink.sender.camera_config import CameraConfig, load_camera_config

if TYPE_CHECKING:  # the models load only for a calibration run
    from gazelink.sender.estimator import GazeEstimator

log = logging.getLogger("gazelink.calibrate")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gazelink calibrate", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--site", default=env_default("SITE", "a"), help="this site's id (env GAZELINK_SITE)")
    p.add_argument("--layout", default=env_default("LAYOUT", None), help="session layout TOML (default: bundled)")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--camera", metavar="INDEX|PATH", help="calibrate live: a window shows the targets")
    src.add_argument("--video", metavar="FILE", help="a recorded calibration video (needs --targets)")
    src.add_argument("--write-targets", metavar="FILE", help="write the standard 9-point target list and exit")
    p.add_argument("--targets", metavar="FILE", help="the target list of --video (TOML, gazelink-targets)")
    p.add_argument("--poses", default="", metavar="LIST",
                   help="after the nine targets, five more in each of these head poses, e.g. left,right,near,far "
                        "(each gets its own correction, used near that pose; live and --write-targets)")
    p.add_argument("--out", metavar="FILE", help="where to write the profile")
    p.add_argument("--force", action="store_true", help="overwrite an existing profile")
    p.add_argument("--user", default=env_default("USER_NAME", "participant"), help="whose profile this is")
    p.add_argument("--dwell", type=float, default=2.0, help="seconds each target is shown (live)")
    p.add_argument("--settle", type=float, default=0.6, help="seconds ignored after a target appears")
    p.add_argument("--window-size", default="1280x720", metavar="WxH", help="the target window (live)")
    p.add_argument("--backend", default=env_default("BACKEND", "auto"), help="inference engine for the face models")
    p.add_argument("--model-dir", default=env_default("MODEL_DIR", None),
                   help="read the face model files from this folder (default: the installed ones)")
    p.add_argument("--report", metavar="FILE", help="write the fit's per-target figures as JSON")
    add_verbosity(p)
    return p


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise Fatal(f"--window-size: expected WIDTHxHEIGHT, got {text!r}") from None
    if not (64 <= w <= 8192 and 64 <= h <= 8192):
        raise Fatal(f"--window-size: {w}x{h} is not a usable window")
    return w, h


def _estimator(args: argparse.Namespace, layout: SessionLayout, site: Site, camera: CameraConfig) -> GazeEstimator:
    from gazelink.sender.estimator import GazeEstimator
    from gazelink.sender.landmarks import load_landmarker

    model_dir = Path(args.model_dir) if args.model_dir else None
    return GazeEstimator(load_landmarker(args.backend, model_dir=model_dir), camera, layout, site.id)


def from_video(args: argparse.Namespace, layout: SessionLayout, site: Site, camera: CameraConfig,
               targets: TargetList) -> tuple[Collector, int]:
    from gazelink.sender.capture import VideoCapture

    video = VideoCapture(args.video, realtime=False, start_ns=0)
    try:
        estimator = _estimator(args, layout, site, camera.for_frame(video.width, video.height))
        samples = Collector()
        while (got := video.read()) is not None:
            samples.add(got.t_ns, estimator.process(got.frame, got.t_ns))
    finally:
        video.close()
    return samples, 0


def live(args: argparse.Namespace, layout: SessionLayout, site: Site, camera: CameraConfig,
         targets: TargetList, clock: Callable[[], int] = time.monotonic_ns) -> tuple[Collector, int]:
    """Show the targets in a window while estimating the gaze from the camera."""
    from gazelink.models.geometry import uv_sphere
    from gazelink.receiver.render import Renderer, create_current_context
    from gazelink.receiver.scene import DrawItem, rigid
    from gazelink.receiver.viewpoint import Screen, off_axis_projection
    from gazelink.receiver.window import Window, WindowUnavailable
    from gazelink.sender.capture import CameraCapture, parse_camera

    width, height = _size(args.window_size)
    cap = CameraCapture(parse_camera(args.camera), camera.width, camera.height, camera.fps, clock=clock)
    try:
        estimator = _estimator(args, layout, site, camera.for_frame(cap.width, cap.height))
        try:
            window = Window(width, height, "gazelink calibrate — look at each dot")
        except WindowUnavailable as exc:
            raise Fatal(str(exc)) from None
        try:
            marker = uv_sphere(0.008, 10, 16)
            marker = replace(marker, colors=np.tile(np.array([[0.95, 0.2, 0.15]], np.float32),
                                                     (len(marker.positions), 1)))
            renderer = Renderer(width, height, {"dot": marker}, ctx=create_current_context())
            centre, rot = site.display_pose()
            screen = Screen(site.display.width, site.display.height, centre, rot)
            eye = site.default_viewer_eye()
            proj, view = off_axis_projection(screen, eye)
            eye_room = centre + rot @ eye
            samples = Collector()
            end_s = max(t.end_s for t in targets.targets)
            announced = {""}
            start = clock()
            print("look at each red dot until it moves")
            while not window.closed:
                t_s = (clock() - start) / 1e9
                if t_s >= end_s:
                    break
                current = next((tg for tg in targets.targets if tg.start_s <= t_s < tg.end_s), None)
                coming = next((tg for tg in targets.targets if tg.end_s > t_s), None)
                if coming is not None and coming.pose not in announced:
                    announced.add(coming.pose)
                    print(f"now {POSE_INSTRUCTIONS.get(coming.pose, 'hold your head in pose ' + repr(coming.pose))}")
                items = []
                if current is not None:
                    # on the screen plane, so it lands on the same pixel from any eye position
                    items.append(DrawItem("dot", rigid(rot, centre + rot @ np.array([current.x, current.y, 0.0]))))
                renderer.render(items, proj, view, eye_room)
                renderer.blit_to_screen()
                window.present()
                got = cap.read()
                if got is not None:
                    samples.add(got.t_ns, estimator.process(got.frame, got.t_ns))
        finally:
            window.close()
    finally:
        cap.close()
    return samples, start


def _run(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args.verbose, args.quiet)
    layout = load_layout(args.layout)
    site = layout.site(args.site)
    display = site.display
    poses = tuple(p.strip() for p in args.poses.split(",") if p.strip())
    if not 0 <= args.settle < args.dwell <= 60:  # NaN fails too
        raise Fatal(f"--dwell {args.dwell:g} / --settle {args.settle:g}: expected 0 <= settle < dwell <= 60 seconds")
    grid = standard_grid(display.width, display.height, dwell_s=args.dwell, settle_s=args.settle)
    try:
        grid = with_poses(grid, poses)
    except ValueError as exc:  # with_poses says which label is wrong
        raise Fatal(f"--poses: {exc}") from None
    if args.write_targets:
        save_targets(args.write_targets, grid)
        print(f"wrote {args.write_targets}: {len(grid.targets)} targets, {args.dwell:g} s each")
        return 0
    if args.camera is None and args.video is None:
        raise Fatal("say where the face comes from: --camera INDEX|PATH (live) or --video FILE --targets FILE")
    if args.out is None:
        raise Fatal("--out FILE: where to write the profile")
    out = Path(args.out)
    if out.exists() and not args.force:
        raise Fatal(f"{out}: exists already (use --force to overwrite)")
    if args.video and not args.targets:
        raise Fatal("--video needs --targets FILE: where each target was and when")
    camera = load_camera_config(args.layout, site.id)
    if args.video:
        targets = load_targets(args.targets)
    else:
        targets = grid
    if abs(targets.display_width - display.width) > 1e-3 or abs(targets.display_height - display.height) > 1e-3:
        log.warning("the target list is for a %.3f × %.3f m display; site %s's is %.3f × %.3f m",
                    targets.display_width, targets.display_height, site.id, display.width, display.height)
    log_effective("calibrate", {"site": site.id, "layout": layout.source,
                                "source": args.video or f"camera {args.camera}", "targets": len(targets.targets),
                                "out": out, "user": args.user})
    samples, origin = (from_video(args, layout, site, camera, targets) if args.video
                       else live(args, layout, site, camera, targets))
    profile, report = fit_profile(targets, samples, origin, args.user, site)
    save_profile(out, profile)
    if args.report:
        Path(args.report).write_text(json.dumps(report, indent=2))
    before = np.median(report["error_before_deg"])
    after = np.median(report["error_after_deg"])
    print(f"wrote {out}: {profile.correction.model.value} correction from {report['targets_used']} targets; "
          f"median error {before:.1f}° → {after:.1f}° (leave-one-out {report['loo_rms_deg']:.1f}° RMS) "
          f"at {profile.viewer_distance:.2f} m")
    for pose in report["poses"]:
        print(f"  pose {pose['pose']}: {pose['model']} correction from {pose['targets_used']} targets at "
              f"{pose['distance_m']:.2f} m, head turned {pose['yaw_deg']:+.0f}°; median error "
              f"{np.median(pose['error_before_deg']):.1f}° → {np.median(pose['error_after_deg']):.1f}°")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(_run, argv)
