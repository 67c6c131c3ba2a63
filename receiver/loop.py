"""The receive loop: subscriptions → session → animation → scene → renderer → sinks.

One object runs what `gazelink receive`, `gazelink bench latency` and a coming `gazelink join`
run. Each pass waits for the next frame tick taking in what arrives, advances the avatars,
renders the view from the viewer's eyes, shows it (window) and/or hands it to the sinks (video,
PNGs; a frame per tick, so a video keeps its duration when rendering falls behind), writes the
timeline, prepares the next frame's room, and probes the senders' clocks every
`clock_probe_ns` (after the frame, so a probe's wait for its answer never delays one).

How frames are paced (`RenderMode`): on the --fps tick; on the tick and also as soon as a remote
gaze sample arrives (`--on-arrival`, for a live window); or only when one arrives (the latency
bench: nothing waits for a tick). With `viewer_moved` (a join whose own estimator runs beside
the loop) a tick's frame comes as soon as the viewer's head pose moves within that tick's
period: right after the estimator finished a frame, so drawing never delays the next one.

The viewer's own head: from their sender's HeadPose over a socket (`follow_local`), or — when
sender and receiver share a process — from `viewer_head`, a callable the loop asks once a frame
(`ViewerHeadFeed` is one, fed by the send loop's `on_sent` hook).

Time is injected (`clock`, monotonic ns); the loop waits in the subscriber's poll.
"""

from __future__ import annotations

import enum
import json
import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, TextIO

import numpy as np

from gazelink.models.avatar import AvatarModel
from gazelink.protocol import codec
from gazelink.protocol.layout import SessionLayout
from gazelink.protocol.messages import Body, GazeState, HeadPose, TrackingState
from gazelink.protocol.transport import Clock, ClockClient, Peer, Subscriber
from gazelink.receiver import animation, scene
from gazelink.receiver.keys import Action, action_for, hint
from gazelink.receiver.outputs import FrameSink
from gazelink.receiver.overlay import Overlay
from gazelink.receiver.peer_watch import PeerWatch
from gazelink.receiver.session import Percentiles, Session
from gazelink.receiver.status import SiteStatus, site_status
from gazelink.receiver.stereo import DEFAULT_IPD, MODES, eye_to_room, views_for
from gazelink.receiver.viewpoint import Screen

if TYPE_CHECKING:  # GL is loaded where a loop is opened, once the arguments are good
    from gazelink.receiver.render import Renderer

log = logging.getLogger("gazelink.receive")

LOOKING_AT_DEG = 3.0
#: The keys a receive loop acts on itself (calibrating needs an estimator: gazelink.live_calibration).
LOOP_KEYS = (Action.QUIT, Action.FULLSCREEN, Action.STEREO, Action.OVERLAY)
#: How often the overlay's text is worded anew (a texture upload only when it changed).
STATUS_PERIOD_NS = 500_000_000
#: How many times in a row a site's clock probe gives way to an arriving frame before the next one
#: waits its answer out regardless.
CLOCK_GIVE_WAY = 2


def never() -> bool:
    return False


class RenderMode(enum.Enum):
    TICK = "tick"
    TICK_AND_ARRIVAL = "tick+arrival"
    ARRIVAL = "arrival"


