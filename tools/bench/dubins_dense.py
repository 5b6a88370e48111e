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
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from dubins_controller import play  # noqa: E402

from fmrc.domains.dubins_traffic.instance import TrialsConfig  # noqa: E402
from fmrc.domains.dubins_traffic.monitor import monitor_record  # noqa: E402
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


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--trials", type=int, default=50)
    p.add_argument("--seconds", type=int, default=120, help="simulated seconds per trial (goals need the time to reach them)")
    p.add_argument("--seed", type=int, default=9)
    p.add_argument("--all-way-stop", action="store_true")
    p.add_argument("--rule-breakers", action="store_true")
    args = p.parse_args()
    print(f"# {' '.join(sys.argv)}")
    cores = [MaestroCore(trialconf(args.seconds, rnd, args.all_way_stop, args.rule_breakers), args.seed + rnd,
                         clock="lockstep", period=0.05) for rnd in (False, True)]
    for core in cores:
        core.begin(0)
    totals = dict(goals=0, visited=0, collisions=0, deadlocks=0, offroad_lawful=0.0, stops_run=0, ego_stops_run=0)
    worst_standing = 0.0
    t0 = time.monotonic()
    for k in range(args.trials):
        rec = play(cores[k % 2])
        s = score_trial(rec)
        report = monitor_record(rec)["summary"]
        cars, times, poses, inputs = trajectory_poses(rec)
        standing = longest_standing(times, inputs[:, 0, 0])
        breakers = {a["name"] for a in rec["problem_instance"]["e-agents"] if a.get("params", {}).get("rule_breaking")}
        offroad = sum(v["off_road_s"] for c, v in report["cars"].items() if c != "ego" and c not in breakers)
        stops = sum(v.get("stops_run", 0) for c, v in report["cars"].items() if c not in breakers)
        visited = round(s["goals_fraction"] * s["goals"])
        totals["goals"] += s["goals"]
        totals["visited"] += visited
        totals["collisions"] += s["collisions"]
        totals["deadlocks"] += standing > 10
        totals["offroad_lawful"] += offroad
        totals["stops_run"] += stops
        totals["ego_stops_run"] += report["ego"].get("stops_run", 0)
        worst_standing = max(worst_standing, standing)
        print(f"trial {k:2d} {'random' if k % 2 else 'grid  '} {s['rows']}x{s['cols']} {s['e_agents']:2d} e-agents: "
              f"goals {visited}/{s['goals']} coll {s['collisions']} longest standing {standing:5.1f} s "
              f"lawful e-agents off road {offroad:.2f} s stops run {stops}", flush=True)
    g = totals["goals"]
    print(f"\n{args.trials} trials ({args.seconds} s each) in {time.monotonic() - t0:.0f} s wall; "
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
