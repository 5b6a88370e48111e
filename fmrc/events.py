"""What the pure cores of the trial runners hand to their shells, shared by every domain.

A core never does I/O: it returns ``Publish`` (a message for a key) and ``Log``
events, plus its domain's own "trial done" event, and the node that hosts it
carries them out in order.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np


@dataclass
class Publish:
    name: str  # ROS name of the key, resolved in the node's namespace by the bus
    msg: Any


@dataclass
class Log:
    level: str  # "debug" | "info" | "warning"
    text: str


def timing_stats(lateness_ns: list[int], period_ns: int) -> dict:
    """|actual - nominal| step-time percentiles (ms) and the drift of the last step."""
    err = np.abs(np.asarray(lateness_ns, dtype=float)) / 1e6
    return {
        "steps": len(lateness_ns),
        "abs_error_ms_p50": float(np.percentile(err, 50)),
        "abs_error_ms_p99": float(np.percentile(err, 99)),
        "abs_error_ms_max": float(err.max()),
        "worst_step": int(err.argmax()) + 1,  # 1-based step number of the max, to find its cause
        "drift_ms": lateness_ns[-1] / 1e6,
        "period_ms": period_ns / 1e6,
    }


class LogLimiter:
    """At most one log line per kind per ``interval_s``: a controller that sends thousands of bad
    messages must not flood the log.  The lines held back are counted, and the next line of
    the same kind says how many there were.  (Nothing is lost for the record: every rejection
    is still counted and recorded by the core; only the log is thinned.)"""

    def __init__(self, interval_s: float = 1.0, clock: Callable[[], float] = time.monotonic):
        self.interval_s, self._clock = interval_s, clock
        self._last: dict[str, float] = {}
        self._held: dict[str, int] = {}

    def admit(self, kind: str, text: str) -> str | None:
        """The line to log now (with the count of lines held back since the last one), or None."""
        now = self._clock()
        last = self._last.get(kind)
        if last is not None and now - last < self.interval_s:
            self._held[kind] = self._held.get(kind, 0) + 1
            return None
        self._last[kind] = now
        held = self._held.pop(kind, 0)
        return f"{text} (and {held} more like it in the last {now - last:.1f} s)" if held else text
