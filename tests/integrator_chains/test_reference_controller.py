"""The reference controller: its decision is the oracle's, and what it flies passes the exact checker.

The policy plays in process against the runner core itself on a simulated clock
(``tools/bench/common.play_in_process``), plus short sessions through `fmrc run`.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from fmrc.bus import free_tcp_endpoint
from fmrc.controllers.integrator_chains.reference import ReferencePolicy, plan, recover
from fmrc.controllers.integrator_chains.reference import fly as flying
from fmrc.domains.integrator_chains.checker import INPUT_OUTSIDE_U, check_motion, check_trial
from fmrc.domains.integrator_chains.dynamics import Chain
from fmrc.domains.integrator_chains.generator import draw_duration, generate_instance, trial_rng
from fmrc.domains.integrator_chains.hardcases import generate_known
from fmrc.domains.integrator_chains.instance import ProblemInstance, TrialsConfig
from fmrc.domains.integrator_chains.oracle import Realizable, decide, is_realizable
from fmrc.domains.integrator_chains.runner import DynamaestroCore, TrialSource
from fmrc.domains.integrator_chains.spec import Spec, with_spec
from fmrc.results import load
from tools.bench.common import play_in_process

from ..conftest import REPO

CONF = TrialsConfig()


def fly(inst: ProblemInstance, seconds: float, late: set[int] = frozenset()):
    """One trial of ``seconds`` against the runner core, decided at once; the answers to the states
    numbered in ``late`` miss their period.  Returns (decision, policy, (check, inputs) or None)."""
    policy = ReferencePolicy()
    core = DynamaestroCore(TrialSource(lambda _: (inst, math.ceil(seconds), {})), 1, clock="realtime")
    record = play_in_process(core, policy, late=late, decision_s=0.0)
    verdict = record.get("realizable")  # absent: no decision was sent
    if verdict is not True:
        return verdict, policy, None
    inputs = np.array([row[2:2 + inst.n] for row in record["trajectory"]])
    return verdict, policy, (check_trial(record), inputs)


def assert_inputs_in_U(inst: ProblemInstance, inputs: np.ndarray) -> None:
    assert np.all(inputs @ inst.U.H.T <= inst.U.K + 1e-9), float((inputs @ inst.U.H.T - inst.U.K).max())


class Counting:
    """A policy whose k-th answer is the input k (the decision's is 0): shows which answer was applied."""

    def decide(self, instance: ProblemInstance) -> bool:
        self.n, self.k = instance.n, -1
        return True

    def act(self, x: np.ndarray) -> np.ndarray:
        self.k += 1
        return np.full(self.n, float(self.k))


def test_in_process_play_applies_late_answers_as_the_runner_core_holds_them():
    """``fly``'s driver: a late answer misses its step (zero input, or the late answer still held),
    is held for the step after unless the next answer replaces it."""
    inst = generate_instance(CONF, trial_rng(2016, 0))
    core = DynamaestroCore(TrialSource(lambda _: (inst, 2, {})), 1, clock="realtime")
    record = play_in_process(core, Counting(), late={2, 5, 6}, decision_s=0.0)
    applied = [row[2] for row in record["trajectory"]][:9]
    assert applied == [0.0, 1.0, 0.0, 3.0, 4.0, 0.0, 5.0, 7.0, 8.0]
    assert record["end_reason"] == "duration" and record["steps"] == int(2 / inst.period)


@pytest.mark.parametrize("k", range(16))
def test_default_configuration_decision_is_the_oracles_and_the_trial_satisfies_the_spec(k):
    rng = trial_rng(2016, k)
    inst = generate_instance(CONF, rng)
    duration = draw_duration(CONF, rng)
    verdict, _, result = fly(inst, duration)
    assert verdict == is_realizable(decide(inst))
    if result is not None:
        check, inputs = result
        assert check.satisfied, [(v.kind, v.region, v.time) for v in check.violations]
        assert_inputs_in_U(inst, inputs)


@pytest.mark.parametrize("k", range(12))
def test_hard_cases_are_decided_right_and_gapped_walls_are_flown_through_the_slit(k):
    known = generate_known(CONF, np.random.default_rng([77, k]))
    verdict, _, result = fly(known.instance, 60)
    assert verdict == known.realizable, known.kind
    if known.realizable:
        check, inputs = result
        assert check.satisfied, (known.kind, [(v.kind, v.region) for v in check.violations])
        assert_inputs_in_U(known.instance, inputs)


def test_late_inputs_are_resynchronised_from_the_received_state():
    """Zero input for a period (and stale inputs after two late answers in a row) must not
    derail the plan: the controller rejoins it from the state it receives."""
    resynced = 0
    for k in range(6):
        inst = generate_instance(CONF, trial_rng(5, k))
        if not is_realizable(decide(inst)):
            continue
        steps = int(90 / inst.period)
        rng = np.random.default_rng(k)
        late = set(np.flatnonzero(rng.random(steps) < 0.03).tolist())
        late |= {j + 1 for j in list(late)[:3]}  # two late answers in a row: a stale input applied
        verdict, policy, (check, inputs) = fly(inst, 90, late)
        assert check.satisfied, [(v.kind, v.region) for v in check.violations]
        assert_inputs_in_U(inst, inputs)
        resynced += sum(policy.resyncs.values())
    assert resynced > 0


def test_a_drop_recovers_by_braking_and_replanning_when_the_plan_cannot_be_rejoined(monkeypatch):
    inst = next(i for i in (generate_instance(CONF, trial_rng(9, k)) for k in range(50))
                if i.m >= 2 and is_realizable(decide(i)))
    monkeypatch.setattr(flying.Flight, "rejoin", lambda self, x, k: False)
    verdict, policy, (check, inputs) = fly(inst, 60, late={40})
    assert policy.resyncs["recovered"] >= 1
    assert check.safe and not any(v.kind == INPUT_OUTSIDE_U for v in check.violations)


def test_unknown_means_abstaining_not_guessing():
    inst = generate_instance(CONF, trial_rng(1, 0))
    moving = replace(inst, Xinit=np.r_[inst.Xinit[:inst.n], np.full(inst.Xinit.size - inst.n, 0.5)])
    if moving.m == 1:
        pytest.skip("m = 1 has no derivatives to set")
    assert is_realizable(decide(moving)) is None
    assert ReferencePolicy().decide(moving) is None


def test_a_plan_that_fails_the_exact_check_is_not_attempted(monkeypatch):
    inst = next(i for i in (generate_instance(CONF, trial_rng(3, k)) for k in range(20)) if is_realizable(decide(i)))
    monkeypatch.setattr(flying, "rows_safe", lambda *a: False)
    assert ReferencePolicy().decide(inst) is None


def test_form_8_deadlines_are_met_when_the_oracle_says_they_are_reachable():
    met = 0
    for k in range(12):
        inst = generate_instance(CONF, trial_rng(88, k))
        base = decide(inst)
        if not isinstance(base, Realizable) or not inst.goals:
            continue
        # deadlines the oracle can prove reachable: its own timed tour's arrivals, plus a little
        probe = decide(with_spec(inst, Spec(8, {g.label: 1e6 for g in inst.goals})))
        arrivals: dict[str, float] = {}
        for label, idx in probe.witness.visits:
            arrivals.setdefault(label, probe.witness.arrival[idx])
        timed = with_spec(inst, Spec(8, {g: t + 0.3 for g, t in arrivals.items()}))
        answer = decide(timed)
        if not isinstance(answer, Realizable):
            continue
        verdict, _, (check, _) = fly(timed, max(arrivals.values()) + 2)
        assert verdict is True
        assert all(g.deadline_met for g in check.goals), [(g.label, g.first_visit, g.deadline) for g in check.goals]
        met += 1
    assert met >= 4


def test_lockstep_session_with_the_reference_controller(tmp_path):
    conf = tmp_path / "conf.json"
    conf.write_text(json.dumps({"version": 0, "duration_bounds": [30, 30]}))
    results = tmp_path / "results.json"
    out = subprocess.run([sys.executable, "-m", "fmrc", "run", "integrator-chains", "--listen", free_tcp_endpoint(),
                          "--results", str(results), "--trials", "3", "--seed", "4", "--clock", "lockstep",
                          "--trialconf", str(conf), "--controller", "reference"],
                         capture_output=True, text=True, timeout=150, cwd=REPO)
    assert out.returncode == 0, out.stderr[-3000:] + out.stdout[-2000:]
    data = load(results)
    assert len(data["trials"]) == 3
    for i, trial in enumerate(data["trials"]):
        inst = ProblemInstance.from_json(trial["problem_instance"])
        assert trial["realizable"] == is_realizable(decide(inst))
        if trial["realizable"]:
            check = check_trial(trial, i)
            assert check.satisfied, [(v.kind, v.region) for v in check.violations]
            assert trial["violation_counts"] == {} and sum(trial["rejected_input_counts"].values()) == 0


def test_abstaining_over_the_bus_sends_no_decision_and_the_next_trial_is_played(tmp_path):
    """The SDK's abstention (``decide`` -> None): ChainsClient sends nothing for that trial, the
    runner records it as ended without a decision and nothing rejected, and the next is played."""
    base = next(i for i in (generate_instance(CONF, trial_rng(1, k)) for k in range(50))
                if i.m >= 2 and is_realizable(decide(i)))
    unknown = replace(base, Xinit=np.r_[base.Xinit[:base.n], np.full(base.Xinit.size - base.n, 0.5)])
    assert is_realizable(decide(unknown)) is None
    instances, conf, results = tmp_path / "instances.json", tmp_path / "conf.json", tmp_path / "results.json"
    instances.write_text(json.dumps([unknown.to_json(), base.to_json()]))
    conf.write_text(json.dumps({"version": 0, "duration_bounds": [4, 4]}))
    out = subprocess.run([sys.executable, "-m", "fmrc", "run", "integrator-chains", "--listen", free_tcp_endpoint(),
                          "--results", str(results), "--trials", "2", "--seed", "1", "--clock", "lockstep",
                          "--instances", str(instances), "--trialconf", str(conf), "--controller", "reference"],
                         capture_output=True, text=True, timeout=150, cwd=REPO)
    assert out.returncode == 0, out.stderr[-3000:] + out.stdout[-2000:]
    abstained, flown = load(results)["trials"]
    assert abstained["end_reason"] == "no_decision"
    assert "decision_time" not in abstained and "realizable" not in abstained
    assert sum(abstained["rejected_input_counts"].values()) == 0
    assert flown["realizable"] is True and flown["steps"] > 0 and check_trial(flown, 1).safe


def _lap_rows(inst, blend):
    answer = decide(inst)
    w = answer.witness
    pts = [np.asarray(p, float) for p in w.waypoints]
    return next(plan.segment_inputs(inst, pts, w.loop_start, plan.SPEED, blend=blend))


def test_blended_moves_pass_waypoints_without_stopping_and_stay_free_and_visit_every_goal():
    """Overlapping consecutive moves is faster than rest to rest, and the exact checker accepts the
    whole first lap: no obstacle between samples, inside Y, inputs in 0.9·U, every goal visited."""
    faster = 0
    for k in range(40):
        inst = generate_instance(CONF, trial_rng(11, k))
        answer = decide(inst)
        if not isinstance(answer, Realizable) or len(answer.witness.waypoints) < 3 or inst.m < 2:
            continue
        plain = sum(len(b) for b, _ in zip(plan.segment_inputs(inst, [np.asarray(p, float) for p in
                                                                     answer.witness.waypoints],
                                                               answer.witness.loop_start, plan.SPEED),
                                           range(len(answer.witness.waypoints) - 1)))
        rows = _lap_rows(inst, True)
        assert len(rows) <= plain
        faster += len(rows) < plain
        states, x = [], inst.Xinit.copy()
        chain = Chain(inst.n, inst.m, inst.period)
        for u in rows:
            x = chain.step(x, u)
            states.append(x)
        times = inst.period * np.arange(1, len(rows) + 1)
        check = check_motion(inst, decision=0.0, times=times, inputs=rows, states=np.array(states))
        assert check.safe, [(v.kind, v.region) for v in check.violations]
        assert all(g.first_visit is not None for g in check.goals)
        assert np.all(rows @ inst.U.H.T <= plan.SPEED * inst.U.K + 1e-12)
        if faster >= 3:
            break
    assert faster >= 3


def test_brake_fallback_is_safe_when_the_minimum_norm_brake_overshoots_into_an_obstacle():
    """Fast towards a wall just ahead: the minimum-norm brakes run into it; the brake returned is
    one the exact checker accepts (the braking LP inside the free box)."""
    wall = {"label": "obstacle_0", "H": [[-1.0], [1.0]], "K": [-3.0, 4.0]}
    inst = ProblemInstance.from_json({"version": 0, "Xinit": [0.0, 0.0, 0.0], "period": 0.05,
                                      "goals": [{"label": "goal_0", "H": [[-1.0], [1.0]], "K": [5.0, -4.0]}],
                                      "obstacles": [wall], "Y": {"H": [[-1.0], [1.0]], "K": [10.0, 10.0]},
                                      "U": {"H": [[-1.0], [1.0]], "K": [1.0, 1.0]}})
    x = np.array([0.0, 1.9, 0.0])  # y = 0, speed 1.9 towards the wall at 3: stopping takes >= 1.8
    chain = Chain(1, 3, inst.period)

    def depth(u):
        states, s = [], x.copy()
        for row in u:
            s = chain.step(s, row)
            states.append(s)
        return recover.violation_depth(inst, x, u, np.array(states))

    AL, C, _ = flying.deadbeat(3, inst.period, 6)
    naive = -np.linalg.pinv(C[1:]) @ (AL @ x.reshape(3, 1))[1:]
    u = recover.brake(inst, x)
    assert u is not None and depth(u) == 0.0
    assert np.all(np.abs(u) <= 1.0)
    assert not flying.inputs_in_U(inst.U, naive) or depth(naive) > 0  # the short brake is no option
