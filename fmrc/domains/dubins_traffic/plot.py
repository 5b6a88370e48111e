"""PNG pictures of a road network, a problem instance, or a recorded trial (matplotlib, Agg backend).

Roads are drawn 4w wide with their lane divider and direction arrows (the
arrow is the direction of the segment; traffic along it keeps to the right of
it), intersection squares, goals with their intersection radius, spawn poses
as car bodies with a heading tick, and, for a trial, every car's path.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from .instance import DEFAULT_VEHICLE, ProblemInstance
from .lanes import LaneGeometry
from .roads import RoadNetwork, load_rnd


def _load(path: Path) -> tuple[RoadNetwork, ProblemInstance | None, dict | None]:
    if path.suffix == ".rnd":
        return load_rnd(path), None, None
    data = json.loads(path.read_text())
    if isinstance(data, dict) and "trials" in data:
        trial = next((t for t in data["trials"] if t.get("trajectory")), data["trials"][0] if data["trials"] else None)
        if trial is None:
            raise ValueError(f"{path}: a results file without trials")
        inst = ProblemInstance.from_dict(trial["problem_instance"])
        return inst.rnd, inst, trial
    if isinstance(data, dict) and "goals" in data:
        inst = ProblemInstance.from_dict(data)
        return inst.rnd, inst, None
    return RoadNetwork.from_dict(data), None, None


def plot_path(path: str | Path, out: str | Path) -> Path:
    """Draw the file's network (and instance, and first played trial) into `out`."""
    network, instance, trial = _load(Path(path))
    return plot_network(network, out, instance, trial, title=Path(path).name)


def plot_network(network: RoadNetwork, out: str | Path, instance: ProblemInstance | None = None,
                 trial: dict | None = None, title: str | None = None) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Polygon

    vehicle = instance.vehicle if instance is not None else DEFAULT_VEHICLE
    geo = LaneGeometry(network, vehicle.width)
    h = geo.half_width
    fig, ax = plt.subplots(figsize=(8, 8), dpi=110)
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
        mid = (a + b) / 2 - geo.vehicle_width * np.array([-d[1], d[0]])
        ax.annotate("", xy=mid + 0.25 * d, xytext=mid - 0.25 * d,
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
        colours = _colours(len(instance.spawn or {}) or 1)
        for k, (car, pose) in enumerate((instance.spawn or {}).items()):
            _car(ax, vehicle, pose, colours[k], car)
    if trial is not None and trial.get("trajectory"):
        from .record import trajectory_poses

        cars, _, poses, _ = trajectory_poses(trial)
        colours = _colours(len(cars))
        for k in range(len(cars)):
            ax.plot(poses[:, k, 0], poses[:, k, 1], color=colours[k], lw=1.3, alpha=0.8, zorder=6)
            _car(ax, vehicle, poses[-1, k], colours[k], None, alpha=0.5)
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
