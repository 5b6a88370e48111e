"""Clearance distances on hand-made poses against independent computations: closed forms for
spheres and boxes, and a bounded least-squares solve (scipy) for two oriented boxes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from fmrc.domains.cart_clearing.clearance import ClearanceScene, box, capsule, cylinder, rotation_matrix, sphere

UP = (0.0, 0.0, 0.0, 1.0)


def _yaw(angle: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(angle / 2), math.cos(angle / 2))


def _box_box_reference(sa, ta, qa, sb, tb, qb) -> float:
    """min |p - q| over p in box a, q in box b: a convex bounded problem in the boxes' own coordinates."""
    Ra, Rb = rotation_matrix(qa), rotation_matrix(qb)
    ta, tb = np.asarray(ta, float), np.asarray(tb, float)

    def residual(x):
        return ta + Ra @ x[:3] - tb - Rb @ x[3:]

    def f(x):
        r = residual(x)
        return r @ r, np.concatenate([2 * Ra.T @ r, -2 * Rb.T @ r])

    half = np.concatenate([sa, sb]) / 2
    best = math.inf
    for start in (np.zeros(6), half * 0.5, -half * 0.5):
        res = minimize(f, start, jac=True, method="L-BFGS-B", bounds=[(-h, h) for h in half],
                       options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 500})
        best = min(best, math.sqrt(max(0.0, res.fun)))
    return best


def _point_box(p, size, t, q) -> float:
    local = rotation_matrix(q).T @ (np.asarray(p, float) - np.asarray(t, float))
    gap = np.maximum(0.0, np.abs(local) - np.asarray(size) / 2)
    return float(np.linalg.norm(gap))


def _single(part, obstacle, part_pose, obstacle_pose) -> float:
    scene = ClearanceScene({"part": [part]})
    scene.set_obstacle("obstacle", [obstacle], obstacle_pose)
    return scene.query({"part": part_pose}).distance


def test_sphere_sphere_and_contact():
    d = _single(sphere(0.1), sphere(0.2), ((0, 0, 0), UP), ((0.5, 0.4, -0.2), UP))
    assert d == pytest.approx(math.sqrt(0.25 + 0.16 + 0.04) - 0.3, abs=1e-6)
    # overlapping bodies: distance 0, not fcl's -1
    assert _single(sphere(0.3), sphere(0.3), ((0, 0, 0), UP), ((0.1, 0, 0), UP)) == 0.0


def test_sphere_against_rotated_box_matches_the_closed_form():
    rng = np.random.default_rng(3)
    for _ in range(40):
        size = rng.uniform(0.05, 0.8, 3)
        q = Rotation.random(random_state=int(rng.integers(1 << 30))).as_quat()  # (x, y, z, w)
        t = rng.uniform(-0.3, 0.3, 3)
        c = rng.uniform(-1.5, 1.5, 3)
        r = float(rng.uniform(0.01, 0.1))
        expected = max(0.0, _point_box(c, size, t, q) - r)
        if expected == 0.0:
            continue
        assert _single(sphere(r), box(size), (c, UP), (t, q)) == pytest.approx(expected, abs=1e-6)


def test_yawed_box_above_an_axis_aligned_box_is_not_overestimated():
    """The case fcl's GJK alone gets wrong (an edge parallel to a face): a box yawed by 45 degrees."""
    d = _single(box((1, 1, 1)), box((1, 1, 1)), ((0, 0, 0), UP), ((0, 3, 0), _yaw(math.pi / 4)))
    assert d == pytest.approx(3 - 0.5 - math.sqrt(0.5), abs=1e-9)


def test_oriented_boxes_match_the_least_squares_reference():
    rng = np.random.default_rng(7)
    checked = 0
    for k in range(60):
        sa, sb = rng.uniform(0.05, 0.6, 3), rng.uniform(0.05, 0.6, 3)
        # a third general orientations, the rest yaw-only (a held object above the cart, the degenerate family)
        qa = Rotation.random(random_state=k).as_quat() if k % 3 == 0 else _yaw(rng.uniform(0, math.pi))
        qb = UP if k % 2 else _yaw(rng.choice([0.0, math.pi / 2, rng.uniform(0, math.pi)]))
        ta = np.zeros(3)
        tb = rng.uniform(-1.0, 1.0, 3)
        if k % 4 == 0:
            tb[2] = 0.0  # same height: faces level with each other
        expected = _box_box_reference(sa, ta, qa, sb, tb, qb)
        if expected < 1e-6:
            continue
        got = _single(box(sa), box(sb), (ta, qa), (tb, qb))
        assert got == pytest.approx(expected, abs=2e-4), (k, got, expected)
        checked += 1
    assert checked >= 30


