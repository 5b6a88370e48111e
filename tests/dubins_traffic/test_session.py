"""A whole session as a user starts it: `fmrc run dubins-traffic` in lockstep, every node a process."""

from __future__ import annotations

import json
import subprocess
import sys
import threading

import msgspec
import numpy as np

from fmrc.bus import free_tcp_endpoint
from fmrc.domains.dubins_traffic.eagents import EAgent, agent_seed
from fmrc.domains.dubins_traffic.instance import ProblemInstance
from fmrc.domains.dubins_traffic.messages import ModelStates, Odometry, TrackedPoses, pose_msgs
from fmrc.domains.dubins_traffic.monitor import monitor_record
from fmrc.domains.dubins_traffic.protocol import CLOCK, EGO_ODOM, LABELS, MODEL_STATES, TRACKED
from fmrc.domains.dubins_traffic.record import trajectory_poses
from fmrc.domains.dubins_traffic.score import score_results
from fmrc.msgs import Clock, LabelStamped
from fmrc.results import load

from ..conftest import REPO
from ..test_bus import wait_until


def hosted_mismatches(record: dict) -> int:
    """Steps at which an e-agent's applied command differs from what its pure policy, fed the
    recorded states as the bus delivered them, answers (lockstep: row k applies the answers to
    state k-1; only a step whose budget expired may hold an older command)."""
    problemjson = json.dumps(record["problem_instance"])
    inst = ProblemInstance.from_dict(record["problem_instance"])
    agents = [EAgent(a.name, inst, a.strategy, a.params, agent_seed(a.name, problemjson)) for a in inst.e_agents]
    cars, times, poses, inputs = trajectory_poses(record)
    mismatches = 0
    for k in range(len(times) - 1):
        seen = np.array([p.xytheta() for p in pose_msgs(poses[k])])
        for a in agents:
            u, omega = a.act(times[k], cars, seen, inputs[k, :, 0])
            mismatches += not np.allclose(inputs[k + 1, cars.index(a.name)], [u, omega], rtol=0, atol=1e-9)
    return mismatches


def test_lockstep_session_runs_every_node_and_records_and_scores_each_trial(tmp_path):
    conf = tmp_path / "conf.json"
    conf.write_text(json.dumps({
        "version": 0, "problem_domain": "dubins_traffic",
        "rnd": {"version": 0, "length": 3, "transform": [0, 0, 0], "shape": [3, 3]},
        "e-agents": [{"type": "fmrc/wander", "name": "agent0"},
                     {"type": "fmrc/blocker", "name": "agent1", "params": {"stop_bounds": [1, 2]}}],
        "number_trials": 2, "duration_bounds": [8, 8], "number_goals_bounds": [2, 2]}))
    results = tmp_path / "results.json"
    out = subprocess.run([sys.executable, "-m", "fmrc", "run", "dubins-traffic", "--listen", free_tcp_endpoint(),
                          "--trialconf", str(conf), "--seed", "3", "--clock", "lockstep", "--step-budget", "5",
                          "--results", str(results)],
                         capture_output=True, text=True, timeout=120, cwd=REPO)
    assert out.returncode == 0, out.stderr + out.stdout
    assert "dubins traffic" in out.stdout and "2016" in out.stdout
    data = load(results)
    assert data["seed"] == 3 and data["clock"] == "lockstep" and len(data["trials"]) == 2
    assert data["trials"][0]["rejected_input_counts"] == {}
    for t in data["trials"]:
        assert t["end_reason"] == "duration" and t["steps"] == 160 and len(t["trajectory"]) == 161
        assert t["cars"] == ["ego", "agent0", "agent1"]
        assert t["step_budget_expired"] <= 2  # every car answered every state
        # every car's answer to the previous trial's last state is a late answer, not a rejected command
        counts = t["rejected_input_counts"]
        assert set(counts) <= {"stale"} and t["late_answers"] <= len(t["cars"]), (counts, t["late_answers"])
        assert t["violation_counts"] == {} and t["time_base"] == "simulated"
        assert t["controller"].startswith("dubins_reference_controller/")
        # both e-agents played by the maestro itself (the default), each car owned by it
        assert all(t["e_agent_senders"][a].startswith("dubins_traffic_maestro/") for a in ("agent0", "agent1"))
        # exactly reproducible: an e-agent never answers a trial's last state (`last`), so a late
        # answer to it cannot be taken for an answer to the next trial's first state
        assert hosted_mismatches(t) <= t["step_budget_expired"]
        assert "monitor_missing" not in t
        assert 0 < t["time_to_begin_s"] < 5
        report = t["monitor"]
        assert report is not None and report["steps"] == 161 and report["labels"]
        assert report["summary"]["ego"]["collisions"] == 0 and report["summary"]["ego"]["off_road_s"] == 0
        # the live monitor and the offline recomputation agree
        assert monitor_record(t)["summary"] == report["summary"]
    scores = score_results([data])
    assert scores["totals"]["collisions"] == 0 and scores["totals"]["score_2016"] > 0
    assert set(scores["curves"]["e_agents"]) == {"2"} and set(scores["curves"]["road_size"]) == {"3x3"}
    # the generic commands a user runs next
    score = subprocess.run([sys.executable, "-m", "fmrc", "score", f"team/reference={results}", "--trials"],
                           capture_output=True, text=True, timeout=60, cwd=REPO)
    assert score.returncode == 0, score.stderr
    assert "== dubins_traffic" in score.stdout and "by e agents" in score.stdout and "score_2016" in score.stdout
    png = tmp_path / "trial.png"
    plot = subprocess.run([sys.executable, "-m", "fmrc", "plot", str(results), "-o", str(png)],
                          capture_output=True, text=True, timeout=60, cwd=REPO)
    assert plot.returncode == 0, plot.stderr
    assert png.read_bytes()[:4] == b"\x89PNG" and png.stat().st_size > 10_000


