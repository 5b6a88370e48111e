"""The runner's state machine, driven by hand with explicit times (no bus, no clock)."""

from __future__ import annotations

import numpy as np
import pytest

from fmrc.domains.integrator_chains.instance import ProblemInstance, Region
from fmrc.domains.integrator_chains.messages import Vector, VectorStamped
from fmrc.domains.integrator_chains.polytope import Polytope
from fmrc.domains.integrator_chains.runner import (
    DynamaestroCore,
    InputPolicy,
    Log,
    Mode,
    Phase,
    Publish,
    TrialDone,
    TrialSource,
)
from fmrc.msgs import Header, Time

S = 1_000_000_000
T0 = 1_800_000_000 * S


def instance(period=0.1) -> ProblemInstance:
    return ProblemInstance(
        Xinit=np.array([0.0, 0.0]), goals=[Region("goal_0", Polytope.box([2], [3]))],
        obstacles=[Region("obstacle_0", Polytope.box([-3], [-2]))],
        Y=Polytope.box([-10], [10]), U=Polytope.box([-1], [1]), period=period)


def core(trials=2, duration=2, clock="realtime", policy=InputPolicy.APPLY) -> DynamaestroCore:
    drawn = []

    def draw(k):
        drawn.append(k)
        return instance(), duration, {"seed": 42}

    c = DynamaestroCore(TrialSource(draw), trials, clock, policy)
    c.drawn = drawn
    return c


def inp(*point, stamp=0) -> VectorStamped:
    return VectorStamped(Header(Time.from_ns(stamp)), Vector(list(point)))


def published(events, name):
    return [e.msg for e in events if isinstance(e, Publish) and e.name == name]


def done(events):
    return [e.record for e in events if isinstance(e, TrialDone)]


def start(c, now=T0):
    ok, events = c.handle_mode(Mode.START, now)
    assert ok
    return events


def test_start_publishes_instance_then_initial_state_and_labels():
    c = core()
    assert c.handle_mode(Mode.READY, T0) == (True, [])
    events = start(c)
    names = [e.name for e in events if isinstance(e, Publish)]
    assert names == ["dynamaestro/probleminstance_JSON", "state", "dynamaestro/loutput"]
    inst_msg = published(events, "dynamaestro/probleminstance_JSON")[0]
    assert inst_msg.stamp == Time.from_ns(T0)
    assert ProblemInstance.from_json(inst_msg.problemjson).n == 1
    assert c.phase is Phase.WAITING
    assert c.handle_mode(Mode.READY, T0)[0] is False
    assert c.handle_mode(Mode.START, T0)[0] is False  # no double start


