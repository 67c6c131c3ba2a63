"""`gazelink send`: publish one participant's gaze, blinks and head pose."""

from __future__ import annotations

import argparse
import json
import logging
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from gazelink.protocol import codec
from gazelink.protocol.layout import LayoutError, SessionLayout, load_layout
from gazelink.protocol.recording import RecordingError
from gazelink.commands.common import (Fatal, StopFlag, add_verbosity, configure_logging,
                                      env_default, log_effective, run_command)
from gazelink.commands.keys import add_security_options
from gazelink.commands.ready import ReadyFile, add_ready_option
from gazelink.protocol.transport import any_port, clock_endpoint_for
from gazelink.security import site_security
from gazelink.sender.loop import SenderLoop, SenderLoopConfig
from gazelink.sender.pipeline import PipelinedSource
from gazelink.sender.sources import EstimatorSource, HidSource, ReplaySource, Source, SyntheticSource
from gazelink.commands.options import check_outputs, endpoint, env, number, seconds, speed, whole
from gazelink.sender.synthetic import ScriptedParticipant

#: `--precision`'s choices: int8 (the default), f32, bf16 (sender.inference)
PRECISIONS = ("int8", "f32", "bf16")

log = logging.getLogger("gazelink.send")
#: The iris model's warm-up lead (docs/sender.md, "Camera frame to rendered frame"): long enough
#: for the throw-away run (~3 ms on these 2-core VMs) to be done when the frame arrives.
DEFAULT_WARM_UP_MS = 4.0
MAX_WARM_UP_MS = 30.0


RATE = number(1.0, 1000.0)
SEED = whole(0, 2**32 - 1)


