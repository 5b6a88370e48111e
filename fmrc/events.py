"""What the pure cores of the trial runners hand to their shells, shared by every domain.

A core never does I/O: it returns ``Publish`` (a message for a key) and ``Log``
events, plus its domain's own "trial done" event, and the node that hosts it
carries them out in order.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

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
