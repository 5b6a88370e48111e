"""Per-trial score table of a results file, as `fmrc run dubins-traffic` prints it at the end."""

from __future__ import annotations

from typing import Any

from rich.table import Table

from .score import rules_trials, score_trial


def trial_row(k: int, trial: dict[str, Any]) -> dict[str, Any]:
    s = score_trial(trial)
    return {**s, "trial": k, "steps": trial.get("steps", 0),
            "rejected": sum((trial.get("rejected_input_counts") or {}).values()),
            "violations": sum((trial.get("violation_counts") or {}).values())}


COLUMNS = [("trial", "#"), ("grid", "grid"), ("e_agents", "e-ag"), ("goals_visited", "goals"),
           ("unique_goal_visits", "visits"), ("time_to_begin_s", "t_begin s"), ("steps", "steps"),
           ("collisions", "coll"), ("lane_departures", "lane dep"), ("off_road_s", "off-road s"),
           ("wrong_lane", "wrong s (unneeded)"), ("rejected", "rejected"), ("violations", "viol"),
           ("score_2016", "2016"), ("score_weighted", "weighted"), ("end_reason", "end")]


def results_table(results: dict[str, Any], title: str | None = None) -> Table:
    rows = [trial_row(k, t) for k, t in enumerate(results["trials"])]
    scored_ids = {id(t) for t in rules_trials(results["trials"])}
    scored = [r for r, t in zip(rows, results["trials"], strict=True) if id(t) in scored_ids]
    for r, t in zip(rows, results["trials"], strict=True):
        if id(t) not in scored_ids:  # an attempt of an instance restarted later: shown, not scored
            r["end_reason"] = f"{r['end_reason']} (not scored)"
    table = Table(title=title, show_footer=True,
                  caption="about the ego car; 2016: -1 on a collision, else #e-agents*rows*cols*visits/max(1, s off-road)")
    totals = {"trial": str(len(scored)), "collisions": str(sum(r["collisions"] or 0 for r in scored)),
              "score_2016": f"{sum(r['score_2016'] for r in scored):.1f}",
              "score_weighted": f"{sum(r['score_weighted'] or 0 for r in scored):.2f}",
              "rejected": str(sum(r["rejected"] for r in rows)), "violations": str(sum(r["violations"] for r in rows))}
    for key, head in COLUMNS:
        table.add_column(head, footer=totals.get(key, ""), justify="left" if key == "end_reason" else "right")
    for r in rows:
        table.add_row(*[_fmt(key, r) for key, _ in COLUMNS])
    return table


def _fmt(key: str, r: dict) -> str:
    if key == "grid":
        return f"{r['rows']}x{r['cols']}"
    if not r["started"] and key not in ("trial", "e_agents", "steps", "rejected", "violations", "end_reason"):
        return "-"
    if key == "goals_visited":
        return f"{round(r['goals_fraction'] * r['goals'])}/{r['goals']}"
    if key == "wrong_lane":
        return f"{r['wrong_lane_s']:.1f} ({r['wrong_lane_fraction'] * r['duration_s']:.1f})"
    v = r[key]
    if isinstance(v, float):
        return f"{v:.2f}" if key != "time_to_begin_s" else f"{v:.3f}"
    return str(v)
