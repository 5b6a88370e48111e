"""Scoring of cart-clearing trials: carts processed (section 9.3) and weighted criteria besides.

The rules' score is the number of carts processed.  A cart counts when, within the trial's
time limit, every object on it reached its signalled bin (put there by the arm, or taken by
the partner), in priority order, none was dropped or put in a wrong bin or before its signal,
and no clearance infraction happened while the cart was at the station or one of its objects
was held.  Every cart of the instance gets an outcome with the reasons it does not count
(`checker.cart_outcomes`).

Weighted criteria of a trial (``Weights``; a rules file ``{"version": 0, "weights": {...},
"primary": "carts"|"weighted"}`` changes them):

- ``carts_counted`` (+10 each): the rules' score;
- ``objects_right_fraction`` (+5): objects in their right bin in time / objects on the carts that arrived;
- ``time_per_cart_s`` (-0.05 per s): mean time from a counted cart's arrival to its last object binned;
- ``clearance_margin_m`` (+20 per m): the least distance over the trial minus the required
  clearance, capped at `MARGIN_CAP` (being far away earns nothing more) and negative on an infraction;
- ``grasp_attempts_per_object`` (-1): grasp requests per object picked (1 is the least possible);
- ``infractions`` (-2 each): clearance infraction records.

A criterion without a value (no counted cart: no time per cart; no monitor report: no margin)
adds nothing.  The leaderboard ranks teams by the primary rule (default ``carts``: carts
counted, the weighted score breaking ties), a team scoring its best controller; a trial the
organiser restarted counts once, as its last attempt.
"""

from __future__ import annotations

import io
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec
from msgspec import Meta

from ...config import dump, load_as_dict
from ..dubins_traffic.score import _cell, rules_trials
from ..integrator_chains.score import parse_label
from .checker import Timeline, cart_outcomes, check_trial
from .instance import PROBLEM_DOMAIN

CRITERIA = ("carts_counted", "objects_right_fraction", "time_per_cart_s", "clearance_margin_m",
            "grasp_attempts_per_object", "infractions")
MARGIN_CAP = 0.05  # m


