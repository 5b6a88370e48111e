"""Reference controller over seeded trials (lockstep, in one process, the nodes' own cores and policies).

Each trial: a random network of rows x cols in [3..5] x [4..5] (random
connected subgraph, random rigid transform), 1-4 goals, up to 6 e-agents
(wander / blocker / follower), 30 s.  The maestro core steps, the e-agents'
and the reference controller's policies answer every state (the controller
sees only cars within the sensing radius), and the monitor core scores it.
Prints collisions, fraction of goals visited, unnecessary wrong-lane time and
off-road time against the targets of the issue.

    .venv/bin/python tools/bench/dubins_controller.py [--trials 50] [--seconds 30]
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from fmrc.controllers.dubins_traffic.driving import DrivingPolicy  # noqa: E402
from fmrc.domains.dubins_traffic.eagents import EAgent  # noqa: E402
from fmrc.domains.dubins_traffic.instance import TrialsConfig  # noqa: E402
from fmrc.domains.dubins_traffic.messages import twist  # noqa: E402
from fmrc.domains.dubins_traffic.runner import MaestroCore, Mode  # noqa: E402
from fmrc.domains.dubins_traffic.score import score_trial  # noqa: E402
from fmrc.events import TrialDone  # noqa: E402


def trialconf(seconds: int) -> TrialsConfig:
    strategies = ["wander", "blocker", "follower", "wander", "blocker", "wander"]
    return TrialsConfig.from_dict({
        "version": 0, "problem_domain": "dubins_traffic",
        "road_network": {"rows_bounds": [3, 5], "cols_bounds": [4, 5], "keep_fraction": [0.4, 1.0], "length": 3},
        "e-agents": [{"type": f"fmrc/{s}", "name": f"agent{i}"} for i, s in enumerate(strategies)],
        "number_e_agents_bounds": [1, 6], "duration_bounds": [seconds, seconds], "number_goals_bounds": [1, 4]})


def play(core: MaestroCore, watch: Callable[[float, Any, dict[str, EAgent], DrivingPolicy], None] | None = None) -> dict:
    """Play the core's next trial; ``watch(now, trial, agents, ego)`` (optional) sees every state."""
    core.handle_mode(Mode.START, 1)
    inst = core.trial.instance
    agents = {a.name: EAgent(a.name, inst, a.strategy, a.params, seed=k) for k, a in enumerate(inst.e_agents)}
    ego = DrivingPolicy(inst)
    while True:
        t = core.trial
        now = t.steps * core.period_ns / 1e9
        near = {c: t.poses[i].copy() for i, c in enumerate(t.cars)
                if i and np.hypot(*(t.poses[i, :2] - t.poses[0, :2])) <= inst.sensing_radius}
        speeds = t.u.copy()
        if watch is not None:
            watch(now, t, agents, ego)
        commands = [("ego", ego.act(now, t.poses[0].copy(), near))]
        commands += [(n, a.act(now, t.cars, t.poses.copy(), speeds)) for n, a in agents.items()]
        for name, (u, w) in commands:
            core.handle_velocity(name, twist(u, w), 0)
        for ev in core.step(wall_ns=0):
            if isinstance(ev, TrialDone):
                return ev.record


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--trials", type=int, default=50)
    p.add_argument("--seconds", type=int, default=30)
    p.add_argument("--seed", type=int, default=2016)
    args = p.parse_args()
    core = MaestroCore(trialconf(args.seconds), args.seed, clock="lockstep", period=0.05)
    core.begin(0)
    rows = []
    t0 = time.monotonic()
    for k in range(args.trials):
        rec = play(core)
        s = score_trial(rec)
        rows.append(s)
        print(f"trial {k:2d}: {s['rows']}x{s['cols']} {s['e_agents']} e-agents {s['goals']} goals: "
              f"visited {s['goals_fraction']:.2f} visits {s['unique_goal_visits']} coll {s['collisions']} "
              f"wrong(unneeded) {s['wrong_lane_fraction'] * s['duration_s']:.2f} s off-road {s['off_road_s']:.2f} s "
              f"lane dep {s['lane_departures']}", flush=True)
    goals = sum(r["goals"] for r in rows)
    visited = sum(round(r["goals_fraction"] * r["goals"]) for r in rows)
    print(f"\n{len(rows)} trials in {time.monotonic() - t0:.0f} s wall")
    print(f"collisions (ego): {sum(r['collisions'] for r in rows)}  (target 0)")
    print(f"goals visited: {visited}/{goals} = {100 * visited / max(1, goals):.1f} %  (target >= 95 %)")
    print(f"unnecessary wrong-lane time: {sum(r['wrong_lane_fraction'] * r['duration_s'] for r in rows):.2f} s  (target 0)")
    print(f"off-road time: {sum(r['off_road_s'] for r in rows):.2f} s  (target 0)")
    print(f"trials with a collision: {sum(r['collisions'] > 0 for r in rows)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
