"""One site's view of the session: decodes what arrives, keeps every remote avatar's state,
and composes the frame's draw list. No sockets and no GL here; the clock is injected."""

from __future__ import annotations

import logging
from collections import Counter, deque
from dataclasses import dataclass

import numpy as np

from gazelink.models.avatar import AvatarModel
from gazelink.protocol import codec
from gazelink.protocol.clock import ClockOffsetEstimator, ClockSample
from gazelink.receiver.counters import DropCounter
from gazelink.protocol.layout import LayoutError, SessionLayout
from gazelink.protocol.messages import BlinkEvent, GazeState, HeadPose, Hello
from gazelink.receiver import animation, scene
from gazelink.receiver.animation import AvatarState

log = logging.getLogger("gazelink.receive")
MAX_LATENCY_SAMPLES = 200_000
#: A site silent this long and then heard again has resumed (restarted, reconnected): its
#: arrival is kept in `resumed` (a live site sends a Hello a second and gaze far more often).
RESUME_GAP_NS = 1_500_000_000
MAX_RESUMES = 1000


@dataclass(frozen=True)
class Percentiles:
    n: int
    p50: float
    p99: float
    max: float

    @staticmethod
    def of(values: list[float] | deque[float]) -> Percentiles | None:
        if not values:
            return None
        a = np.asarray(values, np.float64)
        return Percentiles(len(a), float(np.percentile(a, 50)), float(np.percentile(a, 99)), float(a.max()))


class Session:
    def __init__(self, layout: SessionLayout, local_site: str, model: AvatarModel) -> None:
        self.layout = layout
        self.local = layout.site(local_site)
        self.model = model
        self.avatars: dict[str, AvatarState] = {}
        self.clocks: dict[str, ClockOffsetEstimator] = {}
        self.received: Counter[str] = Counter()
        self.drops = DropCounter(log, "message")
        self.latency_ms: deque[float] = deque(maxlen=MAX_LATENCY_SAMPLES)
        #: site -> its newest gaze sample's one-way latency (the window's status)
        self.last_latency_ms: dict[str, float] = {}
        self.blink_events = 0
        #: blink events per remote site
        self.blinks_by_site: Counter[str] = Counter()
        #: (site, last heard before the silence, first heard after it (monotonic ns), its blink
        #: events counted before it resumed)
        self.resumed: deque[tuple[str, int, int, int]] = deque(maxlen=MAX_RESUMES)
        self._last_seq: dict[tuple[str, int], int] = {}
        self.seq_gaps = 0
        self.names: dict[str, str] = {}
        #: site -> when its last decodable frame arrived (for receiver.peer_watch)
        self.last_heard: dict[str, int] = {}
        #: The local participant's tracked eye midpoint (room frame), from our own sender's head
        #: pose; None until one arrives (the viewer then sits at the seat's default).
        self.viewer_eyes: np.ndarray | None = None

    def remote_sites(self) -> list[str]:
        return [s.id for s in self.layout.sites if s.id != self.local.id]

    def add_clock_sample(self, site_id: str, sample: ClockSample) -> None:
        self.clocks.setdefault(site_id, ClockOffsetEstimator()).add(sample)

    def _clock(self, site_id: str) -> ClockOffsetEstimator:
        return self.clocks.setdefault(site_id, ClockOffsetEstimator())

    def _avatar(self, site_id: str) -> AvatarState | None:
        if site_id == self.local.id:
            return None
        if site_id not in self.avatars:
            try:
                self.avatars[site_id] = scene.seat_state(self.layout, site_id)
            except LayoutError:
                return None
            log.info("site %s joined", site_id)
        return self.avatars[site_id]

    def handle(self, data: bytes, recv_ns: int) -> codec.Frame | None:
        """Apply one received frame and return it decoded; a bad one is dropped and counted
        (None), never raised."""
        try:
            frame = codec.decode_frame(data)
        except codec.DecodeError as exc:
            self.drops.drop(exc.code, exc.detail)
            return None
        site, packet = frame.site_id, frame.packet
        before = self.last_heard.get(site)
        if before is not None and recv_ns - before > RESUME_GAP_NS:
            self.resumed.append((site, before, recv_ns, self.blinks_by_site[site]))
        self.last_heard[site] = recv_ns
        if site == self.local.id:
            if isinstance(packet.body, HeadPose):
                self.viewer_eyes = np.asarray(packet.body.position, np.float64)
            return frame
        state = self._avatar(site)
        if state is None:
            self.drops.drop("unknown_site", f"site {site!r} has no seat in {self.layout.source}")
            return None
        key = (site, int(packet.type))
        last = self._last_seq.get(key)
        if last is not None and packet.seq != (last + 1) % 2**32 and packet.seq > last:
            self.seq_gaps += 1  # expected for conflated state; counted for the summary
        self._last_seq[key] = packet.seq
        self.received[packet.type.name.lower()] += 1
        body = packet.body
        clock = self._clock(site)
        if isinstance(body, GazeState):
            self.latency_ms.append((recv_ns - clock.to_local_ns(packet.capture_ns)) / 1e6)
            self.last_latency_ms[site] = self.latency_ms[-1]
            state = animation.on_gaze(state, body, recv_ns)
        elif isinstance(body, BlinkEvent):
            self.blink_events += 1
            self.blinks_by_site[site] += 1
            state = animation.on_blink(state, body, int(clock.to_local_ns(body.start_ns)), recv_ns)
            # each event as it comes, with its counter value: what a test (or a user with -v)
            # waits on and checks against the sender's count
            log.debug("blink %d from site %s", body.blink_count, site)
        elif isinstance(body, HeadPose):
            state = animation.on_head(state, body)
        elif isinstance(body, Hello):
            self.names[site] = body.display_name
        self.avatars[site] = state
        return frame

    def step(self, now_ns: int, viewer_eyes_room: np.ndarray) -> list[scene.DrawItem]:
        """Advance every avatar to `now_ns` and return what to draw."""
        items = scene.room_items()
        current = dict(self.avatars)
        for site, state in current.items():
            goal = scene.resolve_goal(state, self.local.id, viewer_eyes_room,
                                      {k: v for k, v in current.items() if k != site}, self.model)
            self.avatars[site] = animation.advance(state, now_ns, goal)
            items += scene.avatar_items(self.avatars[site], self.model, now_ns)
        return items

    def summary(self) -> dict[str, object]:
        lat = Percentiles.of(self.latency_ms)
        return {
            "site": self.local.id,
            "received": dict(self.received),
            "dropped": dict(self.drops.counts),
            "dropped_total": self.drops.total,
            "blink_events": self.blink_events,
            "blink_events_by_site": dict(self.blinks_by_site),
            "resumed": [{"site": site, "silent_since_ns": a, "back_ns": b, "blink_events_before": n}
                        for site, a, b, n in self.resumed],
            "missed_blinks": sum(a.missed_blinks for a in self.avatars.values()),
            "blinks_awaiting_event": sum(len(a.ledger.awaiting) for a in self.avatars.values()),
            "blink_count_discontinuities": sum(a.ledger.discontinuities for a in self.avatars.values()),
            "state_seq_gaps": self.seq_gaps,
            "one_way_latency_ms": None if lat is None else lat.__dict__,
            "clock_offset_ns": {s: c.offset_ns for s, c in self.clocks.items() if c.ready},
            "clock_uncertainty_ns": {s: c.uncertainty_ns for s, c in self.clocks.items() if c.ready},
        }
