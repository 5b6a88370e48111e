"""Fault injection against real processes: the maestro, monitor and e-agent nodes, and misbehaving
controllers (misbehaving_controller.py), each its own process on a real Zenoh bus.  Every session
must end within a bound, with the right verdicts and a valid results file."""

from __future__ import annotations

import json
import math
import random
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fmrc.bus import BusError
from fmrc.domains.dubins_traffic.protocol import INSTANCE, MODE, ORGANISER_MODE
from fmrc.domains.dubins_traffic.runner import Mode
from fmrc.domains.dubins_traffic.score import score_results
from fmrc.launch import stop_process
from fmrc.msgs import ModeReply, ModeRequest, ProblemInstanceJSON
from fmrc.results import load

from ..conftest import recorded_trials, start, start_trial
from ..test_bus import wait_until

CONTROLLER = Path(__file__).with_name("misbehaving_controller.py")
PERIOD = 0.1
DURATION = 2  # s: 20 steps a trial


def write_conf(tmp_path: Path, trials: int, e_agents: int = 0) -> Path:
    conf = tmp_path / "conf.json"
    conf.write_text(json.dumps({
        "version": 0, "problem_domain": "dubins_traffic",
        "rnd": {"version": 0, "length": 3, "transform": [0, 0, 0], "shape": [2, 3]},
        "e-agents": [{"type": "fmrc/wander", "name": "a0"}], "number_e_agents_bounds": [e_agents, e_agents],
        "duration_bounds": [DURATION, DURATION], "number_trials": trials, "umax": 0.7, "omega_max": 2.0}))
    return conf


class Nodes:
    """The processes of one test, each stopped by its PID at the end."""

    def __init__(self, router: str, tmp_path: Path):
        self.router, self.tmp = router, tmp_path
        self.procs: list = []

    def node(self, name: str, argv: list[str]):
        log = self.tmp / f"{name}.log"
        proc = start([sys.executable, "-m", "fmrc", "node", *argv, "--connect", self.router], log)
        self.procs.append(proc)
        return proc, log

    def maestro(self, trials: int, e_agents: int = 0, *extra: str):
        results = self.tmp / "results.json"
        proc, log = self.node("maestro", [
            "dubins-maestro", "--trials", str(trials), "--seed", "11", "--clock", "lockstep",
            "--period", str(PERIOD), "--trialconf", str(write_conf(self.tmp, trials, e_agents)),
            "--results", str(results), "--start-timeout", "60", *extra])
        assert wait_until(lambda: "maestro ready" in log.read_text(), timeout=30), log.read_text()
        return proc, log, results

    def controller(self, name: str, *args: str):
        """A misbehaving controller; its stats file is written when it ends (see stats_of)."""
        out = self.tmp / f"{name}.json"
        proc = start([sys.executable, str(CONTROLLER), "--connect", self.router, "--name", name,
                      "--stats", str(out), *args], self.tmp / f"{name}.log")
        self.procs.append(proc)
        return proc, out

    def stop(self) -> None:
        for proc in reversed(self.procs):
            stop_process(proc, grace=5)


def stats_of(proc, out: Path) -> dict:
    """What a misbehaving controller did; it ends by itself once the maestro is gone."""
    assert ended(proc, 30), f"{out.stem} did not end"
    return json.loads(out.read_text())


def ended(proc, timeout: float) -> bool:
    try:
        proc.wait(timeout=timeout)
        return True
    except Exception:
        return False


def ego_inputs(trial: dict) -> np.ndarray:
    """(u, omega) of ego applied over each step (rows after the initial state)."""
    cols = trial["trajectory_columns"]
    rows = np.asarray(trial["trajectory"], dtype=float)
    return rows[1:, [cols.index("ego.u"), cols.index("ego.omega")]]


