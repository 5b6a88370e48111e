"""Integrator chains with process and sensor noise (issue 13): formats, exact integration of a held
disturbance, seeded streams, the robust oracle against a brute-force game, and a noisy session."""

from __future__ import annotations

import json
import subprocess
import sys

import msgspec
import numpy as np
import pytest
from scipy.linalg import expm

from fmrc.config import ConfigError
from fmrc.controllers.integrator_chains.reference import ReferencePolicy
from fmrc.domains.integrator_chains.checker import check_trial
from fmrc.domains.integrator_chains.dynamics import Chain, continuous_matrices
from fmrc.domains.integrator_chains.instance import NoiseFile, ProblemInstance, TrialsConfig, noise_of
from fmrc.domains.integrator_chains.messages import Vector, VectorStamped
from fmrc.domains.integrator_chains.noise import Signal
from fmrc.domains.integrator_chains.oracle import Realizable, Unrealizable, decide
from fmrc.domains.integrator_chains.protocol import STATE
from fmrc.domains.integrator_chains.robust import tube
from fmrc.domains.integrator_chains.runner import DynamaestroCore, TrialDone, generated_source, listed_source
from fmrc.domains.integrator_chains.score import build_report, load_rules, score_trial, wilson_interval
from fmrc.domains.integrator_chains.stat import summary
from fmrc.events import Publish
from fmrc.msgs import Header, Mode

T0 = 1_700_000_000 * 1_000_000_000


def box(lo, hi):
    lo, hi = np.atleast_1d(lo), np.atleast_1d(hi)
    H = []
    K = []
    for j in range(lo.size):
        e = [0.0] * lo.size
        H.append([-v for v in (e[:j] + [1.0] + e[j + 1:])])
        K.append(-float(lo[j]))
        H.append(e[:j] + [1.0] + e[j + 1:])
        K.append(float(hi[j]))
    return {"H": H, "K": K}


def instance_1d(x0, goal, obstacle, r_xi, r_eta=0.0, period=0.1, signal="random", m=1) -> dict:
    d = {"version": 0, "Xinit": [x0] + [0.0] * (m - 1), "goals": [{"label": "goal_0", **box(*goal)}],
         "obstacles": [] if obstacle is None else [{"label": "obstacle_0", **box(*obstacle)}],
         "Y": box(-1.0, 1.0), "U": box(-1.0, 1.0), "period": period,
         "noise": {"process": {"kind": "bounded", **box(-r_xi, r_xi), "signal": signal},
                   "sensor": {"kind": "bounded", **box([-r_eta] * m, [r_eta] * m), "signal": signal}}}
    return d


# -- formats ------------------------------------------------------------------------------
def test_noise_keys_are_optional_version_0_keys_and_bad_ones_are_refused():
    plain = instance_1d(0.0, (0.5, 0.6), None, 0.01)
    del plain["noise"]
    assert noise_of(ProblemInstance.from_json(plain)) is None  # the reference's format still loads
    noisy = instance_1d(0.0, (0.5, 0.6), None, 0.01)
    inst = ProblemInstance.from_json(noisy)
    assert inst.to_json()["version"] == 0 and noise_of(inst) is not None
    # a version-0 reader that ignores unknown keys reads the same instance
    bare = {k: v for k, v in inst.to_json().items() if k != "noise"}
    assert ProblemInstance.from_json(bare).to_json() == bare
    for bad, where in (({"process": {"kind": "gaussian", "cov": [[1.0, 0.0], [0.0, 1.0]]}}, "noise.process.cov"),
                       ({"process": {"kind": "gaussian", "cov": [[-1.0]]}}, "positive semidefinite"),
                       ({"sensor": {"kind": "bounded", "H": [[1.0, 0.0]], "K": [1.0]}}, "noise.sensor"),
                       ({"process": {"kind": "bounded", "H": [[1.0]], "K": [1.0]}}, "bounded polytope"),
                       ({"process": {"kind": "laplace"}}, "kind")):
        with pytest.raises(ConfigError, match=where):
            ProblemInstance.from_json({**noisy, "noise": bad})
    with pytest.raises(ConfigError, match="radius_bounds"):
        TrialsConfig.from_json({"process_noise": {"kind": "bounded", "radius_bounds": [0.2, 0.1]}})
    assert NoiseFile().active is False


