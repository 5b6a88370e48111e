"""Instances, trials configurations and the generator, in the reference's version-0 format."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fmrc.domains.integrator_chains.generator import draw_duration, generate_instance, trial_rng
from fmrc.domains.integrator_chains.instance import ProblemInstance, TrialsConfig
from fmrc.domains.integrator_chains.labeler import Labeler
from fmrc.domains.integrator_chains.polytope import Polytope

from ..conftest import fixture_path

RULES_EXAMPLE = {
    "version": 0, "Xinit": [0, 0, 0, 0],
    "goals": [{"label": "goal_0", "H": [[-1, 0], [1, 0], [0, -1], [0, 1]], "K": [-6.3594, 9.66338, -2.61279, 3.93709]}],
    "obstacles": [],
    "Y": {"H": [[-1, 0], [1, 0], [0, -1], [0, 1]], "K": [1, 10, 2, 10]},
    "U": {"H": [[-1, 0], [1, 0], [0, -1], [0, 1]], "K": [1, 1, 1, 1]},
    "period": 0.0800622,
}


def test_rules_example_instance_reads_with_n_from_Y():
    inst = ProblemInstance.from_json(RULES_EXAMPLE)
    assert (inst.n, inst.m) == (2, 2)
    assert inst.Y.box_bounds()[0].tolist() == [-1, -2]
    assert ProblemInstance.from_json(inst.to_json()).to_json() == inst.to_json()


def test_reference_results_instances_and_trialconf_load():
    results = json.loads(fixture_path("integrator_chains-results-reference-run.json").read_text())
    for trial in results["trials"]:
        inst = ProblemInstance.from_json(trial["problem_instance"])
        assert inst.Xinit.size == inst.n * inst.m
        assert inst.to_json()["goals"][0]["label"] == trial["problem_instance"]["goals"][0]["label"]
    conf = TrialsConfig.load(fixture_path("integrator_chains-trialconf-mc-small-out3-order3.json"))
    assert conf.number_trials == 5 and conf.number_goals_bounds == (1, 10) and conf.duration_bounds == (30, 60)
    assert conf.Y == 10 and conf.U == 1
    ref = TrialsConfig.from_json(results["trialconf"])
    assert ref.duration_bounds == (15, 25)


def test_the_spec_key_is_kept_and_other_keys_are_refused():
    obj = dict(RULES_EXAMPLE, spec={"form": 8})
    assert ProblemInstance.from_json(obj).to_json()["spec"] == {"form": 8}
    with pytest.raises(ValueError, match=r"unknown field `specs` - at `\$`"):
        ProblemInstance.from_json(dict(RULES_EXAMPLE, specs={"form": 8}))


@pytest.mark.parametrize("change, message", [
    ({"Xinit": [0, 0, 0]}, "multiple of n=2"),
    ({"Xinit": "zero"}, "Xinit"),
    ({"period": -1}, "period"),
    ({"period": "fast"}, "period"),
    ({"version": 3}, "version"),
    ({"Y": {"H": [[1, 0]], "K": [1, 2]}}, "rows but K has"),
    ({"U": {"H": [[1]], "K": [1]}}, "dimension"),
    ({"goals": [{"H": [[1, 0]], "K": [1]}]}, r"missing required field `label` - at `\$\.goals\[0\]`"),
    ({"period": 0}, r"Expected `float` > 0\.0 - at `\$\.period`"),
    ({"colour": 1}, r"unknown field `colour` - at `\$`"),
])
def test_bad_instances_are_refused_with_a_reason(change, message):
    with pytest.raises(ValueError, match=message):
        ProblemInstance.from_json({**RULES_EXAMPLE, **change})
    with pytest.raises(ValueError, match="problem instance: JSON is malformed"):
        ProblemInstance.from_json("{oops")


@pytest.mark.parametrize("conf, message", [
    ({"problem_domain": "dubins_traffic"}, r"Invalid enum value 'dubins_traffic' - at `\$\.problem_domain`"),
    ({"number_trials": -2}, r"Expected `int` >= 0 - at `\$\.number_trials`"),
    ({"period_bounds": [0.05, 0.01]}, "period_bounds: low 0.05 is above high 0.01"),
    ({"output_dim_bounds": [1.5, 2]}, r"Expected `int`, got `float` - at `\$\.output_dim_bounds\[0\]`"),
    ({"output_dim_bounds": [0, 2]}, r"Expected `int` >= 1 - at `\$\.output_dim_bounds\[0\]`"),
    ({"Y": [-3]}, r"Expected `float` > 0\.0 - at `\$\.Y\[0\]`"),
    ({"U": [1, 2]}, r"length <= 1 - at `\$\.U`"),
    ({"duration_bounds": "long"}, r"Expected `array`, got `str` - at `\$\.duration_bounds`"),
    ({"unrealizable_ratio": 1.5}, r"Expected `float` <= 1\.0 - at `\$\.unrealizable_ratio`"),
    ({"max_execution_time": 0}, r"Expected `float` > 0\.0 - at `\$\.max_execution_time`"),
    ({"spec_forms": [6]}, r"Invalid enum value 6 - at `\$\.spec_forms\[0\]`"),
    ({"number_trails": 3}, r"unknown field `number_trails` - at `\$`"),
])
def test_bad_trials_configurations_are_refused(conf, message):
    with pytest.raises(ValueError, match=message):
        TrialsConfig.from_json({"version": 0, **conf})


def test_missing_trialconf_file_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="absent.json"):
        TrialsConfig.load(tmp_path / "absent.json")


def test_generator_follows_the_reference_distributions_and_is_seeded():
    conf = TrialsConfig()
    insts = [generate_instance(conf, trial_rng(7, k)) for k in range(300)]
    assert {i.n for i in insts} == {1, 2, 3} and {i.m for i in insts} == {1, 2, 3}
    assert {len(i.goals) for i in insts} == {1, 2, 3, 4} and {len(i.obstacles) for i in insts} == {0, 1, 2, 3, 4}
    for inst in insts:
        assert 0.01 <= inst.period <= 0.05
        lo, hi = inst.Y.box_bounds()
        assert lo.tolist() == [-10] * inst.n and hi.tolist() == [10] * inst.n
        assert inst.U.box_bounds()[1].tolist() == [1] * inst.n
        assert inst.Y.contains(inst.Xinit[: inst.n]) and not inst.Xinit[inst.n:].any()
        for r in inst.goals + inst.obstacles:
            rlo, rhi = r.poly.box_bounds()
            assert np.all(rlo <= rhi) and np.all(rlo >= -10) and np.all(rhi <= 10)
        assert [g.label for g in inst.goals] == [f"goal_{i}" for i in range(len(inst.goals))]
    again = generate_instance(conf, trial_rng(7, 123))
    assert again.to_json() == insts[123].to_json()
    assert generate_instance(conf, trial_rng(8, 123)).to_json() != insts[123].to_json()
    durations = {draw_duration(conf, trial_rng(1, k)) for k in range(400)}
    assert min(durations) == 30 and max(durations) == 90


def test_labeler_uses_closed_regions():
    inst = ProblemInstance.from_json(RULES_EXAMPLE)
    inst.obstacles.append(type(inst.goals[0])("obstacle_0", Polytope.box([0, 0], [1, 1])))
    lab = Labeler(inst)
    assert lab.labels(np.array([1.0, 1.0, 0, 0])) == ["obstacle_0"]  # on the boundary: inside
    assert lab.labels(np.array([7.0, 3.0, 0, 0])) == ["goal_0"]
    assert lab.labels(np.array([5.0, 5.0, 0, 0])) == []


def test_pull_inside_clips_boxes_and_scales_general_polytopes():
    box = Polytope.box([-1, -1], [1, 1])
    assert box.pull_inside(np.array([3.0, -0.5])).tolist() == [1.0, -0.5]
    diamond = Polytope(np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]]), np.ones(4))
    u = diamond.pull_inside(np.array([2.0, 0.0]))
    assert diamond.contains(u) and np.allclose(u, [1.0, 0.0])
