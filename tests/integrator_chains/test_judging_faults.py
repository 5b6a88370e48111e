"""Issue 7, items 4-8: no record a runner's mode requests produce, and no forged results file,
may raise a score or bend a verdict.

Results files of the exploits are produced by the real runner core (``DynamaestroCore``, the
pure state machine the node runs) driven in-process, written with the real ``ResultsWriter``
and scored with the real scorer; the whole judged pipeline is also run end to end: a results
file written by a ``fmrc run`` session, then ``fmrc score`` and ``fmrc stat --checksat`` as
subprocesses, on it and on tampered copies of it.
"""

from __future__ import annotations

import copy
import json
import subprocess
import sys

import numpy as np
import pytest

from fmrc.domains.integrator_chains import checker as ck
from fmrc.domains.integrator_chains.instance import ProblemInstance, Region
from fmrc.domains.integrator_chains.messages import Vector, VectorStamped
from fmrc.domains.integrator_chains.oracle import Realizable, decide, is_realizable, witness_inputs
from fmrc.domains.integrator_chains.polytope import Polytope
from fmrc.domains.integrator_chains.runner import DynamaestroCore, Mode, Phase, Publish, TrialDone, TrialSource
from fmrc.domains.integrator_chains.score import VIOLATION_GROUPS, load_rules, score_files, score_trial
from fmrc.domains.integrator_chains.spec import Spec, with_spec
from fmrc.msgs import Header, Time
from fmrc.results import ResultsWriter, load
from tests.conftest import REPO, fmrc_in_process
from tests.integrator_chains.test_checker import START, box, instance, make_trial

S = 1_000_000_000
T0 = 1_800_000_000 * S
WEIGHTED = {"primary": "weighted"}


def scaled(poly: Polytope, factor: float) -> Polytope:
    """The same set, every row multiplied by ``factor``."""
    return Polytope(poly.H * factor, poly.K * factor)


# -- the runner core driven as a controller (and an organiser) would --------------------------------
def chain_instance() -> ProblemInstance:
    """m = 2: a rest-to-rest move to goal_0 takes about 3.2 s; obstacle_0 is behind the start."""
    return ProblemInstance(np.array([0.0, 0.0]), [Region("goal_0", Polytope.box([2.0], [3.0]))],
                           [Region("obstacle_0", Polytope.box([-3.0], [-2.0]))],
                           Polytope.box([-10.0], [10.0]), Polytope.box([-1.0], [1.0]), 0.1)


INST = chain_instance()
PLAN = witness_inputs(INST, decide(INST).witness)


class Driver:
    """Plays DynamaestroCore through its mode service, its input handler and its step clock."""

    def __init__(self, number_trials: int, duration: int = 6):
        self.core = DynamaestroCore(TrialSource(lambda k: (INST, duration, {"seed": 0})), number_trials, "lockstep")
        self.now = T0
        self.records: list[dict] = []
        self.first_start: dict[int, int] = {}  # instance number -> first START
        self.state: list[float] = INST.Xinit.tolist()
        self.state_stamp = 0

    def _take(self, events) -> None:
        for e in events:
            if isinstance(e, TrialDone):
                self.records.append(e.record)
            elif isinstance(e, Publish) and e.name == "state" and e.msg.v.point:
                self.state, self.state_stamp = e.msg.v.point, e.msg.header.stamp.to_ns()

    def wait(self, seconds: float) -> None:
        self.now += round(seconds * S)

    def mode(self, mode: Mode) -> bool:
        if mode is Mode.START and self.core.phase is Phase.READY:
            self.first_start.setdefault(self.core.trial.number, self.now)
        ok, events = self.core.handle_mode(mode, self.now)
        self._take(events)
        return ok

    def send(self, u) -> None:
        """An input stamped, as a correct client does, with the state it answers."""
        msg = VectorStamped(Header(Time.from_ns(self.state_stamp)), Vector([float(v) for v in u]))
        self._take(self.core.handle_input(msg, self.now))

    def decide(self, u) -> None:
        self.state_stamp = self.core.trial.start_ns  # the decision answers the instance
        self.send(u)

    def fly(self, plan=PLAN, until=None) -> None:
        """Answer every state with the next input of ``plan`` (then 0) while the trial runs;
        stop early (trial still running) when ``until(y)`` holds."""
        k = 1
        while self.core.phase is Phase.RUNNING:
            self.now = self.core.next_step_ns()
            self._take(self.core.step(wall_ns=self.now))
            if self.core.phase is not Phase.RUNNING:
                break
            if until is not None and until(self.state[0]):
                return
            self.wait(0.001)
            self.send(plan[k] if k < len(plan) else [0.0])
            k += 1

    def results(self, tmp_path, name: str) -> str:
        path = tmp_path / f"{name}.json"
        writer = ResultsWriter(path, {"trialconf": {"problem_domain": "integrator_chains",
                                                    "number_trials": self.core.number_trials}})
        for rec in self.records:
            writer.append(rec)
        return str(path)


