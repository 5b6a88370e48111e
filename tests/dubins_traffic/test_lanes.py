"""Lane geometry and labels on hand-made cases (w = 0.3: road 1.2 m, lanes 0.6 m)."""

import math

import numpy as np
import pytest

from fmrc.domains.dubins_traffic import compiled
from fmrc.domains.dubins_traffic.lanes import LaneGeometry, parse_label, point_segment_distance
from fmrc.domains.dubins_traffic.roads import RoadNetwork

W = 0.3


def geometry(segments, length=4.0, transform=(0.0, 0.0, 0.0)):
    return LaneGeometry(RoadNetwork.from_segments(segments, length, transform), W)


def test_point_segment_distance_is_true_distance():
    a, b = (0.0, 0.0), (4.0, 0.0)
    pts = np.array([[2.0, 1.0], [5.0, 1.0], [-3.0, -4.0], [4.0, 0.0]])
    np.testing.assert_allclose(point_segment_distance(pts, a, b), [1.0, math.sqrt(2), 5.0, 0.0])
    assert point_segment_distance([3.0, 4.0], a, a) == pytest.approx(5.0)


def test_dimensions():
    g = geometry([[0, 0, 1, 0]])
    assert (g.road_width, g.lane_width, g.half_width) == pytest.approx((1.2, 0.6, 0.6))
    with pytest.raises(ValueError, match="road width"):
        LaneGeometry(RoadNetwork.from_segments([[0, 0, 1, 0]], 1.2), W)


@pytest.mark.parametrize(
    "pose, side, wrong",
    [
        ((2.0, -0.3, 0.0), "right", False),  # right lane, travelling along the segment
        ((2.0, -0.3, math.pi), "right", True),  # same lane, heading against its traffic
        ((2.0, 0.3, 0.0), "left", True),
        ((2.0, 0.3, math.pi), "left", False),
        ((2.0, 0.3, 3.0), "left", False),
        ((2.0, -0.55, 0.4), "right", False),
    ],
)
def test_lane_side_and_wrong_lane(pose, side, wrong):
    g = geometry([[0, 0, 1, 0]])
    loc = g.locate(pose)
    assert loc.on_road and loc.segment == (0, 0, 1, 0) and loc.intersection is None
    assert loc.side == side and loc.wrong_lane is wrong
    assert g.lane_side(pose[:2], (0, 0, 1, 0)) == side and g.in_wrong_lane(pose, (0, 0, 1, 0)) is wrong


def test_segment_direction_decides_the_right_lane():
    g = geometry([[1, 0, 0, 0]])  # same road, directed towards the origin
    loc = g.locate((2.0, -0.3, 0.0))
    assert loc.side == "left" and not loc.wrong_lane
    assert g.locate((2.0, -0.3, math.pi)).wrong_lane


def test_off_road_and_edges():
    g = geometry([[0, 0, 1, 0], [1, 0, 1, 1]])
    assert g.on_road([[2.0, 0.59], [2.0, -0.59], [-0.59, 0.0], [4.59, 4.59]]).all()
    assert not g.on_road([[2.0, 0.61], [2.0, -0.61], [-0.61, 0.0], [4.7, 3.0], [2.0, 2.0]]).any()
    loc = g.locate((2.0, 0.7, 0.0))
    assert loc == type(loc)(False, None, None, None, False)
    assert g.labels("ego", (2.0, 0.7, 0.0), intersection_radius=1.0) == []


def test_intersection_squares():
    g = geometry([[0, 0, 1, 0], [1, 0, 1, 1]])
    assert g.intersection_at((0.5, 0.5)) == (0, 0)  # a corner of a dead end's square is road
    assert g.intersection_at((4.55, -0.55)) == (1, 0)
    assert g.intersection_at((0.7, 0.0)) is None
    inside = g.locate((3.7, 0.2, 0.0))
    assert inside.intersection == (1, 0) and inside.side is None and not inside.wrong_lane
    assert set(g.segments_containing((3.7, 0.2))) == {(0, 0, 1, 0), (1, 0, 1, 1)}
    assert g.segments_containing((2.0, 0.0)) == [(0, 0, 1, 0)]


def test_labels_use_world_intersection_radius():
    g = geometry([[0, 0, 1, 0], [1, 0, 1, 1]])
    assert g.labels("ego", (0.9, -0.3, 0.0), 1.0) == ["ego_s_0_0_1_0", "ego_t_0_0"]
    assert g.labels("ego", (1.1, -0.3, 0.0), 1.0) == ["ego_s_0_0_1_0"]
    assert g.labels("ego", (1.1, -0.3, 0.0), 1.2) == ["ego_s_0_0_1_0", "ego_t_0_0"]
    labels = g.labels_many(["ego", "agent_0"], [(2.0, -0.3, 0.0), (4.3, 2.0, 1.57)], 1.0)
    assert labels == ["ego_s_0_0_1_0", "agent_0_s_1_0_1_1"]
    with pytest.raises(ValueError):
        g.labels_many(["ego"], [(0, 0, 0), (1, 1, 1)], 1.0)


