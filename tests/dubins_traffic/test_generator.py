"""Random road networks, problem instances and the trials configuration."""

import json
import math
import shutil
from collections import Counter

import numpy as np
import pytest

from fmrc.domains.dubins_traffic.collision import CarBody
from fmrc.domains.dubins_traffic.generator import draw_road_network, draw_trial, random_instance, random_road_network
from fmrc.domains.dubins_traffic.instance import ProblemInstance, RoadNetworkParams, TrialsConfig, load_trialconf
from fmrc.domains.dubins_traffic.roads import RoadNetwork, grid_segments

TRIALCONF = "dubins_traffic-trialconf-mc-small-4grid-agents2.json"


from ..conftest import fixture_path as fixture

# -- independent checks of graph properties, in world coordinates -------------------------


def _orient(a, b, c):
    return (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (
        c[..., 0] - a[..., 0]
    )


def _point_segment(p, a, b):
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, axis=-1) / np.sum(ab * ab, axis=-1), 0, 1)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def assert_planar_embedding(net: RoadNetwork):
    segs = np.array(net.segments, dtype=float)
    assert_planar(net.to_world(segs[:, :2]), net.to_world(segs[:, 2:]), 1e-9 * net.length)


def assert_planar(p0, p1, eps):
    """No two roads p0[k]-p1[k] meet except at a shared endpoint, where they do not overlap."""
    i, j = np.triu_indices(len(p0), k=1)
    a, b, c, d = p0[i], p1[i], p0[j], p1[j]
    crossing = (_orient(a, b, c) * _orient(a, b, d) < -eps) & (_orient(c, d, a) * _orient(c, d, b) < -eps)
    assert not crossing.any(), "two roads cross"
    ends = np.stack(
        [_point_segment(a, c, d), _point_segment(b, c, d), _point_segment(c, a, b), _point_segment(d, a, b)]
    )
    shared = (np.linalg.norm(a - c, axis=1) < eps) | (np.linalg.norm(a - d, axis=1) < eps)
    shared |= (np.linalg.norm(b - c, axis=1) < eps) | (np.linalg.norm(b - d, axis=1) < eps)
    touching = (ends < eps).sum(axis=0)
    # disjoint roads touch nowhere; roads sharing one endpoint touch exactly there (counted twice)
    assert np.all(np.where(shared, touching == 2, touching == 0)), (
        "two roads overlap or touch off their endpoints"
    )


def components(net: RoadNetwork) -> int:
    parent = {v: v for v in net.intersections}

    def root(v):
        while parent[v] != v:
            v = parent[v]
        return v

    for x0, y0, x1, y1 in net.segments:
        parent[root((x0, y0))] = root((x1, y1))
    return len({root(v) for v in parent})


@pytest.mark.parametrize("keep", [0.0, 0.3, 1.0])
def test_random_networks_are_connected_planar_and_of_degree_at_most_4(keep):
    for seed in range(60):
        rng = np.random.default_rng(1000 + seed)
        rows, cols = int(rng.integers(2, 7)), int(rng.integers(2, 7))
        net = random_road_network(seed, rows, cols, keep_fraction=keep)
        assert components(net) == 1 and net.is_connected()
        degrees = Counter(v for s in net.segments for v in ((s[0], s[1]), (s[2], s[3])))
        assert max(degrees.values()) <= 4
        assert_planar_embedding(net)
        assert len(net.intersections) == rows * cols and net.shape == (rows, cols)
        n_grid, n_tree = len(grid_segments(rows, cols)), rows * cols - 1
        assert len(net.segments) == n_tree + round(keep * (n_grid - n_tree))
        lengths = np.linalg.norm(
            np.subtract(*(net.to_world(np.array(net.segments)[:, k]) for k in ((2, 3), (0, 1)))), axis=1
        )
        np.testing.assert_allclose(lengths, net.length)


def test_planarity_check_catches_crossings_and_overlaps():
    # the RND reader rejects these itself, so the check is fed world coordinates directly
    t_junction = np.array([[0, 1], [1, 1], [1, 0]]), np.array([[1, 1], [2, 1], [1, 1]])
    assert_planar(*t_junction, 1e-9)
    for p0, p1 in [
        ([[0, 1], [1, 0]], [[2, 1], [1, 2]]),  # a cross
        ([[0, 0], [1, 0]], [[2, 0], [1, 1]]),  # a T through the middle of a road
        ([[0, 0], [1, 0]], [[2, 0], [3, 0]]),  # collinear overlap
    ]:
        with pytest.raises(AssertionError):
            assert_planar(np.array(p0, float), np.array(p1, float), 1e-9)