def in_goal(y: float) -> bool:
    return 2.0 <= y <= 3.0


def totals(path: str) -> tuple[float, float, list]:
    r16 = score_files([f"t/c={path}"])
    rw = score_files([f"t/c={path}"], WEIGHTED)
    return r16.controllers[0].score_2016, rw.controllers[0].score_weighted, r16.trials


def per_record_2016(path: str) -> float:
    """What scoring every record on its own, from its own start, gave (the exploits' gain)."""
    records = load(path)["trials"]
    own = [{k: v for k, v in r.items() if k != "first_start_time"} | {"end_reason": "duration"} for r in records]
    return sum(score_trial(r, load_rules(None)).score_2016 for r in own)


def honest(trials: int = 1, look: float = 0.5) -> Driver:
    d = Driver(trials)
    for _ in range(trials):
        d.mode(Mode.START)
        d.wait(look)
        d.decide(PLAN[0])
        d.fly()
        d.wait(0.05)
    return d


def test_honest_baseline_is_one_satisfied_trial_per_configured_trial(tmp_path):
    s16, sw, trials = totals(honest().results(tmp_path, "honest"))
    assert [t.category for t in trials] == ["satisfied"]
    assert trials[0].decision_time == pytest.approx(0.5, abs=1e-6)
    assert s16 == pytest.approx(INST.n * INST.m / 0.5, rel=1e-6) and sw > 0


def test_look_restart_start_decide_at_once_is_timed_from_the_first_start(tmp_path):
    base16, basew, _ = totals(honest().results(tmp_path, "honest"))
    d = Driver(1)
    d.mode(Mode.START)
    d.wait(0.5)  # looks at the instance
    assert d.mode(Mode.RESTART)
    d.wait(0.01)
    d.mode(Mode.START)
    d.wait(0.001)
    d.decide(PLAN[0])  # "at once": 1 ms after the second START
    d.fly()
    path = d.results(tmp_path, "restart")
    assert [r["end_reason"] for r in load(path)["trials"]] == ["restart", "duration"]
    s16, sw, trials = totals(path)
    assert len(trials) == 1 and trials[0].attempts == [0, 1]
    assert trials[0].decision_time == pytest.approx(0.511, abs=1e-6)  # from the first START, not 0.001
    assert s16 <= base16 and sw <= basew
    assert per_record_2016(path) > 100 * base16  # the records do hold the exploit


