"""Scoring: the reference's own run scored by hand, categories, the 2016 rule, the weighted
criteria's orderings under any valid weights, rules files, tables and the leaderboard."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fmrc.domains.integrator_chains.score import (
    CATEGORIES,
    DEFAULT_RULES,
    first_available_ns,
    load_rules,
    render_table,
    score_files,
    score_trial,
    trial_attempts,
)
from tests.conftest import fixture_path
from tests.integrator_chains.test_checker import box, instance, make_trial

REF = "integrator_chains-results-reference-run.json"


def test_reference_run_scored_by_hand():
    path = fixture_path(REF)
    report = score_files([f"ref/baseline={path}"])
    cats = [t.category for t in report.trials]
    # 0: starts inside obstacle_0 and moves (claimed realizable on an unrealizable instance)
    # 1: two goals never reached; 2: start inside obstacle_0, "unrealizable" is right;
    # 3: "unrealizable" but the oracle has a witness
    assert cats == ["violated", "violated", "correct_unrealizable", "incorrect_unrealizable"]
    t0 = report.trials[0]
    assert "obstacle" in t0.reasons and t0.truth is False and t0.answer_correct is False
    assert t0.violations[0]["kind"] == "start_in_obstacle" and t0.violations[0]["region"] == "obstacle_0"
    assert "goal_never_reached" in report.trials[1].reasons
    data = json.loads(path.read_text())
    t2 = data["trials"][2]
    dec = (t2["decision_time"][0] - t2["start_time"][0]) + (t2["decision_time"][1] - t2["start_time"][1]) / 1e9
    assert report.trials[2].score_2016 == pytest.approx(2 * 3 / dec)
    assert [t.score_2016 for t in report.trials][:2] == [-1.0, -1.0] and report.trials[3].score_2016 == -1.0
    row = report.controllers[0]
    assert row.score_2016 == pytest.approx(-3.0 + 6 / dec)
    assert row.counts["violated"] == 2 and sum(row.counts.values()) == 4
    assert report.teams[0].team == "ref" and report.teams[0].best_controller == "baseline"


def _trials():
    """A skipped, a satisfied, a violated, a correct and an incorrect unrealizable trial."""
    free = instance([0.0], goals=[box(0.9, 1.1)], Y=box(-5, 5), U=box(-1, 1), period=0.1)
    blocked = instance([0.0], goals=[box(3, 4)], obstacles=[box(1, 2)], Y=box(-5, 5), U=box(-1, 1), period=0.1)
    skipped = make_trial(free, [])
    del skipped["decision_time"], skipped["realizable"], skipped["trajectory"]
    ok = make_trial(free, np.ones((12, 1)), decision=0.2)
    crash = make_trial(blocked, np.ones((20, 1)), decision=0.1)
    right = make_trial(blocked, [], decision=0.4, realizable=False)
    wrong = make_trial(free, [], decision=0.05, realizable=False)
    return [skipped, ok, crash, right, wrong]


def _write(tmp_path, name, trials, **top):
    p = tmp_path / f"{name}.json"
    p.write_text(json.dumps({"version": 0, "date": "2016-01-01 00:00:00",
                             "trialconf": {"problem_domain": "integrator_chains"}, "trials": trials, **top}))
    return p


def test_categories_and_2016_scores(tmp_path):
    p = _write(tmp_path, "a", _trials())
    report = score_files([f"team/ctl={p}"])
    got = [(t.category, t.score_2016) for t in report.trials]
    assert [c for c, _ in got] == ["skipped", "satisfied", "violated", "correct_unrealizable",
                                   "incorrect_unrealizable"]
    assert got[0][1] == 0.0 and got[1][1] == pytest.approx(1 / 0.2) and got[2][1] == -1.0
    assert got[3][1] == pytest.approx(1 / 0.4) and got[4][1] == -1.0
    assert "obstacle" in report.trials[2].reasons
    assert set(report.controllers[0].counts) == set(CATEGORIES)


@pytest.mark.parametrize("seed", range(5))
def test_weighted_orderings_hold_for_random_valid_weights(tmp_path, seed):
    rng = np.random.default_rng(seed)
    w = {k: float(rng.uniform(0.01, 10)) for k in ("correct_answer", "wrong_answer", "violation",
                                                     "decision_time", "time_scale", "cycle_time",
                                                     "cycle_time_scale")}
    w.update({k: float(rng.uniform(0, 3)) for k in ("integrators_exponent", "dims_exponent",
                                                     "goals_exponent", "obstacles_exponent")})
    rules = load_rules({"primary": "weighted", "weighted": w})
    scores = [score_trial(t, rules).score_weighted for t in _trials()]
    skipped, ok, crash, right, wrong = scores
    assert wrong < skipped == 0.0  # a wrong answer is worse than no answer
    assert crash < skipped  # any violation is worse than not trying
    assert ok > 0 and right > 0


def test_rules_validation_and_options(tmp_path):
    with pytest.raises(ValueError):
        load_rules({"weighted": {"violation": 0}})
    with pytest.raises(ValueError):
        load_rules({"weighted": {"wrong_answer": -1}})
    with pytest.raises(ValueError):
        load_rules({"bogus": 1})
    with pytest.raises(ValueError):
        load_rules({"organisers_2016": {"violations": ["teleport"]}})
    f = tmp_path / "rules.json"
    f.write_text(json.dumps({"organisers_2016": {"violations": ["obstacle", "goal_never_reached",
                                                                "input_outside_U"]}}))
    strict = load_rules(f)
    over_u = make_trial(instance([0.0], goals=[box(0.9, 1.1)], Y=box(-5, 5), U=box(-1, 1), period=0.1),
                        np.full((12, 1), 2.0), decision=0.2)
    assert score_trial(over_u, load_rules(None)).score_2016 > 0  # the literal 2016 text ignores U
    assert score_trial(over_u, strict).score_2016 == -1.0
    # decision time reward grows with n·m (criterion 4) and shrinks with time
    r = load_rules(None)
    fast = make_trial(instance([0.0], goals=[box(-1, 1)], Y=box(-5, 5)), np.zeros((3, 1)), decision=0.1)
    slow = make_trial(instance([0.0], goals=[box(-1, 1)], Y=box(-5, 5)), np.zeros((3, 1)), decision=2.0)
    big = make_trial(instance([0.0, 0.0, 0.0, 0.0], goals=[box([-1, -1], [1, 1])], Y=box([-5, -5], [5, 5])),
                     np.zeros((3, 2)), decision=0.1)
    sf, ss, sb = (score_trial(t, r).score_weighted for t in (fast, slow, big))
    assert ss < sf < sb
    assert DEFAULT_RULES["weighted"]["goals_exponent"] == 0.0  # [not used 2016] off by default


def test_leaderboard_takes_each_teams_best_controller(tmp_path):
    good, bad = _trials()[1], _trials()[2]
    files = [_write(tmp_path, "a1", [good, good]), _write(tmp_path, "a2", [bad]),
             _write(tmp_path, "b1", [good], team="bravo", controller="solo")]
    report = score_files([f"alpha/fast={files[0]}", f"alpha/slow={files[1]}", str(files[2])])
    assert [(t.team, t.best_controller) for t in report.teams] == [("alpha", "fast"), ("bravo", "solo")]
    assert report.teams[0].score == pytest.approx(2 / 0.2)
    text = render_table(report, trials=True)
    assert "alpha" in text and "bravo" in text and "leaderboard" in text and "violated" in text
    assert all(ord(ch) < 128 for ch in text)


def test_other_domains_and_bad_files_are_refused(tmp_path):
    p = _write(tmp_path, "d", [], trialconf={"problem_domain": "dubins_traffic"})
    p.write_text(json.dumps({"version": 0, "trialconf": {"problem_domain": "dubins_traffic"}, "trials": []}))
    with pytest.raises(ValueError):
        score_files([p])
    q = tmp_path / "torn.json"
    q.write_text('{"version": 0, "trials": [')
    with pytest.raises(ValueError):
        score_files([q])


def test_attempts_of_a_restarted_trial_are_grouped_and_timed_from_the_first_start():
    free = instance([0.0], goals=[box(0.9, 1.1)], Y=box(-5, 5), U=box(-1, 1), period=0.1)
    other = instance([0.0], goals=[box(1.9, 2.1)], Y=box(-5, 5), U=box(-1, 1), period=0.1)
    first = dict(make_trial(free, []), end_reason="restart", instance_number=0)
    del first["decision_time"], first["realizable"]
    second = dict(make_trial(free, np.ones((12, 1)), decision=0.2), end_reason="duration", instance_number=0)
    for pair in [second["start_time"], second["decision_time"], *second["trajectory"]]:
        pair[0] += 2
        pair[1] += 500_000_000  # every stamp 2.5 s later: the second attempt started at 1003.0 s
        pair[0], pair[1] = pair[0] + pair[1] // 10**9, pair[1] % 10**9
    third = dict(make_trial(other, []), end_reason="restart", instance_number=1)
    fourth = dict(make_trial(free, []), end_reason="duration", instance_number=2)  # another instance number
    records = [first, second, third, fourth]
    assert trial_attempts(records) == [[0, 1], [2], [3]]
    assert first_available_ns([first, second]) == START_SEC * 10**9 + 500_000_000
    # the runner's first_start_time, when recorded, is honoured too
    assert first_available_ns([dict(second, first_start_time=[START_SEC - 1, 0])]) == (START_SEC - 1) * 10**9
    out = score_trial(second, load_rules(None), available_ns=first_available_ns([first, second]))
    assert out.category == "satisfied" and out.decision_time == pytest.approx(2.7)  # not 0.2


START_SEC = 1000