# -- dynamics ---------------------------------------------------------------------------------
@pytest.mark.parametrize("n,m", [(1, 1), (2, 2), (2, 3), (3, 4)])
def test_held_disturbance_is_integrated_exactly_like_expm_of_the_augmented_matrix(n, m):
    rng = np.random.default_rng([n, m])
    A, B = continuous_matrices(n, m)
    dt = 0.037
    x, u, xi = rng.normal(size=n * m), rng.normal(size=n), rng.normal(size=n)
    # z = (x, u, ξ), u and ξ constant over the period: z' = [[A, B, B], [0, 0, 0], [0, 0, 0]] z
    aug = np.zeros((n * m + 2 * n, n * m + 2 * n))
    aug[:n * m, :n * m] = A
    aug[:n * m, n * m:n * m + n] = B
    aug[:n * m, n * m + n:] = B
    exact = (expm(aug * dt) @ np.concatenate([x, u, xi]))[:n * m]
    assert np.allclose(Chain(n, m, dt).step(x, u + xi), exact, rtol=1e-12, atol=1e-12)


# -- streams -------------------------------------------------------------------------------------
def _play(core: DynamaestroCore, policy) -> dict:
    """Lockstep play of the core's next trial: START, the decision, one answer per state."""
    ok, events = core.handle_mode(Mode.START, T0)
    assert ok
    inst = core.trial.instance
    assert policy.decide(inst)
    stamp = next(e.msg for e in events if isinstance(e, Publish) and e.name == STATE).header.stamp
    events = core.handle_input(VectorStamped(Header(stamp), Vector(policy.act(inst.Xinit.copy()).tolist())), T0 + 1)
    while True:
        events = core.step()
        done = [e for e in events if isinstance(e, TrialDone)]
        if done:
            return done[0].record
        state = next(e.msg for e in events if isinstance(e, Publish) and e.name == STATE)
        u = policy.act(np.asarray(state.v.point))
        core.handle_input(VectorStamped(Header(state.header.stamp), Vector(np.asarray(u).tolist())),
                          state.header.stamp.to_ns())


NOISY_CONF = {"duration_bounds": [4, 4], "output_dim_bounds": [2, 2], "number_integrators_bounds": [2, 2],
              "number_obstacles_bounds": [0, 1], "period_bounds": [0.05, 0.05],
              "process_noise": {"kind": "bounded", "radius_bounds": [0.01, 0.02], "signal": "adversarial"},
              "sensor_noise": {"kind": "gaussian", "std_bounds": [0.0005, 0.001]}}


def _realizable_trial(seed: int) -> tuple[DynamaestroCore, ReferencePolicy]:
    core = DynamaestroCore(generated_source(TrialsConfig.from_json(NOISY_CONF), seed), 1, clock="lockstep")
    return core, ReferencePolicy()


def test_noise_is_reproducible_per_seed_and_recorded():
    seed = next(s for s in range(50) if ReferencePolicy().decide(_realizable_trial(s)[0].trial.instance))
    a, b = (_play(*_realizable_trial(seed)) for _ in range(2))
    assert a["noise_seeds"] == b["noise_seeds"] and set(a["noise_seeds"]) == {"process", "sensor"}
    for key in ("trajectory", "measured", "process_noise"):
        assert list(a[key]) == list(b[key]) and len(a[key])
    assert len(a["measured"]) == len(a["trajectory"]) + 1  # the state published at START too
    rows, meas, xi = (np.array(list(a[k])) for k in ("trajectory", "measured", "process_noise"))
    n = 2
    assert np.all(np.abs(xi[:, 2:]) <= 0.02 + 1e-15)  # within the drawn box
    assert not np.allclose(meas[1:, 2:], rows[:, 2 + n:])  # the controller saw measurements, not the truth
    # the trajectory is the plant's: its rows are exact ZOH successors under u + ξ
    check = check_trial(a)
    assert check.valid and check.safe and check.max_state_mismatch < 1e-9, check.violations
    assert "input_outside_U" not in check.kinds()  # U bounds the commanded input, not u + ξ
    # the recorded seeds regenerate the same sensor stream
    inst = ProblemInstance.from_json(a["problem_instance"])
    sig = Signal(noise_of(inst).sensor, inst.n * inst.m, a["noise_seeds"]["sensor"])
    eta0 = sig.draw(np.zeros(inst.n * inst.m))
    assert np.allclose(meas[0, 2:], inst.Xinit + eta0)
    other = DynamaestroCore(generated_source(TrialsConfig.from_json(NOISY_CONF), seed + 1000), 1)
    assert other.trial.extra["noise_seeds"] != a["noise_seeds"]


