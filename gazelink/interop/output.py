"""What every bridge output implements; `gazelink.interop.bridge` drives them."""

from __future__ import annotations

from typing import Protocol

from gazelink.protocol.messages import BlinkEvent, GazeState, HeadPose


class Output(Protocol):
    name: str

    def gaze(self, gaze: GazeState, head: HeadPose, capture_local_ns: int) -> None:
        """A new gaze state, captured at `capture_local_ns` (this machine's monotonic clock)."""

    def blink(self, event: BlinkEvent, start_local_ns: int) -> None:
        """A blink event, its onset mapped to this machine's monotonic clock."""

    def tick(self, now_ns: int, live: bool) -> None:
        """Called often (every few ms): rate-paced sends, servers' requests. `live` is False
        while the stream is silent (a vanished sender): outputs then show the participant idle."""

    def close(self) -> None: ...
