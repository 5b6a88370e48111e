"""The maestro core without a bus: trials, exact steps, bounds, every rejected command, modes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fmrc.domains.dubins_traffic.collision import colliding_pairs
from fmrc.domains.dubins_traffic.dynamics import step
from fmrc.domains.dubins_traffic.instance import TrialsConfig
from fmrc.domains.dubins_traffic.messages import Twist, Vector3, twist
from fmrc.domains.dubins_traffic.protocol import INSTANCE, MODEL_STATES
from fmrc.domains.dubins_traffic.record import trajectory_poses
from fmrc.domains.dubins_traffic.runner import MaestroCore, Mode, Phase, Publish
from fmrc.events import TrialDone
from fmrc.msgs import CONTROLLER_MODES

S = 1_000_000_000


def conf(**extra) -> TrialsConfig:
    return TrialsConfig.from_dict({
        "version": 0, "problem_domain": "dubins_traffic",
        "rnd": {"version": 0, "length": 3, "transform": [1, 2, 0.3], "shape": [3, 3]},
        "e-agents": [{"type": "x/wander", "name": "a0"}, {"type": "x/wander", "name": "a1"}],
        "duration_bounds": [2, 2], "number_trials": 2, "umax": 0.7, "omega_max": 2.0, **extra})


def published(events, name):
    return [e.msg for e in events if isinstance(e, Publish) and e.name == name]


def started(core, t0=10 * S):
    core.begin(t0)
    ok, events = core.handle_mode(Mode.START, t0 + S // 2)
    assert ok
    return events


def test_instance_is_published_before_start_with_spawn_poses_and_time_to_begin_is_recorded():
    core = MaestroCore(conf(), seed=5, clock="lockstep")
    events = core.begin(10 * S)
    inst = json.loads(published(events, INSTANCE)[0].problemjson)
    assert set(inst["spawn"]) == {"ego", "a0", "a1"} and not published(events, MODEL_STATES)
    poses = np.array([inst["spawn"][c] for c in ("ego", "a0", "a1")])
    assert colliding_pairs(poses, core.trial.instance.vehicle) == []
    assert core.handle_mode(Mode.READY, 10 * S)[0] is True
    ok, events = core.handle_mode(Mode.START, 10 * S + 250_000_000)
    assert ok and published(events, MODEL_STATES)[0].header.stamp.to_ns() == 10 * S + 250_000_000
    assert core.handle_mode(Mode.START, 11 * S)[0] is False
    record = _finish(core)
    assert record["time_to_begin_s"] == pytest.approx(0.25)
    assert record["trial_seed"] != record["seed"] and record["cars"] == ["ego", "a0", "a1"]


def _finish(core):
    while True:
        for ev in core.step(wall_ns=0):
            if isinstance(ev, TrialDone):
                return ev.record


def test_held_commands_are_integrated_exactly_and_bounds_are_enforced_and_recorded():
    core = MaestroCore(conf(), seed=1, clock="lockstep", period=0.1)
    started(core)
    p0 = core.trial.poses.copy()
    core.handle_velocity("ego", twist(0.5, 0.4), 0)
    core.handle_velocity("a0", twist(3.0, -9.0), 0)  # outside both bounds: clipped, recorded
    events = core.step(wall_ns=0)
    states = published(events, MODEL_STATES)[0]
    expected = step(p0, [0.5, 0.7, 0.0], [0.4, -2.0, 0.0], 0.1)
    got = np.array([p.xytheta() for p in states.pose])
    assert np.allclose(got, expected, atol=1e-12)
    assert states.twist[1].linear.x == 0.7 and states.twist[1].angular.z == -2.0
    record = _finish(core)
    assert record["violation_counts"] == {"input_bounds": 1}
    v = record["violations"][0]
    assert v["car"] == "a0" and v["value"] == [3.0, -9.0] and v["applied"] == [0.7, -2.0]
    cars, times, poses, inputs = trajectory_poses(record)
    assert np.allclose(poses[1], expected) and np.allclose(inputs[1, 0], [0.5, 0.4])
    assert np.allclose(np.diff(times), 0.1)


def test_a_command_is_held_until_it_times_out():
    core = MaestroCore(conf(), seed=1, clock="lockstep", period=0.1, command_timeout=0.3)
    started(core)
    core.handle_velocity("ego", twist(0.5, 0.0), 0)
    speeds = [published(core.step(wall_ns=0), MODEL_STATES)[0].twist[0].linear.x for _ in range(6)]
    assert speeds == [0.5, 0.5, 0.5, 0.5, 0.0, 0.0]


def test_every_bad_command_is_rejected_or_flagged_and_counted():
    core = MaestroCore(conf(), seed=2, clock="lockstep")
    core.begin(0)
    core.handle_velocity("ego", twist(0.1, 0), 1)  # before START
    core.handle_mode(Mode.START, 2)
    core.handle_velocity("nobody", twist(0.1, 0), 3)
    core.handle_velocity("ego", Twist(Vector3(float("nan")), Vector3()), 4)
    core.handle_velocity("ego", Twist(Vector3(0.1, 0.2), Vector3(0.3)), 5)  # side-slip and roll ignored
    core.reject("a1", 6, "malformed", "invalid Twist", b"{}")
    rec = _finish(core)
    assert rec["rejected_input_counts"] == {"before_start": 1, "not_in_trial": 1, "not_finite": 1, "malformed": 1}
    assert rec["violation_counts"] == {"ignored_components": 1}
    assert {r["car"] for r in rec["rejected_inputs"]} == {"ego", "nobody", "a1"}
    assert rec["rejected_inputs"][-1]["payload"] == "{}"


def test_lockstep_waits_for_every_car_and_trials_end_with_an_empty_instance():
    core = MaestroCore(conf(), seed=3, clock="lockstep")
    started(core)
    for car in ("ego", "a0"):
        core.handle_velocity(car, twist(0.1, 0), 0)
        assert not core.all_answered
    core.handle_velocity("a1", twist(0.1, 0), 0)
    assert core.all_answered
    events, states = [], []
    while core.trial.number == 0:
        events = core.step(wall_ns=0)
        states += published(events, MODEL_STATES)
    instances = published(events, INSTANCE)
    assert instances[0].problemjson == "" and json.loads(instances[1].problemjson)["goals"]
    # only the state the trial ends with is marked last (nobody answers it), and the empty
    # instance carries its stamp
    assert [s.last for s in states] == [False] * (len(states) - 1) + [True]
    assert instances[0].stamp == states[-1].header.stamp
    assert core.phase is Phase.READY and core.trial.number == 1


def test_restart_offers_the_same_spawn_and_reset_draws_anew_and_the_run_finishes():
    core = MaestroCore(conf(), seed=4, clock="lockstep")
    started(core)
    first = core.trial.instance.to_dict()
    ok, events = core.handle_mode(Mode.RESTART, 20 * S)
    assert ok and any(isinstance(e, TrialDone) and e.record["end_reason"] == "restart" for e in events)
    assert core.trial.instance.to_dict() == first and core.completed == 0
    assert core.handle_mode(Mode.RESTART, 21 * S)[0] is False  # not running
    ok, _ = core.handle_mode(Mode.RESET, 22 * S)  # in ready: redraw the unseen instance
    assert ok and core.trial.instance.to_dict() != first
    core.handle_mode(Mode.START, 23 * S)
    core.handle_mode(Mode.RESET, 24 * S)
    core.handle_mode(Mode.START, 25 * S)
    _finish(core)
    assert core.phase is Phase.FINISHED and core.completed == 2
    assert core.handle_mode(Mode.START, 26 * S)[0] is False
    assert core.handle_mode(42, 26 * S)[0] is False
    # the reference's MMode has no PAUSE/UNPAUSE: refused with the modes that are offered
    ok, events = core.handle_mode(Mode.PAUSE, 26 * S)
    assert ok is False and "RESET=0, RESTART=1, READY=4, START=5" in events[0].text


def test_the_same_seed_draws_the_same_trials():
    a, b = MaestroCore(conf(), seed=9), MaestroCore(conf(), seed=9)
    a.begin(0), b.begin(5)
    assert a.trial.instance.to_dict() == b.trial.instance.to_dict()
    c = MaestroCore(conf(), seed=10)
    c.begin(0)
    assert c.trial.instance.spawn != a.trial.instance.spawn


# -- who drives which car, stale commands, organiser modes, loss (issue 7) --------------------------
def _rejected(core) -> list[str]:
    return [r["reason"] for r in core.trial.rejected]


def test_only_the_start_sender_drives_ego_and_only_its_e_agent_node_drives_an_e_agent():
    core = MaestroCore(conf(), seed=3, clock="lockstep", owners={"a0": "dubins_eagent_a0/", "a1": "dubins_eagent_a1/"})
    core.begin(10 * S)
    assert core.handle_mode(Mode.START, 11 * S, sender="ctl/1@h", offered=CONTROLLER_MODES)[0]
    core.handle_velocity("ego", twist(0.3, 0), 12 * S, sender="ctl/1@h")
    core.handle_velocity("ego", twist(0.6, 0), 12 * S, sender="other/2@h")  # a second controller
    core.handle_velocity("ego", twist(0.6, 0), 12 * S)  # anonymous
    core.handle_velocity("a0", twist(0.2, 0), 12 * S, sender="dubins_eagent_a0/5@h")
    core.handle_velocity("a0", twist(0.6, 0), 12 * S, sender="dubins_eagent_a0/6@h")  # another process of that name
    core.handle_velocity("a1", twist(0.6, 0), 12 * S, sender="intruder/7@h")
    assert _rejected(core) == ["foreign"] * 4 and core.trial.answered == {"ego", "a0"}
    assert core.trial.u.tolist() == [0.3, 0.2, 0.0]
    rec = next(e.record for e in core.controller_lost(13 * S, "gone") if isinstance(e, TrialDone))
    assert rec["end_reason"] == "controller_lost" and rec["controller_lost"] == "gone"
    assert rec["controller"] == "ctl/1@h" and rec["e_agent_senders"] == {"a0": "dubins_eagent_a0/5@h"}
    assert {r["sender"] for r in rec["rejected_inputs"]} == {"other/2@h", None, "dubins_eagent_a0/6@h", "intruder/7@h"}
    assert core.phase is Phase.READY and core.trial.number == 1  # the session goes on


def test_an_anonymous_controller_owns_the_commands_without_a_sender():
    core = MaestroCore(conf(), seed=3, clock="lockstep")
    started(core)
    core.handle_velocity("ego", twist(0.3, 0), 0, sender="someone/1@h")
    core.handle_velocity("ego", twist(0.2, 0), 0)
    core.handle_velocity("a0", twist(0.1, 0), 0, sender="x/1@h")  # no owners known: the first sender binds
    core.handle_velocity("a0", twist(0.5, 0), 0, sender="y/1@h")
    assert _rejected(core) == ["foreign", "foreign"] and core.trial.u.tolist()[:2] == [0.2, 0.1]


def test_commands_between_trials_or_overtaken_by_start_are_never_applied_and_late_answers_are_told_apart():
    core = MaestroCore(conf(), seed=3, clock="lockstep", period=0.1)
    started(core)
    _finish(core)
    t1 = core.trial
    wall_end = 0  # _finish steps with wall_ns=0: the trial ended at wall time 0
    core.handle_velocity("ego", twist(0.6, 0), wall_end + 100_000_000)  # an answer to the last state: late
    core.handle_velocity("a0", twist(0.6, 0), wall_end + 200_000_000)  # an e-agent's answer: late too
    core.handle_velocity("ego", twist(0.6, 0), wall_end + 2 * S)
    assert core.handle_mode(Mode.START, 3 * S)[0]
    core.handle_velocity("ego", twist(0.6, 0), 3 * S + 1, received_ns=3 * S - 1)  # sent before START, later
    core.handle_velocity("ego", twist(0.1, 0), 3 * S + 2, received_ns=3 * S + 2)
    assert core.trial is t1 and _rejected(core) == ["before_start", "stale"] and t1.late_answers == 2
    assert core.trial.u[0] == 0.1


def test_only_who_drove_a_car_of_the_ended_trial_sends_it_late_answers():
    """Within the late-answer window after a trial's end, a command is a late answer only from its
    controller or an e-agent node that drove one of its cars; a third party's commands then are
    early for the next trial (before_start), on the ego's key and on an e-agent's alike, and they
    never add to the next trial's late answers."""
    core = MaestroCore(conf(), seed=3, clock="lockstep", period=0.1)
    core.begin(10 * S)
    assert core.handle_mode(Mode.START, 10 * S, sender="ctl/1@h")[0]
    ended = False
    while not ended:  # every state answered by both; the trial ends at wall time 11 s
        core.handle_velocity("ego", twist(0.1, 0), 10 * S + 1, sender="ctl/1@h")
        core.handle_velocity("a0", twist(0.1, 0), 10 * S + 1, sender="dubins_eagent_a0/5@h")
        ended = any(isinstance(ev, TrialDone) for ev in core.step(wall_ns=11 * S))
    t2 = core.trial
    assert core.phase is Phase.READY and t2.number == 1
    for car, sender in (("ego", "intruder/9@h"), ("a0", "intruder/9@h"), ("ego", None)):
        core.handle_velocity(car, twist(0.6, 0), 11 * S + 100_000_000, sender=sender)
    assert _rejected(core) == ["before_start"] * 3 and t2.late_answers == 0
    core.handle_velocity("ego", twist(0.6, 0), 11 * S + 100_000_000, sender="ctl/1@h")
    core.handle_velocity("a0", twist(0.6, 0), 11 * S + 200_000_000, sender="dubins_eagent_a0/5@h")
    assert t2.late_answers == 2 and _rejected(core) == ["before_start"] * 3
    core.handle_velocity("ego", twist(0.6, 0), 13 * S, sender="ctl/1@h")  # past the window: early
    assert _rejected(core) == ["before_start"] * 4 and t2.late_answers == 2


