"""One configuration style: every file format is a msgspec Struct that refuses unknown keys by name,
names the key path and the expected value of a bad one in one line, reads the 2016 reference's
samples unchanged and survives load -> dump -> load; the docs list every key (generated)."""

from __future__ import annotations

import copy
import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from fmrc.config import ConfigError, fields_table
from fmrc.domains.dubins_traffic import instance as dt
from fmrc.domains.dubins_traffic import score as dt_score
from fmrc.domains.dubins_traffic.generator import draw_trial
from fmrc.domains.dubins_traffic.roads import RoadNetwork, load_rnd
from fmrc.domains.integrator_chains import instance as ic
from fmrc.domains.integrator_chains import score as ic_score

from .conftest import REPO, fixture_path

IC_RESULTS = json.loads(fixture_path("integrator_chains-results-reference-run.json").read_text())
IC_TRIALCONF = json.loads(fixture_path("integrator_chains-trialconf-mc-small-out3-order3.json").read_text())
DT_TRIALCONF = json.loads(fixture_path("dubins_traffic-trialconf-mc-small-4grid-agents2.json").read_text())
DT_RND = json.loads(fixture_path("dubins_traffic-rnd-square.json").read_text())
DT_INSTANCE = draw_trial(dt.TrialsConfig.from_dict(DT_TRIALCONF), 3).instance.to_dict()


def _read_json(path: Path) -> Any:
    return json.loads(path.read_text())


# name -> (a valid object of the format, the loader of a file holding one)
FORMATS: dict[str, tuple[dict, Callable[[Path], Any]]] = {
    "ic-trialconf": (IC_TRIALCONF, ic.TrialsConfig.load),
    "ic-instance": (IC_RESULTS["trials"][1]["problem_instance"],
                    lambda p: ic.ProblemInstance.from_json(p.read_bytes(), str(p))),
    "ic-rules": ({"primary": "weighted"}, ic_score.load_rules),
    "dt-trialconf": (DT_TRIALCONF, dt.load_trialconf),
    "dt-trialconf-road_network": ({**{k: v for k, v in DT_TRIALCONF.items() if k != "rnd"},
                                   "road_network": {"rows_bounds": [2, 3]}}, dt.load_trialconf),
    "dt-instance": (DT_INSTANCE, lambda p: dt.ProblemInstance.from_dict(_read_json(p), str(p))),
    "dt-rnd": (DT_RND, load_rnd),
    "dt-rules": ({"weights": {"collisions": -5}}, dt_score.load_rules),
}


def _write(tmp_path: Path, name: str, obj: Any) -> Path:
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps(obj))
    return path


def _changed(obj: dict, where: list, value: Any) -> dict:
    out = copy.deepcopy(obj)
    node = out
    for k in where[:-1]:
        node = node.setdefault(k, {}) if isinstance(node, dict) else node[k]
    node[where[-1]] = value
    return out


def _refused(tmp_path: Path, name: str, obj: dict) -> str:
    path = _write(tmp_path, name, obj)
    with pytest.raises(ConfigError) as info:
        FORMATS[name][1](path)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and "\n" not in message, message
    return message


@pytest.mark.parametrize("name", FORMATS)
def test_every_format_reads_its_valid_example(name, tmp_path):
    obj, load = FORMATS[name]
    assert load(_write(tmp_path, name, obj)) is not None


# (format, where the unknown key goes, msgspec's path of the object holding it)
UNKNOWN = [
    ("ic-trialconf", ["number_trails"], "$"),
    ("ic-instance", ["goals", 0, "colour"], "$.goals[0]"),
    ("ic-instance", ["Y", "colour"], "$.Y"),
    ("ic-rules", ["weighted", "colour"], "$.weighted"),
    ("ic-rules", ["colour"], "$"),
    ("dt-trialconf", ["rnd", "colour"], "$.rnd"),
    ("dt-trialconf", ["e-agents", 0, "colour"], "$.e-agents[0]"),
    ("dt-trialconf-road_network", ["road_network", "colour"], "$.road_network"),
    ("dt-instance", ["vehicle", "colour"], "$.vehicle"),
    ("dt-instance", ["colour"], "$"),
    ("dt-rnd", ["colour"], "$"),
    ("dt-rules", ["weights", "colour"], "$.weights"),
]


@pytest.mark.parametrize("name, where, at", UNKNOWN, ids=[f"{n}:{'.'.join(map(str, w))}" for n, w, _ in UNKNOWN])
def test_an_unknown_key_is_refused_by_its_name(name, where, at, tmp_path):
    message = _refused(tmp_path, name, _changed(FORMATS[name][0], where, 1))
    assert message.endswith(f"Object contains unknown field `{where[-1]}` - at `{at}`"), message


