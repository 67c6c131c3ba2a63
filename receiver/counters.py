"""Counting dropped messages without flooding the log."""

from __future__ import annotations

import logging
from collections import Counter


class DropCounter:
    """Counts drops by reason; logs the first of each reason and then every 10×."""

    def __init__(self, logger: logging.Logger, what: str) -> None:
        self._log = logger
        self._what = what
        self.counts: Counter[str] = Counter()

    def drop(self, code: str, detail: str) -> None:
        self.counts[code] += 1
        n = self.counts[code]
        if n == 1 or (n >= 10 and str(n).rstrip("0") == "1"):
            self._log.warning("dropped %s (%s: %s); %d %s so far", self._what, code, detail, n, code)

    @property
    def total(self) -> int:
        return sum(self.counts.values())
