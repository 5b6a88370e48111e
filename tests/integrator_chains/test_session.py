"""Whole sessions as a user starts them: `fmrc run integrator-chains` with each controller."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fmrc.bus import free_tcp_endpoint
from fmrc.results import load

from ..conftest import REPO, start


def fmrc_run(tmp_path, *extra, timeout=180):
    results = tmp_path / "results.json"
    ep = free_tcp_endpoint()
    # a generous lockstep budget: these tests check that the controller answers every state,
    # which a loaded CI machine must not turn into a missed 0.2 s budget
    budget = [] if "--step-budget" in extra else ["--step-budget", "5"]
    out = subprocess.run([sys.executable, "-m", "fmrc", "run", "integrator-chains", "--listen", ep,
                          "--results", str(results), *budget, *extra], capture_output=True, text=True,
                         timeout=timeout, cwd=REPO)
    return out, results


CONTROLLERS = ("honest", "example")


@pytest.fixture(scope="module")
def lockstep_sessions(tmp_path_factory) -> dict[str, tuple[subprocess.CompletedProcess, Path]]:
    """One lockstep session per controller, same trials and seed: each controller's test checks its
    own, and the two of them show that the same seed gives the same instances (whatever plays)."""
    return {controller: fmrc_run(tmp_path_factory.mktemp(controller), "--trials", "3", "--seed", "1", "--clock",
                                 "lockstep", "--controller", controller) for controller in CONTROLLERS}


# both tests of the module-scoped sessions on one xdist worker (--dist loadgroup): they run once
@pytest.mark.xdist_group("ic_lockstep_sessions")
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_lockstep_session_with_a_controller_completes_and_prints_the_table(lockstep_sessions, controller):
    out, results = lockstep_sessions[controller]
    assert out.returncode == 0, out.stderr + out.stdout
    data = load(results)
    assert len(data["trials"]) == 3 and data["seed"] == 1 and data["clock"] == "lockstep"
    realizable = [t for t in data["trials"] if t.get("realizable")]
    assert realizable, "the controller attempted nothing"
    for t in realizable:
        assert t["end_reason"] == "duration" and len(t["trajectory"]) == t["steps"] > 100
        assert t["violation_counts"] == {}  # inputs always within U
        # lockstep: the controller answered (almost) every state in its budget
        assert t["step_budget_expired"] <= 2, t["step_budget_expired"]
        assert sum(t["rejected_input_counts"].values()) == 0, t["rejected_inputs"][:3]
        assert t["late_answers"] <= 1  # at most its answer to the previous trial's last state
    assert "integrator chains" in out.stdout and "reached" in out.stdout
    # the same seed gives the same instances: the other session's (another run, another controller)
    other, results2 = next(lockstep_sessions[c] for c in CONTROLLERS if c != controller)
    assert other.returncode == 0, other.stderr + other.stdout
    assert [t["problem_instance"] for t in load(results2)["trials"]] == [t["problem_instance"] for t in data["trials"]]


@pytest.mark.long
def test_honest_controller_reaches_goals_and_proves_unrealizability_it_claims(tmp_path):
    out, results = fmrc_run(tmp_path, "--trials", "8", "--seed", "3", "--clock", "lockstep", "--controller", "honest")
    assert out.returncode == 0, out.stderr
    from fmrc.controllers.integrator_chains.honest import unrealizability_proof
    from fmrc.domains.integrator_chains.instance import ProblemInstance
    from fmrc.domains.integrator_chains.summary import trial_row

    data = load(results)
    reached = 0
    for k, t in enumerate(data["trials"]):
        inst = ProblemInstance.from_json(t["problem_instance"])
        assert t["realizable"] == (unrealizability_proof(inst) is None)  # never a guess
        reached += trial_row(k, t)["goals_reached"]
    assert reached >= 4


def test_realtime_session_and_instances_file(tmp_path):
    conf = tmp_path / "conf.json"
    conf.write_text(json.dumps({"version": 0, "duration_bounds": [2, 3]}))
    out, results = fmrc_run(tmp_path, "--trials", "2", "--seed", "5", "--trialconf", str(conf))
    assert out.returncode == 0, out.stderr
    data = load(results)
    for t in data["trials"]:
        if t.get("realizable"):
            timing = t["step_timing"]
            assert timing["steps"] == t["steps"]
            assert abs(timing["drift_ms"]) < timing["period_ms"]  # absolute deadlines: no drift
    # the same trials again, from the results file (section 9.3)
    again, results2 = fmrc_run(tmp_path / "b", "--instances", str(results), "--trialconf", str(conf),
                               "--clock", "lockstep")
    assert again.returncode == 0, again.stderr
    assert [t["problem_instance"] for t in load(results2)["trials"]] == [t["problem_instance"] for t in data["trials"]]


def test_ctrl_c_stops_every_child_and_keeps_the_trial_in_progress(tmp_path):
    results = tmp_path / "results.json"
    ep = free_tcp_endpoint()
    proc = start([sys.executable, "-m", "fmrc", "run", "integrator-chains", "--listen", ep, "--results",
                  str(results), "--trials", "5", "--seed", "2"], tmp_path / "run.log")
    _wait_for_log(tmp_path / "results.logs" / "dynamaestro.log", "started by", timeout=120)
    time.sleep(1)  # inside the first (30-90 s) trial
    children = _children_of(proc.pid)
    assert len(children) == 3, children  # router, runner, controller
    os.kill(proc.pid, signal.SIGINT)
    proc.wait(timeout=60)
    assert proc.returncode == 130
    for pid in children:
        assert not _alive(pid), f"child {pid} survived"
    data = load(results)
    assert data["trials"] and data["trials"][-1]["end_reason"] == "stopped"


def _wait_for_log(path, text: str, timeout: float) -> None:
    """Until ``text`` is in the log at ``path`` (a loaded machine can take seconds to start a node)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and text in path.read_text():
            return
        time.sleep(0.1)
    raise AssertionError(f"{text!r} never appeared in {path}")


