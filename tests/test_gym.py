"""The Gymnasium environments (fmrc.gym) pass gymnasium's checker, and their rewards and end-of-episode
scores are the scorer's on the record the runner core hands out."""

from __future__ import annotations

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium", reason="gymnasium is not installed (pip install 'fmrc[gym]')")

from gymnasium.utils.env_checker import check_env  # noqa: E402

import fmrc.gym  # noqa: E402,F401  (registers the environments)

SMALL_DUBINS = {"version": 0, "problem_domain": "dubins_traffic",
                "rnd": {"version": 0, "length": 3, "transform": [0, 0, 0], "shape": [2, 3]},
                "e-agents": [{"type": "fmrc/wander", "name": "agent0"}],
                "duration_bounds": [3, 3], "number_goals_bounds": [2, 2]}


def play(env, seed: int, policy) -> tuple[float, dict, int]:
    obs, _ = env.reset(seed=seed)
    total, steps = 0.0, 0
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        assert env.observation_space.contains(obs)
        total, steps = total + reward, steps + 1
        assert not terminated
        if truncated:
            return total, info, steps


@pytest.mark.parametrize("env_id", ["fmrc/IntegratorChains-v0", "fmrc/DubinsTraffic-v0"])
def test_the_environment_passes_gymnasiums_checker(env_id):
    kwargs = {"trialconf": SMALL_DUBINS} if "Dubins" in env_id else {"trialconf": {"duration_bounds": [1, 1]}}
    check_env(gymnasium.make(env_id, **kwargs).unwrapped, skip_render_check=True)


def test_a_dubins_episode_is_one_trial_and_its_return_is_the_scorers_weighted_score():
    from fmrc.domains.dubins_traffic.monitor import monitor_record
    from fmrc.domains.dubins_traffic.score import score_trial

    env = gymnasium.make("fmrc/DubinsTraffic-v0", trialconf=SMALL_DUBINS).unwrapped
    total, info, steps = play(env, 3, lambda obs: np.array([0.6, 0.4], dtype=np.float32))  # drives in circles
    record = info["record"]
    assert steps == record["steps"] == 60 and record["end_reason"] == "duration"
    scored = score_trial(record)
    assert total == pytest.approx(scored["score_weighted"], abs=1e-9) == info["score_weighted"]
    assert info["score_2016"] == scored["score_2016"]
    # the environment's monitor is the live monitor's: the offline recomputation agrees
    assert monitor_record(record)["summary"] == record["monitor"]["summary"]
    assert scored["off_road_fraction"] > 0 or scored["wrong_lane_fraction"] > 0 or scored["lane_departures"] > 0, \
        "circling across the lanes should cost something"
    # the same seed draws the same trial
    again, info2, _ = play(env, 3, lambda obs: np.array([0.6, 0.4], dtype=np.float32))
    assert again == total and info2["record"]["problem_instance"] == record["problem_instance"]


def test_an_integrator_chains_episode_ends_with_the_scorers_verdict_on_its_record():
    from fmrc.domains.integrator_chains.score import load_rules, score_trial

    env = gymnasium.make("fmrc/IntegratorChains-v0", trialconf={"duration_bounds": [2, 2]}).unwrapped
    total, info, steps = play(env, 5, lambda obs: np.zeros(1, dtype=np.float32))  # hold still at Xinit
    record = info["record"]
    assert record["realizable"] is True and record["end_reason"] == "duration" and steps == record["steps"]
    outcome = score_trial(record, load_rules(None))
    assert (info["category"], info["score_2016"], info["score_weighted"]) == \
        (outcome.category, outcome.score_2016, outcome.score_weighted)
    assert outcome.category == "violated" and total <= 0  # standing still reaches no goal


def test_gymnasiums_module_id_form_registers_the_environments_itself():
    env = gymnasium.make("fmrc.gym:fmrc/IntegratorChains-v0")
    assert isinstance(env.unwrapped, fmrc.gym.chains.IntegratorChainsEnv)


def test_docs_gym_md_says_what_the_environments_docstrings_say():
    from fmrc.gym import chains, dubins

    from .conftest import REPO

    text = " ".join((REPO / "docs" / "gym.md").read_text().split())
    for module in (chains, dubins):
        body = module.__doc__.split("\n", 1)[1]
        assert " ".join(body.split()) in text, f"docs/gym.md is stale for {module.__name__}"
