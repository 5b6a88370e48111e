"""Benchmark of the reference integrator-chains controller (by hand, not a timed test).

Over N seeded trials of a trials configuration (default: the reference's
defaults), played in process against the runner core itself (``DynamaestroCore``,
the instances and durations it draws, its real-time semantics on a simulated
clock: ``common.play_in_process``), it measures:

* decision correct on every instance the oracle knows (and abstentions on the others);
* % of realizable instances whose trial satisfies the spec (exact checker);
* decision time p50/p95 (of the trials decided): ``decide`` plus the first
  input, which the real client computes before it sends the decision;
* optionally ``--late P``: each answer misses its period with probability P.

    .venv/bin/python tools/bench/ic_controller.py -n 300
    .venv/bin/python tools/bench/ic_controller.py -n 300 \\
        --trialconf tests/samples/integrator_chains-trialconf-mc-small-out3-order3.json
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from common import decision_seconds, play_in_process  # noqa: E402

from fmrc.controllers.integrator_chains.reference import ReferencePolicy  # noqa: E402
from fmrc.domains.integrator_chains.checker import check_trial  # noqa: E402
from fmrc.domains.integrator_chains.instance import TrialsConfig  # noqa: E402
from fmrc.domains.integrator_chains.oracle import decide, is_realizable  # noqa: E402
from fmrc.domains.integrator_chains.runner import DynamaestroCore, generated_source  # noqa: E402


def run(conf: TrialsConfig, n: int, seed: int, late: float) -> dict:
    """Fly n trials; returns counts, failures and decision times (s)."""
    out = {"trials": n, "known": 0, "correct": 0, "abstained": 0, "realizable": 0, "satisfied": 0,
           "failures": [], "decision_s": [], "oracle_s": [], "resyncs": 0}
    core = DynamaestroCore(generated_source(conf, seed), n, clock="realtime")
    for k in range(n):
        inst, duration = core.trial.instance, core.trial.duration
        t0 = time.perf_counter()
        truth = is_realizable(decide(inst))
        out["oracle_s"].append(time.perf_counter() - t0)
        policy = ReferencePolicy()
        drops = np.random.default_rng([seed, k, 1]).random(int(duration / inst.period) + 1) < late
        record = play_in_process(core, policy, late=set(np.flatnonzero(drops).tolist()))
        verdict = record.get("realizable")  # None: abstained, no decision sent
        if verdict is not None:
            out["decision_s"].append(decision_seconds(record))
        if truth is not None:
            out["known"] += 1
            out["correct"] += verdict == truth
        if verdict is None:
            out["abstained"] += 1
        if not verdict:
            continue
        out["realizable"] += 1
        check = check_trial(record, k)
        out["resyncs"] += sum(policy.resyncs.values())
        if check.satisfied:
            out["satisfied"] += 1
        else:
            out["failures"].append((k, inst.n, inst.m, len(inst.goals), len(inst.obstacles), duration,
                                    sorted({v.kind for v in check.violations})))
    return out


def report(name: str, r: dict) -> None:
    d = np.array(r["decision_s"]) * 1e3
    print(f"== {name}: {r['trials']} trials")
    print(f"decision correct: {r['correct']}/{r['known']} known to the oracle; abstained {r['abstained']}")
    pct = 100.0 * r["satisfied"] / max(1, r["realizable"])
    print(f"spec satisfied: {r['satisfied']}/{r['realizable']} attempted = {pct:.1f} %")
    if d.size:
        print(f"decision time: p50 {np.percentile(d, 50):.1f} ms, p95 {np.percentile(d, 95):.1f} ms, "
              f"max {d.max():.1f} ms")
    o = np.array(r["oracle_s"]) * 1e3
    print(f"oracle alone: p50 {np.percentile(o, 50):.1f} ms, p95 {np.percentile(o, 95):.1f} ms, max {o.max():.1f} ms")
    print(f"resynchronisations: {r['resyncs']}")
    for f in r["failures"][:20]:
        print("  failed trial %d: n=%d m=%d goals=%d obstacles=%d duration=%d s: %s" % f)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("-n", type=int, default=200, help="instances (default 200)")
    p.add_argument("--seed", type=int, default=2016)
    p.add_argument("--trialconf", action="append", default=[], help="trials configuration(s); default: defaults")
    p.add_argument("--late", type=float, default=0.0, help="probability that an answer misses its period")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    confs = [(path, TrialsConfig.load(path)) for path in args.trialconf] or [("defaults", TrialsConfig())]
    for name, conf in confs:
        report(Path(name).name, run(conf, args.n, args.seed, args.late))
    return 0


if __name__ == "__main__":
    sys.exit(main())
