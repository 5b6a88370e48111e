"""The realizability oracle: brute force on small grids, hard cases, witnesses that fly,
deadlines, general polytopes, the reference's fixture, and speed on the default config."""

from __future__ import annotations

import itertools
import json
import time
from collections import deque

import numpy as np
import pytest

from fmrc.domains.integrator_chains.checker import check_motion
from fmrc.domains.integrator_chains.dynamics import Chain
from fmrc.domains.integrator_chains.generator import generate_instance, trial_rng
from fmrc.domains.integrator_chains.hardcases import REALIZABLE_KINDS, UNREALIZABLE_KINDS, generate_known, hard_case
from fmrc.domains.integrator_chains.instance import ProblemInstance, Region, TrialsConfig
from fmrc.domains.integrator_chains.oracle import (
    DEADLINE_TOO_SHORT,
    GOAL_DISCONNECTED,
    GOAL_IN_OBSTACLES,
    START_IN_OBSTACLE,
    Realizable,
    Unknown,
    Unrealizable,
    Witness,
    decide,
    is_realizable,
    min_reach_time,
    verify_witness,
    witness_inputs,
)
from fmrc.domains.integrator_chains.polytope import Polytope
from fmrc.domains.integrator_chains.spec import Spec, with_spec
from tests.conftest import fixture_path


def make(y0, goals, obstacles, Y, m=1, period=0.05, U=1.0) -> ProblemInstance:
    n = len(y0)
    x = np.zeros(n * m)
    x[:n] = y0
    return ProblemInstance(x, [Region(f"goal_{i}", Polytope.box(*g)) for i, g in enumerate(goals)],
                           [Region(f"obstacle_{i}", Polytope.box(*o)) for i, o in enumerate(obstacles)],
                           Polytope.box(*Y), Polytope.box(-U * np.ones(n), U * np.ones(n)), period)


# -- brute force -----------------------------------------------------------------------
def brute_force(y0, goals, obstacles, Y) -> bool:
    """BFS over the lattice of spacing 1/4 (integer boxes: every cell has a lattice centre and
    every lattice edge lies in one cell, so its midpoint decides it)."""
    lo, hi = np.asarray(Y[0], float), np.asarray(Y[1], float)
    n = lo.size

    def free(p):
        if np.any(p < lo) or np.any(p > hi):
            return False
        return not any(np.all(p >= a) and np.all(p <= b) for a, b in obstacles)

    start = tuple(np.round(np.asarray(y0) * 4).astype(int))
    if not free(np.array(start) / 4):
        return False
    seen = {start}
    queue = deque([start])
    while queue:
        p = queue.popleft()
        for j, d in itertools.product(range(n), (-1, 1)):
            q = list(p)
            q[j] += d
            q = tuple(q)
            if q in seen:
                continue
            if free(np.array(q) / 4) and free((np.array(p) + np.array(q)) / 8):
                seen.add(q)
                queue.append(q)
    pts = np.array(sorted(seen)) / 4
    return all(np.any(np.all((pts >= np.asarray(a)) & (pts <= np.asarray(b)), axis=1)) for a, b in goals)


def random_grid_case(rng, n, size=6):
    def rbox(allow_flat=True):
        a = rng.integers(0, size + 1, n)
        b = rng.integers(0, size + 1, n)
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        if not allow_flat:
            hi = np.where(hi == lo, np.minimum(lo + 1, size), hi)
            lo = np.where(hi == lo, hi - 1, lo)
        return lo.astype(float), hi.astype(float)

    Y = (np.zeros(n), np.full(n, float(size)))
    obstacles = [rbox(False) for _ in range(int(rng.integers(1, 5 if n == 2 else 3)))]
    goals = [rbox() for _ in range(int(rng.integers(1, 4)))]
    y0 = rng.integers(0, 2 * size + 1, n) / 2.0  # on faces and corners too
    return y0, goals, obstacles, Y