def test_random_networks_are_reproducible_and_vary():
    a = random_road_network(42, 4, 5, keep_fraction=0.4)
    assert a == random_road_network(42, 4, 5, keep_fraction=0.4)
    assert a.to_dict() == random_road_network(np.random.default_rng(42), 4, 5, keep_fraction=0.4).to_dict()
    others = [random_road_network(s, 4, 5, keep_fraction=0.4) for s in range(43, 53)]
    assert all(o != a for o in others)
    assert len({o.segments for o in others}) == len(others)


def test_random_network_directions_and_transform():
    flipped = total = 0
    for seed in range(30):
        net = random_road_network(seed, 3, 3, keep_fraction=1.0, max_translation=4.0)
        flipped += sum(x1 < x0 or y1 < y0 for x0, y0, x1, y1 in net.segments)
        total += len(net.segments)
        tx, ty, theta = net.transform
        assert abs(tx) <= 4 and abs(ty) <= 4 and -math.pi <= theta < math.pi
    assert 0.35 < flipped / total < 0.65
    fixed = random_road_network(1, 3, 3, transform=(1.0, 2.0, 0.5), length=2.5)
    assert fixed.transform == (1.0, 2.0, 0.5) and fixed.length == 2.5
    assert RoadNetwork.from_rnd_text(fixed.to_rnd_text()) == fixed


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"rows": 1, "cols": 1}, "at least 2 intersections"),
        ({"rows": 3, "cols": 3, "keep_fraction": 1.5}, "keep_fraction"),
        ({"rows": 3, "cols": 3, "max_translation": -1}, "max_translation"),
    ],
)
def test_random_network_rejects_bad_parameters(kwargs, message):
    with pytest.raises(ValueError, match=message):
        random_road_network(0, **kwargs)
    with pytest.raises(ValueError, match="seed"):
        random_road_network(1.5, 3, 3)


# -- trials configuration and instances --------------------------------------------------


def test_reference_trialconf_loads():
    conf = load_trialconf(fixture(TRIALCONF))
    assert conf.rnd is not None and conf.road_network is None
    assert conf.rnd.shape == (3, 4) and conf.rnd.length == 3.0 and len(conf.rnd.segments) == 17
    assert [(a.name, a.type, a.strategy) for a in conf.e_agents] == [
        ("agent0", "wander/wander", "wander"),
        ("agent1", "wander/wander", "wander"),
    ]
    assert conf.number_trials == 1 and conf.duration_bounds == (5, 10) and conf.number_goals_bounds == (1, 3)
    assert conf.number_e_agents_bounds == (2, 2)
    assert TrialsConfig.from_dict(json.loads(json.dumps(conf.to_dict()))) == conf


def test_instances_from_the_reference_trialconf():
    conf = load_trialconf(fixture(TRIALCONF))
    goal_counts, durations = Counter(), Counter()
    for seed in range(200):
        trial = draw_trial(conf, seed)
        inst = trial.instance
        assert inst.rnd == conf.rnd
        assert len(set(inst.goals)) == len(inst.goals) and set(inst.goals) <= set(conf.rnd.intersections)
        goal_counts[len(inst.goals)] += 1
        durations[trial.duration] += 1
        assert [a.name for a in inst.e_agents] == ["agent0", "agent1"]
    assert set(goal_counts) == {1, 2, 3} and set(durations) == set(range(5, 11))
    assert draw_trial(conf, 7) == draw_trial(conf, 7)
    assert len({draw_trial(conf, s).instance.goals for s in range(20)}) > 5


def test_instance_json_round_trip_has_explicit_segments():
    conf = load_trialconf(fixture(TRIALCONF))
    inst = random_instance(conf, 3)
    data = json.loads(json.dumps(inst.to_dict()))
    assert data["version"] == 0 and data["intersection_radius"] == 1.0
    assert data["rnd"]["shape"] == [3, 4] and len(data["rnd"]["segments"]) == 17
    assert set(data) >= {"umax", "omega_max", "vehicle", "sensing_radius", "e-agents"}
    assert ProblemInstance.from_dict(data) == inst


def test_the_rules_example_instance_parses_with_defaults():
    example = {
        "version": 0,
        "goals": [[2, 0]],
        "rnd": {"version": 0, "length": 3, "transform": [0, 0, 0], "shape": [3, 4], "segments": [
            [0, 0, 1, 0], [0, 0, 0, 1], [0, 1, 1, 1], [0, 1, 0, 2], [1, 0, 2, 0], [1, 0, 1, 1], [1, 1, 2, 1],
            [1, 1, 1, 2], [2, 0, 3, 0], [2, 0, 2, 1], [2, 1, 3, 1], [2, 1, 2, 2], [0, 2, 1, 2], [1, 2, 2, 2],
            [2, 2, 3, 2], [3, 0, 3, 1], [3, 1, 3, 2]]},
        "intersection_radius": 1,
    }  # fmt: skip
    inst = ProblemInstance.from_dict(example)
    assert inst.goals == ((2, 0),) and inst.intersection_radius == 1.0
    assert inst.umax == 0.7 and inst.omega_max == pytest.approx(math.pi)
    assert inst.vehicle == CarBody.circle(0.3) and inst.sensing_radius == 3.0 and inst.e_agents == ()
    assert inst.rnd == RoadNetwork.grid(3, 4, 3.0)


