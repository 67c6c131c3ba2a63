"""One site of a meeting in one process: the send loop and the receive loop side by side.

The send loop (source → estimator → publisher, on a thread of its own) and the receive loop
(subscriptions → avatars → renderer → window or files, on the thread that owns the GL context)
meet in-process in two places, never over a socket:

- the viewer's head pose: each HeadPose the local estimator sends is what the receive loop
  draws the view from (`ViewerHeadFeed`);
- the remote participants' heads: once a frame, the receive loop's avatars (their live HeadPose,
  else their seats) are handed to the sender's snapping (`GazeEstimator.set_remote_heads`), so
  "looking at b" means at b's head where it is now (`RemoteHeads`).

Sender and receiver never import each other; this module, above both, composes them.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from gazelink.protocol.messages import Body, GazeState, HeadPose, TrackingState
from gazelink.protocol.transport import Link
from gazelink.receiver.loop import ReceiverLoop, ViewerHeadFeed
from gazelink.receiver.session import Session
from gazelink.sender.loop import SenderLoop
from gazelink.sender.sources import Source, Stamped, WrappedSource

log = logging.getLogger("gazelink.join")

#: site -> (eye midpoint, head rotation), room frame: what snapping aims at.
Heads = dict[str, tuple[np.ndarray, np.ndarray]]
SnapTargets = Callable[[Mapping[str, tuple[np.ndarray, np.ndarray]]], None]


def snap_targets_of(source: object) -> SnapTargets | None:
    """The source's estimator's `set_remote_heads`, where it snaps to faces (camera, video,
    HID); None for a synthetic or replayed source, which has no estimator."""
    estimator = getattr(source, "estimator", None)
    return getattr(estimator, "set_remote_heads", None)


class RemoteHeads:
    """The remote avatars' heads, handed from the receive thread to the send thread: `offer`
    copies them out of the session (receive thread), `apply` gives the newest to the snapping
    (send thread, before the source's next frame), each offer once."""

    def __init__(self, snap: SnapTargets | None) -> None:
        self._snap = snap
        self._lock = threading.Lock()
        self._pending: Heads | None = None
        self.applied = 0

    def offer(self, session: Session) -> None:
        if self._snap is None:
            return
        heads = {site: (st.head_position.copy(), st.head_rotation.copy()) for site, st in session.avatars.items()}
        with self._lock:
            self._pending = heads

    def apply(self) -> None:
        with self._lock:
            heads, self._pending = self._pending, None
        if heads and self._snap is not None:
            self._snap(heads)
            self.applied += 1


class HeadsBeforeFrames(WrappedSource):
    """A send loop's source with the remote heads applied before each take (the send thread):
    the snapping sees the heads as they were at the last drawn frame."""

    def __init__(self, source: Source, heads: RemoteHeads) -> None:
        super().__init__(source)
        self._heads = heads

    def take(self, now_ns: int) -> Sequence[Body | Stamped]:
        self._heads.apply()
        return self._source.take(now_ns)


#: How often the window's status line is rewritten.
STATUS_PERIOD_NS = 1_000_000_000


def peer_states(receiver: ReceiverLoop) -> dict[str, str]:
    """Each remote site: "waiting" (nothing yet), "connected", "quiet" (3 s of silence),
    "untrusted" (its end refused this site's key) or "reconnecting" (with its retry backoff),
    with its tracking state when connected (receiver.status words them)."""
    return {p.site: p.summary() for p in receiver.status().peers}


def peer_links(receiver: ReceiverLoop) -> dict[str, Link | None]:
    """Each remote site's connection: its endpoint's retry/backoff state (a site met through a
    hub: the hub's link); None where nothing is dialled for it."""
    links = receiver.subscriber.links()
    direct = dict(receiver.config.peers)
    hub = next(iter(receiver.config.endpoints), None)
    return {site: links.get(direct.get(site) or hub or "") for site in receiver.session.remote_sites()}


def status_line(receiver: ReceiverLoop, own_tracking: TrackingState | None) -> str:
    """The window's title while a site runs: each peer's state (with its next retry while it
    is not connected), the latest one-way latency and our own tracking."""
    peers = "; ".join(f"{site}: {state}" for site, state in peer_states(receiver).items())
    lat = receiver.session.latency_ms
    latency = f" | latency {lat[-1]:.1f} ms" if lat else ""
    own = "no estimate yet" if own_tracking is None else own_tracking.name.lower()
    return f"gazelink {receiver.config.site_id} | {peers}{latency} | you: {own}"


@dataclass
class SiteOutcome:
    sender: dict[str, object]
    receiver: dict[str, object]
    sender_error: BaseException | None


class Site:
    """Runs one site: the send loop on a thread, the receive loop on this one (GL stays on
    the thread that made its context). Build the loops with `viewer_feed.offer` as the send
    loop's `on_sent` and `self.viewer_head` as the receive loop's `viewer_head`."""

    def __init__(self, heads: RemoteHeads, *, clock: Callable[[], int] | None = None,
                 set_title: Callable[[str], None] | None = None) -> None:
        self.viewer_feed = ViewerHeadFeed()
        self.heads = heads
        self.receiver: ReceiverLoop | None = None
        self.own_tracking: TrackingState | None = None
        self._clock = clock
        #: where the status line goes (a live window's title), if anywhere
        self.set_title = set_title
        self._next_status = 0

    def on_sent(self, body: Body, capture_ns: int) -> None:
        """The send loop's hook (send thread): the viewer's head pose, our own tracking state."""
        self.viewer_feed.offer(body, capture_ns)
        if isinstance(body, GazeState):
            self.own_tracking = TrackingState(body.tracking)
            if self.receiver is not None:
                self.receiver.own_tracking = self.own_tracking  # for its overlay

    def viewer_head(self) -> HeadPose | None:
        """Asked by the receive loop once a frame: the viewer's newest head pose; meanwhile the
        remote heads are offered to the sender's snapping, and the status line is kept."""
        if self.receiver is not None:
            self.heads.offer(self.receiver.session)
            if self.set_title is not None and self._clock is not None and (now := self._clock()) >= self._next_status:
                self.set_title(status_line(self.receiver, self.own_tracking))
                self._next_status = now + STATUS_PERIOD_NS
        return self.viewer_feed.latest()

    def on_key(self, key: str) -> None:
        """A live window's keys beyond quit and full screen (receiver.keys): the receive loop's
        (s stereo, o overlay)."""
        if self.receiver is not None:
            self.receiver.on_key(key)

    def run(self, sender: SenderLoop, receiver: ReceiverLoop, stop: Callable[[], bool]) -> SiteOutcome:
        """Both loops until `stop()`, the duration or the window says so; a send loop that fails
        ends the receive loop too (and its error is handed back)."""
        self.receiver = receiver
        ended = threading.Event()
        error: list[BaseException] = []

        def send() -> None:
            try:
                sender.run(lambda: stop() or ended.is_set())
            except BaseException as exc:  # noqa: BLE001  (handed to the main thread, which raises it)
                error.append(exc)
            else:
                if sender.stats.finished:
                    log.info("the source ended; the view stays until the duration or a stop")

        thread = threading.Thread(target=send, name="gazelink-send", daemon=True)
        thread.start()
        try:
            summary = receiver.run(lambda: stop() or bool(error))
        finally:
            ended.set()
            thread.join()
        return SiteOutcome(sender.stats.as_dict(), summary, error[0] if error else None)
