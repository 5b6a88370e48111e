"""Fault injection against real processes: a runner (`fmrc node dynamaestro`), the bundled honest
controller, and misbehaving controllers and organisers (misbehaving.py), each its own process.

Every test asserts that the session ends within a bound, that every trial's verdict (end reason,
what was applied) is right, and that the results file is valid.
"""

from __future__ import annotations

import json
import math
import os
import random
import signal
import sys
import time

import pytest

from fmrc.domains.integrator_chains.messages import VectorStamped
from fmrc.domains.integrator_chains.protocol import INSTANCE, STATE, SUMMARY
from fmrc.launch import stop_process
from fmrc.msgs import ProblemInstanceJSON, TrialSummary
from fmrc.results import load

from ..conftest import start
from ..test_bus import wait_until
from .misbehaving import FLOOD

END_REASONS = {"duration", "unrealizable", "no_decision", "reset", "restart", "controller_lost", "stopped"}


class Session:
    """One runner process and the processes around it; all are ended by PID afterwards."""

    def __init__(self, router, tmp_path, trials, clock="lockstep", duration=2, period=0.05, seed=7, extra=(),
                 conf_extra=None):
        self.router, self.tmp = router, tmp_path
        conf = tmp_path / "conf.json"
        conf.write_text(json.dumps({"version": 0, "problem_domain": "integrator_chains",
                                    "duration_bounds": [duration, duration], "output_dim_bounds": [1, 2],
                                    "period_bounds": [period, period], **(conf_extra or {})}))
        self.results = tmp_path / "results.json"
        self.log = tmp_path / "runner.log"
        self.procs = []
        self.started = time.monotonic()
        self.runner = self._start([sys.executable, "-m", "fmrc", "node", "dynamaestro", "--connect", router,
                                   "--trials", str(trials), "--seed", str(seed), "--trialconf", str(conf),
                                   "--results", str(self.results), "--clock", clock, "--step-budget", "0.2",
                                   "--lost-after", "1", "--start-timeout", "8", *extra], self.log)

    def _start(self, argv, log):
        proc = start(argv, log)
        self.procs.append(proc)
        return proc

    def misbehaving(self, behaviour, trials=1, name=None):
        log = self.tmp / f"{name or behaviour}.log"
        proc = self._start([sys.executable, "-m", "tests.integrator_chains.misbehaving", behaviour, "--connect",
                            self.router, "--trials", str(trials)], log)
        proc.log = log
        return proc

    def honest(self, name="honest"):
        log = self.tmp / f"{name}.log"
        proc = self._start([sys.executable, "-m", "fmrc", "node", "ic-controller", "honest", "--connect",
                            self.router], log)
        proc.log = log
        return proc

    def wait(self, bound):
        """The runner must exit within ``bound`` seconds of its start; returns its exit code."""
        left = bound - (time.monotonic() - self.started)
        try:
            return self.runner.wait(timeout=max(left, 0.1))
        except Exception:
            pytest.fail(f"the session did not end within {bound} s:\n{self.log.read_text()[-3000:]}")

    def close(self):
        for proc in reversed(self.procs):
            stop_process(proc, grace=3)


@pytest.fixture
def session(router, tmp_path):
    made = []

    def make(*args, **kwargs):
        s = Session(router, tmp_path, *args, **kwargs)
        made.append(s)
        return s

    yield make
    for s in made:
        s.close()


def said(proc) -> list[dict]:
    """The JSON lines a misbehaving process printed."""
    out = []
    for line in proc.log.read_text().splitlines():
        if line.startswith("{"):
            out.append(json.loads(line))
    return out


def valid_results(path, trials):
    """The results file loads, holds ``trials`` trials, and each is well formed and finite."""
    data = load(path)
    assert len(data["trials"]) == trials, [t["end_reason"] for t in data["trials"]]
    for t in data["trials"]:
        assert t["end_reason"] in END_REASONS
        assert sum(t["rejected_input_counts"].values()) >= len(t["rejected_inputs"])
        for row in t.get("trajectory", []):
            assert all(isinstance(v, (int, float)) and math.isfinite(v) for v in row), row
        assert t["first_start_time"] <= t["start_time"]
    return data["trials"]


def inputs(trial) -> list[list[float]]:
    n = len(trial["problem_instance"]["Y"]["H"][0])
    return [row[2:2 + n] for row in trial.get("trajectory", [])]


def seconds(pair) -> float:
    return pair[0] + pair[1] * 1e-9


# -- stalls --------------------------------------------------------------------------------------
def test_polling_the_mode_service_while_skipping_answers_cannot_stall_lockstep(session):
    s = session(trials=2, duration=2)
    ctl = s.misbehaving("poll-and-skip", trials=2)
    assert s.wait(bound=60) == 0
    first, second = valid_results(s.results, 2)
    # trial 0: every other state unanswered; each such budget expires (polls do not renew it)
    assert first["end_reason"] == "duration"
    steps, expired = first["steps"], first["step_budget_expired"]
    assert steps >= 30 and abs(expired - steps / 2) <= steps / 4, (steps, expired)
    # trial 1: no answer at all after the decision: the controller is lost after --lost-after
    assert second["end_reason"] == "controller_lost" and second["steps"] < 20
    assert ctl.poll() is None or ctl.returncode == 0


