"""A rerun recording (.rrd) that animates a trial: regions, the output's path, its labels."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .instance import ProblemInstance
from .labeler import Labeler
from .plot import projected_box


def write_recording(inst: ProblemInstance, trial: dict, out: Path, axes: tuple[int, ...] | None = None,
                    violations: list[dict] | None = None) -> Path:
    """Write ``out`` (.rrd); the first three output axes are drawn unless ``axes`` says otherwise.
    ``violations`` (``{"kind", "time": [sec, nsec], ...}``) are shown as warnings at their time."""
    os.environ.setdefault("RERUN_ANALYTICS", "false")  # rerun writes analytics under HOME otherwise
    import rerun as rr

    n = inst.n
    axes = tuple(axes or range(min(3, n)))

    def lift(v: np.ndarray) -> list[float]:  # pad 1-D/2-D outputs to 3-D points
        p = [float(v[a]) for a in axes]
        return p + [0.0] * (3 - len(p))

    rec = rr.RecordingStream("fmrc_integrator_chains")
    rec.save(str(out))
    for kind, regions, colour in (("goals", inst.goals, [40, 170, 60, 90]), ("obstacles", inst.obstacles, [210, 40, 40, 90])):
        for r in regions:
            b = projected_box(r.poly, axes)
            if b is None:
                continue
            lo, hi = lift(b[0]), lift(b[1])
            sizes = [max(h - lo_, 1e-3) for lo_, h in zip(lo, hi)]
            rec.log(f"world/{kind}/{r.label}", rr.Boxes3D(mins=[lo], sizes=[sizes], labels=[r.label], colors=[colour]),
                    static=True)
    rows = np.asarray(trial.get("trajectory") or [], dtype=float)
    start = trial["start_time"][0] + trial["start_time"][1] * 1e-9
    labeler = Labeler(inst)
    path: list[list[float]] = [lift(inst.Xinit[:n])]
    rec.set_time("trial_time", duration=0.0)
    rec.log("world/output", rr.Points3D([path[0]], radii=[0.12], colors=[[30, 80, 220]]))
    last_labels: list[str] | None = None
    for row in rows:
        t = row[0] + row[1] * 1e-9 - start
        x = row[2 + n:]
        rec.set_time("trial_time", duration=t)
        path.append(lift(x[:n]))
        rec.log("world/output", rr.Points3D([path[-1]], radii=[0.12], colors=[[30, 80, 220]]))
        rec.log("world/path", rr.LineStrips3D([path], colors=[[30, 80, 220]]))
        for j in range(n):
            rec.log(f"output/y{j}", rr.Scalars(float(x[j])))
        for j, u in enumerate(row[2: 2 + n]):
            rec.log(f"input/u{j}", rr.Scalars(float(u)))
        labels = labeler.labels(x)
        if labels != last_labels:
            rec.log("labels", rr.TextLog(", ".join(labels) or "(none)"))
            last_labels = labels
    for v in violations if violations is not None else trial.get("violations") or []:
        if isinstance(v.get("time"), list):
            rec.set_time("trial_time", duration=v["time"][0] + v["time"][1] * 1e-9 - start)
        rec.log("violations", rr.TextLog(f"{v.get('kind')}: {v.get('region', '')} {v.get('value', '')}",
                                         level="WARN"))
    rec.flush()
    return out