def test_in_lockstep_the_controllers_late_answers_to_its_ended_trial_are_late_however_late():
    """When a lockstep trial ends, its controller owes an answer to each state it has not answered
    (published minus its commands): that many of its commands after the end are late answers even
    2 s later (a loaded machine), never applied; anything more, or another sender's, is early for
    the next trial."""
    for skipped, expected, late in ((0, ["before_start", "before_start"], 1),
                                    (1, ["before_start"], 2)):  # it fell one state behind
        core = MaestroCore(conf(), seed=3, clock="lockstep", period=0.1)
        core.begin(10 * S)
        assert core.handle_mode(Mode.START, 10 * S, sender="ctl/1@h")[0]
        k, ended = 0, False
        while not ended:
            if k != 5 or not skipped:
                core.handle_velocity("ego", twist(0.1, 0), 0, sender="ctl/1@h")
            ended = any(isinstance(ev, TrialDone) for ev in core.step(wall_ns=0))
            k += 1
        core.handle_velocity("ego", twist(0.6, 0), 2 * S, sender="other/2@h")  # not the trial's controller
        core.handle_velocity("ego", twist(0.6, 0), 2 * S, sender="ctl/1@h")  # its answer to the last state, late
        core.handle_velocity("ego", twist(0.6, 0), 2 * S, sender="ctl/1@h")
        assert _rejected(core) == expected and core.trial.late_answers == late, skipped


