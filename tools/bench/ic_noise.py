"""Benchmark of the reference integrator-chains controller under process and sensor noise (issue 13).

For each noise bound r (the process noise box ±r on every input axis; the sensor noise box ±r/10
on every published state component, unless --sensor-ratio says otherwise), N seeded trials of the
trials configuration are played in process against the runner core (``common.play_in_process``:
the real-time runner's semantics on a simulated clock), the first bound being r = 0 (noiseless
instances: the baseline of the same invocation).  It prints per bound:

* decisions: the robust oracle's verdict (truth: Realizable / Unrealizable / Unknown) against the
  controller's (realizable, unrealizable, abstained); "wrong" counts a declared verdict the oracle
  contradicts;
* obstacle entries (exact checker on the TRUE output, between samples too), Y exits, inputs outside U;
* satisfied: realizable-by-the-oracle trials whose whole trial satisfies the spec, with the 95 %
  Wilson interval;
* decision time p50 / p95 (decide + the first input), and its ratio to the r = 0 baseline.

    .venv/bin/python tools/bench/ic_noise.py -n 200 --bounds 0 0.005 0.01 0.02 0.05
    .venv/bin/python tools/bench/ic_noise.py -n 100 --signal adversarial --kind gaussian
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from common import decision_seconds, play_in_process  # noqa: E402

from fmrc.controllers.integrator_chains.reference import ReferencePolicy  # noqa: E402
from fmrc.domains.integrator_chains.checker import INPUT_OUTSIDE_U, OBSTACLE, OUTSIDE_Y, check_trial  # noqa: E402
from fmrc.domains.integrator_chains.instance import TrialsConfig  # noqa: E402
from fmrc.domains.integrator_chains.oracle import decide, is_realizable, without_noise  # noqa: E402
from fmrc.domains.integrator_chains.runner import DynamaestroCore, generated_source  # noqa: E402
from fmrc.domains.integrator_chains.score import wilson_interval  # noqa: E402


def noisy_conf(base: dict, r: float, sensor_ratio: float, kind: str, signal: str) -> TrialsConfig:
    conf = dict(base)
    if r > 0:
        for key, bound in (("process_noise", r), ("sensor_noise", r * sensor_ratio)):
            if kind == "bounded":
                conf[key] = {"kind": "bounded", "radius_bounds": [bound, bound], "signal": signal}
            else:  # r is 3σ: the same scale as the bounded box
                conf[key] = {"kind": "gaussian", "std_bounds": [bound / 3, bound / 3]}
    return TrialsConfig.from_json(conf)


def run(conf: TrialsConfig, n: int, seed: int) -> dict:
    out = {"trials": n, "decisions": Counter(), "wrong": 0, "obstacle": 0, "outside_Y": 0, "input_U": 0,
           "realizable": 0, "satisfied": 0, "attempted": 0, "attempt_satisfied": 0, "decision_s": [],
           "not_guaranteed": Counter(), "failures": [], "unknown_nominal_realizable": 0}
    core = DynamaestroCore(generated_source(conf, seed), n, clock="realtime")
    for k in range(n):
        inst = core.trial.instance
        truth = is_realizable(decide(inst))
        if truth is None and is_realizable(decide(without_noise(inst))):
            out["unknown_nominal_realizable"] += 1
        policy = ReferencePolicy()
        record = play_in_process(core, policy)
        verdict = record.get("realizable")
        out["decisions"][(truth, verdict)] += 1
        if verdict is not None:
            out["decision_s"].append(decision_seconds(record))
            out["wrong"] += truth is not None and verdict != truth
        if truth:
            out["realizable"] += 1
        if not verdict:
            continue
        check = check_trial(record, k)
        kinds = check.kinds()
        out["obstacle"] += OBSTACLE in kinds
        out["outside_Y"] += OUTSIDE_Y in kinds
        out["input_U"] += INPUT_OUTSIDE_U in kinds
        out["attempted"] += 1
        out["attempt_satisfied"] += check.satisfied
        if truth:
            out["satisfied"] += check.satisfied
        if policy.tracker is not None:
            for key in ("clipped_inputs", "bound_exceeded", "recovered"):
                out["not_guaranteed"][key] += policy.tracker.counts[key] > 0
        if not check.satisfied:
            out["failures"].append((k, inst.n, inst.m, len(inst.goals), len(inst.obstacles),
                                    record["duration"], sorted(kinds), check.goals_missed))
    return out


def report(r_bound: float, r: dict, baseline_p50: float | None) -> float | None:
    d = np.array([v for v in r["decision_s"] if v is not None]) * 1e3
    dec = r["decisions"]
    truth_counts = Counter()
    for (truth, _), c in dec.items():
        truth_counts[truth] += c
    declared = Counter()
    for (_, verdict), c in dec.items():
        declared[verdict] += c
    sat, real = r["satisfied"], r["realizable"]
    lo, hi = wilson_interval(sat, real)
    print(f"== noise bound r = {r_bound:g}: {r['trials']} trials")
    print(f"oracle: {truth_counts[True]} realizable, {truth_counts[False]} unrealizable, {truth_counts[None]} unknown "
          f"({r['unknown_nominal_realizable']} of them realizable without noise); "
          f"controller: {declared[True]} realizable, {declared[False]} unrealizable, {declared[None]} abstained; "
          f"wrong decisions: {r['wrong']}")
    print(f"obstacle entries: {r['obstacle']}, Y exits: {r['outside_Y']}, inputs outside U: {r['input_U']} "
          f"(of {r['attempted']} attempted)")
    pct = 100.0 * sat / max(1, real)
    print(f"satisfied: {sat}/{real} realizable-by-the-oracle = {pct:.1f} % (95 % Wilson {100 * lo:.1f}-{100 * hi:.1f} %); "
          f"all attempted: {r['attempt_satisfied']}/{r['attempted']}")
    if r["not_guaranteed"]:
        print(f"trials outside the proof: {dict(r['not_guaranteed'])}")
    p50 = None
    if d.size:
        p50 = float(np.percentile(d, 50))
        ratio = "" if not baseline_p50 else f", p50 ratio to r = 0: {p50 / baseline_p50:.2f}"
        print(f"decision time: p50 {p50:.1f} ms, p95 {np.percentile(d, 95):.1f} ms, max {d.max():.1f} ms{ratio}")
    for f in r["failures"][:10]:
        print("  not satisfied: trial %d n=%d m=%d goals=%d obstacles=%d duration=%d s: %s missed %s" % f)
    return p50


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("-n", type=int, default=200, help="instances per bound (default 200)")
    p.add_argument("--seed", type=int, default=2016)
    p.add_argument("--bounds", type=float, nargs="+", default=[0.0, 0.005, 0.01, 0.02, 0.05],
                   help="process noise bounds r (the first should be 0: the baseline)")
    p.add_argument("--sensor-ratio", type=float, default=0.1, help="sensor bound = ratio × r (default 0.1)")
    p.add_argument("--kind", choices=("bounded", "gaussian"), default="bounded")
    p.add_argument("--signal", choices=("random", "adversarial"), default="random")
    p.add_argument("--trialconf", help="trials configuration (default: the reference's defaults)")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    import json

    base = json.loads(Path(args.trialconf).read_text()) if args.trialconf else {}
    baseline = None
    for r in args.bounds:
        p50 = report(r, run(noisy_conf(base, r, args.sensor_ratio, args.kind, args.signal), args.n, args.seed), baseline)
        if r == 0:
            baseline = p50
    return 0


if __name__ == "__main__":
    sys.exit(main())
