"""``fmrc/DubinsTraffic-v0``: a Dubins-traffic trial as a Gymnasium environment, in one process.

The same pure cores as a session over the bus: the maestro's (``MaestroCore``, lockstep, the ego
an anonymous controller), the e-agents' policies (``EAgent``, played in one batch by ``act_all`` as the
maestro plays them, compiled where numba is: the same commands as each agent's own ``act``), the monitor's
(``MonitorCore``) and the scorer's criteria (``score.trial_criteria``), so what an agent learns here is judged over
the bus with the same semantics.  One episode is one trial drawn from the trials configuration
and the seed; it ends (``truncated``) when the trial's hidden duration has elapsed, as over the
bus; ``terminated`` is never set (no state ends a trial early).

Action: ``[a_u, a_omega]`` in [-1, 1]^2, the command ``u = a_u * umax``, ``omega = a_omega *
omega_max`` of the trial's instance (its bounds vary per trial; a command inside them is never
clipped), held over one period (``period``, default 0.05 s).

Observation (a Dict; positions in m, headings in rad, world frame):

- ``ego``: ``[x, y, theta, u, omega]``: the ego's pose and the command it holds (what
  ``ego/odom`` says);
- ``others``: ``(max_others, 4)`` rows ``[x, y, theta, 1]`` of the cars within the instance's
  ``sensing_radius`` of the ego, nearest first (what the pose tracker says without noise or
  latency), rows ``[0, 0, 0, 0]`` when fewer;
- ``goals``: ``(max_goals, 4)`` rows ``[x, y, visited, 1]`` of the instance's goals (``visited``:
  the monitor has seen the ego within the intersection radius of it), zeros beyond them;
- ``time``: ``[simulated s since the trial's first state]``.

Reward: the step's change of the trial's weighted score (``fmrc score``'s default weights, or
``weights``) computed from the monitor's running summary exactly as the scorer computes it from
the record, so an episode's return is the weighted score the scorer gives the trial (time to
begin is 0 here: START is immediate).  ``info``: the monitor's ``labels`` of the state, its new
``infractions`` (dicts), and at the end the ``record`` (as a results file holds it, the monitor's
report included) and ``score_2016`` / ``score_weighted`` of the scorer.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import gymnasium as gym
import msgspec
import numpy as np
from gymnasium import spaces

from ..domains.dubins_traffic.eagents import EAgent, act_all
from ..domains.dubins_traffic.instance import EGO, TrialsConfig
from ..domains.dubins_traffic.lanes import LaneGeometry
from ..domains.dubins_traffic.messages import twist
from ..domains.dubins_traffic.monitor import MonitorCore
from ..domains.dubins_traffic.paths import StandingTracker
from ..domains.dubins_traffic.policy_kernels import RoutePack
from ..domains.dubins_traffic.right_of_way import AllWayStop
from ..domains.dubins_traffic.runner import MaestroCore
from ..domains.dubins_traffic.score import rule_2016, trial_criteria, weighted_score
from ..events import TrialDone
from ..msgs import Mode, Time

# a small default: a 3x3 grid, a wanderer and a blocker, 20-40 s trials
DEFAULT_TRIALCONF: dict[str, Any] = {
    "version": 0, "problem_domain": "dubins_traffic",
    "rnd": {"version": 0, "length": 3, "transform": [0, 0, 0], "shape": [3, 3]},
    "e-agents": [{"type": "fmrc/wander", "name": "agent0"}, {"type": "fmrc/blocker", "name": "agent1"}],
    "duration_bounds": [20, 40], "number_goals_bounds": [1, 3],
}
START_NS = 1_000_000_000  # simulated time of the first state (any positive time would do)


class DubinsTrafficEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, trialconf: dict[str, Any] | None = None, period: float = 0.05, max_others: int = 8,
                 max_goals: int = 4, weights: dict[str, float] | None = None) -> None:
        self.conf = TrialsConfig.from_dict(trialconf or DEFAULT_TRIALCONF, source="trialconf")
        self.period = period
        self.max_others, self.max_goals = max_others, max_goals
        self.weights = weights
        if self.conf.number_goals_bounds[1] > max_goals:
            raise ValueError(f"the trials configuration allows {self.conf.number_goals_bounds[1]} goals; "
                             f"max_goals is {max_goals}")
        inf = np.inf
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = spaces.Dict({
            "ego": spaces.Box(-inf, inf, shape=(5,), dtype=np.float64),
            "others": spaces.Box(-inf, inf, shape=(max_others, 4), dtype=np.float64),
            "goals": spaces.Box(-inf, inf, shape=(max_goals, 4), dtype=np.float64),
            "time": spaces.Box(0.0, inf, shape=(1,), dtype=np.float64),
        })
        self.core: MaestroCore | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        trial_seed = int(self.np_random.integers(2**31))
        self.core = MaestroCore(replace(self.conf, number_trials=1), trial_seed, clock="lockstep",
                                period=self.period)
        self.core.begin(START_NS)
        self.core.handle_mode(int(Mode.START), START_NS)
        t = self.core.trial
        self.instance = inst = t.instance
        self.cars = list(t.cars)
        # one geometry and one all-way-stop core for all, as the maestro's e-agents: `act_all` plays them
        # in one batch (compiled where numba is), the same commands as each agent's own `act`
        geometry = LaneGeometry(inst.rnd, inst.vehicle.width)
        stops = AllWayStop(geometry, inst.vehicle.length) if inst.all_way_stop else None
        self.agents = {a.name: EAgent(a.name, inst, a.strategy, a.params, seed=trial_seed + k, geometry=geometry,
                                      stops=stops) for k, a in enumerate(inst.e_agents)}
        self._standing, self._routes = StandingTracker(), RoutePack()
        self.monitor = MonitorCore(inst, self.cars)
        self._goals_xy = inst.rnd.to_world(np.array(inst.goals, dtype=float)).reshape(-1, 2)
        self._score = 0.0
        labels, _ = self.monitor.observe(START_NS, self.cars, t.poses, np.zeros(len(self.cars)))
        self._score = self._weighted()
        return self._observation(t, np.zeros(len(self.cars)), np.zeros(len(self.cars))), {"labels": labels}

    def step(self, action):
        if self.core is None or self.core.trial is None:
            raise RuntimeError("step() after the episode ended: call reset()")
        t = self.core.trial
        a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        inst = self.instance
        now = t.last_stamp_ns
        self.core.handle_velocity(EGO, twist(a[0] * inst.umax, a[1] * inst.omega_max), now)
        elapsed = t.steps * self.period
        agents = list(self.agents.values())
        for agent, (u, w) in zip(agents, act_all(agents, elapsed, self.cars, t.poses, self._standing, self._routes),
                                 strict=True):
            self.core.handle_velocity(agent.name, twist(u, w), now, sender=None)
        events = self.core.step(wall_ns=0)
        u, omega = t.u, t.omega
        labels, new = self.monitor.observe(t.last_stamp_ns, self.cars, t.poses, u)
        score = self._weighted()
        reward, self._score = score - self._score, score
        info: dict[str, Any] = {"labels": labels, "infractions": [msgspec.to_builtins(f) for f in new]}
        done = [e.record for e in events if isinstance(e, TrialDone)]
        if done:
            record = done[0]
            record["monitor"] = msgspec.to_builtins(self.monitor.report(Time(*record["instance_time"])))
            criteria = trial_criteria(record)
            info.update(record=record, score_2016=rule_2016(criteria),
                        score_weighted=weighted_score(criteria, self.weights))
        return self._observation(t, u, omega), float(reward), False, bool(done), info

    def _weighted(self) -> float:
        """The weighted score of the trial so far, as the scorer computes it from a record."""
        record = {"problem_instance": {"goals": self.instance.goals, "rnd": {"shape": self.instance.rnd.shape}},
                  "cars": self.cars, "start_time": [0, 0], "time_to_begin_s": 0.0,
                  "monitor": {"summary": self.monitor.summary(), "infractions": self.monitor.infractions}}
        return float(weighted_score(trial_criteria(record), self.weights))

    def _observation(self, t: Any, u: np.ndarray, omega: np.ndarray) -> dict[str, np.ndarray]:
        poses = t.poses
        ego = poses[0]
        others = np.zeros((self.max_others, 4))
        d = np.hypot(*(poses[1:, :2] - ego[:2]).T)
        near = [int(k) for k in np.argsort(d, kind="stable") if d[k] <= self.instance.sensing_radius]
        for row, k in enumerate(near[: self.max_others]):
            others[row] = [*poses[k + 1], 1.0]
        goals = np.zeros((self.max_goals, 4))
        for k, xy in enumerate(self._goals_xy):
            goals[k] = [xy[0], xy[1], float(k in self.monitor.visited), 1.0]
        return {"ego": np.array([*ego, u[0], omega[0]], dtype=np.float64), "others": others, "goals": goals,
                "time": np.array([t.steps * self.period])}
