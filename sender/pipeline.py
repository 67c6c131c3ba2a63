"""The sender's frames on two cores (`gazelink send --pipeline 2`): a front thread reads each
frame (capture and decode) and starts it — detection or tracking and the face mesh
(`GazeEstimator.start`), then the mesh's between-frames refresh (`GazeEstimator.idle`) — while the
send loop's thread finishes the frame before it: irises, head pose, lids, blinks, gaze, the
fixation filter and the room (`GazeEstimator.finish`). The estimator's two halves share no state,
the front's models (detector, mesh) are not the back's (iris), and the inference engines and
OpenCV let go of the interpreter while they compute, so the two halves of consecutive frames run
at once. The outputs are the one-thread pipeline's, frame for frame.

What it buys: throughput where frames come faster than one core finishes them (a 60 fps camera,
`--video --fast`); it does not shorten one frame's own path from capture to publication (that is
still both halves, one after the other, plus the hand-over). The one-core figures (the peers
bench) do not use it.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from gazelink.protocol.messages import Body, TrackingState
from gazelink.sender.sources import Stamped

if TYPE_CHECKING:
    from gazelink.sender.capture import FrameSource
    from gazelink.sender.estimator import FrameResult, FrameStart, GazeEstimator

#: How long the front thread waits for its turn before it looks at the stop flag again (s).
_POLL_S = 0.05


@dataclass(frozen=True)
class _End:
    """The front thread is done: the capture ended (`error` None) or failed."""

    error: BaseException | None = None


class PipelinedSource:
    """`sender.sources.EstimatorSource`'s frames and messages, the estimator split over two
    threads (the module docstring). The front reads a frame only once the back has taken the
    one before (`depth` frames read ahead of the one being finished at most): a frame read
    earlier would only wait, and its latency is counted from when it is read; a camera's later
    frames wait in its driver, as they do for the one-thread loop. So when frames come faster
    than the back finishes them, a frame waits for the one before it at most once (its latency
    about twice the slower half's). The warm-up of the iris model (`--warm-up-ms`) is not done
    here: the back is busy with the frame before whenever the next one arrives."""

    def __init__(self, capture: FrameSource, estimator: GazeEstimator, clock: Callable[[], int],
                 depth: int = 1) -> None:
        if depth < 1:
            raise ValueError("depth must be at least 1")
        self.capture = capture
        self.estimator = estimator
        self._clock = clock
        self._handover: queue.SimpleQueue[tuple[int, FrameStart] | _End] = queue.SimpleQueue()
        self._turns = threading.Semaphore(depth)  # frames the front may read before the back takes one
        self._stop = threading.Event()
        self._ended = False
        self.frames = 0
        self.lost = 0
        self.warm_ups = 0  # none here (the class docstring); kept for the send command's stats
        self.last: FrameResult | None = None
        self._front = threading.Thread(target=self._run_front, name="gazelink-front", daemon=True)
        self._front.start()

    def _run_front(self) -> None:
        try:
            while not self._stop.is_set():
                if not self._turns.acquire(timeout=_POLL_S) or self._stop.is_set():
                    continue
                got = self.capture.read()
                if got is None:
                    self._handover.put(_End())
                    return
                self._handover.put((got.t_ns, self.estimator.start(got.frame, got.t_ns)))
                self.estimator.idle()  # the mesh's periodic refresh, while the back finishes the frame
        except BaseException as exc:  # handed to the loop's thread, which raises it
            self._handover.put(_End(exc))

    def next_time(self) -> int | None:
        return None if self._ended else self._clock()

    def take(self, now_ns: int) -> list[Body | Stamped]:
        if self._ended:
            return []
        item = self._handover.get()
        self._turns.release()  # the front may read the next frame while this one is finished
        if isinstance(item, _End):
            self._ended = True
            if item.error is not None:
                raise item.error
            return []
        t_ns, begun = item
        result = self.estimator.finish(begun)
        self.frames += 1
        self.lost += result.gaze.tracking == TrackingState.LOST
        self.last = result
        return [Stamped(m, t_ns) for m in result.messages]

    def idle(self) -> None:
        pass  # the front thread does the estimator's between-frames work

    def close(self) -> None:
        """Stop the front thread (a frame it is reading or starting is done first) and the capture."""
        self._stop.set()
        self._turns.release()  # a front waiting for its turn sees the flag at once
        self._front.join()
        self.capture.close()