# (format, key path, bad value, what the line must say: the expected value and the key path)
BAD = [
    ("ic-trialconf", ["number_trials"], -1, "Expected `int` >= 0 - at `$.number_trials`"),
    ("ic-trialconf", ["hard_realizable_fraction"], 2, "Expected `float` <= 1.0 - at `$.hard_realizable_fraction`"),
    ("ic-trialconf", ["Y"], "big", "Expected `float | array`, got `str` - at `$.Y`"),
    ("ic-trialconf", ["period_bounds"], [0.05, 0.01], "period_bounds: low 0.05 is above high 0.01"),
    ("ic-instance", ["period"], "fast", "Expected `float`, got `str` - at `$.period`"),
    ("ic-instance", ["goals", 0, "label"], 3, "Expected `str`, got `int` - at `$.goals[0].label`"),
    ("ic-instance", ["Xinit"], [0, 0, 0], "Xinit has 3 entries, not a positive multiple of n="),
    ("ic-rules", ["weighted", "wrong_answer"], 0, "Expected `float` > 0.0 - at `$.weighted.wrong_answer`"),
    ("ic-rules", ["primary"], "best", "Invalid enum value 'best' - at `$.primary`"),
    ("ic-rules", ["organisers_2016", "violations"], ["obstacle"],
     "organisers_2016.violations must include ['goal_never_reached']"),
    ("dt-trialconf", ["duration_bounds"], [0, 5], "Expected `int` >= 1 - at `$.duration_bounds[0]`"),
    ("dt-trialconf", ["duration_bounds"], [9, 5], "duration_bounds: lo 9 is above hi 5"),
    ("dt-trialconf", ["e-agents", 0, "name"], "a/b", "at `$.e-agents[0].name`"),
    ("dt-trialconf", ["umax"], [1.0, 0.5], "umax: lo 1.0 is above hi 0.5"),
    ("dt-trialconf", ["vehicle"], {"shape": "triangle", "width": 1}, "Invalid value 'triangle' - at `$.vehicle.shape`"),
    ("dt-trialconf-road_network", ["road_network", "keep_fraction"], 2,
     "Expected `float` <= 1.0 - at `$.road_network.keep_fraction`"),
    ("dt-trialconf-road_network", ["road_network", "rows_bounds"], [4, 3], "rows_bounds: lo 4 is above hi 3"),
    ("dt-instance", ["sensing_radius"], 0, "Expected `float` > 0.0 - at `$.sensing_radius`"),
    ("dt-instance", ["goals"], [[7, 7]], "goal [7, 7] is not an intersection of the road network"),
    ("dt-rnd", ["length"], 0, "Expected `float` > 0.0 - at `$.length`"),
    ("dt-rnd", ["segments", 0], [0, 0, 1], "Expected `array` of length 4 - at `$.segments[0]`"),
    ("dt-rules", ["weights", "collisions"], "x", "Expected `float`, got `str` - at `$.weights.collisions`"),
]


@pytest.mark.parametrize("name, where, value, expected", BAD,
                         ids=[f"{n}:{'.'.join(map(str, w))}" for n, w, _, _ in BAD])
def test_a_bad_value_names_the_file_the_key_and_the_expected_value(name, where, value, expected, tmp_path):
    message = _refused(tmp_path, name, _changed(FORMATS[name][0], where, value))
    assert expected in message, message


def test_the_reference_samples_load_unchanged():
    """Their keys are the contract: every key they hold is a field, and its value is read as written."""
    conf = ic.TrialsConfig.load(fixture_path("integrator_chains-trialconf-mc-small-out3-order3.json"))
    assert {k: v for k, v in conf.to_json().items() if k in IC_TRIALCONF} == IC_TRIALCONF
    ref = ic.TrialsConfig.from_json(IC_RESULTS["trialconf"])
    assert {k: v for k, v in ref.to_json().items() if k in IC_RESULTS["trialconf"]} == IC_RESULTS["trialconf"]
    for trial in IC_RESULTS["trials"]:
        assert ic.ProblemInstance.from_json(trial["problem_instance"]).to_json() == trial["problem_instance"]
    dconf = dt.load_trialconf(fixture_path("dubins_traffic-trialconf-mc-small-4grid-agents2.json"))
    assert dconf.rnd == RoadNetwork.grid(3, 4, 3.0) and [a.name for a in dconf.e_agents] == ["agent0", "agent1"]
    assert (dconf.number_trials, dconf.duration_bounds, dconf.number_goals_bounds) == (1, (5, 10), (1, 3))
    square = load_rnd(fixture_path("dubins_traffic-rnd-square.json"))
    assert square.to_dict() == DT_RND and load_rnd(fixture_path("dubins_traffic-rnd-square.rnd")) == square


