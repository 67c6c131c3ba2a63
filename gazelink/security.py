"""Which security a command's sockets get, decided in one place for every command.

- Every endpoint on loopback (127.0.0.0/8, ::1, localhost, ipc://, inproc://): plaintext; no
  one else can reach it.
- Otherwise CURVE with this site's keys and its trusted peers (gazelink.keys), unless the user
  passed `--insecure`, which is logged once as a warning naming the endpoints.

`SiteSecurity.peer()` turns an endpoint into a transport `Peer` that names the key the other
end must prove: by its site id (a direct peer), else by the trusted peer whose invitation gave
that address or host, else the peer named `hub`.
"""

from __future__ import annotations

import ipaddress
import logging
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from gazelink.keys import KeysError, KeyStore
from gazelink.protocol.transport import (PLAINTEXT, Clock, ClockClient, ClockServer, Peer, Publisher, Security,
                                         Subscriber, Tap)

log = logging.getLogger("gazelink.security")
HUB_SITE = "hub"


def host_of(endpoint: str) -> str:
    """`tcp://HOST:PORT` -> HOST (brackets of an IPv6 address removed)."""
    rest = endpoint.partition("://")[2]
    host = rest.rpartition(":")[0] or rest
    return host.strip("[]")


def is_loopback(endpoint: str) -> bool:
    scheme = endpoint.partition("://")[0]
    if scheme in ("ipc", "inproc"):
        return True
    host = host_of(endpoint)
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a name or a wildcard (`*`): reachable from elsewhere


@dataclass(frozen=True)
class SiteSecurity:
    security: Security
    #: site id -> the address its invitation gave
    addresses: Mapping[str, str] = field(default_factory=dict)

    @property
    def curve(self) -> bool:
        return self.security.curve

    def peer(self, endpoint: str, site_id: str = "") -> Peer:
        """A connection to `endpoint`; with CURVE, the key it must prove. `site_id`: the site
        it serves (its frames must carry that id); "" for a hub."""
        if not self.curve:
            return Peer(endpoint, None, site_id)
        if site_id:
            key = self.security.key_of(site_id)
            if key is None:
                raise KeysError(f"site {site_id!r} at {endpoint} is not trusted: paste its invitation "
                                "into `gazelink keys trust` first (or --insecure)")
            return Peer(endpoint, key, site_id)
        return Peer(endpoint, self._key_for_address(endpoint), "")

    # The sockets a command needs, built with this security (so that each command's edit is a line).

    def publisher(self, endpoint: str, *, bind: bool) -> Publisher:
        """Bound: a CURVE server for trusted subscribers. Connected: into a hub, proving its key."""
        server_key = None if bind else self.peer(endpoint).server_key
        return Publisher(endpoint, bind=bind, security=self.security, server_key=server_key)

    def clock_server(self, endpoint: str, clock: Clock) -> ClockServer:
        return ClockServer(endpoint, clock=clock, security=self.security)

    def clock_client(self, site_id: str, endpoint: str, client_id: str, clock: Clock) -> ClockClient:
        return ClockClient(endpoint, client_id, clock=clock, server_key=self.peer(endpoint, site_id).server_key,
                           security=self.security)

    def subscriber(self, peers: Mapping[str, str], hubs: Iterable[str], clock: Clock) -> Subscriber:
        """`peers`: site -> its sender's endpoint (only that site's frames are taken from it);
        `hubs`: endpoints carrying many sites (the hub checks who publishes what)."""
        return Subscriber([self.peer(ep, site) for site, ep in peers.items()] + [self.peer(ep) for ep in hubs],
                          clock=clock, security=self.security)

    def tap(self, endpoints: Iterable[str], clock: Clock) -> Tap:
        return Tap([self.peer(ep) for ep in endpoints], clock=clock, security=self.security)

    def _key_for_address(self, endpoint: str) -> bytes:
        trusted = self.security.trusted
        exact = [s for s, a in self.addresses.items() if a == endpoint]
        same_host = [s for s, a in self.addresses.items() if a and host_of(a) == host_of(endpoint)]
        for candidates in (exact, same_host):
            if len(candidates) == 1:
                return trusted[candidates[0]]
        if HUB_SITE in trusted:
            return trusted[HUB_SITE]
        raise KeysError(f"no trusted key for {endpoint}: trust the invitation of the site or hub "
                        "listening there (`gazelink keys trust ...`), or name it SITE=ENDPOINT")


def _well_formed(endpoint: str) -> bool:
    scheme, sep, rest = endpoint.partition("://")
    if not sep:
        return False
    if scheme != "tcp":
        return True
    port = rest.rpartition(":")[2]
    return port == "*" or port.isdigit()


_warned_insecure = False


def site_security(config_dir: str | os.PathLike[str] | None, site_id: str, endpoints: Iterable[str],
                  *, insecure: bool = False, force_curve: bool = False) -> SiteSecurity:
    """The security for a command of site `site_id` using `endpoints` (bound or connected)."""
    global _warned_insecure
    # A malformed endpoint is left to the transport, whose error names it ("cannot bind ...").
    endpoints = [e for e in endpoints if e and _well_formed(e)]
    remote = [e for e in endpoints if not is_loopback(e)]
    if insecure:
        if remote and not _warned_insecure:
            _warned_insecure = True
            log.warning("--insecure: plaintext on %s; anyone on that network can read, inject and "
                        "impersonate sites", ", ".join(remote))
        return SiteSecurity(PLAINTEXT)
    if not remote and not force_curve:
        return SiteSecurity(PLAINTEXT)
    store = KeyStore(config_dir)
    peers = store.peers()
    if not peers:  # checked before the key pair is made: a refused start leaves nothing behind
        raise KeysError(f"{', '.join(remote or endpoints)} leave this machine, so they are encrypted and only "
                        f"trusted peers get in, but {store.peers_path} trusts no one yet: exchange "
                        "invitations (`gazelink keys invite`, `gazelink keys trust`), or pass --insecure")
    security = Security(store.keys(), {p.site_id: p.public for p in peers.values()}, site_id)
    log.info("CURVE on: this site %s, trusting %s", site_id or "(hub)", ", ".join(sorted(peers)))
    return SiteSecurity(security, {p.site_id: p.address for p in peers.values()})