def _children_of(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True)
    return [int(p) for p in out.stdout.split()]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    stat = open(f"/proc/{pid}/stat").read().split()[2] if os.path.exists(f"/proc/{pid}/stat") else "X"
    return stat not in ("Z", "X")


def test_controller_none_waits_for_an_external_controller_started_as_a_node(tmp_path):
    results = tmp_path / "results.json"
    ep = free_tcp_endpoint()
    session = start([sys.executable, "-m", "fmrc", "run", "integrator-chains", "--listen", ep, "--results",
                     str(results), "--trials", "2", "--seed", "4", "--clock", "lockstep", "--controller", "none"],
                    tmp_path / "run.log")
    _wait_for_log(tmp_path / "results.logs" / "dynamaestro.log", "dynamaestro ready", timeout=120)
    time.sleep(1)
    assert session.poll() is None  # still waiting: nobody has started a trial
    external = start([sys.executable, "-m", "fmrc", "node", "ic-controller", "example", "--connect", ep],
                     tmp_path / "external.log")
    try:
        session.wait(timeout=120)
    finally:
        from fmrc.launch import stop_process

        stop_process(external)
    assert session.returncode == 0, (tmp_path / "run.log").read_text()
    assert len(load(results)["trials"]) == 2


def test_a_killed_launcher_takes_its_children_with_it(tmp_path):
    results = tmp_path / "results.json"
    proc = start([sys.executable, "-m", "fmrc", "run", "integrator-chains", "--listen", free_tcp_endpoint(),
                  "--results", str(results), "--trials", "5"], tmp_path / "run.log")
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(_children_of(proc.pid)) < 3:
        time.sleep(0.1)
    children = _children_of(proc.pid)
    assert len(children) == 3
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and any(_alive(p) for p in children):
        time.sleep(0.1)
    assert not any(_alive(p) for p in children)
