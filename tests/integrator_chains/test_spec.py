"""Specification forms (7) and (8): JSON keys, version-0 compatibility, SPIN LTL text, drawing."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fmrc.domains.integrator_chains.generator import generate_instance, trial_rng
from fmrc.domains.integrator_chains.instance import ProblemInstance, TrialsConfig
from fmrc.domains.integrator_chains.spec import Spec, SpecConfig, draw_spec, spec_of, to_formula, with_spec
from tests.conftest import fixture_path


def test_version_0_instance_means_form_7_and_formula():
    data = json.loads(fixture_path("integrator_chains-results-reference-run.json").read_text())
    inst = ProblemInstance.from_json(data["trials"][3]["problem_instance"])
    assert spec_of(inst) == Spec()
    assert to_formula(inst) == "[] !obstacle_0 && []<> goal_0 && []<> goal_1"


def test_form_8_lives_in_an_optional_key_and_round_trips():
    inst = generate_instance(TrialsConfig(number_goals_bounds=(2, 2)), trial_rng(1, 0))
    spec = Spec(8, {"goal_0": 12.0, "goal_1": 30.5}, counter_init=2.0, counter_rate=4.0)
    obj = with_spec(inst, spec).to_json()
    assert obj["version"] == 0 and obj["spec"]["form"] == 8
    back = ProblemInstance.from_json(json.dumps(obj))
    assert spec_of(back) == spec
    assert spec.deadline_time("goal_0") == pytest.approx(2.0 + 12.0 / 4.0)
    assert spec.deadline_time("goal_9") is None
    formula = to_formula(back)
    assert "((counter_0 <= 12) U goal_0)" in formula and "((counter_1 <= 30.5) U goal_1)" in formula
    # a version-0-only reader: every version-0 key is as before, the extra key is ignorable
    plain = inst.to_json()
    assert {k: v for k, v in obj.items() if k != "spec"} == plain
    assert "spec" not in with_spec(back, Spec()).to_json()


def test_bad_specs_are_rejected():
    with pytest.raises(ValueError):
        Spec(9)
    with pytest.raises(ValueError):
        Spec(8, {"goal_0": -1.0})
    with pytest.raises(ValueError):
        Spec(7, {"goal_0": 1.0})
    with pytest.raises(ValueError):
        Spec.from_json({"form": 8, "deadline": {}})
    inst = generate_instance(TrialsConfig(number_goals_bounds=(1, 1)), trial_rng(1, 1))
    with pytest.raises(ValueError):
        spec_of(with_spec(inst, Spec(8, {"goal_7": 3.0})))


def test_trials_configuration_keys_and_drawing():
    assert SpecConfig.from_trialconf({}).forms == (7,)
    conf = SpecConfig.from_trialconf({"deadline_bounds": [5, 10], "counter_rate_bounds": [2, 2]})
    assert conf.forms == (8,)
    inst = generate_instance(TrialsConfig(number_goals_bounds=(3, 3)), trial_rng(2, 0))
    spec = draw_spec(conf, inst, np.random.default_rng(0))
    assert spec.form == 8 and set(spec.deadlines) == {"goal_0", "goal_1", "goal_2"}
    assert all(5 <= T <= 10 for T in spec.deadlines.values()) and spec.counter_rate == 2
    mixed = SpecConfig.from_trialconf({"spec_forms": [7, 8]})
    forms = {draw_spec(mixed, inst, np.random.default_rng(s)).form for s in range(20)}
    assert forms == {7, 8}
    with pytest.raises(ValueError):
        SpecConfig.from_trialconf({"spec_forms": [6]})
    with pytest.raises(ValueError):
        SpecConfig.from_trialconf({"deadline_bounds": [10, 5]})


def test_formula_without_regions():
    inst = generate_instance(TrialsConfig(number_goals_bounds=(0, 0), number_obstacles_bounds=(0, 0)),
                             trial_rng(3, 0))
    assert to_formula(inst) == "true"
