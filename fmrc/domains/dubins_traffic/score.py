"""Scoring of Dubins-traffic trials: the six criteria of rules 7.4, their weighted sum, and the 2016 rule.

Criteria of a trial (all about the ego car, read from the monitor's report in
the record, or recomputed from the recorded trajectory with the same monitor
core when the report is missing):

1. ``time_to_begin_s``: instance received (its stamp) -> START requested.
2. ``collisions``: contacts of the ego car's body with another car's.
3. ``goals_fraction``: distinct goals visited (within the intersection radius) / goals.
4. ``lane_departures``: times the ego car left its lane while another car moved.
5. ``off_road_fraction``: time with the ego car's centre off every road / trial time.
6. ``wrong_lane_fraction``: time against the traffic when its lane was not blocked / trial time.

The weighted score is sum_i weight_i * criterion_i with the weights of
``Weights`` (costs negative, goals positive); a rules file
``{"version": 0, "weights": {...}}`` (``Rules``) changes any of them.
The organisers' 2016 rule per trial: -1 if the ego car collided
with a vehicle, else (#e-agents x rows x cols x unique goal visits) /
max(1, seconds off-road), where a unique goal visit is an entry into a goal
other than the last goal entered (so shuttling between goals counts, idling
in one does not); a trial never started scores 0.  A trial the organiser restarted is
recorded once per attempt (``end_reason: "restart"`` for all but the last) and
scored once, as the rules' trial: its last attempt.  Curves: the mean of every
criterion and score grouped by the number of e-agents and by the road size.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec
import numpy as np
from msgspec import Meta

from ...config import decode, dump, load_as_dict

CRITERIA = ("time_to_begin_s", "collisions", "goals_fraction", "lane_departures", "off_road_fraction",
            "wrong_lane_fraction")


class Weights(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Weight of each criterion in the weighted score (costs negative, goals positive)."""

    time_to_begin_s: Annotated[float, Meta(description="per second from the instance to START")] = -0.1
    collisions: Annotated[float, Meta(description="per contact of the ego car with another car")] = -10.0
    goals_fraction: Annotated[float, Meta(description="times the fraction of goals visited")] = 10.0
    lane_departures: Annotated[float, Meta(description="per lane departure while another car moved")] = -0.5
    off_road_fraction: Annotated[float, Meta(description="times the fraction of the trial off every road")] = -10.0
    wrong_lane_fraction: Annotated[float, Meta(description=(
        "times the fraction of the trial against the traffic in an unblocked lane"))] = -10.0


assert tuple(f.name for f in msgspec.structs.fields(Weights)) == CRITERIA


