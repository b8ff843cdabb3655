"""When a long command stops by itself: a wall-clock budget (``--stop-after-seconds``) and signals (Ctrl-C, SIGTERM).

Both stop at the next chunk boundary with a checkpoint, so a job under a cluster's wall-clock limit or on a
preemptible machine loses at most one chunk; ``--resume`` continues it.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from collections.abc import Callable


class Deadline:
    """``--stop-after-seconds``: whether the loop should stop before its next chunk, with a checkpoint.

    It stops once the next chunk would end past the limit, judged by how long the last one took (with the
    evaluations and checkpoint that followed it), rather than once the limit has passed: a command under a
    hard wall-time cap (a GPU call) then ends within it even when each chunk takes seconds. The first chunk
    of a phase (``phase()``) gives no estimate: it holds its program's compile, which the next does not.
    What it cannot foresee is that compile. ``clock`` is ``time.time`` but for tests.
    """

    def __init__(self, seconds: float | None, start: float, clock: Callable[[], float] = time.time):
        self.seconds, self.start, self.clock = seconds, start, clock
        self.phase()

    def phase(self) -> None:
        """A phase's loop begins: its first chunk compiles, so the estimate starts from its second."""
        self.lap_start: float | None = None
        self.last_lap = 0.0

    def lap(self) -> None:
        """A chunk (and what followed it) has ended: its time is the estimate of the next one's."""
        now = self.clock()
        if self.lap_start is not None:
            self.last_lap = now - self.lap_start
        self.lap_start = now

    def passed(self) -> bool:
        if self.seconds is None:
            return False
        return self.clock() - self.start + self.last_lap > self.seconds


class Signals:
    """While open, SIGINT (Ctrl-C) and SIGTERM ask the training loop to stop at its next chunk boundary.

    The loop then writes a checkpoint and prints the command that continues the run, as
    ``stop_after_seconds`` does. A chunk's state cannot be saved halfway (its inputs are donated to it),
    so the first signal waits for the chunk to end; a second one acts at once, with the handlers that
    were there before (Ctrl-C raises ``KeyboardInterrupt``). Outside the main thread nothing is installed.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.received: int | None = None
        self._before: dict = {}

    def __enter__(self) -> Signals:
        if threading.current_thread() is threading.main_thread():
            self._before = {s: signal.signal(s, self._handle) for s in self.SIGNALS}
        return self

    def __exit__(self, *exc) -> None:
        for s, handler in self._before.items():
            signal.signal(s, handler)
        self._before = {}

    def _handle(self, signum, frame):
        if self.received is not None:  # the second one: what it would have done without us
            self.__exit__()
            signal.raise_signal(signum)
            return
        self.received = signum
        print(f"\n{signal.Signals(signum).name}: stopping at the end of this chunk with a checkpoint "
              "(send it again to quit at once, without one)", file=sys.stderr, flush=True)


