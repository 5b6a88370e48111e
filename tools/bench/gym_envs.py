"""Steps per second of the Gymnasium environments in process (fmrc.gym), each against its baseline
run in the same invocation: the bare cores it wraps stepped without the environment (the runner
core, plus for Dubins the e-agents' policies and the monitor core), so the ratio is what the
environment's observations, rewards and checks cost on top of the simulation itself.

    .venv/bin/python tools/bench/gym_envs.py [--steps 2000] [--e-agents 2]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))


def _env_rate(env, steps: int, seed: int) -> float:
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    t0, done = time.perf_counter(), 0
    while done < steps:
        _, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        done += 1
        if terminated or truncated:
            env.reset(seed=seed + done)
    return steps / (time.perf_counter() - t0)


def _dubins_cores_rate(conf: dict, steps: int, seed: int) -> float:
    """MaestroCore + the e-agents (one batch, `act_all`, as the environment plays them) + MonitorCore
    stepped directly, random ego commands."""
    from fmrc.domains.dubins_traffic.eagents import EAgent, act_all
    from fmrc.domains.dubins_traffic.instance import TrialsConfig
    from fmrc.domains.dubins_traffic.lanes import LaneGeometry
    from fmrc.domains.dubins_traffic.messages import twist
    from fmrc.domains.dubins_traffic.monitor import MonitorCore
    from fmrc.domains.dubins_traffic.paths import StandingTracker
    from fmrc.domains.dubins_traffic.policy_kernels import RoutePack
    from fmrc.domains.dubins_traffic.runner import MaestroCore
    from fmrc.msgs import Mode

    rng = np.random.default_rng(seed)
    t0, done = time.perf_counter(), 0
    while done < steps:
        core = MaestroCore(TrialsConfig.from_dict({**conf, "number_trials": 1}), seed + done, clock="lockstep")
        core.begin(1)
        core.handle_mode(int(Mode.START), 1)
        t = core.trial
        inst = t.instance
        geometry = LaneGeometry(inst.rnd, inst.vehicle.width)
        agents = [EAgent(a.name, inst, a.strategy, a.params, seed=k, geometry=geometry)
                  for k, a in enumerate(inst.e_agents)]
        standing, routes = StandingTracker(), RoutePack()
        monitor = MonitorCore(inst, t.cars)
        while core.trial is not None and done < steps:
            core.handle_velocity("ego", twist(*rng.uniform(-1, 1, 2) * [inst.umax, inst.omega_max]), 0)
            for agent, command in zip(agents, act_all(agents, t.steps * 0.05, t.cars, t.poses, standing, routes),
                                      strict=True):
                core.handle_velocity(agent.name, twist(*command), 0)
            core.step(wall_ns=0)
            monitor.observe(t.last_stamp_ns, t.cars, t.poses, t.u)
            done += 1
    return steps / (time.perf_counter() - t0)


def _chains_core_rate(env, steps: int, seed: int) -> float:
    """DynamaestroCore stepped directly with random inputs (same trials configuration)."""
    from fmrc.domains.integrator_chains.messages import Vector, VectorStamped
    from fmrc.domains.integrator_chains.runner import DynamaestroCore, generated_source
    from fmrc.msgs import Header, Mode, Time

    rng = np.random.default_rng(seed)
    t0, done = time.perf_counter(), 0
    while done < steps:
        core = DynamaestroCore(generated_source(env.conf, seed + done), 1, "lockstep")
        core.handle_mode(int(Mode.START), 1)
        t = core.trial
        while core.trial is not None and done < steps:
            stamp = t.start_ns if t.decision_ns is None else t.last_state_ns
            u = (rng.uniform(-1, 1, env.n) * env.u_radius).tolist()
            core.handle_input(VectorStamped(Header(Time.from_ns(stamp)), Vector(u)), stamp)
            core.step(wall_ns=0)
            done += 1
    return steps / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--e-agents", type=int, default=2)
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args(argv)
    from fmrc.gym.chains import IntegratorChainsEnv
    from fmrc.gym.dubins import DEFAULT_TRIALCONF, DubinsTrafficEnv

    agents = [{"type": f"fmrc/{'wander' if k % 2 == 0 else 'blocker'}", "name": f"agent{k}"}
              for k in range(args.e_agents)]
    conf = {**DEFAULT_TRIALCONF, "e-agents": agents, "rnd": {**DEFAULT_TRIALCONF["rnd"], "shape": [4, 4]}}
    chains = IntegratorChainsEnv(n=2, m=3)
    rows = [
        ("fmrc/IntegratorChains-v0 (n=2, m=3)", _env_rate(chains, args.steps, args.seed),
         _chains_core_rate(chains, args.steps, args.seed)),
        (f"fmrc/DubinsTraffic-v0 (4x4, {args.e_agents} e-agents)",
         _env_rate(DubinsTrafficEnv(conf, max_others=max(8, args.e_agents)), args.steps, args.seed),
         _dubins_cores_rate(conf, args.steps, args.seed)),
    ]
    print(f"{'environment':<42} {'env steps/s':>12} {'bare cores steps/s':>19} {'ratio':>6}")
    for name, env_rate, core_rate in rows:
        print(f"{name:<42} {env_rate:>12.0f} {core_rate:>19.0f} {env_rate / core_rate:>6.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