@pytest.mark.parametrize(
    "change, message",
    [
        ({"goals": [[1, 0], [1, 0]]}, "distinct"),
        ({"goals": [[7, 7]]}, "not an intersection"),
        ({"goals": []}, r"length >= 1 - at `\$\.goals`"),
        ({"goals": [[0.5, 0]]}, r"Expected `int`, got `float` - at `\$\.goals\[0\]\[0\]`"),
        ({"intersection_radius": 0}, r"Expected `float` > 0\.0 - at `\$\.intersection_radius`"),
        ({"umax": -1}, r"Expected `float` > 0\.0 - at `\$\.umax`"),
        ({"vehicle": {"shape": "circle", "width": 1.0}}, "road width"),
        ({"e-agents": [{"type": "wander/wander", "name": "a"}, {"type": "x/y", "name": "a"}]}, "distinct"),
        ({"colour": 1}, r"unknown field `colour` - at `\$`"),
    ],
)
def test_bad_instances_are_rejected(change, message):
    base = {
        "version": 0,
        "goals": [[0, 0]],
        "rnd": {"version": 0, "length": 3, "transform": [0, 0, 0], "shape": [2, 2]},
        "intersection_radius": 1,
    }
    with pytest.raises(ValueError, match=message):
        ProblemInstance.from_dict({**base, **change})
    missing = dict(base)
    del missing["intersection_radius"]
    with pytest.raises(ValueError, match=r"missing required field `intersection_radius` - at `\$`"):
        ProblemInstance.from_dict(missing)


@pytest.mark.parametrize("suffix", [".rnd", ".json"])
def test_rnd_given_as_a_path_relative_to_the_conf(tmp_path, suffix):
    shutil.copy(fixture(f"dubins_traffic-rnd-square{suffix}"), tmp_path / f"square{suffix}")
    (tmp_path / "conf.json").write_text(
        json.dumps(
            {"version": 0, "problem_domain": "dubins_traffic", "rnd": f"square{suffix}", "e-agents": []}
        )
    )
    conf = load_trialconf(tmp_path / "conf.json")
    assert conf.rnd.length == 5.0 and conf.rnd.segments == (
        (0, 0, 0, 1),
        (0, 1, 1, 1),
        (1, 1, 1, 0),
        (1, 0, 0, 0),
    )
    assert (
        conf.duration_bounds == (30, 90) and conf.number_goals_bounds == (1, 4) and conf.number_trials is None
    )
    inst = random_instance(conf, 0)
    assert 1 <= len(inst.goals) <= 4


def test_added_keys_and_random_networks():
    conf = TrialsConfig.from_dict(
        {
            "version": 0,
            "problem_domain": "dubins_traffic",
            "road_network": {
                "rows_bounds": [2, 4],
                "cols_bounds": [3, 5],
                "keep_fraction": [0.0, 1.0],
                "length": 2.5,
            },
            "e-agents": [
                {"type": "wander/wander", "name": "agent0"},
                {"type": "fmrc/blocker", "name": "agent1", "params": {"violation_rate": 0.1}},
                {"type": "fmrc/agent", "name": "agent2", "strategy": "follower"},
            ],
            "number_e_agents_bounds": [0, 3],
            "umax": [0.4, 1.0],
            "omega_max": 2,
            "vehicle": {"shape": "rectangle", "length": 0.5, "width": 0.25},
            "sensing_radius": 2.0,
            "intersection_radius": 0.8,
        }
    )
    assert [a.strategy for a in conf.e_agents] == ["wander", "blocker", "follower"]
    assert conf.e_agents[1].params == {"violation_rate": 0.1}
    shapes, counts = set(), Counter()
    for seed in range(60):
        inst = random_instance(conf, seed)
        rows, cols = inst.rnd.shape
        assert 2 <= rows <= 4 and 3 <= cols <= 5 and inst.rnd.length == 2.5 and inst.rnd.is_connected()
        shapes.add((rows, cols))
        assert 0.4 <= inst.umax <= 1.0 and inst.omega_max == 2.0
        assert inst.vehicle == CarBody.rectangle(0.5, 0.25) and inst.sensing_radius == 2.0
        assert inst.intersection_radius == 0.8
        assert inst.e_agents == conf.e_agents[: len(inst.e_agents)]
        counts[len(inst.e_agents)] += 1
        assert ProblemInstance.from_dict(json.loads(json.dumps(inst.to_dict()))) == inst
    assert len(shapes) > 5 and set(counts) == {0, 1, 2, 3}
    assert random_instance(conf, 11) == random_instance(conf, 11)
    assert TrialsConfig.from_dict(json.loads(json.dumps(conf.to_dict()))) == conf


