"""Per-trial table of a results file, as `fmrc run` prints it at the end.

Goals and obstacles are checked at the samples here, which is what a person
wants to glance at after a run; the exact, between-samples verdict belongs to
the checker.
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
        "decision_s": None, "steps": 0, "goals_reached": 0, "obstacle_samples": 0,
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
        hits = 0
        for x in X:
            labels = labeler.labels(x)
            seen.update(labels)
            hits += any(lb.startswith("obstacle") for lb in labels)
        row["steps"] = len(traj)
        row["goals_reached"] = sum(g.label in seen for g in inst.goals)
        row["obstacle_samples"] = hits
    return row


def results_table(results: dict[str, Any], title: str | None = None) -> Table:
    rows = [trial_row(k, t) for k, t in enumerate(results["trials"])]
    table = Table(title=title, show_footer=True, caption="goals reached and time in obstacles are read at the "
                  "samples; t_dec s: mean in the footer")
    cols = [("trial", "#"), ("n", "n"), ("m", "m"), ("goals", "goals"), ("obstacles", "obst"),
            ("period", "period"), ("duration", "dur"), ("decision", "decision"),
            ("decision_s", "t_dec s"), ("steps", "steps"), ("goals_reached", "reached"),
            ("obstacle_samples", "in obst"), ("violations", "U viol"),
            ("rejected", "rejected"), ("end", "end")]
    totals = _totals(rows)
    for key, head in cols:
        table.add_column(head, footer=totals.get(key, ""), justify="left" if key in ("decision", "end") else "right")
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
        "obstacle_samples": str(sum(r["obstacle_samples"] for r in rows)),
        "violations": str(sum(r["violations"] for r in rows)),
        "rejected": str(sum(r["rejected"] for r in rows)),
    }