def test_round_trips_are_equal():
    conf = ic.TrialsConfig.from_json({**IC_TRIALCONF, "spec_forms": [7, 8], "unrealizable_ratio": 0.25,
                                      "max_execution_time": 5})
    assert ic.TrialsConfig.from_json(json.loads(json.dumps(conf.to_json()))) == conf
    assert ic.TrialsConfig.from_json(conf.raw) == conf
    for trial in IC_RESULTS["trials"]:
        inst = ic.ProblemInstance.from_json(trial["problem_instance"])
        assert ic.ProblemInstance.from_json(inst.dumps()).to_json() == inst.to_json()
    rules = ic_score.load_rules({"primary": "weighted", "weighted": {"cycle_time": 0.5}})
    assert ic_score.load_rules(rules) == rules and rules["weighted"]["cycle_time"] == 0.5
    assert ic_score.load_rules(None) == ic_score.DEFAULT_RULES
    for data in (DT_TRIALCONF, FORMATS["dt-trialconf-road_network"][0]):
        dconf = dt.TrialsConfig.from_dict(data)
        assert dt.TrialsConfig.from_dict(json.loads(json.dumps(dconf.to_dict()))) == dconf
    inst = dt.ProblemInstance.from_dict(DT_INSTANCE)
    assert dt.ProblemInstance.from_dict(json.loads(json.dumps(inst.to_dict()))) == inst
    network = RoadNetwork.from_dict(DT_RND)
    assert RoadNetwork.from_json_text(network.to_json_text()) == network
    drules = dt_score.load_rules({"weights": {"collisions": -5}})
    assert dt_score.load_rules(drules) == drules and drules["weights"]["goals_fraction"] == 10.0


def test_raw_holds_the_given_optional_keys_only():
    """runner.py reads ``conf.raw`` (builtins): fmrc's optional keys appear only when given."""
    conf = ic.TrialsConfig.from_json({"version": 0, "unrealizable_ratio": 0.5})
    assert conf.raw["unrealizable_ratio"] == 0.5 and "spec_forms" not in conf.raw
    assert "max_execution_time" not in ic.TrialsConfig().raw and ic.TrialsConfig().raw["number_goals_bounds"] == [1, 4]


def test_the_docs_list_every_key_with_its_default_and_constraint():
    sys.path.insert(0, str(REPO / "tools"))
    try:
        import config_docs
    finally:
        sys.path.remove(str(REPO / "tools"))
    text = (REPO / "docs" / "configuration.md").read_text()
    assert text == config_docs.render(), "docs/configuration.md is stale: run python tools/config_docs.py"
    for _title, _what, struct in config_docs.FORMATS:
        for key, default, constraint, _meaning in fields_table(struct):
            assert f"| `{key}` | {default} | {constraint} |" in text


# -- the CLI: bad configuration is one line and exit 2, never a traceback ----------------------------------
def _fmrc(*argv: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fmrc", *argv], capture_output=True, text=True, cwd=REPO,
                          timeout=timeout, stdin=subprocess.DEVNULL)


def _one_line_error(proc: subprocess.CompletedProcess, *needles: str) -> None:
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]


def test_cli_bad_integrator_chains_trialconf_is_one_line(tmp_path):
    bad = _write(tmp_path, "ic", {**IC_TRIALCONF, "number_trials": -1})
    _one_line_error(_fmrc("run", "integrator-chains", "--trialconf", str(bad), "--controller", "none"),
                    str(bad), "$.number_trials", ">= 0")
    unknown = _write(tmp_path, "ic2", {**IC_TRIALCONF, "duration_bound": [1, 2]})
    _one_line_error(_fmrc("run", "integrator-chains", "--trialconf", str(unknown), "--controller", "none"),
                    str(unknown), "unknown field `duration_bound`")
    _one_line_error(_fmrc("run", "integrator-chains", "--trialconf", str(tmp_path / "absent.json"),
                          "--controller", "none"), "absent.json")


def test_cli_bad_dubins_traffic_trialconf_is_one_line(tmp_path):
    bad = _write(tmp_path, "dt", _changed(DT_TRIALCONF, ["e-agents", 1, "params"], []))
    _one_line_error(_fmrc("run", "dubins-traffic", "--trialconf", str(bad), "--controller", "none"),
                    str(bad), "$.e-agents[1].params", "Expected `object`")


def test_cli_bad_rules_file_is_one_line(tmp_path):
    bad = _write(tmp_path, "rules", {"weighted": {"violation": -1}})
    results = str(fixture_path("integrator_chains-results-reference-run.json"))
    _one_line_error(_fmrc("score", "--rules", str(bad), results), str(bad), "$.weighted.violation", "> 0")
    good = _write(tmp_path, "rules_ok", {"primary": "weighted"})
    proc = _fmrc("score", "--rules", str(good), results)
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
