"""Where each peer stands (receiver.status): a real Session fed encoded frames, the links as the
transport reports them."""

from gazelink.models.gltf import load_default_avatar
from gazelink.protocol import codec
from gazelink.protocol.layout import load_layout
from gazelink.protocol.messages import GazeState, Hello, TrackingState
from gazelink.protocol.transport import Link, LinkState
from gazelink.receiver.session import Session
from gazelink.receiver.status import PeerStatus, link_of, peer_status, site_status

S = 1_000_000_000
LAYOUT = load_layout(None)
B = "tcp://10.0.0.2:5551"


def session_hearing_b(at_ns: int = 5 * S) -> Session:
    session = Session(LAYOUT, "a", load_default_avatar())
    gaze = GazeState((0.0, 1.2, 1.0), 1.0, 1.0, 1.0, TrackingState.FIXATION, "", 0)
    session.handle(codec.encode_frame("b", Hello("b", "Bob at home", 1, "south"), 0, at_ns), at_ns)
    session.handle(codec.encode_frame("b", gaze, 1, at_ns - 7_000_000), at_ns)  # 7 ms on the way
    return session


def test_waiting_connected_quiet_untrusted_and_reconnecting_with_the_time_to_its_next_try():
    fresh = Session(LAYOUT, "a", load_default_avatar())
    heard = session_hearing_b()
    link = Link(B, "b")
    assert peer_status(fresh, "b", link, set(), 0).state == "waiting"
    up = peer_status(heard, "b", replace_state(link, LinkState.CONNECTED), set(), 6 * S)
    assert up == PeerStatus("b", "Bob at home", "connected", B, "fixation", up.latency_ms)
    assert abs(up.latency_ms - 7.0) < 1e-6 and up.summary() == "connected, fixation"
    assert peer_status(heard, "b", replace_state(link, LinkState.CONNECTED), {"b"}, 9 * S).state == "quiet"
    refused = Link(B, "b", LinkState.RETRYING, 9 * S, 400, 3, refused=True)
    assert peer_status(fresh, "b", refused, set(), 8 * S).state == "untrusted"
    retrying = Link(B, "b", LinkState.RETRYING, retry_at_ns=10 * S, retry_ms=800, retries=4)
    gone = peer_status(heard, "b", retrying, {"b"}, int(9.4 * S))  # reconnecting says more than quiet
    assert gone.state == "reconnecting" and abs(gone.retry_in_s - 0.6) < 1e-9
    assert gone.summary() == "reconnecting, retrying in 0.6 s"
    assert peer_status(heard, "b", retrying, set(), 11 * S).retry_in_s == 0.0  # the try is under way
    # before its name arrives, a site is called what the layout calls it
    assert peer_status(fresh, "b", link, set(), 0).name == LAYOUT.site("b").display_name


def test_a_site_through_a_hub_stands_as_the_hub_link_does():
    hub = "tcp://hub:5560"
    links = {hub: Link(hub, "", LinkState.RETRYING, 2 * S, 200, 2)}
    assert link_of("b", links, (hub,)) == links[hub] and link_of("b", links, ()) is None
    status = site_status(Session(LAYOUT, "a", load_default_avatar()), links, (hub,), set(), S, TrackingState.LOST)
    assert [p.state for p in status.peers] == ["reconnecting"] * len(LAYOUT.site_ids()[1:])
    assert all(p.address == "" and p.retry_in_s == 1.0 for p in status.peers)
    assert status.site == "a" and status.own_tracking == "lost" and status.stereo == "mono"
    assert [p.site for p in status.peers] == [s for s in LAYOUT.site_ids() if s != "a"]


def replace_state(link: Link, state: LinkState) -> Link:
    from dataclasses import replace

    return replace(link, state=state)
