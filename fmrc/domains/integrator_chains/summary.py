"""Per-trial table of a results file, as `fmrc run` prints it at the end.

"reached" counts goals visited at the samples, what a person glances at; the
outcome and the points come from the scorer, whose checker is exact between
samples and whose oracle knows the right realizability answer.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from rich.table import Table

from .instance import ProblemInstance
from .labeler import Labeler


def trial_row(k: int, trial: dict[str, Any]) -> dict[str, Any]:
    inst = ProblemInstance.from_json(trial["problem_instance"])
    n, m = inst.n, inst.m
    row: dict[str, Any] = {
        "trial": k, "n": n, "m": m, "goals": len(inst.goals), "obstacles": len(inst.obstacles),
        "period": inst.period, "duration": trial.get("duration"), "decision": "none",
        "decision_s": None, "steps": 0, "goals_reached": 0,
        "violations": sum((trial.get("violation_counts") or {}).values()) or len(trial.get("violations") or []),
        "rejected": sum((trial.get("rejected_input_counts") or {}).values()),
        "end": trial.get("end_reason", ""),
    }
    if "decision_time" in trial:
        start = trial["start_time"][0] + trial["start_time"][1] * 1e-9
        dec = trial["decision_time"][0] + trial["decision_time"][1] * 1e-9
        row["decision_s"] = dec - start
        row["decision"] = "realizable" if trial.get("realizable") else "unrealizable"
    traj = trial.get("trajectory") or []
    if traj:
        X = np.asarray(traj, dtype=float)[:, 2 + n:]
        labeler = Labeler(inst)
        seen: set[str] = set()
        for x in X:
            seen.update(labeler.labels(x))
        row["steps"] = len(traj)
        row["goals_reached"] = sum(g.label in seen for g in inst.goals)
    return row


def results_table(results: dict[str, Any], title: str | None = None) -> Table:
    from .score import load_rules, score_results

    rows = [trial_row(k, t) for k, t in enumerate(results["trials"])]
    for row in rows:  # an attempt ended by RESTART is recorded, not scored: its trial is its last attempt
        row["outcome"], row["points"] = "not scored (restarted)", None
    for outcome in score_results(results, "", "", load_rules(None)):
        shown = outcome.category in ("violated", "invalid", "cut_short")
        reasons = f" ({', '.join(outcome.reasons)})" if outcome.reasons and shown else ""
        rows[outcome.index]["outcome"] = outcome.category.replace("_", " ") + reasons
        rows[outcome.index]["points"] = outcome.score_2016
    table = Table(title=title, show_footer=True, caption="reached: goals visited at the samples; outcome and "
                  "points (the organisers' 2016 rule): exact check; t_dec s: mean in the footer")
    cols = [("trial", "#"), ("n", "n"), ("m", "m"), ("goals", "goals"), ("obstacles", "obst"),
            ("period", "period"), ("duration", "dur"), ("decision", "decision"),
            ("decision_s", "t_dec s"), ("steps", "steps"), ("goals_reached", "reached"),
            ("outcome", "outcome"), ("points", "2016 pts"), ("violations", "U viol"),
            ("rejected", "rejected"), ("end", "end")]
    totals = _totals(rows)
    for key, head in cols:
        table.add_column(head, footer=totals.get(key, ""),
                         justify="left" if key in ("decision", "end", "outcome") else "right")
    for r in rows:
        table.add_row(*[_fmt(key, r[key], r) for key, _ in cols])
    return table


def _fmt(key: str, v: Any, row: dict) -> str:
    if v is None:
        return "-"
    if key == "period":
        return f"{v:.4f}"
    if key == "decision_s":
        return f"{v:.3f}"
    if key == "points":
        return f"{v:.2f}"
    if key == "goals_reached":
        return f"{v}/{row['goals']}"
    return str(v)


def _totals(rows: list[dict]) -> dict[str, str]:
    if not rows:
        return {"trial": "0"}
    decided = [r for r in rows if r["decision_s"] is not None]
    return {
        "trial": f"{len(rows)}",
        "decision": f"{sum(r['decision'] == 'realizable' for r in rows)}R "
                    f"{sum(r['decision'] == 'unrealizable' for r in rows)}U "
                    f"{sum(r['decision'] == 'none' for r in rows)}-",
        "decision_s": f"{np.mean([r['decision_s'] for r in decided]):.3f}" if decided else "",
        "steps": str(sum(r["steps"] for r in rows)),
        "goals_reached": f"{sum(r['goals_reached'] for r in rows)}/{sum(r['goals'] for r in rows if r['steps'])}",
        "points": f"{sum(r['points'] for r in rows if r['points'] is not None):.2f}",
        "violations": str(sum(r["violations"] for r in rows)),
        "rejected": str(sum(r["rejected"] for r in rows)),
    }