def add_source_options(p: argparse.ArgumentParser) -> None:
    """Where the gaze comes from (camera, video, HID, Pupil, LSL, replay, synthetic) and the
    estimator's settings: `send` and `join` take the same."""
    src = p.add_mutually_exclusive_group()
    src.add_argument("--synthetic", action="store_true", help="a scripted participant (default)")
    src.add_argument("--replay", metavar="FILE", help="replay gaze from a recording, original timing")
    src.add_argument("--camera", metavar="INDEX|PATH", help="estimate gaze live from a webcam")
    src.add_argument("--video", metavar="FILE", help="estimate gaze from a video file (frame-exact)")
    src.add_argument("--hid", nargs="?", const="auto", metavar="SELECTOR",
                     help="a HID eye tracker (usage page 0x12): auto, VVVV:PPPP or a device path")
    src.add_argument("--pupil", metavar="ENDPOINT", help="Pupil Core via Pupil Remote, e.g. tcp://127.0.0.1:50020")
    src.add_argument("--lsl", metavar="NAME_OR_TYPE", help="an LSL gaze stream, by name or type (docs/interop.md)")
    p.add_argument("--pupil-surface", default="display",
                   help="--pupil: the Pupil surface defined on the display ('none': gaze norm_pos as is)")
    p.add_argument("--lsl-map", metavar="FILE.toml", default=None,
                   help="--lsl: which channels hold the gaze point and validity (default x=0, y=1, normalized)")
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--realtime", dest="fast", action="store_false", default=False,
                      help="play --video at its own frame rate (default)")
    pace.add_argument("--fast", dest="fast", action="store_true",
                      help="process --video as fast as possible (frames keep the video's timeline)")
    p.add_argument("--profile", default=env_default("PROFILE", None),
                   help="a calibration profile from `gazelink calibrate` (env GAZELINK_PROFILE)")
    p.add_argument("--backend", default=env_default("BACKEND", "auto"),
                   help="inference engine for the face models: auto, onnxruntime or openvino")
    p.add_argument("--precision", default=env_default("PRECISION", "int8"), choices=PRECISIONS,
                   help="OpenVINO inference precision: int8 (the default: the face mesh's and iris model's int8 "
                        "files), f32, or bf16 (faster on CPUs with AVX-512 BF16); env GAZELINK_PRECISION")
    p.add_argument("--landmarks", default=env_default("LANDMARKS", "mesh"), choices=("mesh", "attention"),
                   help="landmark network: mesh (the face mesh, then the iris model per eye; the default) or "
                        "attention (MediaPipe's one-pass attention mesh: mesh and irises in one run, "
                        "bench/bench_networks.py); env GAZELINK_LANDMARKS")
    p.add_argument("--iris-threads", default=env_default("IRIS_THREADS", None), metavar="N",
                   help="threads for the iris model: with 2 (the default where two CPUs are free) "
                        "the two eyes run at once, one thread each, which shortens that stage, the largest")
    p.add_argument("--warm-up-ms", default=env_default("WARM_UP_MS", str(DEFAULT_WARM_UP_MS)), metavar="MS",
                   help="this long before each camera (or real-time video) frame is expected, wake the "
                        f"iris model's threads with a throw-away run (default {DEFAULT_WARM_UP_MS:g}; 0: off): "
                        "a frame that finds them asleep takes ~1-3 ms longer, for ~18 %% of a CPU")
    p.add_argument("--pipeline", default=env_default("PIPELINE", "1"), metavar="1|2",
                   help="1 (the default): each camera frame through the estimator on the loop's thread; 2: a "
                        "second thread reads and starts the next frame (detection, face mesh) while this one "
                        "is finished (irises, gaze): more frames a second where two cores are free, each "
                        "frame's own latency unchanged (docs/sender.md); no --warm-up-ms then")
    p.add_argument("--model-dir", default=env_default("MODEL_DIR", None),
                   help="read the face model files from this folder (default: the installed ones)")
    p.add_argument("--camera-size", default=None, metavar="WxH",
                   help="camera resolution to ask for (default: the layout's [camera], else 640x480)")
    p.add_argument("--camera-fps", type=number(1.0, 1000.0), default=None, help="camera frame rate to ask for")
    p.add_argument("--camera-fov", type=number(above=0.0, hi=179.0), default=None, metavar="DEG",
                   help="the camera's horizontal field of view (default: the layout's, else 60)")
    p.add_argument("--gaze-error-deg", type=number(0.0, 90.0), default=None,
                   help="gaze error to allow for when snapping to a face, without a profile (default 4)")
    p.add_argument("--replay-site", default=None, help="which recorded site to replay")
    p.add_argument("--speed", type=speed, default=1.0, help="replay speed factor")
    p.add_argument("--loop", action="store_true", help="replay in a loop")
    p.add_argument("--rate", type=RATE, default=env("RATE", RATE, 60.0), help="samples per second")
    p.add_argument("--seed", type=SEED, default=env("SEED", SEED, 0))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gazelink send", description=__doc__)
    p.add_argument("--site", default=env_default("SITE", "a"), help="this site's id (env GAZELINK_SITE)")
    p.add_argument("--layout", default=env_default("LAYOUT", None), help="session layout TOML (default: bundled)")
    p.add_argument("--bind", type=endpoint, default=env("BIND", endpoint, "tcp://127.0.0.1:5551"),
                   help="endpoint to publish on (env GAZELINK_BIND); port 0: one the OS chooses, with the "
                        "next one free for the clock (--ready-file says which)")
    p.add_argument("--connect", type=endpoint, default=env("CONNECT", endpoint, None),
                   help="connect to a proxy's XSUB endpoint instead of binding")
    p.add_argument("--clock-bind", type=endpoint, default=env("CLOCK_BIND", endpoint, None),
                   help="clock-sync endpoint (default: publish port + 1)")
    add_ready_option(p)
    add_source_options(p)
    p.add_argument("--duration", type=seconds, default=env("DURATION", seconds, 0.0),
                   help="seconds to run (0: until interrupted)")
    p.add_argument("--stats", default=env_default("STATS", None), help="write a JSON summary here at exit")
    p.add_argument("--record-video", metavar="FILE.mkv", default=None,
                   help="log the camera's frames (lossless FFV1) with their capture times, to re-run "
                        "the estimator offline: `gazelink send --video FILE.mkv` replays them in their timing")
    p.add_argument("--force", action="store_true", help="overwrite existing output files (--stats, --record-video)")
    add_security_options(p)
    add_verbosity(p)
    return p