def test_nearest_segment_by_true_distance_not_midpoint():
    # A long road (0,0)-(3,0) and a short one (3,0)-(3,1), 2 m per unit.  The point is
    # 0.3 m from the long road but nearer the short road's midpoint than the long one's.
    g = geometry([[0, 0, 3, 0], [3, 0, 3, 1]], length=2.0)
    point = (4.9, -0.3)
    assert g.nearest_segment(point) == ((0, 0, 3, 0), pytest.approx(0.3))
    assert g.labels("car", point + (0.0,), 0.5) == ["car_s_0_0_3_0"]


def test_locate_is_invariant_under_the_rigid_transform():
    segs = [[0, 0, 1, 0], [1, 0, 1, 1], [1, 1, 0, 1]]
    plain = geometry(segs)
    moved = geometry(segs, transform=(5.0, -3.0, 2.0))
    rng = np.random.default_rng(1)
    local = np.column_stack([rng.uniform(-1, 5, 300), rng.uniform(-1, 5, 300), rng.uniform(-4, 4, 300)])
    c, s = math.cos(2.0), math.sin(2.0)
    world = np.column_stack(
        [5.0 + c * local[:, 0] - s * local[:, 1], -3.0 + s * local[:, 0] + c * local[:, 1], local[:, 2] + 2.0]
    )
    assert plain.locate_many(local) == moved.locate_many(world)
    assert any(loc.on_road for loc in plain.locate_many(local)) and not all(
        loc.on_road for loc in plain.locate_many(local)
    )


def test_right_lane_centreline():
    g = geometry([[0, 0, 1, 0], [1, 0, 1, 1]], transform=(1.0, 2.0, 0.7))
    for seg in g.network.segments:
        for forward in (True, False):
            lane = g.right_lane(seg, forward)
            assert lane.curvature == 0 and lane.length == pytest.approx(4.0 - 4 * W)
            poses = lane.sample(9)
            for loc in g.locate_many(poses[1:-1]):
                assert loc.on_road and loc.segment == seg and not loc.wrong_lane
                assert loc.side == ("right" if forward else "left")
            start, end = g.network.segment_world(seg) if forward else g.network.segment_world(seg)[::-1]
            direction = (end - start) / np.linalg.norm(end - start)
            right = np.array([direction[1], -direction[0]])
            np.testing.assert_allclose(poses[0, :2], start + 2 * W * direction + W * right, atol=1e-12)
            np.testing.assert_allclose(poses[-1, :2], end - 2 * W * direction + W * right, atol=1e-12)


def test_turns_connect_lanes_through_the_square():
    net = RoadNetwork.grid(3, 3, 4.0, (0.5, -1.0, -0.4))
    g = LaneGeometry(net, W)
    here = (1, 1)
    radii = {}
    for prev in net.neighbours(here):
        for nxt in net.neighbours(here):
            arc = g.turn(prev, here, nxt)
            seg_in, seg_out = net.segment_between(prev, here), net.segment_between(here, nxt)
            lane_in = g.right_lane(seg_in, forward=seg_in[2:] == here)
            lane_out = g.right_lane(seg_out, forward=seg_out[:2] == here)
            np.testing.assert_allclose(arc.pose_at(0.0), lane_in.end, atol=1e-12)
            end = arc.end
            np.testing.assert_allclose(end[:2], lane_out.start[:2], atol=1e-12)
            assert math.cos(end[2] - lane_out.start[2]) == pytest.approx(1.0)
            assert all(g.intersection_at(p[:2]) == here for p in arc.sample(12)[1:-1])
            d_in = np.subtract(here, prev)
            d_out = np.subtract(nxt, here)
            kind = {1: "left", -1: "right", 0: "straight" if d_in @ d_out > 0 else "u-turn"}[
                int(d_in[0] * d_out[1] - d_in[1] * d_out[0])
            ]
            radii[kind] = math.inf if arc.curvature == 0 else 1 / arc.curvature
    assert radii == {
        "straight": math.inf,
        "left": pytest.approx(3 * W),
        "right": pytest.approx(-W),
        "u-turn": pytest.approx(W),
    }
    with pytest.raises(ValueError, match="no segment"):
        g.turn((0, 0), (1, 1), (2, 1))


def test_parse_label():
    assert parse_label("ego_s_0_-1_2_3") == ("ego", "s", (0, -1, 2, 3))
    assert parse_label("agent_0_t_4_5") == ("agent_0", "t", (4, 5))
    with pytest.raises(ValueError):
        parse_label("ego_q_1_2")