def test_signals_stay_in_bounds_and_the_adversary_opposes_the_input():
    inst = ProblemInstance.from_json(instance_1d(0.0, (0.5, 0.6), None, 0.3, signal="adversarial"))
    adv = Signal(noise_of(inst).process, 1, 5)
    assert adv.draw(np.array([0.7]))[0] == pytest.approx(-0.3) and adv.draw(np.array([-0.2]))[0] == pytest.approx(0.3)
    # a triangle (not a box): random draws inside, the adversary at its support point
    tri = {"kind": "bounded", "H": [[-1.0, 0.0], [0.0, -1.0], [1.0, 1.0]], "K": [0.0, 0.0, 1.0], "signal": "random"}
    sig = Signal(msgspec.convert({"process": tri}, NoiseFile).process, 2, 9)
    draws = np.array([sig.draw(np.zeros(2)) for _ in range(500)])
    assert np.all(draws >= -1e-12) and np.all(draws.sum(axis=1) <= 1 + 1e-12) and draws.std() > 0.1
    gauss = Signal(msgspec.convert({"process": {"kind": "gaussian", "cov": [[4e-4, 1e-4], [1e-4, 1e-4]]}},
                                   NoiseFile).process, 2, 3)
    samples = np.array([gauss.draw(np.zeros(2)) for _ in range(20000)])
    assert np.allclose(np.cov(samples.T), [[4e-4, 1e-4], [1e-4, 1e-4]], atol=2e-5)


# -- the robust oracle against a brute-force game ------------------------------------------------------
def brute_force_wins(x0: float, goal: tuple, obstacle: tuple | None, r: float, h: float = 0.1,
                     cells: int = 200, controls: int = 41) -> bool:
    """Does a controller with exact state knowledge win the 1-D single-integrator game x' = u + ξ,
    |u| <= 1, |ξ| <= r held per period, y in Y = [-1, 1] outside the closed obstacle, the goal visited
    infinitely often (continuous time)?  Conservative abstraction (the state is only known to its
    cell, the adversary reaches every cell its interval of successors meets, a move must be safe and
    visit for every point of the cell): a win here is a real winning strategy."""
    edges = np.linspace(-1.0, 1.0, cells + 1)
    lo, hi = edges[:-1], edges[1:]
    us = np.linspace(-1.0, 1.0, controls)
    s_lo = lo[:, None] + h * (us[None, :] - r)
    s_hi = hi[:, None] + h * (us[None, :] + r)
    hull_lo, hull_hi = np.minimum(lo[:, None], s_lo), np.maximum(hi[:, None], s_hi)
    ok = (hull_lo >= -1.0) & (hull_hi <= 1.0)
    if obstacle is not None:
        ok &= (hull_hi < obstacle[0]) | (hull_lo > obstacle[1])
    first = np.clip(np.searchsorted(edges, s_lo, side="right") - 1, 0, cells - 1)
    last = np.clip(np.searchsorted(edges, s_hi, side="left") - 1, 0, cells - 1)
    g0, g1 = goal
    in_goal = ((lo >= g0) & (hi <= g1))[:, None]
    right = (s_lo >= hi[:, None]) & (g1 >= hi[:, None]) & (g0 <= s_lo)  # every path sweeps [hi, s_lo]
    left = (s_hi <= lo[:, None]) & (g0 <= lo[:, None]) & (g1 >= s_hi)
    visit = in_goal | right | left

    def all_in(S: np.ndarray) -> np.ndarray:
        c = np.concatenate([[0], np.cumsum(S)])
        return (c[last + 1] - c[first]) == (last - first + 1)

    Z = np.ones(cells, dtype=bool)
    while True:  # Büchi: νZ. μY. CPre((visit ∧ Z') ∨ Y')
        Y = np.zeros(cells, dtype=bool)
        while True:
            good_z, good_y = all_in(Z), all_in(Y)
            newY = np.any(ok & ((visit & good_z) | good_y), axis=1)
            if np.array_equal(newY, Y):
                break
            Y = newY
        if np.array_equal(Y, Z):
            break
        Z = Y
    start = min(int(np.searchsorted(edges, x0, side="right") - 1), cells - 1)
    return bool(Z[start])