@pytest.mark.long
@pytest.mark.parametrize("n,count", [(1, 300), (2, 300)])
def test_oracle_equals_brute_force_on_integer_grids(n, count):
    rng = np.random.default_rng(100 + n)
    outcomes = set()
    for _ in range(count):
        y0, goals, obstacles, Y = random_grid_case(rng, n)
        inst = make(y0, goals, obstacles, Y)
        answer = decide(inst)
        expected = brute_force(y0, goals, obstacles, Y)
        assert is_realizable(answer) is expected, (y0.tolist(), goals, obstacles, answer)
        if isinstance(answer, Realizable):
            assert verify_witness(inst, answer.witness)
        outcomes.add(answer.reason.kind if isinstance(answer, Unrealizable) else "realizable")
    assert {"realizable", START_IN_OBSTACLE, GOAL_IN_OBSTACLES} <= outcomes
    if n == 2:
        assert GOAL_DISCONNECTED in outcomes


def test_touching_boxes_block_and_a_slit_passes():
    Y = ([0.0, 0.0], [4.0, 4.0])
    wall = [([2.0, 0.0], [2.5, 2.0]), ([2.0, 2.0], [2.5, 4.0])]  # meet along y = 2
    assert isinstance(decide(make([1.0, 1.0], [([3, 3], [4, 4])], wall, Y)), Unrealizable)
    slit = [([2.0, 0.0], [2.5, 2.0]), ([2.0, 2.0 + 1e-6], [2.5, 4.0])]
    answer = decide(make([1.0, 1.0], [([3, 3], [4, 4])], slit, Y))
    assert isinstance(answer, Realizable)
    # corners touching diagonally do not enclose anything
    corners = [([1.0, 1.0], [2.0, 2.0]), ([2.0, 2.0], [3.0, 3.0])]
    assert isinstance(decide(make([0.5, 3.5], [([2.5, 0.5], [3.5, 1.5])], corners, Y)), Realizable)


def test_flat_goal_on_the_boundary_of_Y_is_reachable_and_one_inside_a_face_is_not():
    Y = ([0.0, 0.0], [4.0, 4.0])
    on_edge = decide(make([1.0, 1.0], [([4.0, 1.0], [5.0, 2.0])], [], Y))  # meets Y only on x = 4
    assert isinstance(on_edge, Realizable) and verify_witness(make([1.0, 1.0], [([4.0, 1.0], [5.0, 2.0])], [], Y),
                                                              on_edge.witness)
    flat_in_obstacle_face = make([1.0, 1.0], [([3.0, 1.0], [3.0, 2.0])], [([3.0, 0.0], [3.5, 4.0])], Y)
    assert decide(flat_in_obstacle_face).reason.kind == GOAL_IN_OBSTACLES


# -- hard cases ---------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", UNREALIZABLE_KINDS + ("gapped_wall",))
def test_hard_cases_are_classified_correctly(kind):
    conf = TrialsConfig(number_goals_bounds=(1, 10), number_obstacles_bounds=(0, 4))
    rng = np.random.default_rng(hash(kind) % 2**32)
    for _ in range(40):
        known = hard_case(kind, conf, rng)
        answer = decide(known.instance)
        assert is_realizable(answer) is known.realizable, (kind, answer, known.instance.to_json())
        if known.realizable:
            assert verify_witness(known.instance, answer.witness)


def test_generate_known_hits_the_ratio_and_the_oracle_agrees():
    conf = TrialsConfig()
    rng = np.random.default_rng(5)
    draws = [generate_known(conf, rng, unrealizable_ratio=0.3) for _ in range(200)]
    ratio = np.mean([not d.realizable for d in draws])
    assert 0.2 < ratio < 0.4
    assert {d.kind for d in draws} <= set(UNREALIZABLE_KINDS) | set(REALIZABLE_KINDS)
    for d in draws:
        assert is_realizable(decide(d.instance)) is d.realizable