@pytest.mark.parametrize("length", [1.25, 3.0])  # 1.25: squares too close for the rounded lookup (test every one)
def test_square_index_is_the_first_square_whose_chebyshev_distance_is_within_half_a_road(length):
    from fmrc.domains.dubins_traffic.roads import grid_segments

    geo = geometry(grid_segments(3, 4), length=length, transform=(1.0, -2.0, 0.7))
    rng = np.random.default_rng(5)
    h = geo.half_width
    corners = geo._vertex_world[rng.integers(0, len(geo._vertex_world), 400)]
    edge = np.array([math.cos(0.7) * h, math.sin(0.7) * h])  # on a square's edge, and a hair either side of it
    points = np.vstack([rng.uniform(-2, 4 * length, (2000, 2)), corners + edge, np.nextafter(corners + edge, 0),
                        np.nextafter(corners + edge, 99), corners, [[math.nan, 0.0], [math.inf, 1.0]]])
    with np.errstate(invalid="ignore"):  # the NaN and infinite points
        q = geo._network_frame(points)
        inside = np.max(np.abs(q[:, None, :] - geo._vertex_local[None, :, :]), axis=2) <= h
        want = np.where(inside.any(axis=1), np.argmax(inside, axis=1), -1)
        got = geo._square_index(points)
    assert (geo._square_of is None) == (length == 1.25)
    assert (want >= 0).sum() > 400
    assert got.tolist() == want.tolist()


@pytest.mark.skipif(not compiled.warm_up("locate"), reason="numba is not importable here: no compiled loop")
@pytest.mark.parametrize("transform", [(0.0, 0.0, 0.0), (1.3, -2.0, 0.7)])
def test_the_compiled_locations_are_numpys_bit_for_bit(transform):
    """`locate_many_local` with its compiled loop against numpy's path: every location, and every
    along-segment and lateral coordinate to the bit, on random poses and on the edges that decide
    (a road's sides, its ends' squares, points equally far from several roads beyond their ends)."""
    net = RoadNetwork.grid(3, 4, 2.0, transform)
    compiled, numpy_path = LaneGeometry(net, 0.2), LaneGeometry(net, 0.2)
    numpy_path.compiled = False
    rng = np.random.default_rng(11)
    h = compiled.half_width
    edges = []
    for x0, y0, x1, y1 in net.segments:  # on and about the edges of every road, in grid units
        for f in (0.0, 0.5, 1.0):
            for d in (0.0, h / 2, h, h * (1 + 1e-15), 1.5 * h):
                gx, gy = x0 + f * (x1 - x0), y0 + f * (y1 - y0)
                edges += [(gx * 2.0 + d, gy * 2.0), (gx * 2.0, gy * 2.0 - d), (gx * 2.0 - d, gy * 2.0 + d)]
    local = np.vstack([np.array(edges), rng.uniform(-3, 9, (2000, 2))])
    world = net.to_world(local / 2.0)
    poses = np.column_stack([world, rng.uniform(-math.pi, math.pi, len(world))])
    for chunk in np.array_split(poses, 40):  # states of a few dozen cars
        got, want = compiled.locate_many_local(chunk), numpy_path.locate_many_local(chunk)
        assert got[0] == want[0]
        assert [loc.segment_index for loc in got[0]] == [loc.segment_index for loc in want[0]]
        assert got[1].tobytes() == want[1].tobytes() and got[2].tobytes() == want[2].tobytes()
    assert any(not loc.on_road for loc in numpy_path.locate_many(poses))


def test_without_numba_the_compiled_loops_keep_numpys_path_and_say_so():
    """No numba (a platform without its wheels): `compiled.warm_up` says so, nothing is loaded, and
    the locations and the cars' steps are numpy's."""
    import subprocess
    import sys

    code = ("import logging, sys\nsys.modules['numba'] = None\nlogging.basicConfig(level=logging.WARNING)\n"
            "from fmrc.domains.dubins_traffic import compiled, dynamics, lanes, roads\n"
            "print(compiled.warm_up('locate', 'unicycle_step'), compiled.loaded('locate'), compiled.loaded('unicycle_step'))\n"
            "g = lanes.LaneGeometry(roads.RoadNetwork.grid(2, 2, 2.0), 0.2)\n"
            "print(g.locate((0.3, 0.1, 0.0)).on_road, dynamics.step([[0.0, 0.0, 0.0]], [1.0], [0.0], 0.5).tolist())")
    got = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert got.stdout.split("\n")[:2] == ["False None None", "True [[0.5, 0.0, 0.0]]"]
    for name in ("locate", "unicycle_step"):
        assert f"{name} runs without its compiled loop (ModuleNotFoundError" in got.stderr
