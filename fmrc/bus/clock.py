"""Wall time for stamps, monotonic time for scheduling.

Stamps are epoch nanoseconds, but they are derived from the monotonic clock
(anchored once at start) so that an NTP jump never moves a deadline.  Steps are
scheduled against absolute deadlines: a late step does not delay the next one,
so time never drifts (the reference's ros::Rate drifted 52 ms in 23 s).
"""

from __future__ import annotations

import time

# time.sleep overshoots by tens of microseconds; finish the last stretch spinning
_SPIN_NS = 150_000


class RealClock:
    def __init__(self) -> None:
        self._epoch0 = time.time_ns()
        self._mono0 = time.monotonic_ns()

    def now_ns(self) -> int:
        """Epoch time in ns that advances with the monotonic clock."""
        return self._epoch0 + (time.monotonic_ns() - self._mono0)

    def sleep_until(self, deadline_ns: int) -> int:
        """Sleep until the epoch-ns ``deadline_ns``; return the time woken (epoch ns)."""
        mono_deadline = deadline_ns - self._epoch0 + self._mono0
        remaining = mono_deadline - time.monotonic_ns()
        if remaining > _SPIN_NS:
            time.sleep((remaining - _SPIN_NS) / 1e9)
        while time.monotonic_ns() < mono_deadline:
            pass
        return self.now_ns()

    def sleep_until_released(self, lock, deadline_ns: int) -> int:
        """``sleep_until`` with ``lock`` (held once by the caller) released meanwhile, so that
        callbacks (inputs, mode requests) are taken while a node waits for its next step."""
        lock.release()
        try:
            return self.sleep_until(deadline_ns)
        finally:
            lock.acquire()
