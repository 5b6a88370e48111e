"""Section 9.3's score (carts processed), the weighted criteria, rules files and the leaderboard."""

from __future__ import annotations

import json

import pytest

from fmrc.config import ConfigError
from fmrc.domains.cart_clearing.score import (
    MARGIN_CAP,
    load_rules,
    render_report,
    report_json,
    score_files,
    score_trial,
    weighted_score,
)
from fmrc.domains.cart_clearing.summary import results_table
from fmrc.results import ResultsWriter

from .records import event, good_events, infraction, record


def test_criteria_of_a_clean_trial():
    s = score_trial(record())
    assert s["carts"] == 2 and s["carts_arrived"] == 2 and s["carts_counted"] == 2
    assert s["objects_right_fraction"] == 1.0
    # cart_0: arrived 1.1 s, last object binned 8.0 s; cart_1: 9.3 s -> 12.0 s
    assert s["time_per_cart_s"] == pytest.approx(((8.0 - 1.1) + (12.0 - 9.3)) / 2, abs=1e-6)
    assert s["clearance_margin_m"] == pytest.approx(0.031 - 0.02)
    assert s["grasp_attempts_per_object"] == pytest.approx(4 / 3)
    assert s["infractions"] == 0
    expected = 10 * 2 + 5 * 1.0 - 0.05 * s["time_per_cart_s"] + 20 * 0.011 - 1 * (4 / 3)
    assert s["score_weighted"] == pytest.approx(expected)


def test_one_cart_spoilt_and_reasons_given():
    rec = record(infractions=[infraction(7.0, distance=0.005)])
    s = score_trial(rec)
    assert s["carts_counted"] == 1 and s["infractions"] == 1
    assert s["clearance_margin_m"] == pytest.approx(0.005 - 0.02)
    spoilt = s["cart_outcomes"][0]
    assert spoilt["cart"] == "cart_0" and not spoilt["counted"]
    assert spoilt["reasons"] == ["1 clearance infraction(s), closest 5.0 mm"]
    # late: the second cart's object binned after the 60 s time limit
    events = good_events()
    events[-1] = event(61.0, "release", object="o3", outcome="deposit", bin="bin_b", signalled="bin_b", correct=True)
    s = score_trial(record(events))
    assert s["carts_counted"] == 1
    assert s["cart_outcomes"][1]["reasons"] == ["not in their bins in time: o3"]
    assert s["objects_right_fraction"] == pytest.approx(2 / 3)


def test_margin_cap_weights_and_rules_file(tmp_path):
    crit = {"carts_counted": 1, "objects_right_fraction": None, "time_per_cart_s": None,
            "clearance_margin_m": MARGIN_CAP, "grasp_attempts_per_object": 1.0, "infractions": 0}
    assert weighted_score(crit) == pytest.approx(10 + 20 * MARGIN_CAP - 1)
    assert weighted_score(crit, {"carts_counted": 1.0}) == pytest.approx(1 + 20 * MARGIN_CAP - 1)
    rules = tmp_path / "rules.json"
    rules.write_text(json.dumps({"version": 0, "primary": "weighted", "weights": {"infractions": -100}}))
    assert load_rules(rules)["weights"]["infractions"] == -100
    rules.write_text(json.dumps({"weights": {"carts": 3}}))
    with pytest.raises(ConfigError, match="carts"):
        load_rules(rules)


def _results(path, records, **header):
    w = ResultsWriter(path, {"problem_domain": "cart_clearing", **header})
    for r in records:
        w.append(r)
    return path


def test_leaderboard_ranks_carts_then_weighted_and_a_team_scores_its_best(tmp_path):
    good = _results(tmp_path / "good.json", [record(), record()])
    spoilt = _results(tmp_path / "spoilt.json", [record(infractions=[infraction(7.0)]), record()])
    other = _results(tmp_path / "other.json", [record(infractions=[infraction(7.0), infraction(10.0)])])
    report = score_files([f"alpha/careful={good}", f"alpha/rushed={spoilt}", f"beta/ref={other}"])
    rows = [(r["team"], r["controller"], r["carts_counted"]) for r in report["controllers"]]
    assert rows == [("alpha", "careful", 4), ("alpha", "rushed", 3), ("beta", "ref", 0)]
    assert [(t["team"], t["best_controller"]) for t in report["teams"]] == [("alpha", "careful"), ("beta", "ref")]
    text = render_report(report, trials=True)
    assert "leaderboard" in text and "careful" in text and "1 clearance infraction(s)" in text
    assert json.loads(report_json(report))["teams"][0]["carts_counted"] == 4


def test_restarted_attempt_is_scored_once_and_wrong_domain_refused(tmp_path):
    first = record(infractions=[infraction(7.0)])
    first["end_reason"] = "restart"
    path = _results(tmp_path / "r.json", [first, record()])
    report = score_files([str(path)])
    assert len(report["trials"]) == 1 and report["trials"][0]["carts_counted"] == 2
    bad = _results(tmp_path / "d.json", [record()])
    data = json.loads(bad.read_text())
    data["problem_domain"] = "dubins_traffic"
    bad.write_text(json.dumps(data))
    with pytest.raises(ValueError, match="dubins_traffic"):
        score_files([str(bad)])


def test_summary_table_of_a_results_file():
    from rich.console import Console

    table = results_table({"trials": [record(), record(infractions=[infraction(7.0)])]}, title="t")
    console = Console(width=200, record=True, color_system=None)
    console.print(table)
    text = console.export_text()
    assert "2/2" in text and "1/2" in text
