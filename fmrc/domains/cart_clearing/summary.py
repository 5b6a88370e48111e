"""Per-trial score table of a results file, as `fmrc run cart-clearing` prints it at the end."""

from __future__ import annotations

from typing import Any

from rich.table import Table

from ..dubins_traffic.score import rules_trials
from .score import score_trial

COLUMNS = [("trial", "#"), ("arrival", "arrival"), ("partner", "partner"), ("carts", "carts counted"),
           ("objects_right_fraction", "objects right"), ("time_per_cart_s", "s/cart"),
           ("min_distance_m", "min dist mm"), ("infractions", "infr"), ("grasp_attempts_per_object", "grasps/obj"),
           ("rejected", "rejected"), ("violations", "viol"), ("score_weighted", "weighted"), ("end_reason", "end")]


def trial_row(k: int, trial: dict[str, Any]) -> dict[str, Any]:
    s = score_trial(trial)
    return {**s, "trial": k, "rejected": sum((trial.get("rejected_input_counts") or {}).values()),
            "violations": sum((trial.get("violation_counts") or {}).values())}


def results_table(results: dict[str, Any], title: str | None = None) -> Table:
    """One row per trial; restarted attempts are shown and marked, the footer sums the scored trials."""
    scored_ids = {id(t) for t in rules_trials(results["trials"])}
    rows = []
    for k, t in enumerate(results["trials"]):
        r = trial_row(k, t)
        if id(t) not in scored_ids:
            r["end_reason"] = f"{r['end_reason']} (not scored)"
        r["scored"] = id(t) in scored_ids
        rows.append(r)
    scored = [r for r in rows if r["scored"]]
    totals = {"trial": str(len(scored)),
              "carts": f"{sum(r['carts_counted'] for r in scored)}/{sum(r['carts'] for r in scored)}",
              "infractions": str(sum(r["infractions"] or 0 for r in scored)),
              "score_weighted": f"{sum(r['score_weighted'] for r in scored):.2f}",
              "rejected": str(sum(r["rejected"] for r in rows)), "violations": str(sum(r["violations"] for r in rows))}
    table = Table(title=title, show_footer=True,
                  caption="a cart counts when all its objects are in their signalled bins in priority order, "
                          "none dropped, no clearance infraction, in time (section 9.3)")
    for key, head in COLUMNS:
        table.add_column(head, footer=totals.get(key, ""), justify="left" if key in ("end_reason", "arrival", "partner")
                         else "right")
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
