"""`gazelink study run`: the experiment with a person, in a window; ratings with keys 1–5.

The session is a pure state machine (`Presentation`, times in seconds from an injected clock):

    BREAK  at the start of each condition block: the avatar looks above the viewer, the grey cue
           marker shows; the participant sits at the block's distance and presses space.
    REST   the eyes look above the viewer, the participant looks at the grey marker above the
           avatar's head, for `rest_s`.
    TRIAL  the cue: the marker flashes green and goes, the avatar's eyes saccade onto the target;
           a key 1–5 (the paper's levels) ends the trial. Response time = key − cue.

The window loop only feeds it key presses and draws what it says. Each answer goes to the CSV at
once. Esc or q ends the session early (the trials done so far are kept).
"""

from __future__ import annotations

import argparse
import enum
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gazelink.errors import UserError
from gazelink.study.design import Trial
from gazelink.study.options import (PARTICIPANT, add_design_arguments, add_display_arguments, check_new, design,
                                    log_settings, study_display)
from gazelink.study.ratings import LEVELS, Rating, RatingsWriter
from gazelink.study.scene import rest_point, target_point

RATING_KEYS = "12345"


class Phase(enum.Enum):
    BREAK = "break"
    REST = "rest"
    TRIAL = "trial"
    DONE = "done"


@dataclass(frozen=True)
class Timing:
    rest_s: float = 1.5  # eyes above the viewer before the cue
    cue_flash_s: float = 0.3  # how long the marker shows green at the cue

    def __post_init__(self) -> None:
        if not 0.2 <= self.rest_s <= 30:
            raise ValueError("rest must be 0.2 .. 30 s")


class Presentation:
    """Which trial, which phase, since when — and what the participant's keys do."""

    def __init__(self, trials: Sequence[Trial], participant: str, timing: Timing = Timing(),
                 say: Callable[[str], None] = lambda s: None) -> None:
        if not trials:
            raise ValueError("no trials")
        self.trials = list(trials)
        self.participant = participant
        self.timing = timing
        self.say = say
        self.index = 0
        self.phase = Phase.BREAK
        self.since = 0.0
        self._announce_block()

    @property
    def trial(self) -> Trial:
        return self.trials[min(self.index, len(self.trials) - 1)]

    def _announce_block(self) -> None:
        c = self.trial.condition
        turn = f", the avatar's head turned {c.head_yaw_deg:g}° to your right" if c.head_yaw_deg else ""
        self.say(f"block {c.name}: sit with your eyes {c.distance_m * 100:.0f} cm from the screen, level with the "
                 f"avatar's eyes{turn}; look at the grey mark above its head; press space to start")

    def update(self, now: float) -> None:
        if self.phase is Phase.REST and now - self.since >= self.timing.rest_s:
            self.phase, self.since = Phase.TRIAL, now
            self.say(f"trial {self.index + 1}/{len(self.trials)} cue")

    def key(self, key: str, now: float) -> Rating | None:
        """A key press at `now`; returns the trial's rating when it ends one."""
        if self.phase is Phase.BREAK and key == " ":
            self.phase, self.since = Phase.REST, now
            return None
        if self.phase is not Phase.TRIAL or key not in RATING_KEYS:
            return None  # early or stray keys are ignored
        t = self.trial
        rating = Rating(self.participant, t.condition.name, t.offset_cm, t.repetition, int(key), now - self.since)
        self.say(f"trial {self.index + 1}/{len(self.trials)} rating {rating.rating} ({LEVELS[rating.rating]}) "
                 f"in {rating.response_time_s:.2f} s")
        self.index += 1
        if self.index >= len(self.trials):
            self.phase = Phase.DONE
        elif self.trials[self.index].condition != t.condition:
            self.phase = Phase.BREAK
            self._announce_block()
        else:
            self.phase = Phase.REST
        self.since = now
        return rating

    def goal(self) -> np.ndarray:
        c = self.trial.condition
        return target_point(c, self.trial.offset_cm) if self.phase is Phase.TRIAL else rest_point(c)

    def cue(self, now: float) -> str | None:
        if self.phase is Phase.TRIAL:
            return "go" if now - self.since < self.timing.cue_flash_s else None
        return "rest"


class KeyQueue:
    """Key presses from the window, time-stamped when the window's events are polled."""

    def __init__(self, clock: Callable[[], float]) -> None:
        self.clock = clock
        self.pending: list[tuple[str, float]] = []

    def press(self, key: str) -> None:
        """A key from the window: ratings and space are kept, with the time it was seen."""
        if key in RATING_KEYS or key == " ":
            self.pending.append((key, self.clock()))

    def drain(self) -> list[tuple[str, float]]:
        out, self.pending = self.pending, []
        return out


