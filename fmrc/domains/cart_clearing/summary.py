"""Per-trial table of a cart-clearing results file, as `fmrc run cart-clearing` prints it at the end.

The runner's facts (carts that came, objects in their bins, wrong bins, drops, grasps, limits) beside
the scorer's verdict (score.py): the carts that count (section 9.3), the weighted score.
"""

from __future__ import annotations

from typing import Any

from rich.table import Table

from ..dubins_traffic.score import rules_trials
from .score import score_trial

SORTED = ("right_bin", "taken_by_partner")


def trial_row(k: int, trial: dict[str, Any]) -> dict[str, Any]:
    outcomes = [o for c in trial.get("carts") or [] for o in c["objects"].values()]
    grasps = [e for e in trial.get("events") or [] if e["kind"] == "grasp" and e.get("attempt") is not None]
    return {**score_trial(trial), "trial": k, "steps": trial.get("steps", 0),
            "wrong": sum(o in ("wrong_bin", "before_signal") for o in outcomes), "dropped": outcomes.count("dropped"),
            "grasps": len(grasps), "failed": sum(not e["success"] for e in grasps),
            "rejected": sum((trial.get("rejected_input_counts") or {}).values()),
            "violations": sum((trial.get("violation_counts") or {}).values())}


COLUMNS = [("trial", "#"), ("arrival", "arrival"), ("partner", "partner"), ("carts", "counted"),
           ("carts_arrived", "came"), ("objects_right_fraction", "objects right"), ("wrong", "wrong"),
           ("dropped", "dropped"), ("grasps", "grasps"), ("failed", "failed"), ("time_per_cart_s", "s/cart"),
           ("min_distance_m", "min dist mm"), ("infractions", "infr"), ("steps", "steps"), ("rejected", "rejected"),
           ("violations", "viol"), ("score_weighted", "weighted"), ("end_reason", "end")]
TOTALLED = ("carts_arrived", "wrong", "dropped", "grasps", "failed", "infractions", "steps")


def results_table(results: dict[str, Any], title: str | None = None) -> Table:
    """One row per trial; an attempt restarted later is shown and marked, the footer sums the scored trials."""
    scored_ids = {id(t) for t in rules_trials(results["trials"])}
    rows = []
    for k, t in enumerate(results["trials"]):
        r = trial_row(k, t)
        r["scored"] = id(t) in scored_ids
        if not r["scored"]:
            r["end_reason"] = f"{r['end_reason']} (not scored)"
        rows.append(r)
    scored = [r for r in rows if r["scored"]]
    totals = {key: str(sum(r[key] or 0 for r in scored)) for key in TOTALLED}
    totals.update(trial=str(len(scored)),
                  carts=f"{sum(r['carts_counted'] for r in scored)}/{sum(r['carts'] for r in scored)}",
                  score_weighted=f"{sum(r['score_weighted'] for r in scored):.2f}",
                  rejected=str(sum(r["rejected"] for r in rows)), violations=str(sum(r["violations"] for r in rows)))
    table = Table(title=title, show_footer=True,
                  caption="counted: carts whose objects all reached their signalled bins in priority order, none "
                          "dropped, no clearance infraction, in time (section 9.3; fmrc score has the reasons)")
    for key, head in COLUMNS:
        table.add_column(head, footer=totals.get(key, ""),
                         justify="left" if key in ("end_reason", "arrival", "partner") else "right")
    for r in rows:
        table.add_row(*[_fmt(key, r) for key, _ in COLUMNS])
    return table


def _fmt(key: str, r: dict[str, Any]) -> str:
    if key == "carts":
        return f"{r['carts_counted']}/{r['carts']}"
    v = r.get(key)
    if v is None:
        return "-"
    if key == "min_distance_m":
        return f"{v * 1000:.1f}"
    if isinstance(v, float):
        return f"{v:.2f}"
    return str(v)