class Weights(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Weight of each criterion in the weighted score."""

    carts_counted: Annotated[float, Meta(description="per cart processed (section 9.3)")] = 10.0
    objects_right_fraction: Annotated[float, Meta(description="times the fraction of objects right")] = 5.0
    time_per_cart_s: Annotated[float, Meta(description="per second of mean time per counted cart")] = -0.05
    clearance_margin_m: Annotated[float, Meta(description=(
        f"per metre of the least clearance margin (capped at {MARGIN_CAP} m)"))] = 20.0
    grasp_attempts_per_object: Annotated[float, Meta(description="per grasp request per object picked")] = -1.0
    infractions: Annotated[float, Meta(description="per clearance infraction record")] = -2.0


assert tuple(f.name for f in msgspec.structs.fields(Weights)) == CRITERIA


class Rules(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """The rules file of ``fmrc score`` for cart clearing; every key optional."""

    version: Annotated[Literal[0], Meta(description="format version")] = 0
    primary: Annotated[Literal["carts", "weighted"], Meta(description=(
        "what ranks: carts counted (ties: weighted), or the weighted score"))] = "carts"
    weights: Weights = msgspec.field(default_factory=Weights)


def load_rules(rules: str | Path | Mapping[str, Any] | None) -> dict[str, Any]:
    return load_as_dict(rules, Rules, "rules")


def trial_criteria(record: Mapping[str, Any]) -> dict[str, Any]:
    """The criteria, the per-cart outcomes and the contract's verdicts of one trial record."""
    tl = Timeline.of(dict(record))
    carts = cart_outcomes(tl)
    arrived = [c for c in carts if c["arrived"] is not None]
    counted = [c for c in carts if c["counted"]]
    objects = sum(c["objects"] for c in arrived)
    picked = [o for o in tl.objects.values() if o.attempts]
    times = [c["time_s"] for c in counted if c["time_s"] is not None]
    margin = None if tl.min_distance is None else min(MARGIN_CAP, tl.min_distance - tl.instance.clearance)
    return {
        "carts": len(carts), "carts_arrived": len(arrived),
        "carts_counted": len(counted),
        "objects_right_fraction": (sum(c["objects_right"] for c in arrived) / objects) if objects else None,
        "time_per_cart_s": (sum(times) / len(times)) if times else None,
        "clearance_margin_m": margin,
        "grasp_attempts_per_object": (sum(o.attempts for o in picked) / len(picked)) if picked else None,
        "infractions": None if tl.infractions is None else len(tl.infractions),
        "min_distance_m": tl.min_distance,
        "cart_outcomes": carts,
        "contract": check_trial(dict(record), tl),
        "partner": tl.instance.partner.strategy, "arrival": tl.instance.arrival.variant,
        "end_reason": record.get("end_reason"),
    }


def weighted_score(criteria: Mapping[str, Any], weights: Mapping[str, float] | None = None) -> float:
    w = dump(msgspec.convert(dict(weights or {}), Weights))
    return float(sum(w[c] * criteria[c] for c in CRITERIA if criteria.get(c) is not None))


def score_trial(record: Mapping[str, Any], rules: Mapping[str, Any] | None = None) -> dict[str, Any]:
    c = trial_criteria(record)
    c["score_weighted"] = weighted_score(c, (rules or {}).get("weights"))
    return c


def score_files(paths: Sequence[str | Path], rules: str | Path | Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Score results files labelled ``TEAM/CONTROLLER=PATH`` (or carrying ``team``/``controller``
    keys, else named after the file): every trial, a row per controller, the leaderboard."""
    from ...results import load

    rules = load_rules(rules)
    trials = []
    for spec in paths:
        team, controller, path = parse_label(spec)
        data = load(path)
        domain = data.get("problem_domain") or (data.get("trialconf") or {}).get("problem_domain")
        if domain not in (None, PROBLEM_DOMAIN):
            raise ValueError(f"{path} is for problem domain {domain!r}, not {PROBLEM_DOMAIN}")
        team = team or str(data.get("team") or path.stem)
        controller = controller or str(data.get("controller") or path.stem)
        for k, record in enumerate(rules_trials(data["trials"])):
            trials.append({"team": team, "controller": controller, "source": str(path), "index": k,
                           **score_trial(record, rules)})
    return build_report(trials, rules)


def build_report(trials: list[dict[str, Any]], rules: Mapping[str, Any]) -> dict[str, Any]:
    rows = []
    for team, controller in dict.fromkeys((t["team"], t["controller"]) for t in trials):
        mine = [t for t in trials if (t["team"], t["controller"]) == (team, controller)]
        rows.append({"team": team, "controller": controller, "trials": len(mine),
                     "carts": sum(t["carts"] for t in mine), "carts_arrived": sum(t["carts_arrived"] for t in mine),
                     "carts_counted": sum(t["carts_counted"] for t in mine),
                     "infractions": sum(t["infractions"] or 0 for t in mine),
                     "wrong_or_dropped": sum(len(t["contract"]["guarantees"]["right_bin"]["failures"]) for t in mine),
                     "score_weighted": sum(t["score_weighted"] for t in mine)})
    if rules["primary"] == "carts":
        rows.sort(key=lambda r: (-r["carts_counted"], -r["score_weighted"], r["team"], r["controller"]))
    else:
        rows.sort(key=lambda r: (-r["score_weighted"], r["team"], r["controller"]))
    teams = []
    for r in rows:
        if all(t["team"] != r["team"] for t in teams):
            teams.append({"team": r["team"], "best_controller": r["controller"], "carts_counted": r["carts_counted"],
                          "score_weighted": r["score_weighted"]})
    return {"domain": PROBLEM_DOMAIN, "primary": rules["primary"], "rules": dict(rules), "trials": trials,
            "controllers": rows, "teams": teams}


def render_report(report: Mapping[str, Any], trials: bool = False) -> str:
    """Plain-text tables: per controller, the leaderboard, and optionally every trial and cart."""
    from rich import box
    from rich.console import Console
    from rich.table import Table

    buf = io.StringIO()
    console = Console(file=buf, width=160, color_system=None, force_terminal=False)
    ctab = Table(title=f"{report['domain']}: controllers (primary rule: {report['primary']})", box=box.ASCII)
    cols = ("team", "controller", "trials", "carts", "carts_arrived", "carts_counted", "infractions",
            "wrong_or_dropped", "score_weighted")
    for col in cols:
        ctab.add_column(col, justify="left" if col in ("team", "controller") else "right")
    for r in report["controllers"]:
        ctab.add_row(*[_cell(r[c]) for c in cols])
    console.print(ctab)
    ltab = Table(title="leaderboard (a team scores its best controller)", box=box.ASCII)
    for col in ("rank", "team", "best controller", "carts counted", "weighted"):
        ltab.add_column(col)
    for i, t in enumerate(report["teams"], 1):
        ltab.add_row(str(i), t["team"], t["best_controller"], str(t["carts_counted"]), _cell(t["score_weighted"]))
    console.print(ltab)
    if trials:
        ttab = Table(title="trials", box=box.ASCII)
        tcols = ("index", "arrival", "partner", *CRITERIA, "score_weighted", "end_reason")
        ttab.add_column("team/controller")
        for col in tcols:
            ttab.add_column(col, justify="right")
        for t in report["trials"]:
            ttab.add_row(f"{t['team']}/{t['controller']}", *[_cell(t.get(c)) for c in tcols])
        console.print(ttab)
        ctab2 = Table(title="carts", box=box.ASCII)
        for col in ("team/controller", "trial", "cart", "counted", "objects", "right", "by partner", "time s", "reasons"):
            ctab2.add_column(col)
        for t in report["trials"]:
            for c in t["cart_outcomes"]:
                ctab2.add_row(f"{t['team']}/{t['controller']}", str(t["index"]), c["cart"], "yes" if c["counted"] else "no",
                              str(c["objects"]), str(c["objects_right"]), str(c["by_partner"]), _cell(c["time_s"]),
                              "; ".join(c["reasons"]) or "-")
        console.print(ctab2)
    return buf.getvalue()


def report_json(report: Mapping[str, Any]) -> bytes:
    return json.dumps(report, indent=2).encode()