def test_the_owed_answer_overtaken_by_the_next_start_is_a_late_answer_once():
    """The controller answers the last state, then asks START; the maestro takes commands and mode
    requests on different threads, so it may handle that START first.  The answer (received before
    the START) is a late answer, not a stale command of the new trial; a second command received
    before the START, later than the late-answer window, is stale."""
    core = MaestroCore(conf(), seed=3, clock="lockstep", period=0.1)
    core.begin(10 * S)
    assert core.handle_mode(Mode.START, 10 * S, sender="ctl/1@h")[0]
    ended = False
    while not ended:
        core.handle_velocity("ego", twist(0.1, 0), 0, sender="ctl/1@h")
        ended = any(isinstance(ev, TrialDone) for ev in core.step(wall_ns=0))
    assert core.handle_mode(Mode.START, 5 * S, sender="ctl/1@h")[0]
    t2 = core.trial
    core.handle_velocity("ego", twist(0.6, 0), 5 * S + 1, sender="ctl/1@h", received_ns=2 * S)  # the owed answer
    core.handle_velocity("ego", twist(0.6, 0), 5 * S + 2, sender="ctl/1@h", received_ns=3 * S)
    assert core.trial is t2 and _rejected(core) == ["stale"] and t2.late_answers == 1 and t2.u[0] == 0.0