def _run(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args.verbose, args.quiet)
    if args.profile and not (args.camera is not None or args.video or args.hid or args.pupil or args.lsl):
        raise Fatal("--profile calibrates an estimator: it applies to --camera, --video, --hid, --pupil and --lsl, "
                    "not to the synthetic or replayed participant")
    check_outputs({"--stats": args.stats, "--record-video": args.record_video}, args.force)
    _check_numbers(args)
    layout = load_layout(args.layout)
    site = layout.site(args.site)
    ready = ReadyFile(args.ready_file, "send")
    clock = time.monotonic_ns
    config = SenderLoopConfig.for_site(layout, site.id, publish=args.connect or args.bind,
                                       connect=args.connect is not None, **clock_options(args),
                                       duration_s=max(args.duration, 0.0))
    log_effective("send", {"site": site.id, "layout": layout.source, "publish": config.publish,
                           "clock": config.clock_bind or "publish port + 1", "source": source_name(args),
                           "profile": args.profile or "none", "rate": args.rate,
                           "duration": args.duration or "until stopped",
                           "stats": args.stats, "record_video": args.record_video})
    # before the source: a refused start (no trusted peers) opens no camera
    sec = site_security(args.config_dir, site.id, [config.publish, config.clock_bind or args.bind],
                        insecure=args.insecure)
    source, live, replay = open_source(args, layout, site.id, clock)
    try:
        loop = SenderLoop.open(config, source, clock=clock, sockets=sec)
    except BaseException:
        if live is not None:
            live.close()
        raise
    stop = StopFlag().install()
    with loop, ready:
        ready.announce(loop.listening())
        result = loop.run(lambda: stop.stopped)
    stats = result.as_dict()
    if live is not None:
        stats |= {"frames": live.frames, "lost_frames": live.lost}
        if isinstance(live, EstimatorSource | PipelinedSource):
            stats["warm_ups"] = live.warm_ups
    log.info("sent %s", stats["sent"])
    if args.stats:
        try:
            Path(args.stats).write_text(json.dumps(stats, indent=2))
        except OSError as exc:
            raise Fatal(f"--stats {args.stats}: cannot write ({exc.strerror})") from None
    if replay is not None and replay.stopped_early and not stop.stopped:
        raise Fatal(f"replayed up to the last good record, then stopped: {replay.stopped_early}")
    return 0


def clock_options(args: argparse.Namespace) -> dict[str, object]:
    """Where the clock server binds: --clock-bind; else the port after the one --bind gets
    (bound together, so with port 0 the pair the OS gives is held, never merely checked free).
    Publishing into a hub (--connect), the clock alone takes --bind's port + 1 (any, with 0)."""
    if args.clock_bind:
        return {"clock_bind": args.clock_bind}
    if any_port(args.bind):
        return {"clock_bind": args.bind} if args.connect else {"clock_next_port": True}
    try:
        after = clock_endpoint_for(args.bind)
    except ValueError as exc:
        raise Fatal(f"--bind: {exc} with --clock-bind") from None
    return {"clock_bind": after} if args.connect else {"clock_next_port": True}


def source_name(args: argparse.Namespace) -> str:
    """The source the options ask for, in words (for the effective-settings line)."""
    return (args.replay or (f"camera {args.camera}" if args.camera is not None else None)
            or (f"video {args.video}" + (" (fast)" if args.fast else "") if args.video else None)
            or (f"hid {args.hid}" if args.hid else None) or (f"pupil {args.pupil}" if args.pupil else None)
            or (f"lsl {args.lsl}" if args.lsl else None) or "synthetic")


