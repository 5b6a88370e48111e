"""Car-body collisions on hand-made cases, cross-checked against a separating-axis test."""

import math

import numpy as np
import pytest

from fmrc.domains.dubins_traffic.collision import CarBody, CollisionChecker, colliding_pairs

RECT = CarBody.rectangle(length=2.0, width=1.0)


@pytest.mark.parametrize(
    "other, hit",
    [
        ((1.9, 0.0, 0.0), True),  # nose into tail, overlapping by 0.1
        ((2.1, 0.0, 0.0), False),
        ((0.0, 0.95, 0.0), True),  # side by side, overlapping
        ((0.0, 1.05, 0.0), False),
        ((1.4, 0.0, math.pi / 2), True),  # T: other's half-width 0.5 reaches x = 0.9 < 1
        ((1.6, 0.0, math.pi / 2), False),
        ((0.0, 1.4, math.pi / 2), True),  # other's half-length 1 reaches y = 0.4 < 0.5
        ((0.0, 1.6, math.pi / 2), False),
        ((1.6, 0.9, 0.0), True),  # corner overlap
        ((1.6, 1.1, 0.0), False),
        ((2.1, 0.9, 0.0), False),
    ],
)
def test_rectangles(other, hit):
    assert (colliding_pairs([(0.0, 0.0, 0.0), other], RECT) == [(0, 1)]) is hit


def test_rotated_rectangles():
    thin = CarBody.rectangle(2.0, 0.2)
    # parallel diagonal bars 1.5 apart along x are 1.06 apart across their axes
    assert colliding_pairs([(0, 0, math.pi / 4), (1.5, 0, math.pi / 4)], thin) == []
    assert colliding_pairs([(0, 0, 0.0), (1.5, 0, 0.0)], thin) == [(0, 1)]
    # an X of two bars crossing at their centres
    assert colliding_pairs([(0, 0, math.pi / 4), (0, 0, -math.pi / 4)], thin) == [(0, 1)]
    # a square rotated 45 deg: its corner reaches sqrt(2)/2 from its centre
    square = CarBody.rectangle(1.0, 1.0)
    assert colliding_pairs([(0, 0, 0), (1.15, 0, math.pi / 4)], square) == [(0, 1)]
    assert colliding_pairs([(0, 0, 0), (1.25, 0, math.pi / 4)], square) == []


def test_circles():
    disc = CarBody.circle(1.0)
    assert colliding_pairs([(0, 0, 0), (0.99, 0, 2.0)], disc) == [(0, 1)]
    assert colliding_pairs([(0, 0, 0), (0.7, 0.7, 0.0)], disc) == [(0, 1)]  # 0.99 apart
    assert colliding_pairs([(0, 0, 0), (1.01, 0, 0)], disc) == []
    assert colliding_pairs([(0, 0, 0), (0.7, 0.72, 1.0)], disc) == []  # 1.004 apart


def test_pairs_are_indexed_among_many_cars():
    poses = [(0, 0, 0), (10, 0, 0), (1.9, 0, 0), (10, 0.5, math.pi / 2), (20, 20, 0), (3.8, 0, 0)]
    assert colliding_pairs(poses, RECT) == [(0, 2), (1, 3), (2, 5)]
    checker = CollisionChecker(RECT, 3)
    assert checker.colliding_pairs([(0, 0, 0), (5, 0, 0), (1, 0.2, 0.3)]) == [(0, 2)]
    assert checker.colliding_pairs([(0, 0, 0), (5, 0, 0), (0, 3, 0.3)]) == []  # objects reused, moved
    with pytest.raises(ValueError, match="expected 3 poses"):
        checker.colliding_pairs([(0, 0, 0)])


def separated(p, q):
    """Separating-axis test for two convex polygons (k, 2)."""
    for poly in (p, q):
        edges = np.roll(poly, -1, axis=0) - poly
        for nx, ny in np.column_stack([-edges[:, 1], edges[:, 0]]):
            a, b = p @ (nx, ny), q @ (nx, ny)
            if a.max() < b.min() or b.max() < a.min():
                return True
    return False


def test_rectangles_agree_with_separating_axis_test():
    body = CarBody.rectangle(0.8, 0.3)
    rng = np.random.default_rng(5)
    checker = CollisionChecker(body, 2)
    checked = 0
    for _ in range(400):
        a = (0.0, 0.0, rng.uniform(-math.pi, math.pi))
        b = (*rng.uniform(-0.9, 0.9, 2), rng.uniform(-math.pi, math.pi))
        pa, pb = body.outline(a), body.outline(b)
        # skip near-contact cases where a tolerance decides
        inflated = [CarBody.rectangle(0.82, 0.32).outline(p) for p in (a, b)]
        shrunk = [CarBody.rectangle(0.78, 0.28).outline(p) for p in (a, b)]
        if separated(*inflated) != separated(*shrunk):
            continue
        checked += 1
        assert (checker.colliding_pairs([a, b]) == [(0, 1)]) is (not separated(pa, pb))
    assert checked > 300


@pytest.mark.parametrize(
    "data, message",
    [
        ({"shape": "triangle", "width": 1}, "rectangle' or 'circle"),
        ({"shape": "rectangle", "width": 1}, "missing \\['length'\\]"),
        ({"shape": "circle", "width": 1, "length": 2}, "unknown keys"),
        ({"shape": "circle", "width": -1}, "width must be a finite number > 0"),
        ({"shape": "rectangle", "width": 0.3, "length": "long"}, "length must be a finite number > 0"),
        ("circle", "must be an object"),
    ],
)
def test_bad_vehicle_is_rejected(data, message):
    with pytest.raises(ValueError, match=message):
        CarBody.from_dict(data)


def test_vehicle_round_trip_and_bounding_radius():
    for body in (CarBody.rectangle(0.5, 0.3), CarBody.circle(0.35)):
        assert CarBody.from_dict(body.to_dict()) == body
    assert CarBody.rectangle(0.8, 0.6).bounding_radius == pytest.approx(0.5)
    assert CarBody.circle(0.3).bounding_radius == pytest.approx(0.15)
