"""The exact checker: between-sample events, start violations, visits, cycles, deadlines,
the reference's fixture, and agreement with independent monitors (rtamt's dense-time
STL monitor when installed, a hand-written dense monitor always)."""

from __future__ import annotations

import json
import math
from math import factorial

import numpy as np
import pytest

from fmrc.domains.integrator_chains.checker import (
    DEADLINE,
    GOAL_NEVER_REACHED,
    INPUT_OUTSIDE_U,
    MALFORMED,
    OBSTACLE,
    OUTSIDE_Y,
    START_IN_OBSTACLE,
    check_motion,
    check_results,
    check_trial,
    goal_cycles,
)
from fmrc.domains.integrator_chains.dynamics import Chain
from fmrc.domains.integrator_chains.instance import ProblemInstance, Region
from fmrc.domains.integrator_chains.labeler import Labeler
from fmrc.domains.integrator_chains.polytope import Polytope
from fmrc.domains.integrator_chains.spec import Spec, with_spec
from tests.conftest import fixture_path

START = (1000, 500_000_000)


def box(lo, hi) -> Polytope:
    return Polytope.box(np.atleast_1d(np.asarray(lo, float)), np.atleast_1d(np.asarray(hi, float)))


def instance(xinit, goals=(), obstacles=(), Y=None, U=None, period=0.1) -> ProblemInstance:
    return ProblemInstance(np.asarray(xinit, float), [Region(f"goal_{i}", g) for i, g in enumerate(goals)],
                           [Region(f"obstacle_{i}", o) for i, o in enumerate(obstacles)], Y, U, period)


def simulate(inst: ProblemInstance, inputs: np.ndarray) -> np.ndarray:
    chain = Chain(inst.n, inst.m, inst.period)
    x = inst.Xinit.copy()
    out = []
    for u in inputs:
        x = chain.step(x, np.asarray(u, float))
        out.append(x)
    return np.array(out).reshape(len(inputs), inst.n * inst.m)