def build_parser() -> argparse.ArgumentParser:
    from gazelink.receiver.stereo import DEFAULT_IPD, MODES

    p = argparse.ArgumentParser(prog="gazelink study run", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--participant", required=True, help="participant id (letters, digits, _ -)")
    p.add_argument("--out", default=None, help="the trials CSV (default gazelink-out/study/<participant>.csv)")
    p.add_argument("--force", action="store_true", help="overwrite an existing CSV")
    add_design_arguments(p)
    add_display_arguments(p, 1280, 720)
    p.add_argument("--stereo", choices=MODES, default="mono", help="2D (mono) or a stereo 3D mode")
    p.add_argument("--ipd", type=float, default=DEFAULT_IPD, help="viewer's interpupillary distance, m (stereo)")
    p.add_argument("--rest", type=float, default=1.5, help="seconds of rest (eyes above you) before each cue")
    p.add_argument("--samples", type=int, default=4, help="MSAA samples (0 = off)")
    p.add_argument("--avatar", default=None, help="a glTF 2.0 (.glb) avatar (default: the bundled one)")
    p.add_argument("--fps", type=float, default=60.0, help="frame rate cap")
    return p


def _say(text: str) -> None:
    print(f"study: {text}", flush=True)


def run(argv: Sequence[str] | None) -> int:
    """`gazelink study run` with these arguments (the caller configures logging)."""
    args = build_parser().parse_args(argv)
    if not PARTICIPANT.fullmatch(args.participant):
        raise UserError(f"--participant {args.participant!r}: use 1-32 letters, digits, _ or -")
    if not 0.04 <= args.ipd <= 0.08:
        raise UserError(f"--ipd {args.ipd} m is not a human interpupillary distance (0.04 .. 0.08)")
    if not 1 <= args.fps <= 240:
        raise UserError("--fps must be 1..240")
    try:
        timing = Timing(rest_s=args.rest)
    except ValueError as exc:
        raise UserError(f"--rest: {exc}") from None
    trials = design(args)
    display = study_display(args)
    out = Path(args.out or f"gazelink-out/study/{args.participant}.csv")
    check_new(out, args.force)
    from gazelink.receiver.window import display_present

    if not display_present():
        raise UserError("study run needs a window and there is no display (DISPLAY / WAYLAND_DISPLAY); "
                    "for a run without people: gazelink study observe")
    log_settings("study run", {"participant": args.participant, "trials": len(trials), "out": out,
                                "display": f"{display.width_m}x{display.height_m} m, {display.width_px}x"
                                           f"{display.height_px} px",
                                "stereo": args.stereo, "seed": args.seed, "rest_s": timing.rest_s})

    from gazelink.study.scene import Stimulus, blink_schedule, study_meshes, viewer_eye
    from gazelink.models.gltf import load_avatar, load_default_avatar
    from gazelink.receiver.render import Renderer, create_current_context
    from gazelink.receiver.stereo import views_for
    from gazelink.receiver.window import Window

    model = load_avatar(args.avatar) if args.avatar else load_default_avatar()
    t0 = time.monotonic()
    clock = lambda: time.monotonic() - t0  # noqa: E731
    keys = KeyQueue(clock)
    window = Window(display.width_px, display.height_px, f"gazelink study — {args.participant}",
                    on_key=keys.press)
    renderer = Renderer(display.width_px, display.height_px, study_meshes(model), samples=args.samples,
                        eye=model.eye, ctx=create_current_context())
    screen = display.screen()
    blinks = blink_schedule(args.seed, 4 * 3600.0)
    stimuli = {}
    print("keys: " + "   ".join(f"{k} = {LEVELS[int(k)]}" for k in "54321") + "   (Esc: stop)", flush=True)
    pres = Presentation(trials, args.participant, timing, _say)
    period = 1.0 / args.fps
    frame = 0
    done = 0
    with RatingsWriter(out) as writer:
        try:
            while pres.phase is not Phase.DONE and not window.closed:
                for key, t in keys.drain():
                    rating = pres.key(key, t)
                    if rating is not None:
                        writer.write(rating)
                        done += 1
                if pres.phase is Phase.DONE:
                    break
                now = clock()
                pres.update(now)
                cond = pres.trial.condition
                if cond.name not in stimuli:
                    stimuli[cond.name] = Stimulus(model, cond, blinks)
                    stimuli[cond.name].skip_blinks_before(now)
                stim = stimuli[cond.name]
                stim.step(now, pres.goal())
                views = views_for(args.stereo, screen, viewer_eye(cond), display.width_px, display.height_px,
                                  frame, args.ipd)
                renderer.render_views(stim.items(now, pres.cue(now), display), views)
                renderer.blit_to_screen()
                window.present()
                frame += 1
                spare = period - (clock() - now)
                if spare > 0:
                    time.sleep(spare)
        finally:
            renderer.release()
            window.close()
    if pres.phase is Phase.DONE:
        _say(f"done: {done} trials -> {out}")
    else:
        _say(f"stopped after {done} of {len(trials)} trials -> {out}")
    return 0