def test_steps_follow_the_exact_zoh_and_end_after_the_hidden_duration():
    c = core(trials=1, duration=2)
    start(c)
    c.handle_input(inp(1.0, stamp=T0), T0 + S // 2)  # decision after 0.5 s
    assert c.phase is Phase.RUNNING
    states, rows_end = [], None
    while c.phase is Phase.RUNNING:
        t = c.next_step_ns()
        events = c.step(actual_ns=t + 1000)
        states += published(events, "state")
        if done(events):
            rows_end = done(events)[0]
    # steps at 0.6, 0.7, ..., 2.0 s after start: 15 steps, then the empty state
    assert len(rows_end["trajectory"]) == 15
    assert states[-1].v.point == []
    first = rows_end["trajectory"][0]
    assert first[:2] == Time.from_ns(T0 + 6 * S // 10).as_pair()
    assert first[2] == 1.0 and first[3] == pytest.approx(0.1 ** 2 / 2) and first[4] == pytest.approx(0.1)
    second = rows_end["trajectory"][1]
    assert second[2] == 0.0  # no input arrived in that period: zero input
    assert rows_end["decision_time"] == Time.from_ns(T0 + S // 2).as_pair()
    assert rows_end["realizable"] is True and rows_end["end_reason"] == "duration"
    assert rows_end["step_timing"]["abs_error_ms_max"] == pytest.approx(0.001)
    assert c.phase is Phase.FINISHED


def test_empty_first_input_declares_unrealizable_and_ends_the_trial():
    c = core(trials=2)
    start(c)
    events = c.handle_input(inp(stamp=T0), T0 + S // 10)
    rec = done(events)[0]
    assert rec["realizable"] is False and "trajectory" not in rec and rec["end_reason"] == "unrealizable"
    assert published(events, "state")[-1].v.point == []
    assert c.phase is Phase.READY and c.drawn == [0, 1]


def test_no_decision_within_the_duration_is_recorded_without_decision_keys():
    c = core(trials=1, duration=1)
    start(c)
    assert c.expire(T0 + S // 2) == []
    rec = done(c.expire(T0 + S + 1))[0]
    assert rec["end_reason"] == "no_decision" and "decision_time" not in rec and "realizable" not in rec


@pytest.mark.parametrize("msg, reason", [
    (inp(1.0, 2.0, stamp=T0), "wrong_length"),
    (inp(float("nan"), stamp=T0), "not_finite"),
    (inp(float("inf"), stamp=T0), "not_finite"),
])
def test_bad_decisions_are_rejected_and_are_not_decisions(msg, reason):
    c = core()
    start(c)
    events = c.handle_input(msg, T0 + 1)
    assert any(isinstance(e, Log) and reason in e.text for e in events)
    assert c.phase is Phase.WAITING
    c.handle_input(inp(0.5, stamp=T0), T0 + 2)
    assert c.phase is Phase.RUNNING
    rec = done(c.handle_mode(Mode.RESET, T0 + 3)[1])[0]
    assert rec["rejected_input_counts"] == {reason: 1}
    assert rec["rejected_inputs"][0]["reason"] == reason


def test_input_before_start_and_empty_input_mid_trial_are_recorded_not_fatal():
    c = core()
    c.handle_input(inp(1.0), T0 - S)
    start(c)
    c.handle_input(inp(1.0, stamp=T0), T0 + 1)
    c.handle_input(inp(), T0 + 2)  # empty mid-trial: ignored, recorded
    assert c.phase is Phase.RUNNING
    c.reject(T0 + 3, "malformed", "malformed JSON: ...", b"{bad")
    rec = done(c.handle_mode(Mode.RESET, T0 + 4)[1])[0]
    assert rec["rejected_input_counts"] == {"before_start": 1, "empty_after_decision": 1, "malformed": 1}
    assert rec["rejected_inputs"][2]["payload"] == "{bad"


@pytest.mark.parametrize("policy, applied", [(InputPolicy.APPLY, 5.0), (InputPolicy.CLIP, 1.0),
                                             (InputPolicy.ZERO, 0.0)])
def test_input_outside_U_follows_the_policy_and_is_always_a_violation(policy, applied):
    c = core(policy=policy)
    start(c)
    c.handle_input(inp(5.0, stamp=T0), T0 + 1)
    c.step()
    rec = done(c.handle_mode(Mode.RESET, T0 + S)[1])[0]
    assert rec["trajectory"][0][2] == applied
    assert rec["violation_counts"] == {"input_outside_U": 1}
    v = rec["violations"][0]
    assert v["value"] == [5.0] and v["applied"] == [applied] and v["policy"] == policy.value


def test_pause_stops_steps_and_unpause_resumes_one_period_later():
    c = core(duration=60)
    start(c)
    c.handle_input(inp(0.0, stamp=T0), T0)
    c.step()
    assert c.handle_mode(Mode.PAUSE, T0 + S)[0]
    assert c.next_step_ns() is None and c.step() == []
    assert any("paused" in e.text for e in c.handle_input(inp(1.0), T0 + 2 * S) if isinstance(e, Log))
    assert c.handle_mode(Mode.PAUSE, T0 + 2 * S)[0] is False
    assert c.handle_mode(Mode.UNPAUSE, T0 + 5 * S)[0]
    assert c.next_step_ns() == T0 + 5 * S + S // 10
    rec = done(c.handle_mode(Mode.RESET, T0 + 6 * S)[1])[0]
    assert rec["pauses"] == [[Time.from_ns(T0 + S).as_pair(), Time.from_ns(T0 + 5 * S).as_pair()]]
    assert rec["rejected_input_counts"] == {"paused": 1}


def test_restart_keeps_the_instance_and_does_not_count_reset_draws_a_new_one():
    c = core(trials=2)
    start(c)
    ok, events = c.handle_mode(Mode.RESTART, T0 + S)
    assert ok and done(events)[0]["end_reason"] == "restart"
    assert c.phase is Phase.READY and c.drawn == [0] and c.completed == 0
    start(c, T0 + 2 * S)
    ok, events = c.handle_mode(Mode.RESET, T0 + 3 * S)
    assert ok and done(events)[0]["end_reason"] == "reset" and c.drawn == [0, 1] and c.completed == 1
    assert c.handle_mode(Mode.RESTART, T0 + 4 * S)[0] is False  # nothing to restart in ready
    assert c.handle_mode(Mode.RESET, T0 + 4 * S)[0] is True and c.drawn == [0, 1, 2]


def test_unknown_mode_is_refused():
    ok, events = core().handle_mode(17, T0)
    assert ok is False and "not one of" in events[0].text


def test_lockstep_rejects_late_inputs_but_accepts_unstamped_ones():
    c = core(clock="lockstep")
    start(c)
    c.handle_input(inp(0.0, stamp=T0), T0)
    state = published(c.step(), "state")[0]
    stale = state.header.stamp.to_ns() - 1
    assert any("late" in e.text for e in c.handle_input(inp(0.3, stamp=stale), T0 + 1) if isinstance(e, Log))
    assert not c.has_pending_input
    c.handle_input(inp(0.3), T0 + 2)
    assert c.has_pending_input
    c.step(budget_expired=False)
    c.step(budget_expired=True)
    rec = done(c.handle_mode(Mode.RESET, T0 + S)[1])[0]
    assert rec["step_budget_expired"] == 1 and rec["clock"] == "lockstep"
    assert [r[2] for r in rec["trajectory"]] == [0.0, 0.3, 0.0]


def test_stop_records_the_trial_in_progress():
    c = core()
    start(c)
    rec = done(c.stop(T0 + S))[0]
    assert rec["end_reason"] == "stopped" and c.phase is Phase.FINISHED


def test_declared_minimum_execution_time_lengthens_the_trial_up_to_the_cap():
    drawn = 2
    c = DynamaestroCore(TrialSource(lambda k: (instance(), drawn, {})), 2, "realtime",
                        max_execution_time=4.0)
    assert any("outside a trial" in e.text for e in c.handle_min_execution_time(5.0, T0) if isinstance(e, Log))
    start(c)
    c.handle_min_execution_time(float("nan"), T0 + 1)
    c.handle_min_execution_time(9.0, T0 + 2)
    c.handle_input(inp(0.0, stamp=T0), T0 + 3)
    rec = None
    while rec is None:
        rec = (done(c.step()) or [None])[0]
    assert rec["duration"] == 4 and rec["drawn_duration"] == 2 and rec["declared_min_execution_time"] == 9.0
    assert rec["rejected_input_counts"] == {"min_execution_time_outside_trial": 1, "bad_min_execution_time": 1}


def test_a_submitted_lasso_is_kept_with_the_trial():
    c = core()
    start(c)
    c.handle_lasso({"prefix": [], "loop": [[0.1, 0.0, 0.0, 0.0]], "tolerance": 0.01}, T0 + 5)
    rec = done(c.handle_mode(Mode.RESET, T0 + S)[1])[0]
    assert rec["lasso"]["loop"] == [[0.1, 0.0, 0.0, 0.0]] and rec["lasso"]["time"] == Time.from_ns(T0 + 5).as_pair()


def test_generated_source_known_realizability_and_deadlines_are_reproducible():
    from fmrc.domains.integrator_chains.instance import TrialsConfig
    from fmrc.domains.integrator_chains.oracle import Realizable, Unrealizable, decide
    from fmrc.domains.integrator_chains.runner import generated_source
    from fmrc.domains.integrator_chains.spec import spec_of

    plain = generated_source(TrialsConfig(), 5)
    conf = TrialsConfig.from_json({"version": 0, "unrealizable_ratio": 0.5, "spec_forms": [8],
                                   "deadline_bounds": [20, 40]})
    known = generated_source(conf, 5)
    kinds = set()
    for source, form in ((generated_source(TrialsConfig.from_json({"version": 0, "unrealizable_ratio": 0.5}), 5), 7),
                         (known, 8)):
        for k in range(12):
            inst, duration, extra = source.draw(k)
            assert spec_of(inst).form == form
            if form == 8:
                assert set(spec_of(inst).deadlines) == {g.label for g in inst.goals}
            if "known_realizable" in extra:
                answer = decide(inst, spec_of(inst))
                assert isinstance(answer, Realizable if extra["known_realizable"] else Unrealizable), extra
                kinds.add((form, extra["known_realizable"]))
            assert source.draw(k)[0].to_json() == inst.to_json()
    assert {(7, True), (7, False), (8, False)} <= kinds
    # deadlines come from their own stream: without them, the same seed gives the same instances
    conf7 = TrialsConfig.from_json({"version": 0})
    assert generated_source(conf7, 5).draw(3)[0].to_json() == plain.draw(3)[0].to_json()
    with pytest.raises(ValueError, match="unrealizable_ratio"):
        generated_source(TrialsConfig.from_json({"version": 0, "unrealizable_ratio": 2}), 1)


# -- trial integrity (issue 7) ---------------------------------------------------------------
def test_the_decision_must_carry_the_instance_stamp_and_stale_inputs_are_never_applied():
    c = core(trials=2, clock="lockstep")
    start(c)
    c.handle_input(inp(0.0, stamp=T0), T0 + 1)
    last = published(c.step(), "state")[0].header.stamp.to_ns()
    rec = done(c.handle_mode(Mode.RESET, T0 + S)[1])[0]
    start(c, T0 + 2 * S)
    # trial 1's late answer (the one owed: counted apart), unstamped inputs and wrong stamps: none is a decision
    c.handle_input(inp(0.7, stamp=last), T0 + 2 * S + 1)
    c.handle_input(inp(0.7), T0 + 2 * S + 2)
    c.handle_input(inp(0.7, stamp=T0 + 3 * S), T0 + 2 * S + 3)
    c.handle_input(inp(stamp=last), T0 + 2 * S + 4)  # a late "unrealizable" neither (stale: owed once)
    assert c.phase is Phase.WAITING
    c.handle_input(inp(0.2, stamp=T0 + 2 * S), T0 + 2 * S + 5)
    assert c.phase is Phase.RUNNING
    c.handle_input(inp(0.9, stamp=last), T0 + 2 * S + 6)  # stale after the decision too
    c.step()
    rec = done(c.handle_mode(Mode.RESET, T0 + 3 * S)[1])[0]
    assert rec["decision_time"] == Time.from_ns(T0 + 2 * S + 5).as_pair()
    assert rec["rejected_input_counts"] == {"stale": 2, "decision_stamp": 2} and rec["late_answers"] == 1
    assert [r[2] for r in rec["trajectory"]] == [0.2]


def test_the_answer_to_the_last_state_overtaken_by_the_next_start_is_not_held_against_the_next_trial():
    """A lockstep controller answers the last state, then asks START; the runner takes the two on
    different threads, so START may come first: that one answer is a late answer (never applied,
    counted apart, said at debug level), a second is stale."""
    c = core(trials=2, duration=1, clock="lockstep")
    c.handle_mode(Mode.START, T0, sender="team")
    c.handle_input(inp(0.0, stamp=T0), T0 + 1, sender="team")
    now, events = T0 + 2, []
    while not done(events):
        states = published(events, "state")
        if states and states[-1].v.point:
            c.handle_input(inp(0.1, stamp=states[-1].header.stamp.to_ns()), now, sender="team")
        events = c.step()
        now += 1
    last = [s for s in published(events, "state") if s.v.point][-1].header.stamp.to_ns()
    now += 1_000_000_000  # past the late window: only the owed answer is told apart
    assert c.handle_mode(Mode.START, now, sender="team")[0]
    answer = c.handle_input(inp(0.1, stamp=last), now + 1, sender="team")
    assert answer and all(isinstance(e, Log) and e.level == "debug" for e in answer)
    again = c.handle_input(inp(0.1, stamp=last), now + 2, sender="team")
    assert any(isinstance(e, Log) and "stale" in e.text for e in again)
    c.handle_input(inp(0.0, stamp=c.trial.start_ns), now + 3, sender="team")
    rec = done(c.handle_mode(Mode.RESET, now + 4)[1])[0]
    assert rec["rejected_input_counts"] == {"stale": 1} and rec["late_answers"] == 1


def test_only_the_start_sender_controls_the_trial_and_an_anonymous_one_owns_unattached_inputs():
    c = core(trials=2)
    ok, _ = c.handle_mode(Mode.START, T0, sender="ctl/1@h")
    assert ok
    c.handle_input(inp(0.5, stamp=T0), T0 + 1, sender="intruder/2@h")
    c.handle_input(inp(0.5, stamp=T0), T0 + 2)  # no identity: not the controller either
    assert c.phase is Phase.WAITING
    c.handle_input(inp(0.1, stamp=T0), T0 + 3, sender="ctl/1@h")
    c.handle_input(inp(0.9), T0 + 4, sender="intruder/2@h")
    c.step()
    rec = done(c.handle_mode(Mode.RESET, T0 + S)[1])[0]
    assert rec["controller"] == "ctl/1@h" and rec["rejected_input_counts"] == {"foreign": 3}
    assert [r[2] for r in rec["trajectory"]] == [0.1]
    # anonymous START: unattached inputs are the controller's, attached ones foreign
    start(c, T0 + 2 * S)
    c.handle_input(inp(0.3, stamp=T0 + 2 * S), T0 + 2 * S + 1, sender="ctl/1@h")
    c.handle_input(inp(0.4, stamp=T0 + 2 * S), T0 + 2 * S + 2)
    rec = done(c.handle_mode(Mode.RESET, T0 + 3 * S)[1])[0]
    assert rec["controller"] is None and rec["rejected_input_counts"] == {"foreign": 1}
    assert rec["decision_time"] == Time.from_ns(T0 + 2 * S + 2).as_pair()


def test_the_controller_key_serves_ready_and_start_only_and_restart_keeps_the_first_start():
    from fmrc.msgs import CONTROLLER_MODES

    c = core(trials=1)
    assert c.handle_mode(Mode.START, T0, offered=CONTROLLER_MODES)[0]
    for m in (Mode.RESET, Mode.RESTART, Mode.PAUSE, Mode.UNPAUSE):
        ok, events = c.handle_mode(m, T0 + 1, offered=CONTROLLER_MODES)
        assert ok is False and "dynamaestro/organiser/mode" in events[0].text
    assert c.phase is Phase.WAITING
    ok, events = c.handle_mode(Mode.RESTART, T0 + S)  # the organiser's
    assert ok and done(events)[0]["first_start_time"] == Time.from_ns(T0).as_pair()
    start(c, T0 + 2 * S)
    rec = done(c.handle_input(inp(stamp=T0 + 2 * S), T0 + 3 * S))[0]
    assert rec["first_start_time"] == Time.from_ns(T0).as_pair() and c.phase is Phase.FINISHED


def test_restarted_trial_records_its_first_start_and_the_number_of_restarts():
    c = core(trials=1)
    start(c)
    c.handle_mode(Mode.RESTART, T0 + S)
    start(c, T0 + 2 * S)
    c.handle_mode(Mode.RESTART, T0 + 3 * S)
    start(c, T0 + 4 * S)
    rec = done(c.handle_input(inp(stamp=T0 + 4 * S), T0 + 5 * S))[0]
    assert rec["first_start_time"] == Time.from_ns(T0).as_pair()
    assert rec["start_time"] == Time.from_ns(T0 + 4 * S).as_pair() and rec["restarts"] == 2
    assert rec["end_reason"] == "unrealizable"


def test_a_paused_trial_ends_at_its_end_time_without_unpause():
    c = core(trials=1, duration=3)
    start(c)
    c.handle_input(inp(0.0, stamp=T0), T0)
    c.step()
    assert c.handle_mode(Mode.PAUSE, T0 + S)[0]
    assert c.wait_deadline_ns() == T0 + 3 * S
    assert c.expire(T0 + 2 * S) == []
    rec = done(c.expire(T0 + 3 * S))[0]
    assert rec["end_reason"] == "duration" and c.phase is Phase.FINISHED
    assert rec["pauses"] == [[Time.from_ns(T0 + S).as_pair(), Time.from_ns(T0 + 3 * S).as_pair()]]


def test_an_input_that_would_overflow_the_state_is_rejected_and_zero_is_held():
    c = core(trials=1)
    start(c)
    c.handle_input(inp(1.7e308, stamp=T0), T0)
    states = published(c.step(), "state")
    c.handle_input(inp(1e300), T0 + 1)
    states += published(c.step(), "state")
    assert all(np.all(np.isfinite(s.v.point)) for s in states)
    assert states[-1].v.point == [0.0, 0.0]
    rec = done(c.handle_mode(Mode.RESET, T0 + S)[1])[0]
    assert rec["rejected_input_counts"] == {"state_overflow": 2}


def test_default_cap_on_declared_execution_time_and_lasso_size_limit():
    from fmrc.domains.integrator_chains.runner import DEFAULT_MAX_EXECUTION_TIME, MAX_LASSO_ROWS

    c = core(trials=1)
    start(c)
    c.handle_min_execution_time(1e300, T0 + 1)
    assert c.trial.duration == DEFAULT_MAX_EXECUTION_TIME
    c.handle_lasso({"prefix": [[0.1, 0.0, 0.0, 0.0]] * (MAX_LASSO_ROWS + 1), "loop": [], "tolerance": 0.1}, T0 + 2)
    c.handle_lasso({"prefix": [], "loop": [[0.1] * 50], "tolerance": 0.1}, T0 + 3)
    rec = done(c.handle_mode(Mode.RESET, T0 + S)[1])[0]
    assert "lasso" not in rec and rec["rejected_input_counts"] == {"lasso_too_large": 2}
