"""A trial's record in this domain's results files: the trajectory's layout and its readers.

The runner writes every state as a row ``[sec, nanosec, then per car u, omega, x, y, theta]``
(``trajectory_columns`` names them in the record); scoring, the monitor's offline run, plots
and replays read the rows back through ``trajectory_poses``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ...results import trajectory_rows

CAR_COLUMNS = ("u", "omega", "x", "y", "theta")


def trajectory_columns(cars: list[str]) -> list[str]:
    """The names of a row's columns, as recorded in ``trajectory_columns``."""
    return ["sec", "nanosec"] + [f"{c}.{v}" for c in cars for v in CAR_COLUMNS]


def trajectory_poses(record: dict[str, Any]) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
    """(cars, times s (T,), poses (T, N, 3), inputs (T, N, 2)) of a recorded trial."""
    cars = record["cars"]
    rows = trajectory_rows(record, 2 + len(CAR_COLUMNS) * len(cars))
    times = rows[:, 0] + rows[:, 1] * 1e-9
    per = rows[:, 2:].reshape(len(rows), len(cars), len(CAR_COLUMNS))
    return cars, times, per[:, :, 2:5], per[:, :, 0:2]
