"""`--instances FILE`: the same trials for every team, from a list of instances or a results file."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from fmrc.domains.dubins_traffic.generator import draw_trial
from fmrc.domains.dubins_traffic.instance import TrialsConfig, load_instances
from fmrc.domains.dubins_traffic.runner import MaestroCore
from fmrc.events import TrialDone
from fmrc.msgs import Mode
from fmrc.results import ResultsWriter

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
    from fmrc.config import ConfigError

    bad = tmp_path / "bad.json"
    for content, words in (("[]", "non-empty JSON list"), ('{"trials": [], "problem_domain": "cart_clearing"}',
                                                           "not dubins_traffic"),
                           ('[{"goals": [[9, 9]], "rnd": {"version": 0, "length": 3, "transform": [0, 0, 0], '
                            '"shape": [2, 2]}}]', "instance 0")):
        bad.write_text(content)
        with pytest.raises(ConfigError, match=words):
            load_instances(bad)
    out = _fmrc("run", "dubins-traffic", "--instances", str(tmp_path / "missing.json"))
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1 and "cannot read instances" in lines[0], out.stderr


def test_a_session_starts_the_e_agents_of_the_listed_instances_too(tmp_path):
    import argparse

    from fmrc.domains.dubins_traffic.app import e_agent_names, trialconf_from

    inst = draw_trial(TrialsConfig.from_dict(CONF), 8).instance
    path = tmp_path / "list.json"
    path.write_text(json.dumps([inst.to_dict(), inst.to_dict()]))
    args = argparse.Namespace(trialconf=None, trials=None, instances=str(path))
    conf = trialconf_from(args)  # the default configuration, whose e-agents are agent0 and agent1
    assert conf.number_trials == 2  # one per listed instance
    names = e_agent_names(conf, args)
    assert names[:2] == ["agent0", "agent1"] and set(names) == {"agent0", "agent1"} | {a.name for a in inst.e_agents}
