"""Per-stage stamps of one `gazelink join` site, for `--stats`: what a camera frame here and a
frame drawn there cost, stage by stage, on CLOCK_MONOTONIC.

Two tables, filled by the loops' own hooks and written into the stats file at exit:

- `sent` (the send loop's `on_batch`, send thread): per gaze sample its sequence number, the
  capture time of the frame it came from, when the estimate was done (the source handed it
  over), when it was encoded and when it was published (handed to its socket: the send call began);
- `drawn` (the receive loop's `on_frame`, GL thread): per frame that shows a new remote gaze
  sample (drawn on its arrival, or on the next tick: then the wait for the tick is in `animated`),
  that sample's site and sequence number, when it arrived, when the avatars were animated, when
  the frame was rendered (GL finish) and when it was done (read back, written, shown).

Joined by (site, sequence number) across two sites' files, they give capture → estimate →
encode/send → arrival → animate → render → done. Processes on one machine (network namespaces
included) share CLOCK_MONOTONIC, so the stamps compare directly. Each table keeps its newest
`MAX_ROWS` rows: a long meeting's stats stay bounded."""

from __future__ import annotations

import threading
from collections import deque

from gazelink.protocol.messages import GazeState
from gazelink.receiver.loop import FrameReport
from gazelink.sender.loop import SentBatch

SENT_COLUMNS = ("seq", "capture_ns", "estimated_ns", "encoded_ns", "published_ns")
DRAWN_COLUMNS = ("site", "seq", "arrived_ns", "animated_ns", "rendered_ns", "done_ns")
#: ~15 minutes of 60 Hz gaze per table.
MAX_ROWS = 60_000


class SiteStamps:
    """Both tables of one site; `on_batch` and `on_frame` are the loops' hooks (thread-safe)."""

    def __init__(self, max_rows: int = MAX_ROWS) -> None:
        self._lock = threading.Lock()
        self.sent: deque[tuple[int, int, int, int, int]] = deque(maxlen=max_rows)
        self.drawn: deque[tuple[str, int, int, int, int, int]] = deque(maxlen=max_rows)

    def on_batch(self, batch: SentBatch) -> None:
        rows = [(seq, captured, batch.taken_ns, batch.encoded_ns, handed)
                for (body, captured), seq, handed in zip(batch.messages, batch.seqs, batch.handed_ns, strict=True)
                if isinstance(body, GazeState)]
        with self._lock:
            self.sent.extend(rows)

    def on_frame(self, report: FrameReport) -> None:
        if report.shown is None:
            return  # no new remote sample in this frame
        site, seq, arrived = report.shown
        with self._lock:
            self.drawn.append((site, seq, arrived, report.animated_ns, report.drawn_ns, report.done_ns))

    def as_dict(self) -> dict[str, object]:
        with self._lock:
            return {"sent": {"columns": list(SENT_COLUMNS), "rows": [list(r) for r in self.sent]},
                    "drawn": {"columns": list(DRAWN_COLUMNS), "rows": [list(r) for r in self.drawn]}}
