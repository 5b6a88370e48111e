"""Dense Dubins traffic (issue 9 item 1): the reference controller among 6-10 mixed e-agents.

Seeded lockstep trials in one process on the nodes' own pure cores (the maestro core steps, the
e-agents' and the reference controller's policies answer every state, the controller sees only
cars within the sensing radius, the monitor core labels the trajectory), alternating full 5x5-6x6
grids and random rotated networks on 5x5-6x6 grids; e-agents wander, block and follow, and with
``--rule-breakers`` two of them drive against the traffic now and then.  Targets: zero
collisions, >= 95 % of goals, no deadlock longer than 10 s (the ego standing, |u| < 2 cm/s, for
that long), no e-agent off road unless it is a rule breaker.  ``--all-way-stop`` turns the
intersections into all-way stops (``right_of_way``) and counts the stops run.

    .venv/bin/python tools/bench/dubins_dense.py [--trials 50] [--seconds 120] [--all-way-stop] [--rule-breakers]
        [--only 11,22] [--jobs 2] [--explain]

``--only`` plays chosen trials with the seeds they have in the full run; ``--explain`` prints, when
the ego has stood 10 s, every car near it and the car in its path (who waits for whom).  Each
trial's line ends with a digest of its trajectory (every car's command and pose at every step): the
same digests from two checkouts mean the same driving to the bit.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from dubins_controller import play  # noqa: E402

from fmrc.controllers.dubins_traffic.driving import DrivingPolicy  # noqa: E402
from fmrc.domains.dubins_traffic.eagents import EAgent  # noqa: E402
from fmrc.domains.dubins_traffic.instance import EGO, TrialsConfig  # noqa: E402
from fmrc.domains.dubins_traffic.monitor import monitor_record  # noqa: E402
from fmrc.domains.dubins_traffic.paths import BOX_AIM, free_distance  # noqa: E402
from fmrc.domains.dubins_traffic.record import trajectory_poses  # noqa: E402
from fmrc.domains.dubins_traffic.runner import MaestroCore  # noqa: E402
from fmrc.domains.dubins_traffic.score import score_trial  # noqa: E402

STRATEGIES = ["wander", "blocker", "follower", "wander", "blocker", "follower", "wander", "blocker", "wander", "wander"]
STANDING = 0.02  # m/s


def trialconf(seconds: int, random_network: bool, all_way_stop: bool, rule_breakers: bool) -> TrialsConfig:
    agents = []
    for i, s in enumerate(STRATEGIES):
        params = {"rule_breaking": 0.3} if rule_breakers and i in (3, 7) else {}
        agents.append({"type": f"fmrc/{s}", "name": f"agent{i}", "params": params})
    return TrialsConfig.from_dict({
        "version": 0, "problem_domain": "dubins_traffic",
        "road_network": {"rows_bounds": [5, 6], "cols_bounds": [5, 6], "length": 3,
                         "keep_fraction": [0.4, 1.0] if random_network else 1.0,
                         **({} if random_network else {"transform": [0, 0, 0]})},
        "e-agents": agents, "number_e_agents_bounds": [6, 10], "duration_bounds": [seconds, seconds],
        "number_goals_bounds": [2, 4], "all_way_stop": all_way_stop})


def longest_standing(times: np.ndarray, u: np.ndarray) -> float:
    """Longest stretch (s) with the ego standing."""
    best, since = 0.0, None
    for t, v in zip(times, u, strict=True):
        if abs(v) < STANDING:
            since = t if since is None else since
            best = max(best, t - since)
        else:
            since = None
    return best


class KnotWatcher:
    """Prints who waits for whom once the ego has stood for ``after`` seconds (a deadlock's picture):
    every car near the ego, its speed, the intersection square it is in, and the car in its path."""

    def __init__(self, label: str, after: float = 10.0) -> None:
        self.label, self.after = label, after
        self.since: float | None = None
        self.shown = False
        self.lines: list[str] = []

    def __call__(self, now: float, trial: Any, agents: dict[str, EAgent], ego: DrivingPolicy) -> None:
        if abs(trial.u[0]) >= STANDING:
            self.since, self.shown = None, False
            return
        self.since = now if self.since is None else self.since
        if self.shown or now - self.since < self.after:
            return
        self.shown = True
        geo = ego.geometry
        xy = trial.poses[:, :2]
        self.lines.append(f"  {self.label}: ego standing since {self.since:.1f} s (t = {now:.1f} s):")
        for i, car in enumerate(trial.cars):
            if np.hypot(*(xy[i] - xy[0])) > 2 * ego.instance.sensing_radius:
                continue
            others = np.delete(xy, i, axis=0)
            names = [c for c in trial.cars if c != car]
            if i == 0:
                driver, clearance, look = ego.driver, ego.clearance, ego.body.length + 1.5
                what = "ego"
            else:
                a = agents[car]
                driver, clearance, look = a.driver, a.clearance, a.body.length + a.gap + 1.0
                what = a.strategy + (" (rule breaker)" if a.rule_breaking else "")
            free, k = free_distance(driver.ahead(look), others, clearance)
            square = geo.intersection_at(xy[i])
            waits = f"waits for {names[k]} ({free:.2f} m ahead)" if k >= 0 else "path free"
            if i == 0:
                waits += self._ego_rules(ego, trial.poses[0], others)
            self.lines.append(f"    {car:8s} {what:24s} at ({xy[i, 0]:6.2f}, {xy[i, 1]:6.2f}, {trial.poses[i, 2]:+5.2f}) "
                              f"u {trial.u[i]:.2f} {'square ' + str(square) if square is not None else 'on a road':14s} "
                              f"{waits}")


    @staticmethod
    def _ego_rules(ego: DrivingPolicy, pose: np.ndarray, others: np.ndarray) -> str:
        """What else holds the ego, read off its rules without changing them: its turn at an all-way
        stop, and whether the exit of the square ahead has the room "don't block the box" asks for
        (`BoxRule.limit`'s test, on the true poses)."""
        said = ""
        if ego.stops is not None:
            held = [v for v, car in ego.stops.turn.items() if car == EGO]
            queued = ego.stops.waiting.get(EGO)
            said += (f"; holds the turn at stop {held[0]}" if held else
                     f"; queued at stop {queued[0]}" if queued is not None else "")
        approach = ego.box.approach(ego.driver, pose)
        if approach is not None:
            _, vertex, lane, turn = approach
            box = ego.box
            need = lane.length - ego.driver.s + turn.length + box.half_length + box.keep + BOX_AIM
            room = ego.driver.free_ahead(need + 0.1, others, box.clearance, offset=0.0)
            said += f"; the exit of square {vertex} " + ("has room" if room >= need else
                                                          f"is taken ({room:.2f} of {need:.2f} m free)")
        return said


def trial_core(k: int, args: argparse.Namespace) -> MaestroCore:
    """A core whose next trial is trial ``k`` of the run: even k on full grids, odd on random networks,
    each kind numbered on its own (trial k is number k // 2 of its kind), so any trial can be played
    alone with the seed it has in the full run."""
    random_network = bool(k % 2)
    core = MaestroCore(trialconf(args.seconds, random_network, args.all_way_stop, args.rule_breakers),
                       args.seed + random_network, clock="lockstep", period=0.05)
    core._drawn = k // 2  # the bench's shortcut to trial k // 2 of the run (the core draws trials in order)
    core.begin(0)
    return core


def play_trial(k: int, args: argparse.Namespace) -> dict:
    """Play trial ``k``; its figures and, when the ego knotted, who waited for whom."""
    watcher = KnotWatcher(f"trial {k}") if args.explain else None
    started = time.monotonic()
    rec = play(trial_core(k, args), watcher)
    rec["monitor"] = monitor_record(rec)  # once: the scorer uses it too
    s = score_trial(rec)
    report = rec["monitor"]["summary"]
    _, times, _, inputs = trajectory_poses(rec)
    breakers = {a["name"] for a in rec["problem_instance"]["e-agents"] if a.get("params", {}).get("rule_breaking")}
    return dict(
        k=k, rows=s["rows"], cols=s["cols"], e_agents=s["e_agents"], goals=s["goals"],
        visited=round(s["goals_fraction"] * s["goals"]), collisions=s["collisions"],
        standing=longest_standing(times, inputs[:, 0, 0]),
        offroad=sum(v["off_road_s"] for c, v in report["cars"].items() if c != "ego" and c not in breakers),
        stops=sum(v.get("stops_run", 0) for c, v in report["cars"].items() if c not in breakers),
        ego_stops=report["ego"].get("stops_run", 0), wall=time.monotonic() - started,
        knots=watcher.lines if watcher else [],
        # every car's command and pose at every step: equal digests in two checkouts, the same driving
        digest=hashlib.sha256(json.dumps(list(rec["trajectory"])).encode()).hexdigest()[:16])


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--trials", type=int, default=50)
    p.add_argument("--only", type=lambda v: [int(x) for x in v.split(",")], default=None,
                   help="play only these trials (comma-separated numbers, same seeds as in the full run)")
    p.add_argument("--jobs", type=int, default=1, help="trials played in parallel processes")
    p.add_argument("--explain", action="store_true", help="print who waits for whom when the ego stands 10 s")
    p.add_argument("--seconds", type=int, default=120, help="simulated seconds per trial (goals need the time to reach them)")
    p.add_argument("--seed", type=int, default=9)
    p.add_argument("--all-way-stop", action="store_true")
    p.add_argument("--rule-breakers", action="store_true")
    args = p.parse_args()
    print(f"# {' '.join(sys.argv)}")
    chosen = args.only if args.only is not None else list(range(args.trials))
    totals = dict(goals=0, visited=0, collisions=0, deadlocks=0, offroad_lawful=0.0, stops_run=0, ego_stops_run=0)
    worst_standing = 0.0
    t0 = time.monotonic()
    with ProcessPoolExecutor(args.jobs) if args.jobs > 1 else nullcontext() as pool:
        results = pool.map(play_trial, chosen, [args] * len(chosen)) if pool else (play_trial(k, args) for k in chosen)
        for done, r in enumerate(results, 1):
            totals["goals"] += r["goals"]
            totals["visited"] += r["visited"]
            totals["collisions"] += r["collisions"]
            totals["deadlocks"] += r["standing"] > 10
            totals["offroad_lawful"] += r["offroad"]
            totals["stops_run"] += r["stops"]
            totals["ego_stops_run"] += r["ego_stops"]
            worst_standing = max(worst_standing, r["standing"])
            elapsed = time.monotonic() - t0
            kind = "random" if r["k"] % 2 else "grid  "
            print(f"trial {r['k']:2d} {kind} {r['rows']}x{r['cols']} {r['e_agents']:2d} e-agents: "
                  f"goals {r['visited']}/{r['goals']} coll {r['collisions']} longest standing {r['standing']:5.1f} s "
                  f"lawful e-agents off road {r['offroad']:.2f} s stops run {r['stops']} trajectory {r['digest']}  "
                  f"[{r['wall']:.0f} s; {done}/{len(chosen)} done, {elapsed:.0f} s, "
                  f"~{elapsed / done * (len(chosen) - done):.0f} s left]", flush=True)
            for line in r["knots"]:
                print(line, flush=True)
    g = totals["goals"]
    print(f"\n{len(chosen)} trials ({args.seconds} s each) in {time.monotonic() - t0:.0f} s wall ({args.jobs} jobs); "
          f"all-way stop {'on' if args.all_way_stop else 'off'}, rule breakers {'yes' if args.rule_breakers else 'no'}")
    print(f"collisions (ego): {totals['collisions']}  (target 0)")
    print(f"goals visited: {totals['visited']}/{g} = {100 * totals['visited'] / max(1, g):.1f} %  (target >= 95 %)")
    print(f"deadlocks > 10 s: {totals['deadlocks']}  (longest standing {worst_standing:.1f} s; target 0)")
    print(f"lawful e-agents off road: {totals['offroad_lawful']:.2f} s  (target 0)")
    if args.all_way_stop:
        print(f"stops run by lawful cars: {totals['stops_run']} (ego: {totals['ego_stops_run']})  (target 0)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