def test_the_controller_key_refuses_reset_and_restart_and_times_have_one_base():
    core = MaestroCore(conf(), seed=3, clock="lockstep", period=0.1)
    core.begin(10 * S)
    for m in (Mode.RESET, Mode.RESTART):
        ok, events = core.handle_mode(m, 10 * S, offered=CONTROLLER_MODES)
        assert ok is False and "dubins_traffic_maestro/organiser/mode" in events[0].text
    core.handle_velocity("nobody", twist(0.1, 0), 10 * S)
    core.handle_mode(Mode.START, 11 * S, offered=CONTROLLER_MODES)
    for _ in range(5):
        core.step(wall_ns=11 * S + 1)  # lockstep: much faster than real time
    core.handle_velocity("ego", Twist(Vector3(9.0), Vector3()), 11 * S + 2)
    core.handle_velocity("nobody", twist(0.1, 0), 11 * S + 3)
    rec = _finish(core)
    assert rec["time_base"] == "simulated"
    sim = 11 * S + 5 * 100_000_000
    late = rec["rejected_inputs"][-1]
    assert late["time"] == [sim // S, sim % S] and late["wall_time"] == [11, 3]
    assert rec["violations"][0]["time"] == late["time"]  # same base as the violation


def test_a_restarted_instance_keeps_its_time_to_begin_and_is_scored_once():
    from fmrc.domains.dubins_traffic.score import score_results

    core = MaestroCore(conf(), seed=4, clock="lockstep")
    core.begin(10 * S)
    core.handle_mode(Mode.START, 11 * S)
    records = [e.record for e in core.handle_mode(Mode.RESTART, 15 * S)[1] if isinstance(e, TrialDone)]
    core.handle_mode(Mode.START, 16 * S)
    records.append(_finish(core))
    core.handle_mode(Mode.START, 30 * S)
    records.append(_finish(core))
    assert [r["end_reason"] for r in records] == ["restart", "duration", "duration"]
    assert records[1]["time_to_begin_s"] == pytest.approx(6.0) and records[1]["restarts"] == 1
    scores = score_results([{"trials": records}])
    assert scores["totals"]["trials"] == 2 and scores["trials"][0]["time_to_begin_s"] == pytest.approx(6.0)


def test_a_trial_nobody_starts_is_recorded_and_ends_the_run():
    core = MaestroCore(conf(), seed=4)
    core.begin(10 * S)
    events = core.give_up(20 * S, "no START within 10 s")
    rec = next(e.record for e in events if isinstance(e, TrialDone))
    assert rec["end_reason"] == "no_start" and "start_time" not in rec and core.phase is Phase.FINISHED
    assert core.handle_mode(Mode.READY, 21 * S)[0] is False


def test_the_ego_is_never_spawned_inside_a_goal_region():
    # many goals on small networks with a wide goal radius: the draws most likely to hit one
    c = TrialsConfig.from_dict({
        "version": 0, "problem_domain": "dubins_traffic", "number_goals_bounds": [3, 6], "intersection_radius": 1.4,
        "road_network": {"rows_bounds": [2, 4], "cols_bounds": [2, 4], "keep_fraction": [0.5, 1.0], "length": 3},
        "e-agents": [{"type": "x/wander", "name": f"a{k}"} for k in range(4)], "duration_bounds": [2, 2]})
    inside_before = 0
    for seed in range(150):
        core = MaestroCore(c, seed, number_trials=1)
        core.begin(0)
        inst = core.trial.instance
        goals = inst.rnd.to_world(np.array(inst.goals, dtype=float))
        ego = np.array(inst.spawn["ego"][:2])
        assert np.hypot(*(goals - ego).T).min() > inst.intersection_radius, (seed, inst.spawn["ego"])
        # the e-agents' draws are those a draw without the rule gives: only the ego's slot moved
        inside_before += any(np.hypot(*(goals - np.array(inst.spawn[a.name][:2])).T).min()
                             <= inst.intersection_radius for a in inst.e_agents)
    assert inside_before > 0  # the draws do reach goal regions (e-agents may start there)


def test_the_record_counts_the_late_answers_apart_from_the_rejected_commands():
    """A late answer is no fault: the record counts it (``late_answers``), not among its rejected
    commands, nor in the table's "rejected"."""
    from fmrc.domains.dubins_traffic.summary import trial_row

    core = MaestroCore(conf(), seed=3, clock="lockstep", period=0.1)
    started(core)
    _finish(core)
    core.handle_velocity("ego", twist(0.6, 0), 100_000_000)  # the answer to the last state: late
    core.handle_velocity("ego", twist(0.6, 0), 2 * S)  # early
    assert core.handle_mode(Mode.START, 3 * S)[0]
    record = _finish(core)
    assert record["rejected_input_counts"] == {"before_start": 1} and record["late_answers"] == 1
    assert trial_row(1, record)["rejected"] == 1
