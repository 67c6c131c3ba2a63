"""Says so when a remote site goes quiet: nothing from it for `quiet_ns` (3 s) names the site
and where it was expected, once per silence, and again when it is back. Pure: the receive loop
passes the time and the session's last-heard times; no sockets here."""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping

log = logging.getLogger("gazelink.receive")
QUIET_NS = 3_000_000_000


class PeerWatch:
    def __init__(self, sites: Iterable[str], addresses: Mapping[str, str], start_ns: int,
                 quiet_ns: int = QUIET_NS) -> None:
        self._sites = list(sites)
        self._addresses = dict(addresses)
        self._start_ns = start_ns
        self._quiet_ns = quiet_ns
        self.quiet: set[str] = set()
        self.warnings = 0

    def where(self, site: str) -> str:
        return self._addresses.get(site, "(through the hub)")

    def check(self, now_ns: int, last_heard: Mapping[str, int]) -> list[str]:
        """Warn about sites newly quiet; returns their ids."""
        newly: list[str] = []
        for site in self._sites:
            heard = last_heard.get(site)
            silent = now_ns - (heard if heard is not None else self._start_ns) > self._quiet_ns
            if silent and site not in self.quiet:
                self.quiet.add(site)
                newly.append(site)
                self.warnings += 1
                if heard is None:
                    log.warning("nothing from site %s at %s in %.0f s: is it running, reachable, and does it "
                                "trust this site's key?", site, self.where(site), self._quiet_ns / 1e9)
                else:
                    log.warning("nothing from site %s at %s for %.0f s", site, self.where(site), self._quiet_ns / 1e9)
            elif not silent and site in self.quiet:
                self.quiet.discard(site)
                log.info("site %s at %s is back", site, self.where(site))
        return newly
