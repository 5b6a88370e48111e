"""PNG pictures of a road network, a problem instance, or a recorded trial (matplotlib, Agg backend).

Roads are drawn 4w wide with their lane divider and one arrow in each lane (every
road is two-way: traffic keeps to the right), intersection squares, goals with
their intersection radius, spawn poses as car bodies with a heading tick, and,
for a trial, every car's path: the ego's thick and coloured by simulated time
(colour bar), each e-agent's thin in a colour of its own with a dot every
`TICK_S` seconds; start (circle) and end (the car's body, named) of every path;
and, with `infractions` (the monitor's records; `fmrc plot` passes the trial's),
each collision, off-road, wrong-lane and lane-departure episode marked where it
began, labelled with its car and time.  A legend names all of it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from ...config import ConfigError
from .instance import DEFAULT_VEHICLE, EGO, ProblemInstance
from .lanes import LaneGeometry
from .roads import RoadNetwork, load_rnd

TICK_S = 5.0  # s between the time dots on the e-agents' paths
# marker of each kind of infraction (the monitor's kinds)
INFRACTION_MARKS = {"collision": ("X", "red"), "off_road": ("v", "darkorange"), "wrong_lane": ("D", "magenta"),
                    "lane_departure": ("P", "purple")}
MAX_LABELS = 12  # more labels than this hide the picture


def _load(path: Path, trial: int | None) -> tuple[RoadNetwork, ProblemInstance | None, dict | None]:
    """The network, instance and trial `trial` of the file (None: a results file's first played one)."""
    if path.suffix == ".rnd":
        _no_trials(path, trial)
        return load_rnd(path), None, None
    data = json.loads(path.read_text())
    if isinstance(data, dict) and "trials" in data:
        trials = data["trials"]
        if not trials:
            raise ConfigError(f"{path}: a results file without trials")
        if trial is None:
            record = next((t for t in trials if t.get("trajectory")), trials[0])
        elif not 0 <= trial < len(trials):
            raise ConfigError(f"{path}: trial {trial} is outside the valid range [0, {len(trials) - 1}]")
        else:
            record = trials[trial]
        inst = ProblemInstance.from_dict(record["problem_instance"])
        return inst.rnd, inst, record
    _no_trials(path, trial)
    if isinstance(data, dict) and "goals" in data:
        inst = ProblemInstance.from_dict(data)
        return inst.rnd, inst, None
    return RoadNetwork.from_dict(data), None, None


def _no_trials(path: Path, trial: int | None) -> None:
    if trial not in (None, 0):
        raise ConfigError(f"{path}: -t {trial}: the file is not a results file, it has no trials")


def plot_path(path: str | Path, out: str | Path, trial: int | None = None) -> Path:
    """Draw the file's network (and instance, and trial `trial` of a results file, with the monitor's
    infractions) into `out`; a results file without `trial` draws its first played trial."""
    network, instance, record = _load(Path(path), trial)
    infractions = None
    if record is not None and record.get("trajectory"):
        report = record.get("monitor")
        if report is None:  # no live report recorded: the same core offline
            from .monitor import monitor_record

            report = monitor_record(record)
        infractions = report.get("infractions", [])
    return plot_network(network, out, instance, record, title=Path(path).name, infractions=infractions)


def plot_network(network: RoadNetwork, out: str | Path, instance: ProblemInstance | None = None,
                 trial: dict | None = None, title: str | None = None, infractions: list[dict] | None = None) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Polygon

    vehicle = instance.vehicle if instance is not None else DEFAULT_VEHICLE
    geo = LaneGeometry(network, vehicle.width)
    h = geo.half_width
    fig, ax = plt.subplots(figsize=(8, 9) if trial is not None else (8, 8), dpi=110, layout="constrained")
    rot = network.rotation
    for seg in network.segments:
        a, b = network.segment_world(seg)
        d = (b - a) / np.linalg.norm(b - a)
        n = np.array([-d[1], d[0]])
        corners = [a - h * d + h * n, b + h * d + h * n, b + h * d - h * n, a - h * d - h * n]
        ax.add_patch(Polygon(corners, closed=True, facecolor="0.82", edgecolor="0.55", lw=0.8, zorder=1))
    for seg in network.segments:
        a, b = network.segment_world(seg)
        d = (b - a) / np.linalg.norm(b - a)
        p, q = a + h * d, b - h * d
        ax.plot([p[0], q[0]], [p[1], q[1]], color="white", lw=1.2, ls=(0, (4, 3)), zorder=2)
        n = np.array([-d[1], d[0]])
        for side in (-1.0, 1.0):  # right lane along the segment, left lane against it: two-way
            mid = (a + b) / 2 + side * geo.vehicle_width * n
            heading = -side * d
            ax.annotate("", xy=mid + 0.25 * heading, xytext=mid - 0.25 * heading,
                        arrowprops={"arrowstyle": "->", "color": "0.35", "lw": 1.0}, zorder=3)
    for v in network.intersections:
        c = network.to_world(v)
        square = np.array([[-h, -h], [h, -h], [h, h], [-h, h]]) @ rot.T + c
        ax.add_patch(Polygon(square, closed=True, facecolor="0.75", edgecolor="none", zorder=2))
        ax.text(c[0], c[1], f"{v[0]},{v[1]}", fontsize=6, ha="center", va="center", color="0.3", zorder=4)
    if instance is not None:
        for g in instance.goals:
            c = network.to_world(g)
            ax.add_patch(Circle(c, instance.intersection_radius, facecolor="gold", alpha=0.25, edgecolor="goldenrod",
                                zorder=3))
            ax.plot(*c, marker="*", color="goldenrod", ms=14, zorder=5)
        played = trial is not None and bool(trial.get("trajectory"))
        colours = _colours(len(instance.spawn or {}) or 1)
        for k, (car, pose) in enumerate((instance.spawn or {}).items() if not played else ()):
            _car(ax, vehicle, pose, colours[k], car)  # a played trial marks its starts itself
    if trial is not None and trial.get("trajectory"):
        _paths(fig, ax, vehicle, trial, infractions or [])
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.margins(0.05)
    ax.set_title(title or "road network")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def _paths(fig, ax, vehicle, trial: dict, infractions: list[dict]) -> None:
    """Every car's path with its start, end and time; the infractions; the legend."""
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D

    from .record import trajectory_poses

    cars, times, poses, _ = trajectory_poses(trial)
    t = times - times[0]
    colours = _colours(len(cars))
    handles = []
    for k, car in enumerate(cars):
        xy = poses[:, k, :2]
        if car == EGO:
            segments = np.stack([xy[:-1], xy[1:]], axis=1)
            line = LineCollection(segments, cmap="viridis", linewidths=3.0, zorder=6)
            line.set_array(t[1:])
            ax.add_collection(line)
            fig.colorbar(line, ax=ax, fraction=0.035, pad=0.02, label=f"{EGO}'s simulated time (s)")
            handles.append(Line2D([], [], color="tab:green", lw=3.0, label=f"{EGO} (controller), coloured by time"))
        else:
            ax.plot(xy[:, 0], xy[:, 1], color=colours[k], lw=1.0, alpha=0.8, ls="--", zorder=6)
            ticks = np.searchsorted(t, np.arange(TICK_S, t[-1] + 1e-9, TICK_S))
            ax.plot(xy[ticks, 0], xy[ticks, 1], ".", color=colours[k], ms=5, zorder=6)
            handles.append(Line2D([], [], color=colours[k], lw=1.0, ls="--", marker=".",
                                  label=f"e-agent {car} (dot every {TICK_S:g} s)"))
        ax.plot(*xy[0], "o", ms=7, mfc="white", mec=colours[k], mew=2, zorder=9)
        _car(ax, vehicle, poses[-1, k], colours[k], car, alpha=0.6)
    handles += [Line2D([], [], ls="none", marker="o", mfc="white", mec="black", label="start"),
                Line2D([], [], ls="none", marker="s", mfc="0.6", mec="black", label=f"end: the car's body at {t[-1]:.1f} s"),
                Line2D([], [], ls="none", marker="*", color="goldenrod", ms=10, label="goal")]
    start = times[0]
    seen: set[str] = set()
    for n, f in enumerate(infractions):
        marker, colour = INFRACTION_MARKS.get(f["kind"], ("x", "black"))
        stamp = f["header"]["stamp"]
        when = stamp["sec"] + stamp["nanosec"] * 1e-9 - start
        x, y = f["position"]["x"], f["position"]["y"]
        ax.plot([x], [y], marker=marker, color=colour, ms=10, mec="black", ls="none", zorder=20)
        if n < MAX_LABELS:
            ax.annotate(f"{f['kind']} {'/'.join(f['cars'])} @{when:.1f}s", (x, y), xytext=(6, 6),
                        textcoords="offset points", fontsize=7, color=colour, zorder=21)
        if f["kind"] not in seen:
            seen.add(f["kind"])
            handles.append(Line2D([], [], ls="none", marker=marker, color=colour, mec="black", ms=9,
                                  label=f"{f['kind']} (where it began)"))
    if len(infractions) > MAX_LABELS:
        ax.text(0.01, 0.01, f"{len(infractions)} infractions, {MAX_LABELS} labelled", transform=ax.transAxes,
                fontsize=7, color="darkred")
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(0.0, -0.08), ncol=3, fontsize=7, frameon=False)


def _colours(n: int) -> list[Any]:
    import matplotlib

    cmap = matplotlib.colormaps["tab10"]
    return ["crimson"] + [cmap(i % 10) for i in range(max(n - 1, 0))]


def _car(ax, vehicle, pose, colour, label: str | None, alpha: float = 1.0) -> None:
    from matplotlib.patches import Polygon

    x, y, t = (float(v) for v in pose)
    ax.add_patch(Polygon(vehicle.outline((x, y, t)), closed=True, facecolor=colour, edgecolor="black", lw=0.6,
                         alpha=alpha, zorder=7))
    r = vehicle.length / 2
    ax.plot([x, x + r * np.cos(t)], [y, y + r * np.sin(t)], color="black", lw=1.0, zorder=8)
    if label:
        ax.text(x, y + vehicle.width, label, fontsize=7, ha="center", va="bottom", zorder=9)