def _infractions(t: dict) -> list:
    """The monitor's infractions of a trial record, their stamps relative to its first state."""
    start_ns = t["start_time"][0] * 1_000_000_000 + t["start_time"][1]
    return [{**f, "header": {**f["header"], "stamp": f["header"]["stamp"]["sec"] * 1_000_000_000
                             + f["header"]["stamp"]["nanosec"] - start_ns}} for f in t["monitor"]["infractions"]]


def _relative(messages: list, start_ns: int) -> list:
    """What a controller saw, its stamps made relative to the trial's first state (simulated time
    begins at the START's wall time, which differs between sessions)."""
    out = []
    for m in messages:
        b = msgspec.to_builtins(m)
        if isinstance(m, Clock):
            b["clock"] = m.clock.to_ns() - start_ns
        else:
            b["header"]["stamp"] = m.header.stamp.to_ns() - start_ns
        out.append(b)
    return out


def test_eagents_tracker_and_monitor_in_the_maestro_change_nothing_anyone_sees(tmp_path, router, bus_factory):
    """The same seeded lockstep session, e-agents, tracker and monitor in the maestro's process (the
    default) and in processes of their own (`--eagents hosted --tracker separate --monitor
    separate`): the same trajectory (every e-agent's commands included), the same monitor report,
    and the same messages on every key the ego's controller reads (its odometry, the tracker's
    poses, the labels)."""
    conf = tmp_path / "conf.json"
    conf.write_text(json.dumps({
        "version": 0, "problem_domain": "dubins_traffic",
        "rnd": {"version": 0, "length": 3, "transform": [0, 0, 0], "shape": [3, 3]},
        "e-agents": [{"type": "fmrc/wander", "name": "agent0"}, {"type": "fmrc/follower", "name": "agent1"},
                     {"type": "fmrc/blocker", "name": "agent2", "params": {"stop_bounds": [1, 2]}}],
        "number_trials": 1, "duration_bounds": [6, 6], "number_goals_bounds": [2, 2]}))
    seen: dict[str, list] = {EGO_ODOM: [], TRACKED: [], LABELS: [], CLOCK: []}
    lock = threading.Lock()

    def record(key: str, msg) -> None:
        with lock:
            seen[key].append(msg)

    # the order a state's messages arrive in (one queue for the four keys: Zenoh keeps one sender's order)
    order: list[tuple[str, int]] = []
    stamp_of = {CLOCK: lambda m: m.clock.to_ns(), EGO_ODOM: lambda m: m.header.stamp.to_ns(),
                MODEL_STATES: lambda m: m.header.stamp.to_ns(), TRACKED: lambda m: m.header.stamp.to_ns()}
    bus_factory("test_order").subscribe_in_order(
        [(key, type_, lambda m, key=key: order.append((key, stamp_of[key](m))))
         for key, type_ in ((CLOCK, Clock), (EGO_ODOM, Odometry), (MODEL_STATES, ModelStates), (TRACKED, TrackedPoses))])
    probe = bus_factory("test_controller_view")  # the ego controller's keys only, none organiser-only
    # every state's clock too
    for key, type_ in ((EGO_ODOM, Odometry), (TRACKED, TrackedPoses), (LABELS, LabelStamped), (CLOCK, Clock)):
        probe.subscribe(key, type_, lambda msg, key=key: record(key, msg))
    runs = {}
    for way, options in (("maestro", []), ("own processes", ["--eagents", "hosted", "--tracker", "separate",
                                                                       "--monitor", "separate"])):
        results = tmp_path / f"{way}.json"
        out = subprocess.run([sys.executable, "-m", "fmrc", "run", "dubins-traffic", "--connect", router,
                              "--trialconf", str(conf), "--seed", "5", "--clock", "lockstep", "--step-budget", "5",
                              "--controller", "idle", "--results", str(results), *options],
                             capture_output=True, text=True, timeout=120, cwd=REPO)
        assert out.returncode == 0, out.stderr + out.stdout
        t = load(results)["trials"][0]
        assert t["end_reason"] == "duration" and t["steps"] == 120 and t["step_budget_expired"] == 0
        assert t["rejected_input_counts"] == {} and t["violation_counts"] == {}
        assert hosted_mismatches(t) == 0  # every e-agent answered every state, by its policy
        # a helper's last messages may still be on their way when the session has ended
        tracked = len(runs["maestro"][1][TRACKED]) if runs else 0
        wait_until(lambda: len(seen[EGO_ODOM]) >= 121 and len(seen[LABELS]) >= 121 and len(seen[CLOCK]) >= 121
                   and len(seen[TRACKED]) >= tracked,
                   timeout=10)
        with lock:
            view = {k: list(v) for k, v in seen.items()}
            for v in seen.values():
                v.clear()
            arrived, order[:] = list(order), []
        # each state's clock, then the ego's odometry (what its controller answers), then the state; the
        # maestro's tracker measurements before all three
        keys = [CLOCK, EGO_ODOM, MODEL_STATES] + ([TRACKED] if way == "maestro" else [])
        first = {}
        for at, (key, stamp) in enumerate(arrived):
            first.setdefault((key, stamp), at)
        states = sorted({stamp for key, stamp in arrived if key == MODEL_STATES})
        assert len(states) == 121, way
        for stamp in states:
            at = {key: first.get((key, stamp)) for key in keys}
            assert None not in (at[CLOCK], at[EGO_ODOM]) and at[CLOCK] < at[EGO_ODOM] < at[MODEL_STATES], (way, stamp, at)
            assert at.get(TRACKED) is None or at[TRACKED] < at[CLOCK], (way, stamp, at)
        start_ns = t["start_time"][0] * 1_000_000_000 + t["start_time"][1]
        runs[way] = t, {k: _relative(v, start_ns) for k, v in view.items()}
    (a, seen_a), (b, seen_b) = runs["maestro"], runs["own processes"]
    assert a["e_agent_senders"]["agent0"].startswith("dubins_traffic_maestro/")
    assert b["e_agent_senders"]["agent0"].startswith("dubins_eagents/")
    assert a["problem_instance"] == b["problem_instance"]
    rows_a, rows_b = np.array(a["trajectory"], dtype=float), np.array(b["trajectory"], dtype=float)
    moved = np.abs(rows_a[-1, 2:] - rows_a[0, 2:]).max()
    assert moved > 0.5  # the e-agents drove
    assert np.array_equal(rows_a[:, 2:], rows_b[:, 2:])  # every car's (u, omega, x, y, theta) at every step
    assert [r[2] for r in a["monitor"]["labels"]] == [r[2] for r in b["monitor"]["labels"]]
    assert a["monitor"]["summary"] == b["monitor"]["summary"]
    assert _infractions(a) == _infractions(b)
    assert len(seen_a[EGO_ODOM]) == 121 and len(seen_a[TRACKED]) >= 100 and len(seen_a[LABELS]) == 121
    assert len(seen_a[CLOCK]) == 121
    for key in seen_a:
        assert seen_a[key] == seen_b[key], key