def test_capsule_and_cylinder_against_a_box():
    # a lying capsule (axis along y) above a box top: the gap minus its radius
    lying = (math.sin(math.pi / 4), 0.0, 0.0, math.cos(math.pi / 4))
    d = _single(capsule(0.05, 0.3), box((1, 1, 1)), ((0.1, 0.2, 0.7), lying), ((0, 0, 0), UP))
    assert d == pytest.approx(0.7 - 0.05 - 0.5, abs=1e-5)
    # a disc (the mount) beside a box
    d = _single(cylinder(0.3, 0.05), box((1, 1, 1)), ((0.1, 1.2, 0.2), UP), ((0, 0, 0), UP))
    assert d == pytest.approx(1.2 - 0.3 - 0.5, abs=1e-5)


def _scene(rng: np.random.Generator) -> tuple[ClearanceScene, dict]:
    parts = {f"link_{i}": [capsule(0.05, 0.2), sphere(0.06, (0, 0, 0.15))] for i in range(6)}
    parts["mount"] = [cylinder(0.08, 0.02)]
    parts["held"] = [box((0.1, 0.2, 0.05)), box((0.1, 0.1, 0.05), (0.1, 0.05, 0))]
    scene = ClearanceScene(parts)
    scene.set_obstacle("cart", [box((1.0, 0.8, 0.05))], ((0.6, 0, 0.5), UP))
    for i in range(12):
        scene.set_obstacle(f"object_{i}", [box(rng.uniform(0.05, 0.15, 3))],
                           ((*rng.uniform([0.3, -0.4], [0.9, 0.4]), 0.56), _yaw(rng.uniform(0, 1))))
    scene.set_obstacle("partner", [capsule(0.15, 1.2)], ((1.4, 0.1, 0.8), UP))
    poses = {name: (rng.uniform([0.2, -0.5, 0.55], [1.2, 0.5, 1.2]),
                    Rotation.random(random_state=int(rng.integers(1 << 30))).as_quat()) for name in parts}
    return scene, poses


def test_pruned_query_equals_every_pair_computed():
    rng = np.random.default_rng(11)
    for _ in range(15):
        scene, poses = _scene(rng)
        for threshold in (0.0, 0.05, 0.2):
            fast = scene.query(poses, threshold)
            full = scene.query(poses, threshold, exhaustive=True)
            assert fast.distance == pytest.approx(full.distance, abs=1e-12)
            assert (fast.part, fast.obstacle) == (full.part, full.obstacle) or fast.distance == full.distance
            assert fast.near == pytest.approx(full.near, abs=1e-12)
            assert all(d < threshold for d in full.near.values())
            assert fast.exact_queries <= full.exact_queries


def test_exempt_pairs_and_moving_obstacles():
    scene = ClearanceScene({"effector": [sphere(0.01)]})
    scene.set_obstacle("object_0", [box((0.1, 0.1, 0.1))], ((0, 0, 0.05), UP))
    scene.set_obstacle("partner", [sphere(0.1)], ((1, 0, 0), UP))
    on_top = {"effector": ((0, 0, 0.11), UP)}
    assert scene.query(on_top, 0.05).near == {("effector", "object_0"): pytest.approx(0.0, abs=1e-9)}
    spared = scene.query(on_top, 0.05, exempt=[("effector", "object_0")])
    assert spared.obstacle == "partner" and spared.near == {}
    scene.move_obstacle("partner", ((0.0, 0.0, 0.25), UP))
    assert scene.query(on_top, 0.05, exempt=[("effector", "object_0")]).distance == pytest.approx(0.25 - 0.11 - 0.11)
    scene.remove_obstacle("partner")
    assert scene.obstacles == ["object_0"]
    with pytest.raises(ValueError, match="no pose"):
        scene.query({})
    with pytest.raises(ValueError, match="finite"):
        box((0.1, math.nan, 0.1))
    with pytest.raises(ValueError, match="position"):
        scene.query({"effector": ((0, math.inf, 0), UP)})