GRID = [(x0, goal, obstacle, r)
        for x0 in (-0.8, 0.0)
        for goal in ((0.5, 0.52), (0.9, 1.0), (-0.25, -0.2))
        for obstacle in (None, (-0.5, -0.3), (0.2, 0.45))
        for r in (0.0, 0.05, 0.3, 0.95)]


def test_robust_verdicts_agree_with_a_brute_force_game_on_a_small_grid():
    tally = {"realizable": 0, "unrealizable": 0, "unknown": 0, "unknown_but_won": 0}
    for x0, goal, obstacle, r in GRID:
        if obstacle is not None and obstacle[0] <= x0 <= obstacle[1]:
            continue
        answer = decide(ProblemInstance.from_json(instance_1d(x0, goal, obstacle, r)))
        won = brute_force_wins(x0, goal, obstacle, r)
        if isinstance(answer, Realizable):
            tally["realizable"] += 1
            assert won, (x0, goal, obstacle, r, answer.method)  # the tube's margin is not looser than the game
        elif isinstance(answer, Unrealizable):
            tally["unrealizable"] += 1
            assert not won, (x0, goal, obstacle, r, answer.reason)  # never wrong
        else:
            tally["unknown"] += 1
            tally["unknown_but_won"] += won
    assert tally["realizable"] >= 15 and tally["unrealizable"] >= 10, tally


def test_gaussian_noise_is_never_proved_realizable_but_topological_reasons_still_hold():
    gauss = {"process": {"kind": "gaussian", "cov": [[1e-8]]}}
    free = {**instance_1d(-0.8, (0.5, 0.6), None, 0.0), "noise": gauss}
    walled = {**instance_1d(-0.8, (0.5, 0.6), (0.0, 0.2), 0.0), "noise": gauss}
    assert isinstance(decide(ProblemInstance.from_json({k: v for k, v in free.items() if k != "noise"})), Realizable)
    assert "Gaussian" in decide(ProblemInstance.from_json(free)).why
    assert decide(ProblemInstance.from_json(walled)).reason.kind == "goal_disconnected"
    policy = ReferencePolicy(stochastic="abstain")
    assert policy.decide(ProblemInstance.from_json(free)) is None
    attempt = ReferencePolicy()
    assert attempt.decide(ProblemInstance.from_json(free)) is True
    assert attempt.tracker.report["guarantee"].startswith("NOT guaranteed")