class Rules(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """The rules file of ``fmrc score`` for Dubins traffic; every key optional."""

    version: Annotated[Literal[0], Meta(description="format version")] = 0
    weights: Weights = msgspec.field(default_factory=Weights)


DEFAULT_WEIGHTS = dump(Weights())


def load_rules(rules: str | Path | Mapping[str, Any] | None) -> dict[str, Any]:
    """The rules (a file or a dict; None: the defaults) checked by ``Rules``, as a dict."""
    return load_as_dict(rules, Rules, "rules")


def monitor_summary(record: dict) -> dict[str, Any]:
    report = record.get("monitor")
    if not report:
        from .monitor import monitor_record

        report = monitor_record(record)
    return report


def trial_criteria(record: dict) -> dict[str, Any]:
    inst = record["problem_instance"]
    rows, cols = inst["rnd"]["shape"]
    out: dict[str, Any] = {"e_agents": len(record.get("cars", [])) - 1, "rows": rows, "cols": cols,
                           "goals": len(inst["goals"]), "started": "start_time" in record}
    if not out["started"]:
        out.update({c: None for c in CRITERIA}, unique_goal_visits=0, off_road_s=0.0, duration_s=0.0)
        return out
    report = monitor_summary(record)
    ego = report["summary"]["ego"]
    duration = max(report["summary"]["duration_s"], 1e-9)
    out.update(
        time_to_begin_s=record["time_to_begin_s"],
        collisions=ego["collisions"],
        goals_fraction=len(ego["goals_visited"]) / max(1, ego["goals"]),
        lane_departures=ego["lane_departures_while_others_move"],
        off_road_fraction=ego["off_road_s"] / duration,
        wrong_lane_fraction=ego["wrong_lane_unnecessary_s"] / duration,
        unique_goal_visits=ego["unique_goal_visits"],
        off_road_s=ego["off_road_s"],
        wrong_lane_s=ego["wrong_lane_s"],
        duration_s=report["summary"]["duration_s"],
        infractions=len(report["infractions"]),
    )
    return out


def weighted_score(criteria: dict[str, Any], weights: dict[str, float] | None = None) -> float | None:
    if not criteria["started"]:
        return None
    w = dump(decode(weights or {}, Weights, "weights"))
    return float(sum(w[c] * criteria[c] for c in CRITERIA))


def rule_2016(criteria: dict[str, Any]) -> float:
    if not criteria["started"]:
        return 0.0
    if criteria["collisions"] > 0:
        return -1.0
    return (criteria["e_agents"] * criteria["rows"] * criteria["cols"] * criteria["unique_goal_visits"]
            / max(1.0, criteria["off_road_s"]))


def score_trial(record: dict, rules: dict | None = None) -> dict[str, Any]:
    c = trial_criteria(record)
    c["score_2016"] = rule_2016(c)
    c["score_weighted"] = weighted_score(c, (rules or {}).get("weights"))
    c["end_reason"] = record.get("end_reason")
    return c


def score_results(results: list[dict], rules: str | Path | Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Scores of whole results files (dicts as `fmrc.results.load` returns them)."""
    rules = load_rules(rules)
    trials = [score_trial(t, rules) for r in results for t in rules_trials(r["trials"])]
    started = [t for t in trials if t["started"]]
    totals = {
        "trials": len(trials), "started": len(started),
        "score_2016": float(sum(t["score_2016"] for t in trials)),
        "score_weighted": float(sum(t["score_weighted"] for t in started)),
        "collisions": int(sum(t["collisions"] for t in started)),
        "goals_fraction_mean": _mean([t["goals_fraction"] for t in started]),
        "off_road_s": float(sum(t["off_road_s"] for t in started)),
        "wrong_lane_unnecessary_s": float(sum(t["wrong_lane_fraction"] * t["duration_s"] for t in started)),
        "lane_departures": int(sum(t["lane_departures"] for t in started)),
    }
    return {"weights": rules["weights"], "trials": trials,
            "totals": totals, "curves": {"e_agents": curve(started, lambda t: t["e_agents"]),
                                         "road_size": curve(started, lambda t: f"{t['rows']}x{t['cols']}")}}


def rules_trials(records: list[dict]) -> list[dict]:
    """The trials of one results file that are scored: every attempt of a restarted instance
    shares its ``instance_number``; an attempt ended by ``restart`` is left out when a later
    attempt of that instance was recorded, so the instance counts once, as its last attempt."""
    later: set[Any] = set()
    kept = []
    for t in reversed(records):
        number = t.get("instance_number")
        if t.get("end_reason") == "restart" and number is not None and number in later:
            continue
        later.add(number)
        kept.append(t)
    return kept[::-1]


def curve(trials: list[dict], key) -> dict[str, dict[str, float]]:
    groups: dict[Any, list[dict]] = defaultdict(list)
    for t in trials:
        groups[key(t)].append(t)
    out = {}
    for k in sorted(groups, key=lambda v: (isinstance(v, str), v)):
        g = groups[k]
        out[str(k)] = {"trials": len(g), **{c: _mean([t[c] for t in g]) for c in (*CRITERIA, "score_2016", "score_weighted")}}
    return out


def _mean(values: list) -> float | None:
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else None


def render_report(report: dict[str, Any], trials: bool = False) -> str:
    """Plain-text tables: totals, the curves over #e-agents and road size, optionally every trial."""
    import io

    from rich import box
    from rich.console import Console
    from rich.table import Table

    buf = io.StringIO()
    console = Console(file=buf, width=160, force_terminal=False, color_system=None)
    tot = report["totals"]
    table = Table(title="dubins_traffic: totals", box=box.ASCII)
    for key in tot:
        table.add_column(key, justify="right")
    table.add_row(*[_cell(v) for v in tot.values()])
    console.print(table)
    for name, curve_ in report["curves"].items():
        t = Table(title=f"by {name.replace('_', ' ')}", box=box.ASCII)
        cols = ["trials", *CRITERIA, "score_2016", "score_weighted"]
        t.add_column(name)
        for c in cols:
            t.add_column(c, justify="right")
        for k, row in curve_.items():
            t.add_row(k, *[_cell(row.get(c)) for c in cols])
        console.print(t)
    if trials:
        t = Table(title="trials", box=box.ASCII)
        cols = ["e_agents", "rows", "cols", "goals", *CRITERIA, "score_2016", "score_weighted", "end_reason"]
        t.add_column("#")
        for c in cols:
            t.add_column(c, justify="right")
        for i, row in enumerate(report["trials"]):
            t.add_row(str(i), *[_cell(row.get(c)) for c in cols])
        console.print(t)
    return buf.getvalue()


def _cell(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.3f}"
    return str(v)
