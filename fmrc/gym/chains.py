"""``fmrc/IntegratorChains-v0``: an integrator-chains trial as a Gymnasium environment, in one process.

The runner's pure core (``DynamaestroCore``, lockstep, the agent an anonymous controller), the
labeler the runner and checker use (``Labeler``) and, at the end, the scorer (``score_trial``: the
exact checker and the oracle) on the very record the runner writes, so what an agent learns here
is judged over the bus with the same semantics.  One episode is one trial of a fixed shape (``n``
output axes, chains of order ``m``) drawn from the trials configuration and the seed; the first
action is the decision "realizable" together with the first input (declaring an instance
unrealizable is not an action here: it ends a trial over the bus); the episode ends
(``truncated``) when the trial's hidden duration has elapsed; ``terminated`` is never set.

Action: the input ``u`` in ``[-1, 1]^n`` times the radius of U of the trials configuration
(``U``, default 1): a box, so an action is never outside U.

Observation (a Dict):

- ``x``: the state, ``n*m`` values interleaved as the runner publishes it (entry ``i*n + j`` is
  the i-th derivative of output axis j);
- ``goals``, ``obstacles``: ``(max_goals | max_obstacles, 2n + 2)`` rows ``[lower (n), upper (n),
  inside, 1]`` of each box region (``inside``: the output is in it now, the labeler's verdict),
  zeros beyond them;
- ``time``: ``[simulated s since the decision]``.

Reward, per step, from the labels of the new state (sampled, so a crossing between two samples
that the exact checker finds is not seen here): +1 when the output enters a goal not yet entered
in the current cycle (a cycle ends when every goal has been entered, as the checker's cycles);
-1 when it is inside an obstacle or outside Y.  ``info``: the state's ``labels``; at the end the
``record`` (as a results file holds it) and the scorer's ``category``, ``score_2016`` and
``score_weighted`` of that record (``fmrc score``'s default rules).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..domains.integrator_chains.instance import TrialsConfig
from ..domains.integrator_chains.labeler import Labeler
from ..domains.integrator_chains.messages import Vector, VectorStamped
from ..domains.integrator_chains.runner import DynamaestroCore, generated_source
from ..events import TrialDone
from ..msgs import Header, Mode, Time

START_NS = 1_000_000_000


class IntegratorChainsEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, n: int = 1, m: int = 2, trialconf: dict[str, Any] | None = None, max_goals: int = 4,
                 max_obstacles: int = 4) -> None:
        from ..config import decode

        conf = {"duration_bounds": [10, 20], **(trialconf or {}),
                "output_dim_bounds": [n, n], "number_integrators_bounds": [m, m]}
        self.conf = decode(conf, TrialsConfig, "trialconf")
        if self.conf.number_goals_bounds[1] > max_goals or self.conf.number_obstacles_bounds[1] > max_obstacles:
            raise ValueError("the trials configuration allows more goals or obstacles than max_goals/max_obstacles")
        self.n, self.m, self.max_goals, self.max_obstacles = n, m, max_goals, max_obstacles
        u = self.conf.U
        self.u_radius = float(u[0] if isinstance(u, list) else u)
        inf = np.inf
        self.action_space = spaces.Box(-1.0, 1.0, shape=(n,), dtype=np.float32)
        self.observation_space = spaces.Dict({
            "x": spaces.Box(-inf, inf, shape=(n * m,), dtype=np.float64),
            "goals": spaces.Box(-inf, inf, shape=(max_goals, 2 * n + 2), dtype=np.float64),
            "obstacles": spaces.Box(-inf, inf, shape=(max_obstacles, 2 * n + 2), dtype=np.float64),
            "time": spaces.Box(0.0, inf, shape=(1,), dtype=np.float64),
        })
        self.core: DynamaestroCore | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.core = DynamaestroCore(generated_source(self.conf, int(self.np_random.integers(2**31))), 1, "lockstep")
        self.core.handle_mode(int(Mode.START), START_NS)
        t = self.core.trial
        self.trial, self.instance = t, t.instance
        self.labeler = Labeler(self.instance)
        self._goal_labels = [g.label for g in self.instance.goals]
        self._obstacle_labels = {o.label for o in self.instance.obstacles}
        self._cycle: set[str] = set()
        self._inside: set[str] = set(self.labeler.labels(t.x))
        return self._observation(), {"labels": sorted(self._inside)}

    def step(self, action):
        if self.core is None or self.core.trial is None:
            raise RuntimeError("step() after the episode ended: call reset()")
        t = self.trial
        u = (np.clip(np.asarray(action, dtype=float), -1.0, 1.0) * self.u_radius).tolist()
        stamp = t.start_ns if t.decision_ns is None else t.last_state_ns
        self.core.handle_input(VectorStamped(Header(Time.from_ns(stamp)), Vector(u)), stamp)
        events = self.core.step(wall_ns=0)
        labels = set(self.labeler.labels(t.x))
        reward = 0.0
        for g in self._goal_labels:
            if g in labels and g not in self._inside and g not in self._cycle:
                reward += 1.0
                self._cycle.add(g)
        if self._cycle >= set(self._goal_labels):
            self._cycle = set()
        y = t.x[: self.n]
        if labels & self._obstacle_labels or (self.instance.Y is not None and not self.instance.Y.contains(y)):
            reward -= 1.0
        self._inside = labels
        info: dict[str, Any] = {"labels": sorted(labels)}
        done = [e.record for e in events if isinstance(e, TrialDone)]
        if done:
            from ..domains.integrator_chains.score import load_rules, score_trial

            record = done[0]
            outcome = score_trial(record, load_rules(None))
            info.update(record=record, category=outcome.category, score_2016=outcome.score_2016,
                        score_weighted=outcome.score_weighted)
        return self._observation(), reward, False, bool(done), info

    def _regions(self, regions: list, rows: int) -> np.ndarray:
        out = np.zeros((rows, 2 * self.n + 2))
        for k, r in enumerate(regions[:rows]):
            box = r.poly.box_bounds()
            lo, hi = box if box is not None else (np.full(self.n, -np.inf), np.full(self.n, np.inf))
            out[k] = [*lo, *hi, float(r.label in self._inside), 1.0]
        return out

    def _observation(self) -> dict[str, np.ndarray]:
        t = self.trial
        return {"x": np.asarray(t.x, dtype=np.float64).copy(),
                "goals": self._regions(self.instance.goals, self.max_goals),
                "obstacles": self._regions(self.instance.obstacles, self.max_obstacles),
                "time": np.array([t.steps * self.instance.period])}
