"""A rerun (.rrd) recording of a recorded trial: roads, lanes, goals, every car's body and path,
labels and infractions over simulated time.

Written to a file through a RecordingStream with a file sink; no viewer is
ever spawned and nothing is sent anywhere (open the file with `rerun FILE`).
Entity paths: `world/roads`, `world/lanes`, `world/intersections`,
`world/goals`, `world/cars/<car>/body`, `world/cars/<car>/path`,
`world/infractions`, `labels/<car>`, `infractions`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .instance import ProblemInstance
from .lanes import LaneGeometry
from .record import trajectory_poses


def _rr():
    import os

    os.environ.setdefault("RERUN_ANALYTICS", "false")  # rerun writes analytics under HOME otherwise
    import rerun as rr

    return rr


def record_trial(trial: dict, out: str | Path, every: int = 1) -> Path:
    """Write the .rrd of one trial record (as found in a results file); `every` thins the states."""
    rr = _rr()
    inst = ProblemInstance.from_dict(trial["problem_instance"])
    geo = LaneGeometry(inst.rnd, inst.vehicle.width)
    net = inst.rnd
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream("fmrc_dubins_traffic", recording_id=f"trial-{trial.get('trial_seed', 0)}")
    rec.save(str(out))
    h = geo.half_width
    roads, dividers = [], []
    for seg in net.segments:
        a, b = net.segment_world(seg)
        d = (b - a) / np.linalg.norm(b - a)
        n = np.array([-d[1], d[0]])
        roads.append(np.array([a - h * d + h * n, b + h * d + h * n, b + h * d - h * n, a - h * d - h * n,
                               a - h * d + h * n]))
        dividers.append(np.array([a + h * d, b - h * d]))
    rec.log("world/roads", rr.LineStrips2D(roads, colors=[[150, 150, 150]]), static=True)
    rec.log("world/lanes", rr.LineStrips2D(dividers, colors=[[255, 255, 255]], radii=0.01), static=True)
    squares = [np.array([[-h, -h], [h, -h], [h, h], [-h, h], [-h, -h]]) @ net.rotation.T + net.to_world(v)
               for v in net.intersections]
    rec.log("world/intersections", rr.LineStrips2D(squares, colors=[[110, 110, 110]]), static=True)
    goals = net.to_world(np.array(inst.goals, dtype=float)).reshape(-1, 2)
    rec.log("world/goals", rr.Points2D(goals, radii=inst.intersection_radius, colors=[[255, 200, 0, 70]],
                                       labels=[f"t_{g[0]}_{g[1]}" for g in inst.goals]), static=True)
    cars, times, poses, _ = trajectory_poses(trial)
    palette = [[220, 20, 60]] + [[31, 119, 180], [255, 127, 14], [44, 160, 44], [148, 103, 189], [140, 86, 75]] * 20
    for k in range(0, len(times), max(1, every)):
        rec.set_time("sim_time", duration=float(times[k] - times[0]))
        for i, car in enumerate(cars):
            rec.log(f"world/cars/{car}/body", rr.LineStrips2D([np.vstack([o := inst.vehicle.outline(poses[k, i]), o[:1]])],
                                                               colors=[palette[i]], labels=[car]))
            rec.log(f"world/cars/{car}/path", rr.LineStrips2D([poses[: k + 1, i, :2]], colors=[palette[i]], radii=0.01))
    report = trial.get("monitor") or {}
    for sec, nsec, labels in report.get("labels", []):
        rec.set_time("sim_time", duration=sec + nsec * 1e-9 - times[0] if len(times) else 0.0)
        for car in cars:
            mine = [lb[len(car) + 1:] for lb in labels if lb.startswith(car + "_")]
            rec.log(f"labels/{car}", rr.TextLog(" ".join(mine) or "-"))
    for f in report.get("infractions", []):
        stamp = f["header"]["stamp"]
        rec.set_time("sim_time", duration=stamp["sec"] + stamp["nanosec"] * 1e-9 - (times[0] if len(times) else 0.0))
        text = f"{f['kind']}: {', '.join(f['cars'])} {f.get('detail', '')}"
        rec.log("infractions", rr.TextLog(text, level="WARN"))
        rec.log("world/infractions", rr.Points2D([[f["position"]["x"], f["position"]["y"]]], radii=0.15,
                                                 colors=[[255, 0, 0]], labels=[f["kind"]]))
    rec.flush()
    rec.disconnect()
    return out


def record_results(path: str | Path, out: str | Path, trial: int = 0, every: int = 1) -> Path:
    """The .rrd of trial `trial` of a results file (`fmrc stat FILE -t N --rrd OUT`)."""
    from ...config import ConfigError
    from ...results import load

    trials = load(path)["trials"]
    if not 0 <= trial < len(trials):
        raise ConfigError(f"{path}: trial {trial} is outside the valid range [0, {len(trials) - 1}]"
                          if trials else f"{path}: a results file without trials")
    if not trials[trial].get("trajectory"):
        raise ConfigError(f"{path}: trial {trial} was never played: it has no trajectory to replay")
    return record_trial(trials[trial], out, every)


def entity_paths(rrd: str | Path) -> set[str]:
    """Entity paths stored in an .rrd file (read back with rerun's own reader)."""
    from rerun.chunk import RrdReader

    return {chunk.entity_path for chunk in RrdReader(rrd).stream()}