@dataclass(frozen=True)
class ReceiverLoopConfig:
    """What a receive loop needs besides its layout, avatar and outputs. `endpoints`: where
    frames of any site come from (a hub); `peers`: (site, endpoint) of direct senders, each of
    which may deliver only its own site's frames (with security: proving that site's key);
    `clocks`: (site, clock endpoint) pairs to probe; `follow_local`: subscribe to this site's own
    HeadPose too (the viewer's tracked eyes, from their sender: a peer named by this site)."""

    site_id: str
    endpoints: tuple[str, ...] = ()
    clocks: tuple[tuple[str, str], ...] = ()
    peers: tuple[tuple[str, str], ...] = ()
    follow_local: bool = False
    width: int = 640
    height: int = 360
    fps: float = 30.0
    #: MSAA samples; None: auto (`receiver.render.auto_samples`: off on a software rasteriser).
    samples: int | None = 4
    stereo: str = "mono"
    ipd: float = DEFAULT_IPD
    mode: RenderMode = RenderMode.TICK
    #: Seconds to run; 0: until stopped (or the window closes).
    duration_s: float = 0.0
    curve_server_key: bytes | None = None
    clock_probe_ns: int = 250_000_000
    #: How long one arrival-mode wait lasts before the clocks are looked after again.
    arrival_poll_ms: int = 5
    #: Draw the status overlay (receiver.overlay) from the start; a key toggles it in a window.
    overlay: bool = False

    def __post_init__(self) -> None:
        if not self.endpoints and not self.peers:
            raise ValueError("nothing to receive from: no endpoints")
        if not (16 <= self.width <= 7680 and 16 <= self.height <= 4320):
            raise ValueError(f"size {self.width}x{self.height} out of range")
        if not 1 <= self.fps <= 240:
            raise ValueError("fps must be 1..240")
        if not 0.04 <= self.ipd <= 0.08:
            raise ValueError(f"ipd {self.ipd} m is not a human interpupillary distance (0.04 .. 0.08)")
        if self.stereo not in MODES:
            raise ValueError(f"stereo mode must be one of {', '.join(MODES)}")
        if self.mode is not RenderMode.TICK and self.stereo == "frame-sequential":
            raise ValueError("drawing on arrival and frame-sequential stereo do not mix: the eyes alternate per tick")
        if self.duration_s < 0:
            raise ValueError("duration must be at least 0 seconds")

    @property
    def period_ns(self) -> int:
        return int(1e9 / self.fps)


class ReceiverSockets(Protocol):
    """Makes a receive loop's sockets with a site's security (gazelink.security.SiteSecurity is
    one: CURVE with the allow-list beyond loopback)."""

    def subscriber(self, peers: Mapping[str, str], hubs: Sequence[str], clock: Clock) -> Subscriber: ...

    def clock_client(self, site_id: str, endpoint: str, client_id: str, clock: Clock) -> ClockClient: ...


class Presenter(Protocol):
    """A live window (receiver.window.Window)."""

    @property
    def closed(self) -> bool: ...

    def present(self) -> None: ...

    def close(self) -> None: ...


class ViewerHeadFeed:
    """The newest HeadPose handed over in this process (thread-safe): `offer` is a send loop's
    `on_sent` hook, `latest` a receive loop's `viewer_head`."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._latest: HeadPose | None = None
        self._version = 0

    def offer(self, body: Body, capture_ns: int) -> None:
        if isinstance(body, HeadPose):
            with self._lock:
                self._latest = body
                self._version += 1

    def latest(self) -> HeadPose | None:
        with self._lock:
            return self._latest

    def version(self) -> int:
        """How many head poses were offered so far: a receive loop's `viewer_moved`."""
        with self._lock:
            return self._version


@dataclass(frozen=True)
class FrameReport:
    """One drawn frame, stamped (monotonic ns): `arrived` the remote gaze it was drawn for
    (site, seq, receive time) or None for a tick; `animated` after the avatars moved, `drawn`
    after the GPU finished, `done` after the read-back, sinks and window; `shown` the newest
    remote gaze sample taken in since the previous frame, whatever the frame was drawn for
    (a tick's frame too: then its wait for the tick is part of the sample's path)."""

    arrived: tuple[str, int, int] | None
    animated_ns: int
    drawn_ns: int
    done_ns: int
    shown: tuple[str, int, int] | None = None
    #: a tick's frame drawn early, as soon as the viewer's own head pose moved (`viewer_moved`)
    for_viewer: bool = False


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    c = float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def timeline_entry(session: Session, t_s: float, now_ns: int, viewer: np.ndarray) -> dict[str, object]:
    """Per avatar: its gaze target, both eyes' angle to the viewer's eyes, the lids, and whom
    its lines of sight actually meet ("you", another site, or "")."""
    out: dict[str, object] = {}
    others = {site: scene.eye_centres_room(st, session.model).mean(axis=0) for site, st in session.avatars.items()}
    for site, st in session.avatars.items():
        dirs = animation.eye_directions(st, session.model.eye_centres)
        centres = scene.eye_centres_room(st, session.model)
        candidates = {"you": viewer} | {k: v for k, v in others.items() if k != site}
        worst = {name: max(_angle_deg(d, point - c) for d, c in zip(dirs, centres, strict=True))
                 for name, point in candidates.items()}
        best = min(worst, key=worst.__getitem__)
        out[site] = {"target": st.gaze.target if st.gaze else None,
                     "gaze_to_viewer_deg": [round(_angle_deg(d, viewer - c), 3)
                                            for d, c in zip(dirs, centres, strict=True)],
                     "looking_at": best if worst[best] < LOOKING_AT_DEG else "",
                     "lids": [round(w, 3) for w in animation.lid_weights(st, now_ns)],
                     "stale": animation.is_stale(st, now_ns)}
    return {"t": round(t_s, 4), "avatars": out}


