"""Scaling of the reference integrator-chains controller and the oracle (by hand, not a test).

Criterion 4 of section 6.4: decision time as the number of integrators m and
the output dimension n grow.  For each size, K seeded instances (the default
configuration's goals, obstacles, Y, U and periods, with n or m fixed) are
decided by the oracle alone and by the reference controller (decide plus the
first input, as the client sends them); realizable ones are then flown
in process against the runner core (``common.play_in_process``) for a horizon,
and the first goal visit is found by the exact checker.  Prints a table and writes docs/img/ic_scaling.png.

    .venv/bin/python tools/bench/ic_scaling.py            # n = 1..12 at m = 2, m = 1..10 at n = 2
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from common import decision_seconds, play_in_process  # noqa: E402

from fmrc.controllers.integrator_chains.reference import ReferencePolicy  # noqa: E402
from fmrc.domains.integrator_chains.checker import check_trial  # noqa: E402
from fmrc.domains.integrator_chains.generator import generate_instance, trial_rng  # noqa: E402
from fmrc.domains.integrator_chains.instance import TrialsConfig  # noqa: E402
from fmrc.domains.integrator_chains.oracle import decide  # noqa: E402
from fmrc.domains.integrator_chains.runner import DynamaestroCore, TrialSource  # noqa: E402


def measure(n: int, m: int, k: int, seed: int, horizon: float) -> dict:
    """Median oracle and reference decision times (ms), median time to the first goal (s)."""
    conf = replace(TrialsConfig(), output_dim_bounds=(n, n), number_integrators_bounds=(m, m))
    oracle_ms, ref_ms, first_goal, attempted = [], [], [], 0
    for i in range(k):
        inst = generate_instance(conf, trial_rng(seed, 1000 * n + 10 * m + i))
        t0 = time.perf_counter()
        decide(inst)
        oracle_ms.append((time.perf_counter() - t0) * 1e3)
        core = DynamaestroCore(TrialSource(lambda _: (inst, math.ceil(horizon), {})), 1, clock="realtime")
        record = play_in_process(core, ReferencePolicy())
        verdict = record.get("realizable")  # None: abstained, no decision sent
        if verdict is not None:
            ref_ms.append(decision_seconds(record) * 1e3)
        if not verdict or not inst.goals:
            continue
        attempted += 1
        check = check_trial(record)
        visits = [g.first_visit for g in check.goals if g.first_visit is not None]
        if visits:
            first_goal.append(min(visits))
    med = lambda v: float(np.median(v)) if v else float("nan")  # noqa: E731
    return {"n": n, "m": m, "oracle_ms": med(oracle_ms), "reference_ms": med(ref_ms),
            "reference_ms_max": max(ref_ms, default=float("nan")), "first_goal_s": med(first_goal),
            "attempted": attempted, "reached": len(first_goal), "k": k}


def table(title: str, rows: list[dict]) -> None:
    print(f"\n{title}")
    print(f"{'n':>3} {'m':>3} {'oracle ms':>10} {'reference ms':>13} {'ref max ms':>11} "
          f"{'first goal s':>13} {'reached/attempted':>18}")
    for r in rows:
        print(f"{r['n']:>3} {r['m']:>3} {r['oracle_ms']:>10.1f} {r['reference_ms']:>13.1f} "
              f"{r['reference_ms_max']:>11.1f} {r['first_goal_s']:>13.2f} {r['reached']:>8}/{r['attempted']:<9}")


def plot(by_n: list[dict], by_m: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    for col, (rows, key, label) in enumerate(((by_n, "n", "output dimension n (m = 2)"),
                                              (by_m, "m", "number of integrators m (n = 2)"))):
        x = [r[key] for r in rows]
        ax = axes[0, col]
        ax.semilogy(x, [r["oracle_ms"] for r in rows], "o-", label="oracle")
        ax.semilogy(x, [r["reference_ms"] for r in rows], "s-", label="reference controller")
        ax.axhline(100, color="grey", ls=":", label="100 ms")
        ax.set_xlabel(label)
        ax.set_ylabel("decision time, median (ms)")
        ax.legend()
        ax.grid(True, which="both", alpha=0.3)
        ax = axes[1, col]
        ax.plot(x, [r["first_goal_s"] for r in rows], "d-", color="tab:green")
        ax.set_xlabel(label)
        ax.set_ylabel("time to the first goal, median (s)")
        ax.grid(True, alpha=0.3)
    fig.suptitle("Integrator chains: scaling of the reference controller and the oracle")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("-k", type=int, default=5, help="instances per size (default 5)")
    p.add_argument("--seed", type=int, default=6)
    p.add_argument("--n", type=int, nargs="+", default=[1, 2, 3, 4, 5, 6, 8, 10, 12])
    p.add_argument("--m", type=int, nargs="+", default=[1, 2, 3, 4, 5, 6, 7, 8, 10])
    p.add_argument("--horizon", type=float, default=120.0, help="s flown looking for the first goal")
    p.add_argument("--png", default=str(ROOT / "docs" / "img" / "ic_scaling.png"))
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    by_n = [measure(n, 2, args.k, args.seed, args.horizon) for n in args.n]
    table("as n grows (m = 2)", by_n)
    by_m = [measure(2, m, args.k, args.seed, args.horizon) for m in args.m]
    table("as m grows (n = 2)", by_m)
    plot(by_n, by_m, Path(args.png))
    print(f"\nplot: {args.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
