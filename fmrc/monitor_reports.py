"""The monitor's report of each trial, for a runner node that completes its records with it.

A monitor publishes one report per trial when the trial ends (keyed by its instance's stamp);
the runner node waits for it on its main thread, bounded, and only while a monitor is on the
bus.  Generic over the report type: anything with an ``instance_stamp`` (``fmrc.msgs.Time``).
"""

from __future__ import annotations

import threading
import time
from typing import Any

KEPT = 100  # reports of trials written without them (given up on) are forgotten beyond this


class MonitorReports:
    def __init__(self, monitor_prefix: str, wait_s: float) -> None:
        """``monitor_prefix``: the monitor node's key plus "/" (its liveliness tokens start so)."""
        self.prefix, self.wait_s = monitor_prefix, wait_s
        self._reports: dict[tuple[int, int], Any] = {}
        self._monitors: set[str] = set()
        self._cv = threading.Condition()

    def on_report(self, report: Any) -> None:
        with self._cv:
            self._reports[tuple(report.instance_stamp.as_pair())] = report
            while len(self._reports) > KEPT:
                self._reports.pop(next(iter(self._reports)))
            self._cv.notify_all()

    def on_node(self, node: str, alive: bool) -> None:
        if node.startswith(self.prefix):
            with self._cv:
                (self._monitors.add if alive else self._monitors.discard)(node)
                self._cv.notify_all()

    def wait(self, key: tuple[int, int]) -> tuple[Any | None, str | None]:
        """The report of the trial whose instance is stamped `key`, or None and why it is missing."""
        deadline = time.monotonic() + self.wait_s
        with self._cv:
            while key not in self._reports:
                if not self._monitors:
                    return None, "no monitor on the bus when the trial was written"
                left = deadline - time.monotonic()
                if left <= 0:
                    return None, f"the monitor sent no report within {self.wait_s:g} s (--monitor-wait)"
                self._cv.wait(min(left, 0.5))
            return self._reports.pop(key), None