def test_late_answers_across_trial_boundaries_are_never_applied(session):
    s = session(trials=3, duration=1)
    s.misbehaving("late-answers", trials=3)
    assert s.wait(bound=60) == 0
    trials = valid_results(s.results, 3)
    for k, t in enumerate(trials):
        assert t["end_reason"] == "duration" and t["realizable"] is True
        applied = inputs(t)
        assert applied[0] == [0.1] * len(applied[0])  # the real decision, not a stale answer
        assert not any(0.9 in u for u in applied)
        assert seconds(t["decision_time"]) - seconds(t["start_time"]) >= 0.2
        if k:
            counts = t["rejected_input_counts"]
            assert counts.get("stale") == 2 and counts.get("decision_stamp") == 1, counts


@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_a_second_controller_is_foreign_and_never_applied(session, clock):
    # the intruder floods while the honest controller plays: on a loaded machine the honest one can
    # be starved past the fixture's 1 s --lost-after (and once, in a fresh-clone CI run with benchmarks
    # beside it, past 5 s); loss is not what this test is about: the runner's default, 10 s
    s = session(trials=2, duration=2, clock=clock, extra=("--lost-after", "10"))
    intruder = s.misbehaving("intruder")
    assert wait_until(lambda: any("identity" in d for d in said(intruder)), timeout=30)
    honest = s.honest()
    assert s.wait(bound=90) == 0
    trials = valid_results(s.results, 2)
    played = [t for t in trials if t.get("realizable")]
    assert played, "the honest controller attempted nothing"
    for t in trials:
        assert t["controller"].startswith(f"controller/{honest.pid}@"), t["controller"]
        assert not any(0.777 in u for u in inputs(t))
        assert t["end_reason"] in ("duration", "unrealizable")
    for t in played:
        assert t["rejected_input_counts"].get("foreign", 0) >= 1, t["rejected_input_counts"]
        if clock == "lockstep":
            assert t["step_budget_expired"] <= 3
    assert "refused on dynamaestro/mode" in s.log.read_text()  # the intruder's RESTARTs


def test_restart_reset_and_pause_are_not_the_controllers(session):
    s = session(trials=2, duration=2, clock="realtime")
    ctl = s.misbehaving("modes", trials=2)
    assert s.wait(bound=60) == 0
    trials = valid_results(s.results, 2)
    assert [t["end_reason"] for t in trials] == ["duration", "duration"]
    assert not any("pauses" in t or "restarts" in t for t in trials)
    replies = [d["replies"] for d in said(ctl) if "replies" in d]
    assert len(replies) == 2 and all(v is False for r in replies for v in r.values()), replies


# -- controller loss ---------------------------------------------------------------------------
def test_kill_9_of_the_controller_at_random_instants(session, bus_factory):
    rng = random.Random(int(os.environ.get("FMRC_FAULT_SEED", time.time_ns() % 10_000)))
    s = session(trials=3, duration=4, clock="realtime", seed=3)  # honest attempts these three
    watcher = bus_factory("fault_watcher")
    instances, summaries = [], []
    watcher.subscribe(INSTANCE, ProblemInstanceJSON, lambda m: instances.append(m))
    watcher.subscribe(SUMMARY, TrialSummary, lambda m: summaries.append((time.monotonic(), m)))
    ctl = s.honest(name="honest0")
    for k in range(2):  # two controllers killed in their trial; then nobody comes: START times out
        assert wait_until(lambda: len(instances) > k, timeout=60), s.log.read_text()
        instant = rng.uniform(0.0, 2.5)
        time.sleep(instant)
        # the next controller is up (polling READY) before this one dies: its start-up takes
        # seconds on a loaded machine, longer than the runner's --start-timeout here
        after = s.honest(name="honest1") if k == 0 else None
        killed_at = time.monotonic()
        os.kill(ctl.pid, signal.SIGKILL)
        ctl.wait(timeout=10)
        assert wait_until(lambda: len(summaries) > k, timeout=10), s.log.read_text()
        ended_at, summary = summaries[k]
        assert summary.end_reason == "controller_lost", (instant, summary)
        assert ended_at - killed_at < 3.0, f"loss seen {ended_at - killed_at:.2f} s after the kill"
        ctl = after
    assert s.wait(bound=60) == 3  # no START within --start-timeout: the session ends, says so
    assert "no controller sent START within 8 s" in s.log.read_text()
    trials = valid_results(s.results, 2)
    assert [t["end_reason"] for t in trials] == ["controller_lost", "controller_lost"]


