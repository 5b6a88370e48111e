"""Throughput of the exact checker (trajectory rows per second), against a sample-only check.

The baseline, run in the same invocation on the same trajectories, labels every
sample (what the reference's checker did, without its bugs); the exact checker
also decides everything between samples.  Prints rows/s of both and the ratio.

    .venv/bin/python tools/bench/ic_checker.py [--rows 20000]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from fmrc.domains.integrator_chains.checker import check_motion  # noqa: E402
from fmrc.domains.integrator_chains.dynamics import Chain  # noqa: E402
from fmrc.domains.integrator_chains.generator import generate_instance, trial_rng  # noqa: E402
from fmrc.domains.integrator_chains.instance import TrialsConfig  # noqa: E402
from fmrc.domains.integrator_chains.labeler import Labeler  # noqa: E402


def random_motion(inst, rows: int, rng: np.random.Generator):
    chain = Chain(inst.n, inst.m, inst.period)
    u = rng.uniform(-1, 1, size=(rows, inst.n))
    x = np.empty((rows, inst.n * inst.m))
    prev = inst.Xinit
    for k in range(rows):
        prev = x[k] = chain.step(prev, u[k] * 0.2)
    return inst.period * np.arange(1, rows + 1), u * 0.2, x


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rows", type=int, default=20000)
    args = ap.parse_args()
    print(f"# {' '.join(sys.argv)}")
    print(f"{'n':>2} {'m':>2} {'regions':>7} {'rows':>6} {'exact rows/s':>13} {'samples rows/s':>15} {'ratio':>6}")
    for n, m, goals, obstacles in ((1, 1, 2, 2), (2, 2, 4, 4), (3, 3, 10, 4)):
        conf = TrialsConfig(output_dim_bounds=(n, n), number_integrators_bounds=(m, m),
                            number_goals_bounds=(goals, goals), number_obstacles_bounds=(obstacles, obstacles))
        inst = generate_instance(conf, trial_rng(1, n))
        times, u, x = random_motion(inst, args.rows, np.random.default_rng(0))
        t0 = time.perf_counter()
        check_motion(inst, decision=0.0, times=times, inputs=u, states=x)
        exact = args.rows / (time.perf_counter() - t0)
        labeler = Labeler(inst)
        t0 = time.perf_counter()
        for row in x:
            labeler.labels(row)
        sampled = args.rows / (time.perf_counter() - t0)
        print(f"{n:>2} {m:>2} {goals + obstacles:>7} {args.rows:>6} {exact:>13.0f} {sampled:>15.0f} "
              f"{exact / sampled:>6.2f}")


if __name__ == "__main__":
    main()