def open_source(args: argparse.Namespace, layout: SessionLayout, site_id: str, clock: Callable[[], int]
                ) -> tuple[Source, EstimatorSource | PipelinedSource | HidSource | None, ReplaySource | None]:
    """The source the options of `add_source_options` ask for; also as the live pipeline
    (camera, video, HID, Pupil, LSL) or the replay it is, for their own counters."""
    start = clock()
    if args.camera is not None or args.video or args.hid or args.pupil or args.lsl:
        live = build_live_source(args, layout, site_id, clock)
        return live, live, None
    if args.replay:
        replay = ReplaySource(args.replay, start, site_id=args.replay_site, speed=args.speed, loop=args.loop)
        if replay.stopped_early:
            log.warning("recording is damaged; replaying up to the last good record (%s)", replay.stopped_early)
        return replay, None, replay
    return SyntheticSource(ScriptedParticipant(layout, site_id, args.seed), start, args.rate), None, None


def _size(text: str, what: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise Fatal(f"{what}: expected WIDTHxHEIGHT, e.g. 640x480, got {text!r}") from None
    return w, h


def _check_numbers(args: argparse.Namespace) -> None:
    """The options the sources and the estimator's config would refuse, refused here in
    the options' own words (a NaN fails every range)."""
    if not 0 < args.speed <= 1000:
        raise Fatal(f"--speed {args.speed:g}: expected more than 0, at most 1000")
    if args.gaze_error_deg is not None and not 0 <= args.gaze_error_deg <= 45:
        raise Fatal(f"--gaze-error-deg {args.gaze_error_deg:g}: expected 0 to 45 degrees")
    if args.camera_fov is not None and not 10 <= args.camera_fov <= 170:
        raise Fatal(f"--camera-fov {args.camera_fov:g}: expected 10 to 170 degrees")
    if args.camera_fps is not None and not 1 <= args.camera_fps <= 1000:
        raise Fatal(f"--camera-fps {args.camera_fps:g}: expected 1 to 1000 frames per second")
    if args.precision not in PRECISIONS:  # argparse checks --precision, not the environment's default
        raise Fatal(f"GAZELINK_PRECISION={args.precision!r}: expected one of {', '.join(PRECISIONS)}")
    if args.landmarks not in ("mesh", "attention"):  # likewise
        raise Fatal(f"GAZELINK_LANDMARKS={args.landmarks!r}: expected mesh or attention")
    pipeline_stages(args.pipeline)


def pipeline_stages(text: str | int) -> int:
    """--pipeline (or GAZELINK_PIPELINE): 1 or 2."""
    if str(text).strip() not in ("1", "2"):
        raise Fatal(f"--pipeline: expected 1 or 2, got {text!r}")
    return int(text)


def build_live_source(args: argparse.Namespace, layout: SessionLayout, site_id: str,
                      clock: Callable[[], int]) -> EstimatorSource | PipelinedSource | HidSource:
    """The camera, video or HID pipeline the command line asks for (imported here: the
    synthetic and replay sources need none of it)."""
    from dataclasses import replace

    from gazelink.sender.calibration import load_profile
    from gazelink.sender.camera_config import load_camera_config
    from gazelink.sender.capture import CameraCapture, FrameSource, HidGazeCapture, VideoCapture, parse_camera
    from gazelink.sender.estimator import EstimatorConfig, GazeEstimator, HidEstimator

    profile = load_profile(args.profile) if args.profile else None
    config = EstimatorConfig() if args.gaze_error_deg is None else \
        EstimatorConfig(gaze_error_deg=args.gaze_error_deg)
    if args.pupil or args.lsl:
        from gazelink.interop.sources import build_interop_source

        return build_interop_source(args, layout, site_id, clock, profile, config)
    if args.hid:
        from gazelink.sender.hid_reports import ScreenSize

        d = layout.site(site_id).display
        capture = HidGazeCapture.open(args.hid, default_screen=ScreenSize(d.width, d.height), clock=clock)
        return HidSource(capture, HidEstimator(layout, site_id, profile, config), clock)
    camera = load_camera_config(args.layout, site_id)
    # the options given override the camera file
    width, height = _size(args.camera_size, "--camera-size") if args.camera_size else (camera.width, camera.height)
    camera = replace(camera, width=width, height=height, fps=args.camera_fps or camera.fps,
                     hfov_deg=args.camera_fov or camera.hfov_deg)
    from gazelink.sender.inference import native_bf16
    from gazelink.sender.landmarks import LandmarkConfig, load_landmarker
    from gazelink.sender.runtime import settle

    warm_up_ns = round(warm_up_ms(args.warm_up_ms) * 1e6)  # a bad value before any device opens
    two = pipeline_stages(args.pipeline) == 2
    if two:
        warm_up_ns = 0  # PipelinedSource: the loop's thread is busy with the frame before

    frames: FrameSource
    if args.video:
        frames = VideoCapture(args.video, realtime=not args.fast, clock=clock)
    else:
        frames = CameraCapture(parse_camera(args.camera), camera.width, camera.height, camera.fps, clock=clock)
    try:
        landmarker = load_landmarker(args.backend, LandmarkConfig(landmarks=args.landmarks),
                                     model_dir=Path(args.model_dir) if args.model_dir else None,
                                     precision=args.precision, iris_threads=iris_threads(args.iris_threads))
    except BaseException:
        frames.close()
        raise
    if args.precision == "bf16" and not native_bf16():
        log.warning("this CPU has no native bf16 (AVX-512 BF16 or AMX): the models run in f32")
    log.info("landmarks: %s; warm-up %s; %s", landmarker.describe(),
             f"{warm_up_ns / 1e6:g} ms before each frame" if warm_up_ns and not args.fast else "off",
             "two threads (capture, detection and mesh | irises and gaze)" if two else "one thread")
    camera = camera.for_frame(frames.width, frames.height)
    if args.record_video:
        from gazelink.sender.video_log import LoggedCapture, VideoLog

        frames = LoggedCapture(frames, VideoLog(args.record_video, frames.width, frames.height,
                                                camera.fps, force=args.force))
        log.info("logging the camera's frames to %s (FFV1) with their capture times", args.record_video)
    log.info("camera: %d×%d, f = %.1f px, %s", camera.width, camera.height, camera.focal_px()[0],
             "calibrated" if camera.calibrated else f"{camera.hfov_deg:g}° field of view")
    settle()  # start-up is over: keep the heap's pages, freeze start-up's objects out of the collector
    estimator = GazeEstimator(landmarker, camera, layout, site_id, profile, config)
    if two:
        return PipelinedSource(frames, estimator, clock)
    return EstimatorSource(frames, estimator, clock, warm_up_ns=warm_up_ns)


def warm_up_ms(text: str | float) -> float:
    """--warm-up-ms (or GAZELINK_WARM_UP_MS): 0 (off) to MAX_WARM_UP_MS milliseconds."""
    try:
        ms = float(text)
    except (TypeError, ValueError):
        ms = -1.0
    if not 0.0 <= ms <= MAX_WARM_UP_MS:
        raise Fatal(f"--warm-up-ms: expected 0 (off) to {MAX_WARM_UP_MS:g} milliseconds, got {text!r}")
    return ms


def iris_threads(text: str | int | None) -> int:
    """--iris-threads (or GAZELINK_IRIS_THREADS): a positive count, else the default."""
    from gazelink.sender.inference import parallel_threads

    if text is None or text == "":
        return parallel_threads()
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise Fatal(f"--iris-threads: expected a positive number of threads, got {text!r}")
    return n


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(_run, argv, (LayoutError, RecordingError, codec.DecodeError))