def test_a_controller_that_polls_the_mode_service_while_it_skips_answers_cannot_stall_lockstep(router, tmp_path):
    nodes = Nodes(router, tmp_path)
    try:
        budget = 0.3
        maestro, log, results = nodes.maestro(2, 0, "--step-budget", str(budget), "--lost-after", "0")
        # huge finite commands, clipped: no state may become non-finite
        ctl, out = nodes.controller("poller", "--poll", "--skip", "2", "--u=1.7e308", "--omega=-1.7e308")
        steps = DURATION / PERIOD
        # the bound: every state of both trials waits at most one budget (+ start-up)
        assert ended(maestro, 2 * steps * budget + 30), log.read_text()
        assert maestro.returncode == 0, log.read_text()
        data = load(results)
        assert len(data["trials"]) == 2
        for t in data["trials"]:
            assert t["end_reason"] == "duration" and t["steps"] == steps
            # every skipped state ended on its budget, and only those (polling never reset it)
            assert steps / 2 - 2 <= t["step_budget_expired"] <= steps / 2 + 2, t["step_budget_expired"]
            assert t["violation_counts"]["input_bounds"] >= steps / 2 - 2
            assert np.isfinite(np.asarray(t["trajectory"], dtype=float)).all()
            applied = ego_inputs(t)
            assert np.abs(applied[:, 0]).max() <= 0.7 and np.abs(applied[:, 1]).max() <= 2.0
        assert stats_of(ctl, out)["skipped"] >= steps - 2
    finally:
        nodes.stop()


def test_commands_sent_between_trials_are_never_applied_to_the_next_trial(router, tmp_path):
    nodes = Nodes(router, tmp_path)
    try:
        maestro, log, results = nodes.maestro(3, 0, "--step-budget", "0.5")
        ctl, out = nodes.controller("stale", "--stale", "0.6", "--u", "0.05")
        assert ended(maestro, 60), log.read_text()
        assert maestro.returncode == 0, log.read_text()
        stats = stats_of(ctl, out)
        data = load(results)
        assert len(data["trials"]) == 3 and stats["stale_sent"] >= 3 and stats["starts"] == 3
        rejected = 0
        for t in data["trials"]:
            assert t["end_reason"] == "duration"
            u = ego_inputs(t)[:, 0]
            assert 0.6 not in u.tolist(), u  # no stale command was ever applied
            assert set(u.tolist()) <= {0.0, 0.05}
            counts = t["rejected_input_counts"]
            assert set(counts) <= {"stale", "before_start"}, counts
            rejected += sum(counts.values()) + t["late_answers"]  # those within the late window are counted there
            assert all(r["sender"] == stats["sender"] for r in t["rejected_inputs"])
        # those after the last trial are not recorded: the run had finished
        assert 3 <= rejected <= stats["stale_sent"] + 2  # + its answers to the last states of trials 0 and 1
    finally:
        nodes.stop()


@pytest.mark.parametrize("eagents", ["separate", "maestro"])
def test_an_intruder_drives_no_car_and_every_foreign_command_is_recorded(router, tmp_path, eagents):
    nodes = Nodes(router, tmp_path)
    try:
        maestro, log, results = nodes.maestro(2, 1, "--step-budget", "0.3", "--eagents", eagents)
        if eagents == "separate":
            nodes.node("eagent", ["dubins-eagent", "a0"])
            assert wait_until(lambda: "e-agent a0 ready" in (tmp_path / "eagent.log").read_text(), timeout=30)
        intruder, iout = nodes.controller("intruder", "--intrude", "ego", "a0", "--u", "0.3", "--omega", "1.234567",
                                          "--malformed", "2000")
        assert wait_until(lambda: "rejected (before_start)" in log.read_text(), timeout=30), log.read_text()
        ctl, out = nodes.controller("honest", "--skip", "2", "--u", "0.05")  # about 3 s a trial
        assert ended(maestro, 90), log.read_text()
        assert maestro.returncode == 0, log.read_text()
        honest, bad = stats_of(ctl, out), stats_of(intruder, iout)
        data = load(results)
        assert len(data["trials"]) == 2
        foreign, malformed = 0, 0
        for t in data["trials"]:
            assert t["end_reason"] == "duration" and t["controller"] == honest["sender"]
            assert t["e_agent_senders"]["a0"].startswith("dubins_eagent_a0/" if eagents == "separate"
                                                          else "dubins_traffic_maestro/")
            assert set(ego_inputs(t)[:, 0].tolist()) <= {0.0, 0.05}
            cols = t["trajectory_columns"]
            omegas = np.asarray(t["trajectory"], dtype=float)[:, [cols.index("ego.omega"), cols.index("a0.omega")]]
            assert 1.234567 not in omegas.ravel().tolist()  # the intruder's command was never applied
            foreign += t["rejected_input_counts"].get("foreign", 0)
            malformed += t["rejected_input_counts"].get("malformed", 0)
            assert all(r["sender"] == bad["sender"] for r in t["rejected_inputs"] if r["reason"] == "foreign")
        assert foreign > 20 and malformed == 2000
        # the log is rate-limited: one line per kind of rejection per second, with the count held back
        lines = [ln for ln in log.read_text().splitlines() if "rejected (malformed)" in ln]
        assert 1 <= len(lines) <= 10 and "more like it" in log.read_text()
    finally:
        nodes.stop()