# -- witnesses ------------------------------------------------------------------------------------
def test_flying_the_witness_satisfies_the_spec_exactly_for_m_up_to_4():
    conf = TrialsConfig(output_dim_bounds=(1, 3), number_integrators_bounds=(1, 4))
    flown = 0
    for k in range(40):
        inst = generate_instance(conf, trial_rng(11, k))
        answer = decide(inst)
        if not isinstance(answer, Realizable):
            continue
        inputs = witness_inputs(inst, answer.witness, laps=2)
        if len(inputs) > 60000:
            continue
        chain = Chain(inst.n, inst.m, inst.period)
        x, states = inst.Xinit.copy(), []
        for u in inputs:
            x = chain.step(x, u)
            states.append(x)
        check = check_motion(inst, decision=0.0, times=inst.period * np.arange(1, len(inputs) + 1),
                             inputs=inputs, states=np.array(states).reshape(len(inputs), -1))
        assert check.satisfied, check.violations[:3]
        assert check.cycles.count >= 1
        flown += 1
    assert flown >= 15


def test_verify_witness_rejects_a_segment_through_an_obstacle():
    inst = make([0.0, 0.0], [([3, -1], [4, 1])], [([1, -1], [2, 1])], ([-5, -5], [5, 5]))
    bad = Witness([[0.0, 0.0], [3.5, 0.0], [3.5, 0.0]], [("goal_0", 1), ("goal_0", 2)], 1)
    assert not verify_witness(inst, bad)
    answer = decide(inst)
    assert isinstance(answer, Realizable) and verify_witness(inst, answer.witness)
    assert len(answer.witness.waypoints) > 3  # it had to go around


# -- dynamics and deadlines -------------------------------------------------------------------------
def test_nonzero_initial_velocity_is_unknown_unless_unrealizable():
    inst = make([0.0], [([3.0], [4.0])], [], ([-5.0], [5.0]), m=2)
    inst.Xinit[1] = 0.5
    assert isinstance(decide(inst), Unknown)
    inst = make([0.0], [([3.0], [4.0])], [([1.0], [2.0])], ([-5.0], [5.0]), m=2)
    inst.Xinit[1] = 0.5
    assert decide(inst).reason.kind == GOAL_DISCONNECTED


def test_form_8_deadlines():
    inst = make([0.0, 0.0], [([2.0, -1.0], [3.0, 1.0])], [], ([-5, -5], [5, 5]), m=2, period=0.01)
    # from rest with |u| <= 1 and m = 2 reaching x = 2 takes at least sqrt(2·2/1) = 2 s
    assert min_reach_time(inst, inst.goals[0].poly) == pytest.approx(2.0)
    tight = decide(with_spec(inst, Spec(8, {"goal_0": 1.9})))
    assert isinstance(tight, Unrealizable) and tight.reason.kind == DEADLINE_TOO_SHORT
    assert tight.reason.value == pytest.approx(2.0)
    loose = decide(with_spec(inst, Spec(8, {"goal_0": 30.0})))
    assert isinstance(loose, Realizable) and loose.witness.slack > 0
    between = decide(with_spec(inst, Spec(8, {"goal_0": 2.05})))  # above the bound, below the tour
    assert isinstance(between, Unknown)


# -- general polytopes --------------------------------------------------------------------------------
def test_general_polytope_obstacles():
    diamond = Polytope(np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]], float), np.array([1, 1, 1, 1], float))
    Y = Polytope.box([-5, -5], [5, 5])

    def inst(y0, goal_lo, goal_hi):
        return ProblemInstance(np.array(y0, float), [Region("goal_0", Polytope.box(goal_lo, goal_hi))],
                               [Region("obstacle_0", diamond)], Y, Polytope.box([-1, -1], [1, 1]), 0.05)

    assert decide(inst([0.2, 0.2], [3, 3], [4, 4])).reason.kind == START_IN_OBSTACLE
    clear = decide(inst([-3.0, 3.0], [3, 3], [4, 4]))
    assert isinstance(clear, Realizable) and clear.method == "direct polyline"
    assert isinstance(decide(inst([-3.0, 0.0], [3, -0.5], [4, 0.5])), Unknown)  # the diamond is in the way
    covered = ProblemInstance(np.array([-3.0, 3.0]), [Region("goal_0", Polytope.box([-0.2, -0.2], [0.2, 0.2]))],
                              [Region("obstacle_0", diamond)], Y, None, 0.05)
    assert decide(covered).reason.kind == GOAL_IN_OBSTACLES