def test_restart_whenever_the_goal_is_reached_scores_one_trial(tmp_path):
    base16, basew, _ = totals(honest().results(tmp_path, "honest"))
    d = Driver(1)
    d.mode(Mode.START)
    d.wait(0.5)
    d.decide(PLAN[0])
    for _ in range(5):
        d.fly(until=in_goal)
        assert d.core.phase is Phase.RUNNING and in_goal(d.state[0])
        assert d.mode(Mode.RESTART)
        d.mode(Mode.START)
        d.wait(0.001)
        last_decision = d.now
        d.decide(PLAN[0])
    d.fly()
    path = d.results(tmp_path, "restarts")
    assert len(load(path)["trials"]) == 6  # every attempt is recorded...
    s16, sw, trials = totals(path)
    assert len(trials) == 1 and trials[0].attempts == list(range(6))  # ...and scored once
    # the last attempt's decision, timed from the first START: five flights to the goal later
    assert trials[0].decision_time == pytest.approx((last_decision - T0) / S, abs=1e-6)
    assert trials[0].decision_time > 5 * 2.0
    assert s16 <= base16 and sw <= basew
    assert per_record_2016(path) > 100 * base16


def test_reset_when_ahead_never_beats_playing_on(tmp_path):
    base16, basew, _ = totals(honest().results(tmp_path, "honest"))
    d = Driver(1)
    d.mode(Mode.START)
    d.wait(0.5)
    d.decide(PLAN[0])
    d.fly(until=in_goal)  # every goal reached, nothing violated: "ahead"
    assert d.mode(Mode.RESET)
    path = d.results(tmp_path, "reset")
    assert [r["end_reason"] for r in load(path)["trials"]] == ["reset"]
    s16, sw, trials = totals(path)
    assert trials[0].category == "cut_short" and trials[0].reasons[0] == "reset"
    assert s16 == -1.0 and sw < 0 and s16 <= base16 and sw <= basew
    assert per_record_2016(path) == pytest.approx(base16)  # as played, the prefix was satisfied


def test_a_cherry_picker_that_resets_what_it_dislikes_scores_no_more_trials(tmp_path):
    base16, basew, _ = totals(honest(trials=3).results(tmp_path, "honest"))
    d = Driver(3)
    for _ in range(2):  # looks and resets before deciding: a new instance, the trial is spent
        d.mode(Mode.START)
        d.wait(0.2)
        assert d.mode(Mode.RESET)
    d.mode(Mode.START)
    d.wait(0.5)
    d.decide(PLAN[0])
    d.fly()
    s16, sw, trials = totals(d.results(tmp_path, "cherry"))
    assert [t.category for t in trials] == ["skipped", "skipped", "satisfied"]
    assert s16 <= base16 and sw <= basew


@pytest.mark.parametrize("seed", range(6))
def test_no_random_sequence_of_mode_requests_raises_a_score(tmp_path, seed):
    """Random plays of START / RESTART / RESET / PAUSE / UNPAUSE, decisions and flights: every
    scored trial's decision time counts from its instance's first START, no more trials count
    than configured, and only a trial played to its end scores above 0.  (A RESTART followed
    by a RESET before the next START leaves a lone restarted attempt, which the runner does
    not count: it is scored, never above 0.)"""
    rng = np.random.default_rng(seed)
    d = Driver(3, duration=4)
    for _ in range(200):
        if d.core.phase is Phase.FINISHED:
            break
        action = rng.choice(["start", "restart", "reset", "pause", "unpause", "decide", "fly", "wait"])
        if action == "start":
            d.mode(Mode.START)
        elif action in ("restart", "reset", "pause", "unpause"):
            d.mode(Mode[action.upper()])
        elif action == "decide" and d.core.phase is Phase.WAITING:
            d.decide(PLAN[0])
        elif action == "fly":
            stop_at = float(rng.uniform(0.5, 3.0))
            d.fly(until=lambda y: y >= stop_at if rng.random() < 0.7 else False)
        d.wait(float(rng.uniform(0.0, 0.3)))
    d._take(d.core.stop(d.now))
    path = d.results(tmp_path, f"random{seed}")
    data = load(path)
    for rules in (None, WEIGHTED):
        report = score_files([f"t/c={path}"], rules)
        assert sum(t.end_reason != "restart" for t in report.trials) <= 3
        for t in report.trials:
            last = data["trials"][t.index]
            if t.decision_time is not None:
                dec = last["decision_time"][0] * S + last["decision_time"][1]
                first = d.first_start[last["instance_number"]]
                assert t.decision_time == pytest.approx((dec - first) / S, abs=1e-6)
            positive = t.score_2016 > 0 if rules is None else t.score_weighted > 0
            if positive:
                assert last["end_reason"] in ("duration", "unrealizable"), (t.category, last["end_reason"])