def test_goal_count_is_clipped_to_the_intersections():
    conf = TrialsConfig.from_dict(
        {
            "version": 0,
            "problem_domain": "dubins_traffic",
            "number_goals_bounds": [3, 4],
            "rnd": {"version": 0, "length": 3, "transform": [0, 0, 0], "segments": [[0, 0, 1, 0]]},
        }
    )
    assert all(len(random_instance(conf, s).goals) == 2 for s in range(10))


def test_road_network_params_defaults():
    params = RoadNetworkParams.from_dict({})
    assert params == RoadNetworkParams((3, 5), (3, 5), (0.5, 0.5), 3.0, None, 10.0)
    net = draw_road_network(params, 5)
    assert 3 <= net.shape[0] <= 5 and 3 <= net.shape[1] <= 5 and net == draw_road_network(params, 5)


BASE_CONF = {
    "version": 0,
    "problem_domain": "dubins_traffic",
    "rnd": {"version": 0, "length": 3, "transform": [0, 0, 0], "shape": [3, 4]},
}


@pytest.mark.parametrize(
    "change, message",
    [
        ({"problem_domain": "integrator_chains"}, "problem_domain"),
        ({"version": 1}, r"Invalid enum value 1 - at `\$\.version`"),
        ({"road_network": {}}, "exactly one of 'rnd' and 'road_network'"),
        ({"rnd": None}, "exactly one of 'rnd' and 'road_network'"),
        ({"duration_bounds": [10, 5]}, "duration_bounds"),
        ({"duration_bounds": [0, 5]}, "duration_bounds"),
        ({"duration_bounds": 30}, "duration_bounds"),
        ({"number_goals_bounds": [0, 2]}, "number_goals_bounds"),
        ({"number_trials": -1}, "number_trials"),
        ({"number_trials": 1.5}, "number_trials"),
        ({"umax": [1.0, 0.5]}, "umax"),
        ({"umax": 0}, "umax"),
        ({"omega_max": "fast"}, "omega_max"),
        ({"sensing_radius": -2}, "sensing_radius"),
        ({"e-agents": {"type": "wander/wander", "name": "agent0"}}, r"Expected `array`, got `object` - at `\$\.e-agents`"),
        ({"e-agents": [{"type": "wander/wander"}]}, r"missing required field `name` - at `\$\.e-agents\[0\]`"),
        ({"e-agents": [{"type": "wander/wander", "name": "ego"}]}, "not be 'ego'"),
        ({"e-agents": [{"type": "wander/wander", "name": "a/b"}]}, r"matching regex .* - at `\$\.e-agents\[0\]\.name`"),
        ({"e-agents": [{"type": "w/w", "name": "a", "params": []}]},
         r"Expected `object`, got `array` - at `\$\.e-agents\[0\]\.params`"),
        ({"e-agents": [{"type": "w/w", "name": "a", "colour": 1}]}, r"unknown field `colour` - at `\$\.e-agents\[0\]`"),
        ({"e-agents": [{"type": "w/w", "name": "a"}], "number_e_agents_bounds": [0, 2]}, "exceeds"),
        ({"vehicle": {"shape": "rectangle", "length": 0.5, "width": 0.9}}, "road width"),
        ({"e_agents": []}, r"unknown field `e_agents` - at `\$`"),
    ],
)
def test_bad_trialconfs_are_rejected(change, message):
    data = {**BASE_CONF, **change}
    with pytest.raises(ValueError, match=message):
        TrialsConfig.from_dict(data)


@pytest.mark.parametrize(
    "params, message",
    [
        ({"rows_bounds": [1, 1], "cols_bounds": [1, 3]}, "1 x 1 grid"),
        ({"keep_fraction": 2}, "keep_fraction"),
        ({"length": -3}, "length"),
        ({"transform": [0, 0]}, "transform"),
        ({"size": 3}, r"road_network: Object contains unknown field `size` - at `\$`"),
    ],
)
def test_bad_road_network_params_are_rejected(params, message):
    with pytest.raises(ValueError, match=message):
        RoadNetworkParams.from_dict(params)
