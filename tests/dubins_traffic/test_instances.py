"""`--instances FILE`: the same trials for every team, from a list of instances or a results file."""

from __future__ import annotations

import json
import subprocess
import sys

from fmrc.bus import free_tcp_endpoint
from fmrc.domains.dubins_traffic.generator import draw_trial
from fmrc.domains.dubins_traffic.instance import TrialsConfig, load_instances
from fmrc.domains.dubins_traffic.runner import MaestroCore
from fmrc.events import TrialDone
from fmrc.msgs import Mode
from fmrc.results import ResultsWriter, load

from ..conftest import REPO

S = 1_000_000_000
CONF = {"version": 0, "problem_domain": "dubins_traffic",
        "road_network": {"rows_bounds": [2, 3], "cols_bounds": [2, 3]},
        "e-agents": [{"type": "fmrc/wander", "name": "w0"}, {"type": "fmrc/blocker", "name": "b0"}],
        "duration_bounds": [1, 3], "number_goals_bounds": [1, 2]}


def play(core: MaestroCore) -> list[dict]:
    """Every trial of the core, started at once and stepped to its end."""
    records, now = [], S
    events = core.begin(now)
    while core.number_trials is None or core.completed < core.number_trials:
        ok, events = core.handle_mode(int(Mode.START), now)
        assert ok
        while core.phase.value == "running":
            events += core.step(wall_ns=now)
        records += [e.record for e in events if isinstance(e, TrialDone)]
        now += S
    return records


def test_a_results_file_replays_its_instances_spawn_poses_and_durations_under_another_seed(tmp_path):
    conf = TrialsConfig.from_dict({**CONF, "number_trials": 3})
    first = play(MaestroCore(conf, seed=1, clock="lockstep"))
    results = tmp_path / "first.json"
    writer = ResultsWriter(results, {"problem_domain": "dubins_traffic"})
    for r in first:
        writer.append(r)
    listed = load_instances(results)
    again = play(MaestroCore(TrialsConfig.from_dict(CONF), seed=99, clock="lockstep", instances=listed))
    assert len(again) == 3  # one trial per listed instance
    for a, b in zip(first, again, strict=True):
        assert b["problem_instance"] == a["problem_instance"]  # network, goals, e-agents, spawn poses
        assert b["duration"] == a["duration"] and b["steps"] == a["steps"]
    assert len({json.dumps(r["problem_instance"]["rnd"]) for r in first}) > 1  # not one network thrice


def test_a_list_of_instances_keeps_them_in_order_and_draws_the_missing_spawn_and_duration(tmp_path):
    conf = TrialsConfig.from_dict(CONF)
    insts = [draw_trial(conf, s).instance.to_dict() for s in (4, 5)]
    path = tmp_path / "list.json"
    path.write_text(json.dumps(insts))
    records = play(MaestroCore(conf, seed=3, number_trials=3, clock="lockstep", instances=load_instances(path)))
    for k, r in enumerate(records):  # cycled
        got = {key: v for key, v in r["problem_instance"].items() if key != "spawn"}
        assert got == insts[k % 2]
        assert set(r["problem_instance"]["spawn"]) == {"ego"} | {a["name"] for a in insts[k % 2]["e-agents"]}
        assert 1 <= r["duration"] <= 3


def _fmrc(*argv: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fmrc", *argv], capture_output=True, text=True, timeout=timeout,
                          cwd=REPO)


def test_bad_instances_files_are_one_line_errors(tmp_path):
    bad = tmp_path / "bad.json"
    for content, words in ((None, "cannot read instances"), ("[]", "non-empty JSON list"),
                           ('[{"goals": [[9, 9]], "rnd": {"version": 0, "length": 3, "transform": [0, 0, 0], '
                            '"shape": [2, 2]}}]', "instance 0")):
        if content is not None:
            bad.write_text(content)
        out = _fmrc("run", "dubins-traffic", "--instances", str(bad if content else tmp_path / "missing.json"))
        assert out.returncode == 2, out.stderr
        lines = out.stderr.strip().splitlines()
        assert len(lines) == 1 and words in lines[0], out.stderr


def test_fmrc_run_with_instances_plays_them_with_their_e_agents(tmp_path):
    conf = TrialsConfig.from_dict(CONF)
    inst = draw_trial(conf, 8).instance
    assert inst.e_agents, "the instance should bring e-agents the configuration started"
    path = tmp_path / "list.json"
    path.write_text(json.dumps([inst.to_dict()]))
    results = tmp_path / "results.json"
    out = _fmrc("run", "dubins-traffic", "--listen", free_tcp_endpoint(), "--instances", str(path), "--clock",
                "lockstep", "--period", "0.1", "--seed", "2", "--results", str(results), timeout=120)
    assert out.returncode == 0, out.stderr + out.stdout
    data = load(results)
    assert data["instances"] == str(path)
    (trial,) = data["trials"]
    got = {k: v for k, v in trial["problem_instance"].items() if k != "spawn"}
    assert got == inst.to_dict() and trial["end_reason"] == "duration"
    names = [a.name for a in inst.e_agents]
    assert trial["cars"] == ["ego", *names]
    assert all(trial["e_agent_senders"][n].startswith(f"dubins_eagent_{n}/") for n in names)
    assert trial["step_budget_expired"] <= 1