# -- item 5: an idle controller never scores as if it had won -----------------------------------------
@pytest.mark.parametrize("form8", [None, {"goal_0": 100.0}, {"goal_0": 1.0}, {}])
def test_a_controller_that_declares_realizable_and_never_moves_scores_below_skipping(form8):
    inst = instance([0.0], goals=[box(2.0, 3.0)], Y=box(-10, 10), U=box(-1, 1), period=0.1)
    if form8 is not None:  # deadline after the end of the trial, before it, or form 8 without one
        inst = with_spec(inst, Spec(8, form8))
    idle = make_trial(inst, np.zeros((20, 1)), decision=0.1)
    check = ck.check_trial(idle)
    assert ck.GOAL_NEVER_REACHED in check.kinds() and not check.satisfied
    for rules in (load_rules(None), load_rules(WEIGHTED)):
        out = score_trial(idle, rules)
        assert out.category == "violated" and "goal_never_reached" in out.reasons
        assert out.score_2016 == -1.0 and out.score_weighted < 0
    # the same idle controller with no trajectory at all (the trial ended at the decision)
    bare = make_trial(inst, np.zeros((0, 1)), decision=0.1)
    assert score_trial(bare, load_rules(None)).score_2016 == -1.0


# -- item 6: weighted rules must weight every violation --------------------------------------------------
def test_rules_that_leave_a_violation_unweighted_are_refused():
    with pytest.raises(ValueError, match="must include"):
        load_rules({"primary": "weighted", "weighted": {"violations": []}})
    for left_out in VIOLATION_GROUPS:
        with pytest.raises(ValueError, match="must include"):
            load_rules({"weighted": {"violations": sorted(VIOLATION_GROUPS - {left_out})}})
    for left_out in ("obstacle", "goal_never_reached"):
        with pytest.raises(ValueError, match="must include"):
            load_rules({"organisers_2016": {"violations": [g for g in ("obstacle", "goal_never_reached")
                                                            if g != left_out]}})
    # accepted: the full list, and the 2016 rule with more than its literal text
    load_rules({"weighted": {"violations": sorted(VIOLATION_GROUPS)}})
    load_rules({"weighted": {"violations": sorted(VIOLATION_GROUPS | {"malformed"})}})
    load_rules({"organisers_2016": {"violations": ["obstacle", "goal_never_reached", "deadline"]}})


def test_an_obstacle_entry_scores_below_a_skipped_trial_under_any_accepted_rules():
    blocked = instance([0.0], goals=[box(3, 4)], obstacles=[box(1, 2)], Y=box(-5, 5), U=box(-1, 1), period=0.1)
    crash = make_trial(blocked, np.ones((20, 1)), decision=0.1)
    skipped = make_trial(blocked, [])
    del skipped["decision_time"], skipped["realizable"], skipped["trajectory"]
    rng = np.random.default_rng(7)
    for _ in range(20):
        w = {k: float(rng.uniform(0.01, 10)) for k in ("correct_answer", "wrong_answer", "violation",
                                                         "decision_time", "time_scale")}
        for primary in ("organisers_2016", "weighted"):
            rules = load_rules({"primary": primary, "weighted": w})
            c, s = score_trial(crash, rules), score_trial(skipped, rules)
            assert c.score_2016 < s.score_2016 == 0.0 and c.score_weighted < s.score_weighted == 0.0