def viewer_eye_display(screen: Screen, tracked_room: np.ndarray | None, seated: np.ndarray) -> np.ndarray:
    """The viewer's eye midpoint in the display frame: tracked if we have it and it is in front
    of the screen, else the seated default."""
    if tracked_room is None:
        return seated
    eye = screen.rotation.T @ (tracked_room - screen.centre)
    return eye if eye[2] > 0.05 else seated


class ReceiverLoop:
    """Runs until stopped, its duration is up or the window closes; owns and closes its parts
    (the renderer, subscriber, clock clients, sinks, timeline and window)."""

    def __init__(self, config: ReceiverLoopConfig, layout: SessionLayout, model: AvatarModel, renderer: Renderer,
                 subscriber: Subscriber, clocks: Mapping[str, ClockClient], *,
                 sinks: Sequence[FrameSink] = (), window: Presenter | None = None, timeline: TextIO | None = None,
                 clock: Callable[[], int] = time.monotonic_ns,
                 viewer_head: Callable[[], HeadPose | None] | None = None,
                 on_frame: Callable[[FrameReport], None] | None = None,
                 viewer_moved: Callable[[], int] | None = None) -> None:
        self.config = config
        self.session = Session(layout, config.site_id, model)
        local = layout.site(config.site_id)
        centre, rot = local.display_pose()
        self.screen = Screen(local.display.width, local.display.height, centre, rot)
        self.seated_eye = local.default_viewer_eye()
        self.renderer = renderer
        self.subscriber = subscriber
        self.clocks = dict(clocks)
        self.sinks = list(sinks)
        self.window = window
        self.timeline = timeline
        self._clock = clock
        self._viewer_head = viewer_head
        #: the local head poses offered so far (ViewerHeadFeed.version): a tick's frame is drawn as
        #: soon as it moves within the tick's period, right after this process's own estimator
        #: has finished a frame, instead of at a tick that may fall while it runs (one core: the
        #: estimate would wait for the frame)
        self._viewer_moved = viewer_moved
        self._viewer_seen = -1
        #: where the tick grid sits (ns, within half a period): following the viewer, each tick is
        #: due half a period after the pose its frame was drawn for, so the next pose falls in the
        #: middle of the next tick's period (not just before it opens, when the tick would be drawn
        #: at its due time, while the estimator runs)
        self._phase = 0
        self.frames_for_viewer = 0
        self._on_frame = on_frame
        #: the newest remote gaze sample taken in since the last frame (for `FrameReport.shown`)
        self._shown: tuple[str, int, int] | None = None
        #: the stereo mode drawn now: the config's, until `cycle_stereo` (a key in a live window)
        self.stereo = config.stereo
        self.frames = 0
        self.late_frames = 0
        self._last_tick: int | None = None  # set by run() when it has a duration
        self.rendered = 0
        self.rendered_on_arrival = 0
        self.render_ms: deque[float] = deque(maxlen=100_000)
        self.seconds = 0.0
        self._remote = [s for s in layout.site_ids() if s != config.site_id]
        self._addresses = {s: ep for s, ep in config.peers if s != config.site_id}
        #: warns when a remote site goes quiet for 3 s (made anew when the run starts)
        self.watch = PeerWatch(self._remote, self._addresses, clock())
        self.overlay = Overlay(config.overlay, hint(LOOP_KEYS))
        self._next_status: int | None = None  # when the overlay's text is due again
        #: this site's own tracking state, where its sender runs in this process (gazelink.meeting sets it)
        self.own_tracking: TrackingState | None = None
        #: a line for the overlay from whoever runs the session (a live calibration's progress)
        self.note: str | None = None
        #: drawn over each frame after the scene, before the overlay: (renderer, now) (a live
        #: calibration's target)
        self.on_drawn: Callable[[Renderer, int], None] | None = None

    @classmethod
    def open(cls, config: ReceiverLoopConfig, layout: SessionLayout, model: AvatarModel, *,
             sinks: Sequence[FrameSink] = (), window: Presenter | None = None, timeline: TextIO | None = None,
             clock: Callable[[], int] = time.monotonic_ns,
             viewer_head: Callable[[], HeadPose | None] | None = None,
             on_frame: Callable[[FrameReport], None] | None = None,
             sockets: ReceiverSockets | None = None,
             viewer_moved: Callable[[], int] | None = None) -> ReceiverLoop:
        """The loop with its real parts: a renderer (in the window's GL context, else a
        headless one), the subscriptions (every remote site; this site's own head pose with
        `follow_local`) and a clock client per (site, endpoint); the sockets made by `sockets`
        (a site's security), else plaintext (or `config.curve_server_key`: the latency bench)."""
        from gazelink.receiver.render import Renderer, create_current_context

        ctx = create_current_context() if window is not None else None
        renderer = Renderer(config.width, config.height, scene.scene_meshes(layout, model), samples=config.samples,
                            eye=model.eye, ctx=ctx)
        sub: Subscriber | None = None
        clients: dict[str, ClockClient] = {}
        try:
            if sockets is not None:
                sub = sockets.subscriber(dict(config.peers), config.endpoints, clock)
            else:
                sub = Subscriber([*config.endpoints, *(Peer(ep, None, site) for site, ep in config.peers)],
                                 clock=clock, curve_server_key=config.curve_server_key)
            for site in layout.site_ids():
                if site != config.site_id:
                    sub.follow(site)  # every remote site of the layout
            if config.follow_local:
                sub.follow(config.site_id)
            for site, ep in config.clocks:
                clients[site] = (sockets.clock_client(site, ep, config.site_id, clock) if sockets is not None
                                 else ClockClient(ep, config.site_id, clock=clock))
        except BaseException:  # a bad endpoint: give back what was made
            for client in clients.values():
                client.close()
            if sub is not None:
                sub.close()
            renderer.release()
            raise
        return cls(config, layout, model, renderer, sub, clients, sinks=sinks, window=window, timeline=timeline,
                   clock=clock, viewer_head=viewer_head, on_frame=on_frame, viewer_moved=viewer_moved)

    def __enter__(self) -> ReceiverLoop:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        for sink in self.sinks:
            sink.close()
        if self.timeline is not None:
            self.timeline.close()
        self.subscriber.close()
        for client in self.clocks.values():
            client.close()
        self.renderer.release()
        if self.window is not None:
            self.window.close()

    def _remote_gaze(self, frame: codec.Frame) -> bool:
        return frame.site_id != self.config.site_id and isinstance(frame.packet.body, GazeState)

    def _take(self, timeout_ms: int, arrived: tuple[str, int, int] | None,
              track_arrival: bool) -> tuple[str, int, int] | None:
        """Apply what arrives within `timeout_ms`; the newest remote gaze sample among it, if
        arrivals count (else `arrived` unchanged)."""
        for r in self.subscriber.poll(timeout_ms=timeout_ms):
            frame = self.session.handle(r.data, r.recv_ns)
            if frame is not None and self._remote_gaze(frame):
                self._shown = (frame.site_id, frame.packet.seq, r.recv_ns)
                if track_arrival:
                    arrived = self._shown
        return arrived

    def run(self, stop: Callable[[], bool] = never) -> dict[str, object]:
        """Receive and draw until `stop()`, the duration or the window says so; the summary."""
        cfg, clock = self.config, self._clock
        ticks = cfg.mode is not RenderMode.ARRIVAL
        on_arrival = cfg.mode is not RenderMode.TICK
        start = clock()
        period = cfg.period_ns
        end = start + int(cfg.duration_s * 1e9) if cfg.duration_s > 0 else None
        # the ticks a duration holds: frames caught up after falling behind never run past them,
        # so a video lasts its duration
        self._last_tick = -(-(end - start) // period) if end is not None and ticks else None
        probe_due: dict[str, int] = {}  # site -> when its clock is probed next (from the start)
        gave_way: dict[str, int] = {}  # site -> its probes given way to arriving frames in a row
        self.watch = PeerWatch(self._remote, self._addresses, start)
        tick = 0
        while not stop() and not (self.window is not None and self.window.closed):
            arrived: tuple[str, int, int] | None = None
            if ticks:
                due = start + self._phase + tick * period
                if end is not None and due >= end:
                    break
                while (remaining := due - clock()) > 0 and arrived is None and not self._viewer_new(remaining):
                    arrived = self._take(max(0, min(self._wait_slice_ms, remaining // 1_000_000)), None, on_arrival)
            else:  # one wait for the next sample, then the clocks are looked after
                if end is not None and clock() >= end:
                    break
                arrived = self._take(cfg.arrival_poll_ms, None, True)
            arrived = self._take(0, arrived, arrived is not None)  # the newest of what came with it
            now = clock()
            self.watch.check(now, self.session.last_heard)
            if ticks or arrived is not None:
                self.rendered_on_arrival += arrived is not None
                tick += self._draw(now, start, tick, arrived, ticks)
            # the clocks after the frame: a probe waits up to 5 ms for its answer (stamped when it
            # comes), which between a sample's arrival and its frame would be that frame's delay
            # — and a sample arriving while it waits ends the wait: the probe is tried again on
            # the next pass, after that sample's frame. Only `CLOCK_GIVE_WAY` times in a row: on a
            # loaded machine a frame is waiting whenever a draw ends, and giving way every time
            # would starve the clock for good
            now = clock()
            for site, client in self.clocks.items():
                if now < probe_due.get(site, start):
                    continue
                yielded = gave_way.get(site, 0)
                before = client.gave_way
                for sample in client.exchange(timeout_ms=5, give_way=self.subscriber.waiting
                                              if yielded < CLOCK_GIVE_WAY else None):
                    self.session.add_clock_sample(site, sample)
                if client.gave_way > before:
                    gave_way[site] = yielded + 1
                    break  # that sample's frame first; this site and the rest on the next pass
                gave_way[site] = 0
                probe_due[site] = now + cfg.clock_probe_ns
        self.frames = tick
        self.seconds = (clock() - start) / 1e9
        return self.summary()

    @property
    def _wait_slice_ms(self) -> int:
        """The longest single wait for a tick: short where the viewer's head is followed."""
        return 50 if self._viewer_moved is None else 2

    def _viewer_new(self, remaining_ns: int) -> bool:
        """Whether the viewer's own head pose moved since the last frame, within this tick's
        period (`remaining_ns` before it is due): its frame is then drawn now."""
        return (self._viewer_moved is not None and remaining_ns <= self.config.period_ns
                and self._viewer_moved() != self._viewer_seen)

    def _draw(self, now: int, start: int, tick: int, arrived: tuple[str, int, int] | None, ticks: bool) -> int:
        """One frame for `now`; how many ticks it stands for."""
        cfg, clock, renderer = self.config, self._clock, self.renderer
        due = start + self._phase + tick * cfg.period_ns
        early = ticks and arrived is None and now < due
        if early:
            half = cfg.period_ns // 2
            self._phase = max(-half, min(half, self._phase + now + half - due))
        if self._viewer_moved is not None:
            self._viewer_seen = self._viewer_moved()
        if self._viewer_head is not None and (pose := self._viewer_head()) is not None:
            self.session.viewer_eyes = np.asarray(pose.position, np.float64)
        t0 = clock()
        viewer_display = viewer_eye_display(self.screen, self.session.viewer_eyes, self.seated_eye)
        views = views_for(self.stereo, self.screen, viewer_display, cfg.width, cfg.height, tick, cfg.ipd)
        viewer_room = eye_to_room(self.screen, viewer_display)
        items = self.session.step(now, viewer_room)
        animated = clock()
        renderer.render_views(items, views)
        if self.on_drawn is not None:
            self.on_drawn(renderer, now)
        if self.overlay.visible:
            self._draw_overlay(now)
        drawn = animated
        if self._on_frame is not None:
            renderer.finish()  # the measuring point: the frame is in the framebuffer
            drawn = clock()
        image = renderer.read() if self.sinks else None  # a window alone needs no read-back
        if self.window is not None:
            renderer.blit_to_screen()
            self.window.present()
        self.render_ms.append((clock() - t0) / 1e6)
        self.rendered += 1
        self.frames_for_viewer += early
        period = cfg.period_ns
        if not ticks:
            frames_due = 1
        elif arrived is not None:  # (no sinks here) this frame stands in for the next tick; the one after is due
            frames_due = max(0, (clock() - start - self._phase) // period + 2 - tick)
        else:
            # a frame per tick keeps the video's duration true even when rendering falls behind
            frames_due = max(1, (clock() - start - self._phase) // period + 1 - tick)
        if ticks and self._last_tick is not None:
            frames_due = min(frames_due, max(0, self._last_tick - tick))
        if ticks and arrived is None:
            self.late_frames += max(0, frames_due - 1)
        if image is not None:  # read back whenever there are sinks
            for _ in range(frames_due):
                for sink in self.sinks:
                    sink.write(image)
        if self._on_frame is not None:
            self._on_frame(FrameReport(arrived, animated, drawn, clock(), self._shown, early))
        self._shown = None
        if self.timeline is not None:
            entry = timeline_entry(self.session, (now - start) / 1e9, now, viewer_room)
            self.timeline.write(json.dumps(entry) + "\n")
        renderer.prepare()  # the next frame's room, while waiting for its tick
        if ticks and (tick + frames_due) % max(1, int(cfg.fps * 2)) == 0:
            log.debug("t=%.1fs received=%s", (now - start) / 1e9, dict(self.session.received))
        return frames_due

    def status(self, now_ns: int | None = None) -> SiteStatus:
        """Where each peer stands now (receiver.status): what the overlay shows."""
        return site_status(self.session, self.subscriber.links(), self.config.endpoints, self.watch.quiet,
                           self._clock() if now_ns is None else now_ns, self.own_tracking, self.stereo,
                           self.note)

    def _draw_overlay(self, now: int) -> None:
        if self._next_status is None or now >= self._next_status or self.overlay.panel is None:
            self.overlay.update(self.status(now), self.config.width, self.config.height)
            self._next_status = now + STATUS_PERIOD_NS
        panel = self.overlay.panel
        assert panel is not None
        self.renderer.draw_overlay(panel.rgba, panel.x, panel.y, self.overlay.version)

    def on_key(self, key: str) -> Action | None:
        """A live window's key, as receiver.keys maps it: s cycles the stereo modes, o shows or
        hides the overlay (the window itself quits and goes full screen); the action, if any."""
        action = action_for(key)
        if action is Action.STEREO:
            self.cycle_stereo()
        elif action is Action.OVERLAY:
            self.overlay.toggle()
            self._next_status = None  # worded anew when next shown
        return action

    def cycle_stereo(self) -> str:
        """The next stereo mode (frame-sequential only where frames follow the tick)."""
        modes = [m for m in MODES if m != "frame-sequential" or self.config.mode is RenderMode.TICK]
        self.stereo = modes[(modes.index(self.stereo) + 1) % len(modes)] if self.stereo in modes else modes[0]
        self._next_status = None  # the overlay names the mode
        log.info("stereo: %s", self.stereo)
        return self.stereo

    def summary(self) -> dict[str, object]:
        rms = Percentiles.of(self.render_ms)
        return self.session.summary() | {
            "frames": self.frames, "late_frames": self.late_frames, "rendered": self.rendered,
            "rendered_on_arrival": self.rendered_on_arrival, "rendered_for_viewer": self.frames_for_viewer,
            "quiet_warnings": self.watch.warnings,
            "quiet_at_end": sorted(self.watch.quiet),
            "render_ms": None if rms is None else rms.__dict__, "seconds": self.seconds,
            # every one-way latency sample, for the report page's histogram
            "one_way_latency_samples_ms": [round(v, 3) for v in self.session.latency_ms]}
