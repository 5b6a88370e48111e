"""Lasso trajectories (section 9.2): a flown witness proves the spec; every way of cheating fails."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest

from fmrc.domains.integrator_chains.checker import OBSTACLE
from fmrc.domains.integrator_chains.dynamics import Chain
from fmrc.domains.integrator_chains.instance import ProblemInstance, Region
from fmrc.domains.integrator_chains.lasso import (
    Lasso,
    LassoStamped,
    MinimumExecutionTime,
    check_lasso,
    required_duration,
)
from fmrc.domains.integrator_chains.oracle import Realizable, Witness, decide, witness_inputs
from fmrc.domains.integrator_chains.polytope import Polytope
from fmrc.domains.integrator_chains.spec import Spec, with_spec
from fmrc.msgs import Header, Time


def scene(m=2) -> ProblemInstance:
    x = np.zeros(2 * m)
    x[:2] = [-3.0, 0.0]
    return ProblemInstance(x, [Region("goal_0", Polytope.box([2, -1], [3, 1])),
                               Region("goal_1", Polytope.box([-1, 3], [1, 4]))],
                           [Region("obstacle_0", Polytope.box([-0.5, -2], [0.5, 2]))],
                           Polytope.box([-5, -5], [5, 5]), Polytope.box([-1, -1], [1, 1]), 0.05)


def rows_for(inst: ProblemInstance, inputs: np.ndarray, x0: np.ndarray, t0: float) -> list[list[float]]:
    chain = Chain(inst.n, inst.m, inst.period)
    x, out = x0.copy(), []
    for k, u in enumerate(inputs):
        x = chain.step(x, u)
        out.append([t0 + (k + 1) * inst.period, *u.tolist(), *x.tolist()])
    return out


def lasso_from_witness(inst: ProblemInstance, w: Witness, tolerance=1e-6) -> Lasso:
    pre_in = witness_inputs(inst, Witness(w.waypoints[: w.loop_start + 1], [], 0))
    loop_in = witness_inputs(inst, Witness(w.waypoints[w.loop_start:], [], 0))
    prefix = rows_for(inst, pre_in, inst.Xinit, 0.0)
    x_p = np.array(prefix[-1][1 + inst.n:]) if prefix else inst.Xinit
    loop = rows_for(inst, loop_in, x_p, prefix[-1][0] if prefix else 0.0)
    return Lasso(prefix=prefix, loop=loop, tolerance=tolerance)


@pytest.fixture
def good():
    inst = scene()
    answer = decide(inst)
    assert isinstance(answer, Realizable)
    return inst, lasso_from_witness(inst, answer.witness)


def test_flown_witness_lasso_proves_the_spec(good):
    inst, lasso = good
    result = check_lasso(inst, lasso)
    assert result.proves_spec, result
    assert result.closing_error < 1e-9 and sorted(result.loop_goals) == ["goal_0", "goal_1"]


def test_loop_missing_a_goal_does_not_prove(good):
    inst, lasso = good
    # keep only the loop's way from goal_0 back to goal_0 without goal_1: a loop of zero moves is
    # "closed" but visits only where it sits
    x_p = np.array(lasso.prefix[-1][3:])
    still = rows_for(inst, np.zeros((20, 2)), x_p, lasso.prefix[-1][0])
    result = check_lasso(inst, Lasso(prefix=lasso.prefix, loop=still, tolerance=1e-6))
    assert not result.proves_spec and result.loop_goals == ["goal_0"] and not result.problems


def test_tampered_states_open_loops_and_bad_rows_are_rejected(good):
    inst, lasso = good
    fake = [list(r) for r in lasso.loop]
    fake[5][4] += 0.01
    assert any("successors" in p for p in check_lasso(inst, Lasso(prefix=lasso.prefix, loop=fake,
                                                                   tolerance=1e-6)).problems)
    open_loop = Lasso(prefix=lasso.prefix, loop=lasso.loop[:-40], tolerance=1e-6)
    r = check_lasso(inst, open_loop)
    assert not r.proves_spec and any("closes" in p for p in r.problems)
    assert not check_lasso(inst, lasso, max_tolerance=1e-9).proves_spec
    assert check_lasso(inst, Lasso(prefix=[[0.05, 1.0]], loop=lasso.loop, tolerance=1.0)).problems
    assert check_lasso(inst, Lasso(prefix=lasso.prefix, loop=[], tolerance=1.0)).problems


def test_loop_crossing_an_obstacle_between_samples_is_caught():
    inst = scene(m=1)
    inst = ProblemInstance(inst.Xinit, inst.goals[:1], [Region("obstacle_0", Polytope.box([0.0, -2], [0.02, 2]))],
                           inst.Y, None, 0.05)
    # m = 1: straight at speed 100 (U is None) from x = -3 to 2.5 and back: samples jump over the slab
    go = np.tile([[100.0, 0.0]], (11, 1))
    back = -go
    prefix = rows_for(inst, go, inst.Xinit, 0.0)
    loop = rows_for(inst, np.vstack([back, go]), np.array(prefix[-1][3:]), prefix[-1][0])
    xs = np.array([r[3] for r in prefix + loop])
    assert not np.any((xs >= 0.0) & (xs <= 0.02))
    result = check_lasso(inst, Lasso(prefix=prefix, loop=loop, tolerance=1e-6))
    assert not result.proves_spec and any(v.kind == OBSTACLE for v in result.violations)


def test_form_8_deadlines_count_from_the_trial_start(good):
    inst, lasso = good
    result = check_lasso(with_spec(inst, Spec(8, {"goal_0": 1000.0, "goal_1": 1000.0})), lasso, offset=0.5)
    assert result.proves_spec and result.deadlines_met is True
    late = check_lasso(with_spec(inst, Spec(8, {"goal_0": 1.0})), lasso, offset=0.5)
    assert not late.proves_spec and late.deadlines_met is False


def test_messages_round_trip_and_minimum_execution_time():
    msg = LassoStamped(Header(Time(1, 2)), Lasso(prefix=[[0.1, 0.0, 0.0]], loop=[[0.2, 0.0, 0.0]], tolerance=0.01))
    assert msgspec.json.decode(msgspec.json.encode(msg), type=LassoStamped) == msg
    met = MinimumExecutionTime(Header(Time(1, 2)), 120.5)
    assert msgspec.json.decode(msgspec.json.encode(met), type=MinimumExecutionTime) == met
    assert required_duration(40, None) == 40
    assert required_duration(40, 12.0) == 40
    assert required_duration(40, 120.5) == 121
    assert required_duration(40, 120.5, cap=90) == 90
    assert required_duration(40, 120.5, cap=10) == 40