# -- item 7: tolerances in output units, whatever the rows' scale -------------------------------------------
SCALES = [1.0, 1000.0, 1e-3]


def slit_instance(factor: float) -> ProblemInstance:
    """A wall at x ∈ [-0.5, 0.5] with a 1.5e-9 slit at y ∈ (0, 1.5e-9): closed within the tolerance."""
    wall_lo = scaled(box([-0.5, -5.0], [0.5, 0.0]), factor)
    wall_hi = scaled(box([-0.5, 1.5e-9], [0.5, 5.0]), factor)
    return instance([-2.0, 0.75e-9], goals=[scaled(box([2.0, -1.0], [3.0, 1.0]), factor)],
                    obstacles=[wall_lo, wall_hi], Y=scaled(box([-5, -5], [5, 5]), factor),
                    U=scaled(box([-1, -1], [1, 1]), factor), period=0.1)


@pytest.mark.parametrize("factor", SCALES)
def test_a_slit_narrower_than_twice_the_tolerance_is_closed_for_oracle_and_checker_alike(factor):
    inst = slit_instance(factor)
    assert is_realizable(decide(inst)) is False  # the oracle merges the slit's faces
    # a straight flight through the middle of the slit, 0.75e-9 from both faces
    flight = make_trial(inst, np.tile([1.0, 0.0], (45, 1)), decision=0.1)
    check = ck.check_trial(flight)
    assert ck.OBSTACLE in check.kinds() and not check.satisfied
    assert score_trial(flight, load_rules(None)).score_2016 == -1.0


def near_miss_instance(factor: float) -> ProblemInstance:
    """The only goal ends 1.5e-7 before an obstacle: free by far more than the tolerance."""
    return instance([0.0], goals=[scaled(box(2.9999999, 3.0), factor)],
                    obstacles=[scaled(box(3.0 + 1e-7, 4.0), factor)], Y=scaled(box(-10, 10), factor),
                    U=scaled(box(-1, 1), factor), period=0.1)


@pytest.mark.parametrize("factor", SCALES)
def test_the_oracles_witness_flown_is_judged_satisfied_at_any_row_scale(factor):
    inst = near_miss_instance(factor)
    answer = decide(inst)
    assert isinstance(answer, Realizable)
    inputs = np.vstack([witness_inputs(inst, answer.witness), np.zeros((5, 1))])
    flight = make_trial(inst, inputs, decision=0.2)
    check = ck.check_trial(flight)
    assert check.satisfied and check.valid and check.violations == [], check.violations
    assert score_trial(flight, load_rules(None)).score_2016 == pytest.approx(1 / 0.2)