def test_an_intruder_forging_the_maestros_identity_drives_no_e_agent_car_it_plays(router, tmp_path):
    """With --eagents maestro no command on the bus may drive an e-agent car: the maestro plays them
    in its process, so one that carries the maestro's own identity (an attachment is only a claim,
    and the maestro's liveliness token names it) is foreign too."""
    nodes = Nodes(router, tmp_path)
    try:
        maestro, log, results = nodes.maestro(1, 1, "--step-budget", "0.3", "--eagents", "maestro")
        intruder, iout = nodes.controller("forger", "--intrude", "a0", "--forge-sender", "dubins_traffic_maestro/",
                                          "--u", "0.3", "--omega", "1.234567")
        ctl, out = nodes.controller("honest", "--skip", "2", "--u", "0.05")
        assert ended(maestro, 90), log.read_text()
        assert maestro.returncode == 0, log.read_text()
        bad = stats_of(intruder, iout)
        (t,) = load(results)["trials"]
        assert t["end_reason"] == "duration" and t["e_agent_senders"]["a0"] == bad["forged"]
        cols = t["trajectory_columns"]
        assert 1.234567 not in np.asarray(t["trajectory"], dtype=float)[:, cols.index("a0.omega")].tolist()
        forged = [r for r in t["rejected_inputs"] if r["reason"] == "foreign"]
        assert forged and all(r["car"] == "a0" and r["sender"] == bad["forged"] for r in forged)
    finally:
        nodes.stop()


def test_restart_and_reset_are_refused_to_the_controller_and_an_organiser_restart_is_scored_once(
        router, tmp_path, bus_factory):
    nodes = Nodes(router, tmp_path)
    try:
        maestro, log, results = nodes.maestro(2, 0, "--step-budget", "0.2")
        organiser = bus_factory("organiser")
        # skipping every other answer makes a trial last about 2 s of wall time
        ctl, out = nodes.controller("cheater", "--organiser-attempts", "--skip", "2", "--u", "0.05")
        instances: list[ProblemInstanceJSON] = []
        organiser.subscribe(INSTANCE, ProblemInstanceJSON, instances.append)

        def first_instance() -> bool:  # it may be out before that subscription reached the router
            latched = None if instances else organiser.get_latched(INSTANCE, ProblemInstanceJSON, timeout=1)
            if latched is not None:
                instances.append(latched)
            return bool(instances)

        assert wait_until(first_instance, timeout=30), log.read_text()
        # the organiser restarts the first trial once it runs
        assert wait_until(lambda: len(instances) >= 1 and not _ready(organiser), timeout=30), log.read_text()
        time.sleep(0.3)
        assert organiser.call(ORGANISER_MODE, ModeRequest(int(Mode.RESTART)), ModeReply, timeout=5).result is True
        assert ended(maestro, 60), log.read_text()
        assert maestro.returncode == 0, log.read_text()
        stats = stats_of(ctl, out)
        assert stats["organiser_requests"] >= 2 and stats["organiser_accepted"] == 0
        data = load(results)
        reasons = [t["end_reason"] for t in data["trials"]]
        # on a loaded machine the restart can land in the second trial: either is right
        assert sorted(reasons) == ["duration", "duration", "restart"] and reasons[-1] == "duration", reasons
        i = reasons.index("restart")
        first, rerun = data["trials"][i], data["trials"][i + 1]
        assert first["instance_number"] == rerun["instance_number"] == i and rerun["restarts"] == 1
        # time to begin runs from the first moment the instance was available
        played_before = first["steps"] * PERIOD
        assert rerun["time_to_begin_s"] >= first["time_to_begin_s"] + 0.2
        assert rerun["instance_available_time"] == first["instance_time"] and played_before > 0
        scores = score_results([data])
        assert scores["totals"]["trials"] == 2  # the restarted instance is scored once
        assert [t["end_reason"] for t in scores["trials"]] == ["duration", "duration"]
        assert scores["trials"][i]["time_to_begin_s"] == rerun["time_to_begin_s"]
        assert "RESET and RESTART are served on dubins_traffic_maestro/organiser/mode" in log.read_text()
    finally:
        nodes.stop()