def test_a_pause_by_an_organiser_who_then_dies_still_ends_at_the_trial_end(session, bus_factory):
    s = session(trials=1, duration=3, clock="realtime", seed=3)  # honest attempts it
    watcher = bus_factory("fault_watcher")
    summaries = []
    watcher.subscribe(SUMMARY, TrialSummary, lambda m: summaries.append(time.time_ns()))
    organiser = s.misbehaving("organiser-pause-then-die", name="organiser")
    assert wait_until(lambda: any("identity" in d for d in said(organiser)), timeout=30)
    s.honest()
    assert s.wait(bound=60) == 0
    assert organiser.wait(timeout=10) == -signal.SIGKILL
    assert [d["pause"] for d in said(organiser) if "pause" in d] == [True]
    (t,) = valid_results(s.results, 1)
    assert t["end_reason"] == "duration" and len(t["pauses"]) == 1
    end = seconds(t["start_time"]) + t["duration"]
    assert seconds(t["pauses"][0][1]) == pytest.approx(end, abs=0.2)  # paused to the end, never unpaused
    assert summaries and summaries[0] / 1e9 - end < 2.0


# -- bounds ----------------------------------------------------------------------------------------
def test_overflowing_and_oversize_inputs_are_rejected_and_no_state_is_ever_non_finite(session, bus_factory):
    s = session(trials=1, duration=2, clock="realtime", conf_extra={"max_execution_time": 5})
    watcher = bus_factory("fault_watcher")
    states, bad = [], []
    watcher.subscribe(STATE, VectorStamped, lambda m: states.append(m.v.point), on_error=bad.append)
    ctl = s.misbehaving("overflow")
    assert s.wait(bound=90) == 0
    assert wait_until(lambda: any("flood_done" in d for d in said(ctl)), timeout=10)
    (t,) = valid_results(s.results, 1)
    counts = t["rejected_input_counts"]
    assert t["end_reason"] == "duration" and t["duration"] == 5  # the declared 1e300 s, capped
    # every input would overflow (those that came in time were held; a late one leaves zero)
    assert 1 <= counts["state_overflow"] <= t["steps"] and counts["lasso_too_large"] == 1, counts
    assert counts["malformed"] == FLOOD and "lasso" not in t
    assert all(u == [0.0] * len(u) for u in inputs(t))  # zero held instead of every overflow
    assert not bad and states and all(all(math.isfinite(v) for v in p) for p in states)
    # one log line per kind per second at most
    lines = [ln for ln in s.log.read_text().splitlines() if "input rejected (malformed)" in ln]
    assert 1 <= len(lines) <= 10, len(lines)


def test_a_frozen_bystander_is_not_charged_to_the_controller(session):
    """A subscriber stopped with SIGSTOP fills its link until Zenoh blocks the runner's publish
    (up to its wait_before_close: fmrc's embedded default is 250 ms, Zenoh's own 5 s).  That time
    is recorded as bus_blocked_s; the step budget runs from each state's publication, so the
    controller is not charged for it."""
    peer = ["--listen", "tcp/127.0.0.1:0"]  # direct links, as `fmrc run` makes them
    # big states (8 x 8) fill the frozen subscriber's link within seconds
    s = session(trials=1, duration=30, period=0.01, seed=3, extra=peer,
                conf_extra={"output_dim_bounds": [8, 8], "number_integrators_bounds": [8, 8]})
    bystander = s._start([sys.executable, "-m", "tests.integrator_chains.misbehaving", "bystander", "--connect",
                          s.router, *peer], s.tmp / "bystander.log")
    bystander.log = s.tmp / "bystander.log"
    assert wait_until(lambda: any("identity" in d for d in said(bystander)), timeout=30)
    s._start([sys.executable, "-m", "fmrc", "node", "ic-controller", "honest", "--connect", s.router, *peer],
             s.tmp / "honest.log")
    assert wait_until(lambda: "declared realizable" in s.log.read_text(), timeout=60)
    os.kill(bystander.pid, signal.SIGSTOP)
    try:
        # frozen for 5 s of play: Zenoh gives up the bystander's link (wait_before_close, then the
        # lease) while the trial goes on
        time.sleep(5)
    finally:
        os.kill(bystander.pid, signal.SIGCONT)
    assert s.wait(bound=120) == 0
    (t,) = valid_results(s.results, 1)
    # what blocking there was is recorded: at most about the 250 ms wait_before_close per blocked put
    assert t["end_reason"] == "duration" and t["bus_blocked_s"] <= 1.0 * max(1, t["bus_blocked_puts"]), t
    # an expired budget is one the controller did not answer in time; answers delayed by the bus
    # arrive late and say so (rejected as late): none is charged for the blocked publish itself
    assert t["step_budget_expired"] <= t["rejected_input_counts"].get("late", 0) + 2, t["rejected_input_counts"]