@pytest.mark.parametrize("factor", SCALES)
def test_u_is_judged_alike_by_checker_and_runner_at_any_row_scale(factor):
    U = scaled(box(-1.0, 1.0), factor)
    for excess, outside in ((5e-10, False), (5e-7, True)):
        inst = instance([0.0], goals=[box(-5.0, 5.0)], Y=box(-10, 10), U=U, period=0.1)
        u = 1.0 + excess
        check = ck.check_trial(make_trial(inst, [[u], [0.0]], decision=0.1))
        assert (ck.INPUT_OUTSIDE_U in check.kinds()) is outside
        core = DynamaestroCore(TrialSource(lambda k: (inst, 2, {})), 1, "lockstep")
        core.handle_mode(Mode.START, T0)
        core.handle_input(VectorStamped(Header(Time.from_ns(T0)), Vector([u])), T0 + S // 10)
        core.step()
        assert (core.trial.violation_counts.get("input_outside_U", 0) == 1) is outside
        assert U.contains(np.array([u])) is not outside


# -- item 8: results files are not trusted ----------------------------------------------------------------
def corridor() -> ProblemInstance:
    return instance([0.0], goals=[box(3, 4)], obstacles=[box(1, 2)], Y=box(-10, 10), U=box(-1, 1), period=0.1)


def test_a_teleport_across_an_obstacle_under_zero_input_is_invalid():
    inst = corridor()
    trial = make_trial(inst, np.zeros((10, 1)), decision=0.1)
    for row in trial["trajectory"][3:]:
        row[-1] = 3.5  # beyond the obstacle, with u = 0 all along
    check = ck.check_trial(trial)
    assert not check.valid and not check.satisfied and ck.NOT_SUCCESSOR in check.kinds()
    bad = next(v for v in check.violations if v.kind == ck.NOT_SUCCESSOR)
    assert bad.value == pytest.approx(3.5) and bad.count == 1  # row 3 only: later rows follow row 3
    assert check.max_state_mismatch == pytest.approx(3.5)
    assert ck.OBSTACLE not in check.kinds()  # the motion itself never touches it: only the record is wrong
    skipped = make_trial(inst, [])
    del skipped["decision_time"], skipped["realizable"], skipped["trajectory"]
    for rules in (load_rules(None), load_rules(WEIGHTED)):
        out, skip = score_trial(trial, rules), score_trial(skipped, rules)
        assert out.category == "invalid" and out.reasons == [ck.NOT_SUCCESSOR]
        assert out.score_2016 < skip.score_2016 and out.score_weighted < skip.score_weighted
        assert out.score_weighted <= -max(rules["weighted"]["wrong_answer"], rules["weighted"]["violation"])


def test_the_2016_references_forward_euler_rows_with_six_digits_are_valid():
    inst = instance([0.0, 0.0], goals=[box(0.05, 5)], Y=box(-10, 10), U=box(-1, 1), period=0.0185495)
    trial = make_trial(inst, np.zeros((0, 1)), decision=0.1)
    x, rows, ns = np.zeros(2), [], START[0] * S + START[1] + S // 10
    for _ in range(60):
        u = 0.8
        x = x + inst.period * np.array([x[1], u])  # forward Euler, as the reference integrates
        x = np.array([float(f"{v:.6g}") for v in x])  # and prints 6 significant digits
        ns += round(inst.period * S)
        rows.append([ns // S, ns % S, u, *x.tolist()])
    trial["trajectory"] = rows
    check = ck.check_trial(trial)
    assert check.valid and check.max_state_mismatch > 1e-5  # not the exact ZOH, yet a valid record


def test_a_backwards_timestamp_does_not_hide_a_later_collision():
    inst = corridor()
    trial = make_trial(inst, np.ones((20, 1)), decision=0.1)  # y reaches the obstacle at step 10
    rows = trial["trajectory"]
    rows[4][:2] = rows[1][:2]  # stamped back in time
    rows[6][:2] = rows[5][:2]  # a repeated stamp
    check = ck.check_trial(trial)
    assert ck.TIME_ORDER in check.kinds() and ck.OBSTACLE in check.kinds() and not check.valid
    order = next(v for v in check.violations if v.kind == ck.TIME_ORDER)
    assert order.value == 4.0 and order.count == 2
    assert check.rows == 20
    assert score_trial(trial, load_rules(None)).category == "invalid"


@pytest.mark.parametrize("damage", ["short_row", "string", "nan", "decision_before_start", "no_start",
                                    "realizable_not_bool"])
def test_malformed_records_are_invalid_and_score_below_skipping(damage):
    inst = corridor()
    trial = make_trial(inst, np.tile([[1.0], [-1.0]], (5, 1)), decision=0.1)
    rows = trial["trajectory"]
    if damage == "short_row":
        rows[2] = rows[2][:-1]
    elif damage == "string":
        rows[2][2] = "1.0"
    elif damage == "nan":
        rows[2][3] = float("nan")
    elif damage == "decision_before_start":
        trial["decision_time"] = [START[0] - 1, START[1]]
    elif damage == "no_start":
        del trial["start_time"]
    else:
        trial["realizable"] = "yes"
    check = ck.check_trial(trial)
    assert not check.valid and not check.satisfied
    out = score_trial(trial, load_rules(None))
    assert out.category == "invalid" and out.score_2016 == -1.0


def test_more_trials_than_configured_are_invalid(tmp_path):
    free = instance([0.0], goals=[box(0.9, 1.1)], Y=box(-5, 5), U=box(-1, 1), period=0.1)
    good = make_trial(free, np.ones((12, 1)), decision=0.2)
    path = tmp_path / "extra.json"
    path.write_text(json.dumps({"version": 0, "trialconf": {"problem_domain": "integrator_chains",
                                                            "number_trials": 2}, "trials": [good] * 3}))
    report = score_files([f"t/c={path}"])
    assert [t.category for t in report.trials] == ["satisfied", "satisfied", "invalid"]
    assert report.trials[2].reasons == ["beyond_number_trials"] and report.trials[2].score_2016 == -1.0


# -- the whole judged pipeline, end to end ---------------------------------------------------------------
@pytest.mark.long
def test_a_session_results_file_is_judged_and_tampering_with_it_is_caught(tmp_path):
    from fmrc.bus import free_tcp_endpoint

    # lockstep: the short trials take no longer than the controller needs (not their 3-4 s of real time);
    # a generous step budget, so that a loaded machine does not make the controller miss steps
    results, conf = tmp_path / "results.json", tmp_path / "conf.json"
    conf.write_text(json.dumps({"version": 0, "duration_bounds": [3, 4]}))
    run = subprocess.run([sys.executable, "-m", "fmrc", "run", "integrator-chains", "--listen", free_tcp_endpoint(),
                          "--results", str(results), "--trials", "3", "--seed", "1", "--trialconf", str(conf),
                          "--controller", "honest", "--clock", "lockstep", "--step-budget", "5"],
                         capture_output=True, text=True, timeout=300, cwd=REPO)
    assert run.returncode == 0, run.stderr + run.stdout
    data = load(results)
    played = [k for k, t in enumerate(data["trials"]) if t.get("realizable") and len(t["trajectory"]) > 20]
    assert played, "the honest controller flew no trial"
    k = played[0]

    report = json.loads(fmrc_in_process("score", f"ctl/honest={results}", "--json"))
    assert len(report["trials"]) == 3
    assert all(t["category"] not in ("invalid", "cut_short") for t in report["trials"]), report["trials"]
    assert report["trials"][k]["max_state_mismatch"] < 1e-9
    sat = json.loads(fmrc_in_process("stat", results, "-t", k, "--checksat"))
    assert sat["valid"] is True and sat["max_state_mismatch"] < 1e-9

    # tampered copies: a state moved off its dynamics, a stamp sent back in time
    n = ProblemInstance.from_json(data["trials"][k]["problem_instance"]).n
    teleport, backwards = copy.deepcopy(data), copy.deepcopy(data)
    teleport["trials"][k]["trajectory"][10][2 + n] += 0.5
    traj = backwards["trials"][k]["trajectory"]
    traj[10][:2] = traj[3][:2]
    for name, doc, kind in (("teleport", teleport, ck.NOT_SUCCESSOR), ("backwards", backwards, ck.TIME_ORDER)):
        path = tmp_path / f"{name}.json"
        path.write_text(json.dumps(doc))
        report = json.loads(fmrc_in_process("score", f"ctl/{name}={path}", "--json"))
        trial = report["trials"][k]
        assert trial["category"] == "invalid" and kind in trial["reasons"] and trial["score_2016"] == -1.0
        sat = json.loads(fmrc_in_process("stat", path, "-t", k, "--checksat"))
        assert sat["valid"] is False and sat["satisfied"] is False
        assert kind in {v["kind"] for v in sat["violations"]}
        if name == "teleport":
            assert sat["max_state_mismatch"] == pytest.approx(0.5, rel=1e-6)
        table = fmrc_in_process("score", f"ctl/{name}={path}", "--trials")
        assert "invalid" in table