def test_answers_do_not_depend_on_how_the_rows_are_scaled():
    """Issue 7 item 7: every generated instance, its rows scaled by factors in [1e-3, 1e3], gets
    the same answer, and a witness of the scaled instance is a witness of the original."""
    from tests.integrator_chains.test_checker import _rescaled

    conf = TrialsConfig()
    rng = np.random.default_rng(3)
    for k in range(40):
        inst = generate_instance(conf, trial_rng(9, k))
        a, b = decide(inst), decide(_rescaled(inst, rng))
        assert type(a) is type(b), (k, a, b)
        if isinstance(b, Realizable):
            assert verify_witness(inst, b.witness)
        if isinstance(a, Unrealizable):
            assert a.reason.kind == b.reason.kind
    # near the tolerance, where a tolerance in row units used to decide: a start 0.5e-9 from an
    # obstacle's face (inside the closed set), and a slab goal 1.5e-9 "thick" the wrong way round
    # (empty as written, visitable with the slack of 1e-9 on each face, as the checker judges)
    h = np.array([[1.0, 1.0], [-1.0, -1.0]]) / np.sqrt(2)
    for factor in (1.0, 1e3, 1e-3):
        start = make([0.0, 0.0], [([2, 2], [3, 3])], [([0.5e-9, -1], [1, 1])], ([-5, -5], [5, 5]))
        start = ProblemInstance(start.Xinit, start.goals,
                                [Region("obstacle_0", Polytope(start.obstacles[0].poly.H * factor,
                                                               start.obstacles[0].poly.K * factor))],
                                start.Y, start.U, start.period)
        assert decide(start).reason.kind == START_IN_OBSTACLE
        slab = ProblemInstance(np.zeros(2), [Region("goal_0", Polytope(h * factor, np.array([0.0, -1.5e-9]) * factor))],
                               [], Polytope.box([-5, -5], [5, 5]), Polytope.box([-1, -1], [1, 1]), 0.05)
        answer = decide(slab)  # never "goal_empty" (a tolerance of 1e-12 at rows x1000 said so)
        assert not isinstance(answer, Unrealizable), (factor, answer)
        if isinstance(answer, Realizable):
            assert verify_witness(slab, answer.witness)


# -- the reference's run and speed ---------------------------------------------------------------------------
def test_reference_fixture_realizability():
    data = json.loads(fixture_path("integrator_chains-results-reference-run.json").read_text())
    answers = [decide(ProblemInstance.from_json(t["problem_instance"])) for t in data["trials"]]
    assert answers[0].reason.kind == START_IN_OBSTACLE and answers[0].reason.region == "obstacle_0"
    assert isinstance(answers[1], Realizable)
    assert answers[2].reason.kind == START_IN_OBSTACLE  # its "unrealizable" was right
    assert isinstance(answers[3], Realizable)  # its "unrealizable" was wrong


def test_default_configuration_is_always_decided_and_fast():
    conf = TrialsConfig(number_goals_bounds=(1, 10), number_obstacles_bounds=(0, 4))
    times = []
    for k in range(300):
        inst = generate_instance(conf, trial_rng(3, k))
        # this thread's CPU time: the oracle's own cost, not the waits of a machine busy with other tests
        t = time.thread_time()
        answer = decide(inst)
        times.append(time.thread_time() - t)
        assert not isinstance(answer, Unknown), answer
    assert np.percentile(times, 95) < 0.05