def _ready(bus) -> bool:
    try:
        return bus.call(MODE, ModeRequest(int(Mode.READY)), ModeReply, timeout=3).result
    except BusError:
        return True


@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_kill_9_of_the_controller_ends_its_trial_and_the_session_at_once(router, tmp_path, bus_factory, clock):
    nodes = Nodes(router, tmp_path)
    try:
        watcher = bus_factory("watcher")
        # the controller first (it waits for the maestro): --start-timeout is short, a loaded machine slow
        ctl, _ = nodes.controller("victim", "--skip", "2", "--u", "0.05", "--give-up-after", "60")  # ~2 s a trial
        assert wait_until(lambda: watcher.is_alive("victim", 0.5), timeout=60)
        nodes.node("monitor", ["dubins-monitor"])
        ends: list[float] = []
        watcher.subscribe(INSTANCE, ProblemInstanceJSON,
                          lambda m: ends.append(time.monotonic()) if not m.problemjson else None)
        maestro, log, results = nodes.maestro(4, 0, "--step-budget", "0.2", "--lost-after", "60",
                                              "--start-timeout", "3", "--monitor-wait", "1", "--clock", clock)
        assert wait_until(lambda: ends, timeout=40), log.read_text()  # trial 0 is over: it plays
        time.sleep(random.uniform(0.0, 2.0))
        ctl.kill()
        killed = time.monotonic()
        ctl.wait(timeout=10)
        assert ended(maestro, 3 + 30), log.read_text()
        assert maestro.returncode == 3, log.read_text()  # nobody started the next trial
        assert "no controller sent START within 3 s" in log.read_text()
        data = load(results)
        reasons = [t["end_reason"] for t in data["trials"]]
        assert reasons[0] == "duration" and reasons[-1] == "no_start" and "start_time" not in data["trials"][-1]
        assert set(reasons[1:-1]) <= {"duration", "controller_lost"} and reasons.count("controller_lost") <= 1
        if "controller_lost" in reasons:  # killed during a trial: it ended at once, not on --lost-after
            lost = data["trials"][reasons.index("controller_lost")]
            assert "liveliness token" in lost["controller_lost"] and lost["steps"] < DURATION / PERIOD
            assert ends[-1] - killed < 5
        for t in data["trials"]:
            if "start_time" in t:
                assert t["monitor"] is not None or t["monitor_missing"]
        assert len(score_results([data])["trials"]) == len(reasons)
    finally:
        nodes.stop()


