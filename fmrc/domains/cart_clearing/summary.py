"""Per-trial table of a cart-clearing results file, as `fmrc run cart-clearing` prints it at the end.

The columns are the runner's facts (carts, objects, bins, grasps, limits) and the monitor's minimum
clearance; whether a cart *counts* (priority order, clearance, time limit) is the scorer's
(`fmrc score`).
"""

from __future__ import annotations

from typing import Any

from rich.table import Table

SORTED = ("right_bin", "taken_by_partner")


def trial_row(k: int, trial: dict[str, Any]) -> dict[str, Any]:
    carts = trial.get("carts") or []
    outcomes = [o for c in carts for o in c["objects"].values()]
    events = trial.get("events") or []
    grasps = [e for e in events if e["kind"] == "grasp" and e.get("object")]
    monitor = trial.get("monitor") or {}
    inst = trial.get("problem_instance") or {}
    return {
        "trial": k, "variant": (inst.get("arrival") or {}).get("variant", "?"),
        "partner": (inst.get("partner") or {}).get("strategy", "?"),
        "carts": len(carts), "arrived": sum("arrived" in c for c in carts),
        "sorted": sum(bool(c["objects"]) and all(o in SORTED for o in c["objects"].values()) for c in carts),
        "objects": len(outcomes), "right": sum(o in SORTED for o in outcomes),
        "wrong": sum(o in ("wrong_bin", "before_signal") for o in outcomes),
        "dropped": outcomes.count("dropped"), "grasps": len(grasps),
        "failed": sum(not e["success"] for e in grasps),
        "min_clear": monitor.get("min_distance"), "steps": trial.get("steps", 0),
        "rejected": sum((trial.get("rejected_input_counts") or {}).values()),
        "violations": sum((trial.get("violation_counts") or {}).values()),
        "end_reason": trial.get("end_reason", "?"),
    }


COLUMNS = [("trial", "#"), ("variant", "arrival"), ("partner", "partner"), ("carts", "carts"),
           ("arrived", "came"), ("sorted", "sorted"), ("objects", "objects"), ("right", "right bin"),
           ("wrong", "wrong"), ("dropped", "dropped"), ("grasps", "grasps"), ("failed", "failed"),
           ("min_clear", "min clear m"), ("steps", "steps"), ("rejected", "rejected"), ("violations", "viol"),
           ("end_reason", "end")]
TOTALLED = ("carts", "arrived", "sorted", "objects", "right", "wrong", "dropped", "grasps", "failed", "steps",
            "rejected", "violations")


def results_table(results: dict[str, Any], title: str | None = None) -> Table:
    rows = [trial_row(k, t) for k, t in enumerate(results["trials"])]
    table = Table(title=title, show_footer=True, caption="sorted: every object of the cart in its signalled bin "
                  "(or taken by the partner); whether it counts is fmrc score's")
    totals = {key: str(sum(r[key] for r in rows)) for key in TOTALLED}
    totals["trial"] = str(len(rows))
    for key, head in COLUMNS:
        table.add_column(head, footer=totals.get(key, ""), justify="left" if key == "end_reason" else "right")
    for r in rows:
        table.add_row(*[("-" if r[key] is None else f"{r[key]:.3f}" if isinstance(r[key], float) else str(r[key]))
                        for key, _ in COLUMNS])
    return table