def make_trial(inst: ProblemInstance, inputs, decision: float = 0.5, realizable: bool = True) -> dict:
    inputs = np.asarray(inputs, float).reshape(-1, inst.n)
    states = simulate(inst, inputs)
    start_ns = START[0] * 10**9 + START[1]
    dec_ns = start_ns + round(decision * 1e9)
    rows = []
    for k, (u, x) in enumerate(zip(inputs, states)):
        ns = dec_ns + round((k + 1) * inst.period * 1e9)
        rows.append([ns // 10**9, ns % 10**9, *u.tolist(), *x.tolist()])
    trial = {"duration": 30, "start_time": list(START), "problem_instance": inst.to_json(),
             "decision_time": [dec_ns // 10**9, dec_ns % 10**9], "realizable": realizable}
    if realizable:
        trial["trajectory"] = rows
    return trial


# -- between samples --------------------------------------------------------------
def test_thin_obstacle_crossed_between_samples_is_caught_and_sampling_misses_it():
    # m = 2, y0 = 0, v0 = 1: samples at 0.1, 0.2, ...; obstacle [0.13, 0.17] lies between two samples
    inst = instance([0.0, 1.0], goals=[box(0.9, 1.0)], obstacles=[box(0.13, 0.17)], Y=box(-5, 5),
                    U=box(-1, 1))
    trial = make_trial(inst, np.zeros((12, 1)))
    sampled = [Labeler(inst).labels(np.array(r[3:])) for r in trial["trajectory"]]
    assert not any("obstacle_0" in labels for labels in sampled)  # the reference's view: clean
    check = check_trial(trial)
    hits = [v for v in check.violations if v.kind == OBSTACLE]
    assert len(hits) == 1 and hits[0].region == "obstacle_0"
    # entry at y = 0.13 is t = decision + 0.13 exactly (unit speed)
    assert hits[0].time == pytest.approx(0.5 + 0.13, abs=1e-8)
    assert hits[0].end == pytest.approx(0.5 + 0.17, abs=1e-8)
    assert hits[0].value == pytest.approx(0.02, abs=1e-3)  # half-width: deepest point
    assert not check.safe and not check.satisfied


def test_parabola_grazes_corner_between_samples():
    # 2-D, m = 2: x moves at unit speed, y accelerates; the curve cuts the obstacle's corner
    inst = instance([0.0, 0.0, 1.0, 0.0], goals=[box([2, -1], [3, 3])],
                    obstacles=[box([0.6, 0.02], [0.7, 1.0])], Y=box([-5, -5], [5, 5]), U=box([-1, -1], [1, 1]),
                    period=0.5)
    trial = make_trial(inst, [[0.0, 0.2]] * 6)
    samples = np.array([r[4:6] for r in trial["trajectory"]])
    assert not any(inst.obstacles[0].poly.contains(p) for p in samples)
    check = check_trial(trial)
    hit = [v for v in check.violations if v.kind == OBSTACLE]
    assert hit, check.violations
    # y(s) = 0.1 s^2 reaches 0.02 at s = sqrt(0.2) ≈ 0.447 < 0.6 (x = s): inside for x in [0.6, 0.7]
    assert hit[0].time == pytest.approx(0.5 + 0.6, abs=1e-8)
    assert hit[0].end == pytest.approx(0.5 + 0.7, abs=1e-8)
    assert check.goals[0].first_visit == pytest.approx(0.5 + 2.0, abs=1e-8)


def test_leaving_Y_between_samples_and_inputs_outside_U():
    # m = 2 from rest with a strong input then braking: the peak overshoots Y between samples
    inst = instance([0.0, 0.0], goals=[box(0.0, 0.1)], Y=box(-1, 1), U=box(-1, 1), period=1.0)
    # u = +1.5 for 1 s, then -1.5 for 1 s: y(2) = 1.5, v(2) = 0 (both samples: y(1) = 0.75, y(2) = 1.5)
    # then -1.5 for 1s, +1.5 for 1s: back to 0 at rest
    trial = make_trial(inst, [[1.5], [-1.5], [-1.5], [1.5]], decision=0.0)
    check = check_trial(trial)
    kinds = [v.kind for v in check.violations]
    assert kinds.count(INPUT_OUTSIDE_U) == 1  # four consecutive steps merged
    u = next(v for v in check.violations if v.kind == INPUT_OUTSIDE_U)
    assert u.count == 4 and u.value == pytest.approx(0.5) and u.time == 0.0 and u.end == pytest.approx(4.0)
    y = [v for v in check.violations if v.kind == OUTSIDE_Y]
    assert len(y) == 1
    # y(1 + s) = 0.75 + 1.5 s - 0.75 s^2 = 1 at s = 1 - sqrt(2/3); symmetric about t = 2
    assert y[0].time == pytest.approx(2 - math.sqrt(2 / 3), abs=1e-8)
    assert y[0].end == pytest.approx(2 + math.sqrt(2 / 3), abs=1e-8)
    assert y[0].value == pytest.approx(0.5, abs=1e-2)


def test_touching_a_closed_obstacle_is_a_collision():
    # m = 2, rest at 0, brake exactly at the obstacle face y = 1: touches it at one instant
    inst = instance([0.0, 0.0], goals=[box(-0.1, 0.1)], obstacles=[box(1.0, 2.0)], Y=box(-5, 5), period=1.0)
    trial = make_trial(inst, [[1.0], [-1.0], [-1.0], [1.0]], decision=0.0)
    hits = [v for v in check_trial(trial).violations if v.kind == OBSTACLE]
    # a quadratic touch, widened by the 1e-9 tolerance to about 2·sqrt(2e-9) s
    assert len(hits) == 1 and hits[0].time == pytest.approx(2.0, abs=1e-4)
    assert hits[0].end == pytest.approx(2.0, abs=1e-4)


# -- start, visits, cycles, deadlines ------------------------------------------------------
def test_start_inside_obstacle_is_reported_at_the_start_even_without_a_decision():
    inst = instance([0.5], goals=[box(3, 4)], obstacles=[box(0, 1)], Y=box(-5, 5))
    trial = make_trial(inst, [], realizable=True)
    del trial["decision_time"], trial["realizable"], trial["trajectory"]
    check = check_trial(trial)
    assert not check.answered and check.horizon == 30.0
    assert [v.kind for v in check.violations] == [START_IN_OBSTACLE]
    assert check.violations[0].time == 0.0 and check.violations[0].end == 30.0


def test_unrealizable_declaration_has_no_trajectory_and_no_goal_failure():
    inst = instance([0.0, 0.0], goals=[box(3, 4)], Y=box(-5, 5))
    check = check_trial(make_trial(inst, [], realizable=False))
    assert check.answered and check.realizable is False and check.violations == []
    assert not check.satisfied and check.horizon == pytest.approx(0.5)


def test_every_visit_and_cycles_of_an_oscillation():
    # m = 1, period 1: y goes 0 -> 3 -> 0 -> 3 -> 0 at unit speed; goals [2.5, 3] and [-0.2, 0.2]
    inst = instance([0.0], goals=[box(2.5, 3.0), box(-0.2, 0.2)], Y=box(-5, 5), U=box(-1, 1), period=1.0)
    u = [1, 1, 1, -1, -1, -1, 1, 1, 1, -1, -1, -1]
    check = check_trial(make_trial(inst, np.array(u, float), decision=0.0))
    g0, g1 = check.goals
    assert np.allclose(g0.visits, [(2.5, 3.5), (8.5, 9.5)])
    assert np.allclose(g1.visits, [(0.0, 0.2), (5.8, 6.2), (11.8, 12.0)])
    # cycle 1: g1 at 0, g0 at 2.5 -> ends 2.5; cycle 2: g1 entered 5.8, g0 8.5 -> ends 8.5;
    # cycle 3 would need g0 again
    assert check.cycles.count == 2 and check.cycles.ends == pytest.approx([2.5, 8.5])
    assert check.cycles.shortest == pytest.approx(2.5) and check.cycles.longest == pytest.approx(6.0)
    assert check.satisfied


def test_goal_cycles_ignores_presence_without_reentry():
    assert goal_cycles([[(0.0, 100.0)], [(1.0, 2.0), (3.0, 4.0)]]).count == 1
    assert goal_cycles([[(1.0, 2.0)], []]).count == 0


def test_goal_never_reached_and_deadlines_of_form_8():
    inst = instance([0.0], goals=[box(2.0, 3.0), box(-3.0, -2.0), box(9, 9.5)], Y=box(-10, 10), U=box(-1, 1),
                    period=1.0)
    spec = Spec(8, {"goal_0": 2.0, "goal_1": 100.0}, counter_init=1.0, counter_rate=2.0)
    inst = with_spec(inst, spec)
    # goal_0 reached at t = 2 (deadline 1 + 2/2 = 2: met exactly); goal_1 never (deadline beyond the end)
    check = check_trial(make_trial(inst, [[1.0], [1.0], [0.0]], decision=0.0))
    by = {g.label: g for g in check.goals}
    assert by["goal_0"].deadline == pytest.approx(2.0) and by["goal_0"].deadline_met is True
    assert by["goal_1"].deadline_met is None  # pending: the horizon ended before its deadline
    # issue 7 item 5: a goal never visited is a violation whatever the form, its deadline pending or not
    assert [(v.kind, v.region) for v in check.violations] == [(GOAL_NEVER_REACHED, "goal_1"),
                                                              (GOAL_NEVER_REACHED, "goal_2")]
    late = with_spec(inst, Spec(8, {"goal_0": 1.0}, counter_init=0.0, counter_rate=1.0))
    check = check_trial(make_trial(late, [[1.0], [1.0], [0.0]], decision=0.0))
    miss = [v for v in check.violations if v.kind == DEADLINE]
    assert len(miss) == 1 and miss[0].time == pytest.approx(1.0) and miss[0].value == pytest.approx(1.0)


def test_malformed_rows_are_reported_not_raised():
    inst = instance([0.0], goals=[box(2, 3)], Y=box(-5, 5))
    trial = make_trial(inst, [[1.0], [1.0], [1.0]])
    trial["trajectory"][1] = trial["trajectory"][1][:-1]
    check = check_trial(trial)
    # issue 7 item 8: the malformed row is left out, the check goes on (rows 0 and 2), the trial is invalid
    assert MALFORMED in check.kinds() and check.rows == 2 and not check.valid and not check.satisfied


# -- the reference's own results file ---------------------------------------------------------
def test_reference_fixture():
    data = json.loads(fixture_path("integrator_chains-results-reference-run.json").read_text())
    checks = check_results(data)
    assert len(checks) == 4
    t0 = checks[0]
    first = t0.violations[0]
    assert first.kind == START_IN_OBSTACLE and first.region == "obstacle_0" and first.time == 0.0
    assert INPUT_OUTSIDE_U in t0.kinds()  # its first input is 4.57712 with U = [-1, 1]
    assert t0.max_state_mismatch > 1e-4  # forward Euler is not the exact ZOH
    assert t0.violations_json()[0]["time"] == data["trials"][0]["start_time"]
    assert checks[1].goals_missed == ["goal_2", "goal_3"] and not checks[1].satisfied
    for c in checks[2:]:  # declared unrealizable: no trajectory, no crash
        assert c.realizable is False and c.rows == 0
    assert checks[2].violations[0].kind == START_IN_OBSTACLE


# -- independent monitors on random trajectories -------------------------------------------
def _random_case(rng: np.random.Generator):
    n = int(rng.integers(1, 3))
    m = int(rng.integers(1, 4))
    period = float(rng.uniform(0.05, 0.3))
    ylo, yhi = -np.full(n, 3.0), np.full(n, 3.0)

    def rbox(scale=1.0):
        c = rng.uniform(-2, 2, n)
        w = rng.uniform(0.05, 1.0, n) * scale
        return Polytope.box(c - w, c + w)

    xinit = np.zeros(n * m)
    xinit[:n] = rng.uniform(-1, 1, n)
    if m > 1:
        xinit[n:2 * n] = rng.uniform(-1, 1, n)
    inst = instance(xinit, goals=[rbox() for _ in range(2)], obstacles=[rbox(0.6) for _ in range(2)],
                    Y=Polytope.box(ylo, yhi), U=Polytope.box(-np.ones(n), np.ones(n)), period=period)
    steps = int(rng.integers(10, 30))
    inputs = rng.uniform(-1.3, 1.3, (steps, n)) * (2.0 ** (m - 1))
    return inst, inputs


def _dense_output(inst: ProblemInstance, inputs: np.ndarray, per_step: int):
    """Independent resampling: Taylor expansion of the chain per step, written out here."""
    n, m, h = inst.n, inst.m, inst.period
    x = inst.Xinit.reshape(m, n).copy()
    ts, ys = [], []
    s = np.linspace(0, h, per_step, endpoint=False)[:, None]
    for k, u in enumerate(inputs):
        ys.extend(sum(x[i] * s**i / factorial(i) for i in range(m)) + u * s**m / factorial(m))
        ts.extend(k * h + s[:, 0])
        x = np.array([sum(x[j] * h ** (j - i) / factorial(j - i) for j in range(i, m))
                      + u * h ** (m - i) / factorial(m - i) for i in range(m)])
    ts.append(len(inputs) * h)
    ys.append(x[0])
    return np.array(ts), np.array(ys)


def _slack(poly: Polytope, ys: np.ndarray) -> np.ndarray:
    """min over faces of (k - h·y): >= 0 inside."""
    return (poly.K[None, :] - ys @ poly.H.T).min(axis=1)


@pytest.mark.long
def test_checker_agrees_with_dense_hand_monitor_on_many_random_trajectories():
    rng = np.random.default_rng(20160101)
    compared = decided_between_samples = 0
    for _ in range(300):
        inst, inputs = _random_case(rng)
        check = check_motion(inst, decision=0.0, times=inst.period * np.arange(1, len(inputs) + 1),
                             inputs=inputs, states=simulate(inst, inputs))
        ts, ys = _dense_output(inst, inputs, 400)
        sample_idx = np.arange(0, len(ts), 400)
        for r in inst.obstacles:
            s = _slack(r.poly, ys)
            margin = 5e-4
            if abs(s.max()) < margin:
                continue  # grazing within the resampling error: no verdict
            dense = bool(s.max() > 0)
            exact = any(v.region == r.label for v in check.violations if v.kind in (OBSTACLE, START_IN_OBSTACLE))
            assert exact == dense, (r.label, s.max())
            compared += 1
            decided_between_samples += dense and not bool(s[sample_idx].max() >= 0)
        for g in check.goals:
            poly = next(r.poly for r in inst.goals if r.label == g.label)
            s = _slack(poly, ys)
            if abs(s.max()) < 5e-4:
                continue
            assert (g.first_visit is not None) == bool(s.max() > 0)
            if g.first_visit is not None:
                first_dense = ts[np.argmax(s >= 0)]
                assert first_dense - inst.period / 400 - 1e-9 <= g.first_visit <= first_dense + 1e-9
            compared += 1
    assert compared > 800
    assert decided_between_samples > 5  # the random set does exercise between-sample entries


def _rescaled(inst: ProblemInstance, rng: np.random.Generator) -> ProblemInstance:
    """The same sets with every row of every polytope multiplied by its own factor in [1e-3, 1e3]."""
    def sc(p: Polytope | None) -> Polytope | None:
        if p is None:
            return None
        f = 10.0 ** rng.uniform(-3, 3, p.H.shape[0])
        return Polytope(p.H * f[:, None], p.K * f)
    return ProblemInstance(inst.Xinit, [Region(r.label, sc(r.poly)) for r in inst.goals],
                           [Region(r.label, sc(r.poly)) for r in inst.obstacles], sc(inst.Y), sc(inst.U),
                           inst.period)


def test_verdicts_do_not_depend_on_how_the_rows_are_scaled():
    """Issue 7 item 7: the tolerance is in output units (unit rows), so scaled rows change nothing."""
    rng = np.random.default_rng(11)
    for _ in range(60):
        inst, inputs = _random_case(rng)
        # a face within the tolerance of the path: obstacle_0 ends 0.5e-9 short of the last output
        states = simulate(inst, inputs)
        y_end = states[-1, :inst.n]
        lo, hi = y_end - 0.1, y_end + 0.1
        hi[0] = y_end[0] - 0.5e-9
        inst = ProblemInstance(inst.Xinit, inst.goals, [Region("obstacle_0", Polytope.box(lo, hi))]
                               + inst.obstacles[1:], inst.Y, inst.U, inst.period)
        times = inst.period * np.arange(1, len(inputs) + 1)
        base = check_motion(inst, decision=0.0, times=times, inputs=inputs, states=states)
        other = check_motion(_rescaled(inst, rng), decision=0.0, times=times, inputs=inputs, states=states)
        assert [(v.kind, v.region, v.count) for v in base.violations] == \
            [(v.kind, v.region, v.count) for v in other.violations]
        for a, b in zip(base.violations, other.violations):
            assert a.time == pytest.approx(b.time, abs=1e-9)
            assert (a.value is None and b.value is None) or a.value == pytest.approx(b.value, rel=1e-6, abs=1e-12)
        assert [g.first_visit for g in base.goals] == pytest.approx([g.first_visit for g in other.goals], abs=1e-9)
        assert any(v.region == "obstacle_0" for v in base.violations)  # the touch within 1e-9 counts
    labels = Labeler(instance([0.0], goals=[Polytope(np.array([[1e3], [-1e3]]), np.array([1e3, 0.0]))]))
    assert labels.labels(np.array([1.0 + 0.5e-9])) == ["goal_0"] and labels.labels(np.array([1.0 + 2e-9])) == []


def test_checker_agrees_with_rtamt_dense_time_stl():
    rtamt = pytest.importorskip("rtamt")
    rng = np.random.default_rng(7)
    compared = 0
    for case in range(40):
        inst, inputs = _random_case(rng)
        check = check_motion(inst, decision=0.0, times=inst.period * np.arange(1, len(inputs) + 1),
                             inputs=inputs, states=simulate(inst, inputs))
        ts, ys = _dense_output(inst, inputs, 20)
        for r, formula in [(o, "always") for o in inst.obstacles] + [(g, "eventually") for g in inst.goals]:
            spec = rtamt.StlDenseTimeSpecification()
            names = [f"f{i}" for i in range(len(r.poly.K))]
            for v in names:
                spec.declare_var(v, "float")
            inside = " and ".join(f"({v} >= 0)" for v in names)
            spec.spec = f"always(not({inside}))" if formula == "always" else f"eventually({inside})"
            spec.parse()
            slack = r.poly.K[None, :] - ys @ r.poly.H.T
            rob = spec.evaluate(*[[v, [[float(t), float(x)] for t, x in zip(ts, slack[:, i])]]
                                  for i, v in enumerate(names)])[0][1]
            if abs(rob) < 0.02:  # linear interpolation of 20 points per step: no verdict this close
                continue
            if formula == "always":
                exact_ok = not any(v.region == r.label for v in check.violations)
            else:
                exact_ok = next(g for g in check.goals if g.label == r.label).first_visit is not None
            assert exact_ok == (rob > 0), (case, r.label, rob)
            compared += 1
    assert compared >= 100