def test_kill_9_of_the_monitor_at_a_random_instant_is_recorded_and_the_session_goes_on(router, tmp_path):
    nodes = Nodes(router, tmp_path)
    try:
        maestro, log, results = nodes.maestro(3, 0, "--step-budget", "0.3", "--monitor-wait", "5")
        monitor, mlog = nodes.node("monitor", ["dubins-monitor"])
        assert wait_until(lambda: "monitor ready" in mlog.read_text(), timeout=30)
        nodes.controller("player", "--skip", "2", "--u", "0.05")  # about 3 s a trial
        time.sleep(random.uniform(0.5, 5.0))
        monitor.kill()
        assert ended(maestro, 60), log.read_text()
        assert maestro.returncode == 0, log.read_text()
        data = load(results)
        assert [t["end_reason"] for t in data["trials"]] == ["duration"] * 3
        for t in data["trials"]:
            report = t["monitor"]
            assert (report is None) != ("monitor_missing" not in t)
            if report is not None:
                assert report["steps"] == len(t["trajectory"])
        last = data["trials"][-1]
        assert last["monitor"] is None and "no monitor on the bus" in last["monitor_missing"]
        assert "no monitor report" in log.read_text()
        scores = score_results([data])  # a missing report is recomputed from the trajectory
        assert all(math.isfinite(t["score_2016"]) for t in scores["trials"])
    finally:
        nodes.stop()


def test_a_controller_that_starts_and_never_answers_is_lost_after_the_bounded_stretch(router, tmp_path):
    nodes = Nodes(router, tmp_path)
    try:
        maestro, log, results = nodes.maestro(2, 0, "--step-budget", "0.2", "--lost-after", "1")
        ctl, out = nodes.controller("mute", "--skip", "1")  # alive on the bus, answers no state
        assert ended(maestro, 60), log.read_text()
        assert maestro.returncode == 0, log.read_text()
        data = load(results)
        assert [t["end_reason"] for t in data["trials"]] == ["controller_lost"] * 2
        for t in data["trials"]:
            # 1 s of consecutive expired 0.2 s budgets: 5 states, each left unanswered
            assert t["steps"] == 5 and t["step_budget_expired"] == 5, t["steps"]
            assert "--lost-after" in t["controller_lost"]
        assert stats_of(ctl, out)["starts"] == 2
    finally:
        nodes.stop()


# run first by the maestro's process (its sitecustomize): the monitor's core fails on the 5th state
FAILING_MONITOR = """
import sys
if "dubins-maestro" in sys.argv:
    from fmrc.domains.dubins_traffic import monitor

    _observe, _calls = monitor.MonitorCore.observe, [0]

    def observe(self, *args, **kwargs):
        _calls[0] += 1
        if _calls[0] == 5:
            raise RuntimeError("injected fault of the monitor's core")
        return _observe(self, *args, **kwargs)

    monitor.MonitorCore.observe = observe
"""


def test_a_fault_of_the_monitor_in_the_maestro_is_logged_and_the_trial_plays_on(router, bus_factory, tmp_path):
    """`--monitor maestro`: a monitor that raises on a state costs that state's labels, not the
    trial: the maestro logs it, plays the trial to its end, and records the monitor's report of the
    other states."""
    import os

    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(FAILING_MONITOR)
    results, log = tmp_path / "results.json", tmp_path / "maestro.log"
    repo = Path(__file__).resolve().parents[2]
    proc = start([sys.executable, "-m", "fmrc", "node", "dubins-maestro", "--connect", router, "--trials", "1",
                  "--seed", "3", "--trialconf", str(write_conf(tmp_path, 1, e_agents=1)), "--results", str(results),
                  "--monitor", "maestro", "--clock", "lockstep", "--period", str(PERIOD), "--step-budget", "0.02",
                  "--lost-after", "0"], log, env={**os.environ, "PYTHONPATH": f"{site}{os.pathsep}{repo}"})
    try:
        ctl = bus_factory("test_controller")

        assert start_trial(ctl, MODE), log.read_text()
        trials = recorded_trials(results)
        assert trials, log.read_text()
        t = trials[0]
        assert t["end_reason"] == "duration" and t["steps"] == DURATION / PERIOD
        assert t["monitor"] is not None and t["monitor"]["steps"] == t["steps"]  # every state but the one
        assert "the hosted monitor failed on a message" in log.read_text()
        assert "injected fault of the monitor's core" in log.read_text()
    finally:
        stop_process(proc, grace=5)
