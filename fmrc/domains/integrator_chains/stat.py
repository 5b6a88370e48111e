"""`fmrc stat`: what the reference's tdstat offered, without its bugs, plus the exact checker.

tdstat read the input columns as the output (rows are ``[sec, nsec, u (n), x (nm)]``)
and crashed on trials without a trajectory; here the output is ``x[0:n]`` and a
trial without a trajectory is reported as such.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from ...config import ConfigError
from ...results import load
from .instance import ProblemInstance
from .labeler import Labeler


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="results file (fmrc's or the reference's)")
    p.add_argument("-s", dest="per_trial", action="store_true", help="summary of every trial")
    p.add_argument("-t", "--trial", type=int, metavar="N", help="probe trial N (default: print its JSON)")
    p.add_argument("-p", dest="instance", action="store_true", help="the problem instance of trial N, as JSON")
    p.add_argument("--word", action="store_true", help="labels of the output at every sample (JSON)")
    p.add_argument("--wordmodrep", action="store_true", help="like --word, without repetitions")
    p.add_argument("--checksat", action="store_true",
                   help="exact continuous-time check of the specification (and of a submitted lasso)")
    p.add_argument("--state", metavar="I", default="", help="state indices: comma-separated or '*'")
    p.add_argument("--input", metavar="I", default="", help="input indices: comma-separated or '*'")
    p.add_argument("--time", action="store_true", help="time-series plot of --state/--input (PNG)")
    p.add_argument("--traj", action="store_true",
                   help="plot of the output in every 3-D (2-D, 1-D) subspace with goals and obstacles (PNG); "
                        "--state chooses output axes")
    p.add_argument("--rrd", metavar="FILE", help="write a rerun recording that animates trial N")
    p.add_argument("-o", "--output", metavar="FILE", help="PNG file for --time/--traj (default: next to FILE)")


def _seconds(pair: list[int]) -> float:
    return pair[0] + pair[1] * 1e-9


def summary(data: dict[str, Any], per_trial: bool) -> str:
    lines = [f"version: {data.get('version')}", f"date: {data.get('date')}",
             f"seed: {data.get('seed', '(not recorded)')}", f"clock: {data.get('clock', '(not recorded)')}",
             f"number of trials: {len(data['trials'])}"]
    if per_trial:
        for k, t in enumerate(data["trials"]):
            inst = ProblemInstance.from_json(t["problem_instance"])
            lines.append(f"trial {k}:")
            lines.append(f"\toutput dimensions: {inst.n}, integrators: {inst.m}, goals: {len(inst.goals)}, "
                         f"obstacles: {len(inst.obstacles)}, period: {inst.period:.6g} s")
            lines.append(f"\tnominal duration (s): {t.get('duration')}")
            if "decision_time" in t:
                lines.append(f"\tdecision duration (s): {_seconds(t['decision_time']) - _seconds(t['start_time']):.4f}")
            else:
                lines.append("\tno decision time included.")
            traj = t.get("trajectory") or []
            if traj:
                lines.append(f"\ttrajectory duration (s): {_seconds(traj[-1]) - _seconds(traj[0]):.4f}")
            lines.append(f"\trealizable: {t['realizable']}" if "realizable" in t
                         else "\tno declaration of realizability included.")
            lines.append(f"\tdiscrete length of trajectory: {len(traj)}" if traj else "\tno trajectory included.")
            if "end_reason" in t:
                lines.append(f"\tend: {t['end_reason']}")
            if "noise_seeds" in t:
                lines.append(f"\tnoise: {t['problem_instance'].get('noise')}, seeds {t['noise_seeds']}")
    lines += noise_summary(data["trials"])
    return "\n".join(lines)


def noise_summary(trials: list[dict]) -> list[str]:
    """Per noise kind: the trials declared realizable that satisfy the spec (exact checker, on the
    true output), with the 95 % Wilson interval of the rate; nothing when no trial has noise."""
    from .checker import check_trial
    from .score import noise_kind, satisfaction_rate

    tally: dict[str, list[int]] = {}
    for k, t in enumerate(trials):
        kind = noise_kind(ProblemInstance.from_json(t["problem_instance"]))
        if kind is None or t.get("realizable") is not True:
            continue
        counts = tally.setdefault(kind, [0, 0])
        counts[0] += check_trial(t, k).satisfied
        counts[1] += 1
    out = []
    for kind, (sat, tried) in tally.items():
        rate = satisfaction_rate(sat, tried)
        lo, hi = rate["wilson95"]
        out.append(f"{kind} noise: {sat}/{tried} trials declared realizable satisfy the spec = "
                   f"{100 * rate['rate']:.1f} % (95 % Wilson interval {100 * lo:.1f}-{100 * hi:.1f} %)")
    return out


def word(inst: ProblemInstance, trial: dict, modrep: bool) -> list[list[str]]:
    labeler = Labeler(inst)
    n = inst.n
    out: list[list[str]] = []
    for row in trial.get("trajectory") or []:
        labels = labeler.labels(np.asarray(row[2 + n:]))
        if not modrep or not out or out[-1] != labels:
            out.append(labels)
    return out


def _indices(text: str, size: int, what: str) -> list[int]:
    if not text.strip():
        return []
    if text.strip() == "*":
        return list(range(size))
    try:
        idx = [int(v) for v in text.split(",")]
    except ValueError:
        raise ConfigError(f"--{what} takes comma-separated integers or '*', got {text!r}") from None
    bad = [i for i in idx if not 0 <= i < size]
    if bad:
        raise ConfigError(f"--{what} indices {bad} are outside [0, {size - 1}]")
    return idx


def checksat(inst: ProblemInstance, trial: dict, index: int) -> dict:
    from msgspec import to_builtins

    from .checker import STATE_ATOL, STATE_RTOL, check_trial

    report = check_trial(trial, index)
    out = {
        "valid": report.valid, "satisfied": report.satisfied, "safe": report.safe,
        # largest gap between a recorded state and the exact ZOH successor of the previous one
        "max_state_mismatch": report.max_state_mismatch,
        "state_tolerance": {"atol": STATE_ATOL, "rtol": STATE_RTOL},
        "goals_visited": report.goals_visited, "goals_missed": report.goals_missed,
        "cycles": to_builtins(report.cycles), "violations": report.violations_json(),
    }
    if trial.get("lasso"):
        from .lasso import Lasso, check_lasso

        lasso = trial["lasso"]
        offset = _seconds(trial["decision_time"]) - _seconds(trial["start_time"]) if "decision_time" in trial else 0.0
        result = check_lasso(inst, Lasso(prefix=lasso["prefix"], loop=lasso["loop"], tolerance=lasso["tolerance"]),
                             offset=offset)
        out["lasso"] = {"proves_spec": result.proves_spec, "closing_error": result.closing_error,
                        "problems": result.problems, "loop_goals": result.loop_goals}
    return out


def run(args: argparse.Namespace) -> int:
    data = load(args.file)
    trials = data["trials"]
    if args.trial is None:
        print(summary(data, args.per_trial))
        return 0
    if not 0 <= args.trial < len(trials):
        raise ConfigError(f"trial {args.trial} is outside the valid range [0, {len(trials) - 1}]")
    if args.word and args.wordmodrep:
        raise ConfigError("--word and --wordmodrep cannot be used together")
    trial = trials[args.trial]
    inst = ProblemInstance.from_json(trial["problem_instance"])
    if args.instance:
        print(json.dumps(trial["problem_instance"]))
        return 0
    if args.checksat:
        print(json.dumps(checksat(inst, trial, args.trial), indent=2))
        return 0
    wants_rows = args.word or args.wordmodrep or args.time or args.traj or args.rrd
    if wants_rows and not trial.get("trajectory"):
        why = "declared unrealizable" if trial.get("realizable") is False else "no decision was made"
        print(f"trial {args.trial} has no trajectory ({why})", file=sys.stderr)
        return 1
    if args.word or args.wordmodrep:
        print(json.dumps(word(inst, trial, modrep=args.wordmodrep)))
        return 0
    base = Path(args.output) if args.output else Path(args.file).with_suffix("")
    rows = np.asarray(trial["trajectory"], dtype=float)
    if args.time:
        from .plot import timeseries_figure

        states = _indices(args.state, inst.n * inst.m, "state")
        inputs = _indices(args.input, inst.n, "input")
        if not states and not inputs:
            states, inputs = list(range(inst.n)), list(range(inst.n))
        out = base if args.output else base.with_name(f"{base.name}-trial{args.trial}-time.png")
        print(timeseries_figure(inst, rows, out, states, inputs))
    if args.traj:
        from .plot import trajectory_figures

        axes = _indices(args.state, inst.n, "state") or None
        if axes is not None and len(axes) > 3:
            raise ConfigError("--traj draws 1, 2 or 3 output axes at a time")
        out = base if args.output else base.with_name(f"{base.name}-trial{args.trial}-traj.png")
        for f in trajectory_figures(inst, rows, out, axes):
            print(f)
    if args.rrd:
        from .checker import check_trial
        from .replay import write_recording

        violations = check_trial(trial, args.trial).violations_json()
        print(write_recording(inst, trial, Path(args.rrd), violations=violations + (trial.get("violations") or [])))
    if not (args.time or args.traj or args.rrd):
        print(json.dumps(trial))
    return 0