def test_the_tube_bounds_every_adversarial_and_random_disturbance_between_samples():
    """The proved margin E holds for the tracked motion of a long flight, at a dense set of instants."""
    for m, r_xi, r_eta in ((1, 0.05, 0.002), (2, 0.02, 0.001), (3, 0.01, 0.0005)):
        h = 0.05
        t = next(tt for tt in (tube(m, h, M, np.array([r_xi]), np.full((m, 1), r_eta)) for M in (1, 2, 4, 8, 16))
                 if tt.correction[0] < 1.0)
        K = np.asarray(t.gain)
        chain = Chain(1, m, h / 20)
        rng = np.random.default_rng(m)
        for signal in ("random", "adversarial"):
            e = np.zeros(m)  # nominal at rest: the error is the state
            worst = 0.0
            for k in range(240):
                if k % t.block == 0:
                    eta = rng.uniform(-r_eta, r_eta, m) if signal == "random" else -r_eta * np.sign(e + 1e-30)
                    c = K @ (e + eta)
                xi = rng.uniform(-r_xi, r_xi) if signal == "random" else -r_xi * np.sign(e[0] + 1e-30)
                for _ in range(20):
                    e = chain.step(e, np.array([c[0] if np.ndim(c) else c]) + xi)
                    worst = max(worst, abs(e[0]))
            assert worst <= t.margin[0] * (1 + 1e-9), (m, signal, worst, t.margin)
            assert abs(c) <= t.correction[0] * (1 + 1e-9)


# -- scoring ---------------------------------------------------------------------------------------------
def test_wilson_interval():
    lo, hi = wilson_interval(95, 100)
    assert lo == pytest.approx(0.8882, abs=1e-3) and hi == pytest.approx(0.9785, abs=1e-3)
    assert wilson_interval(0, 0) == (0.0, 1.0) and wilson_interval(10, 10)[1] == pytest.approx(1.0)


# -- a whole noisy trial over the bus --------------------------------------------------------------------
def test_a_noisy_session_over_the_bus_is_judged_on_the_true_output(tmp_path):
    from fmrc.bus import free_tcp_endpoint
    from fmrc.results import load

    inst = instance_1d(-0.5, (0.5, 0.7), None, 0.0, period=0.05, m=2)
    inst["noise"] = {"process": {"kind": "bounded", **box(-0.02, 0.02), "signal": "adversarial"},
                     "sensor": {"kind": "gaussian", "cov": [[1e-6, 0.0], [0.0, 1e-6]]}}
    (tmp_path / "instances.json").write_text(json.dumps([inst]))
    # the decision is due within the trial's duration, in wall time even in lockstep (4 s and then 10 s
    # once ran out in a loaded CI run: no decision, no trajectory; alone it comes 0.05 s after START);
    # 30 s of lockstep trial are 600 steps, a fraction of a second
    (tmp_path / "conf.json").write_text(json.dumps({"version": 0, "duration_bounds": [30, 30]}))
    results = tmp_path / "results.json"
    argv = [sys.executable, "-m", "fmrc", "run", "integrator-chains", "--listen", free_tcp_endpoint(),
            "--instances", str(tmp_path / "instances.json"), "--trialconf", str(tmp_path / "conf.json"),
            "--clock", "lockstep", "--controller", "reference", "--results", str(results), "--seed", "3"]
    subprocess.run(argv, timeout=120, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    trial = load(results)["trials"][0]
    why = {k: trial.get(k) for k in ("end_reason", "rejected_input_counts", "rejected_inputs", "steps", "late_answers")}
    if trial.get("realizable") is not True:  # what the session's processes said, to tell why
        logs = tmp_path / "results.logs"
        why["logs"] = {f.name: f.read_text()[-2000:] for f in sorted(logs.glob("*.log"))} if logs.is_dir() else None
    assert trial.get("realizable") is True and trial["noise_seeds"], why
    assert len(trial["measured"]) == len(trial["trajectory"]) + 1 == len(trial["process_noise"]) + 1
    check = check_trial(trial)
    assert check.valid and check.safe and check.satisfied, check.violations
    outcome = score_trial(trial, load_rules(None))
    assert outcome.noise == "stochastic" and outcome.category == "satisfied"
    row = build_report([outcome], load_rules(None)).controllers[0]
    assert row.satisfaction_under_noise["stochastic"]["attempted"] == 1
    assert "stochastic noise: 1/1 trials declared realizable satisfy the spec = 100.0 %" in summary(load(results), True)
    # the same file under a listed source of the core: the instance keeps its noise
    core = DynamaestroCore(listed_source([ProblemInstance.from_json(inst)], TrialsConfig(), 3), 1)
    assert core.trial.extra["noise_seeds"] == trial["noise_seeds"]
