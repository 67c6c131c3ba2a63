"""Where a site's meeting stands, per peer: the model the window's overlay and title show.

Pure: built from what the receive loop already holds (the session's avatars, names, last-heard
times and latencies; the quiet set of receiver.peer_watch; the subscriber's links from
protocol.transport), with the time passed in. Add fields freely; the state words are fixed:

- "waiting": dialled, nothing heard and no answer yet;
- "connected": frames arrive (with the peer's tracking state once a gaze sample came);
- "quiet": 3 s without a frame although the link is up (peer_watch warns);
- "untrusted": the peer refused this site's key;
- "reconnecting": the link is down; ZeroMQ tries again in `retry_in_s` (its backoff).
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass

from gazelink.protocol.messages import TrackingState
from gazelink.protocol.transport import Link, LinkState
from gazelink.receiver.session import Session


@dataclass(frozen=True)
class PeerStatus:
    site: str
    name: str
    state: str
    #: where it is dialled ("" through a hub)
    address: str = ""
    #: its tracking state (from its newest gaze sample), lower case; None before one came
    tracking: str | None = None
    #: the newest one-way latency of its gaze samples
    latency_ms: float | None = None
    #: seconds until the next reconnection try, while "reconnecting"
    retry_in_s: float | None = None

    def summary(self) -> str:
        """The state as the title line says it: "connected, fixation", "reconnecting, retrying in 2 s"."""
        if self.state == "connected" and self.tracking is not None:
            return f"connected, {self.tracking}"
        if self.state == "reconnecting" and self.retry_in_s is not None:
            return f"reconnecting, retrying in {seconds(self.retry_in_s)}"
        return self.state


@dataclass(frozen=True)
class SiteStatus:
    site: str
    name: str
    peers: tuple[PeerStatus, ...]
    #: this site's own tracking state (its sender's newest gaze sample); None: none yet or no sender here
    own_tracking: str | None = None
    stereo: str = "mono"
    #: one more line from whoever runs the session (a live calibration's progress)
    note: str | None = None


def seconds(s: float) -> str:
    """A countdown as people read it: "0.4 s" under a second, whole seconds above."""
    return f"{s:.1f} s" if s < 1.0 else f"{s:.0f} s"


def tracking_name(state: int | None) -> str | None:
    return None if state is None else TrackingState(state).name.lower()


def link_of(site: str, links: Mapping[str, Link], hubs: Sequence[str]) -> Link | None:
    """The link a site's frames come over: its own (dialled directly), else the hub's."""
    own = [link for link in links.values() if link.site_id == site]
    if own:
        return own[0]
    through = [links[ep] for ep in hubs if ep in links]
    return through[0] if through else None


def peer_status(session: Session, site: str, link: Link | None, quiet: Collection[str], now_ns: int) -> PeerStatus:
    """One remote site's status (see the module's words)."""
    name = session.names.get(site) or session.layout.site(site).display_name
    address = link.endpoint if link is not None and link.site_id == site else ""
    avatar = session.avatars.get(site)
    tracking = tracking_name(avatar.gaze.tracking if avatar is not None and avatar.gaze is not None else None)
    latency = session.last_latency_ms.get(site)
    if link is not None and link.refused:
        state = "untrusted"
    elif link is not None and link.state is LinkState.RETRYING:
        retry = None if link.retry_at_ns is None else max(0.0, (link.retry_at_ns - now_ns) / 1e9)
        return PeerStatus(site, name, "reconnecting", address, tracking, latency, retry)
    elif site in quiet:
        state = "quiet"
    elif site in session.last_heard:
        state = "connected"
    else:
        state = "waiting"
    return PeerStatus(site, name, state, address, tracking if state == "connected" else None, latency)


def site_status(session: Session, links: Mapping[str, Link], hubs: Sequence[str], quiet: Collection[str],
                now_ns: int, own_tracking: TrackingState | None = None, stereo: str = "mono",
                note: str | None = None) -> SiteStatus:
    """The whole site: each remote site of the layout, in the layout's order."""
    peers = tuple(peer_status(session, s, link_of(s, links, hubs), quiet, now_ns) for s in session.remote_sites())
    own = None if own_tracking is None else TrackingState(own_tracking).name.lower()
    return SiteStatus(session.local.id, session.local.display_name, peers, own, stereo, note)
