"""Violations and infractions marked on the domains' own pictures.

The pictures are the ones `fmrc plot` and `fmrc stat --traj/--time` draw; their
functions take no extra artists, so the report decorates each figure just
before it is saved (`before_save`).  This is the one hook the report adds to
the domains' plotting, kept here so that their code stays as it is; a
``decorate=`` argument of those functions would make it unnecessary.
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import contextmanager

import numpy as np

MARK = {"color": "red", "marker": "X", "markersize": 10, "markeredgecolor": "black", "linestyle": "none",
        "zorder": 20}
MAX_LABELS = 12  # more labels than this hide the picture; the page's table lists every violation


@contextmanager
def before_save(decorate: Callable) -> None:
    """Within the block, every matplotlib figure is passed to ``decorate(fig)`` before it is saved."""
    from matplotlib.figure import Figure

    original = Figure.savefig

    def savefig(self, *args, **kwargs):
        decorate(self)
        return original(self, *args, **kwargs)

    Figure.savefig = savefig
    try:
        yield
    finally:
        Figure.savefig = original


def _seconds(pair) -> float:
    return pair[0] + pair[1] * 1e-9


class ChainsMarks:
    """Marks of integrator-chains violations: where the output was at each violation's time."""

    def __init__(self, trial: dict, n: int, xinit: list[float], violations: list[dict]):
        rows = np.asarray(trial.get("trajectory") or [], dtype=float)
        self.start = _seconds(trial["start_time"])
        self.row0 = rows[0, 0] + rows[0, 1] * 1e-9 if len(rows) else self.start
        self.period = float(trial["problem_instance"].get("period", 0.0))
        times = np.concatenate([[self.start], rows[:, 0] + rows[:, 1] * 1e-9]) if len(rows) else np.array([self.start])
        ys = np.vstack([np.asarray(xinit[:n], dtype=float), rows[:, 2 + n: 2 + 2 * n]]) if len(rows) \
            else np.asarray([xinit[:n]], dtype=float)
        self.points = []  # (label, absolute time, output at that time)
        for v in violations:
            if not isinstance(v.get("time"), list) or v.get("kind") == "goal_never_reached":
                continue  # no place in time: listed in the page's table only
            t = _seconds(v["time"])
            y = np.array([np.interp(t, times, ys[:, j]) for j in range(n)])
            region = f" {v['region']}" if v.get("region") else ""
            self.points.append((f"{v['kind']}{region} @{t - self.start:.2f}s", t, y))

    def __call__(self, fig) -> None:
        if not self.points:
            return
        for ax in fig.axes:
            title = ax.get_title()
            if title in ("state", "input"):  # time series: a line at each violation
                for _, t, _ in self.points:
                    ax.axvline(t - self.row0, color="red", lw=0.8, ls="--", zorder=0)
                continue
            x, y = ax.get_xlabel(), ax.get_ylabel()
            z = ax.get_zlabel() if hasattr(ax, "get_zlabel") else ""
            labelled: set[str] = set()
            for label, t, out in self.points:
                if x == "time (s)" and y.startswith("y"):
                    # the picture's time starts with the output held at Xinit: earlier events sit at 0
                    pos = [max(0.0, t - self.row0 + self.period), out[int(y[1:])]]
                elif z.startswith("y"):
                    pos = [out[int(x[1:])], out[int(y[1:])], out[int(z[1:])]]
                elif x.startswith("y") and y.startswith("y"):
                    pos = [out[int(x[1:])], out[int(y[1:])]]
                else:
                    continue
                ax.plot(*[[p] for p in pos], **MARK)
                kind = label.split(" @")[0]
                if kind not in labelled and len(labelled) < MAX_LABELS:  # the first of each kind and region
                    labelled.add(kind)
                    ax.text(*pos, label, fontsize=7, color="darkred", zorder=21)
        fig.text(0.01, 0.01, "red X: violations found by the exact checker (kind, region, time)", fontsize=7,
                 color="darkred")


class TrafficMarks:
    """Marks of Dubins-traffic infractions at their recorded positions."""

    def __init__(self, trial: dict, infractions: list[dict]):
        start = _seconds(trial["start_time"]) if "start_time" in trial else 0.0
        self.points = []
        for f in infractions:
            stamp = f["header"]["stamp"]
            t = stamp["sec"] + stamp["nanosec"] * 1e-9 - start
            self.points.append((f"{f['kind']} ({', '.join(f['cars'])}) @{t:.1f}s",
                                (f["position"]["x"], f["position"]["y"])))

    def __call__(self, fig) -> None:
        if not self.points:
            return
        ax = fig.axes[0]
        for k, (label, (x, y)) in enumerate(self.points):
            ax.plot([x], [y], **MARK)
            if k < MAX_LABELS:
                ax.annotate(label, (x, y), xytext=(6, 6), textcoords="offset points", fontsize=7, color="darkred",
                            zorder=21)
        fig.text(0.01, 0.01, "red X: the monitor's infractions (kind, cars, time)", fontsize=7, color="darkred")
