"""Exact unicycle steps, input clamping, and spawn poses."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fmrc.domains.dubins_traffic import compiled
from fmrc.domains.dubins_traffic.collision import CarBody, colliding_pairs
from fmrc.domains.dubins_traffic.dynamics import clamp_inputs, step, wrap_angle
from fmrc.domains.dubins_traffic.lanes import LaneGeometry, spawn_poses
from fmrc.domains.dubins_traffic.roads import RoadNetwork


def unicycle(_t, s, u, omega):
    return [u * math.cos(s[2]), u * math.sin(s[2]), omega]


def angle_diff(a, b):
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


@pytest.mark.parametrize(
    "u, omega",
    [(1.0, 0.0), (0.5, 1e-9), (0.7, 1e-5), (1.0, 2.0), (-0.5, -3.0), (0.0, 1.0), (0.3, -0.01), (2.0, 25.0)],
)
@pytest.mark.parametrize("dt", [0.05, 0.7, 3.0])
def test_step_matches_numerical_integration(u, omega, dt):
    start = np.array([1.5, -2.0, 2.9])
    ref = solve_ivp(unicycle, (0.0, dt), start, args=(u, omega), method="DOP853", rtol=1e-12, atol=1e-12).y[
        :, -1
    ]
    got = step(start, u, omega, dt)
    np.testing.assert_allclose(got[:2], ref[:2], rtol=0, atol=1e-9)
    assert angle_diff(got[2], ref[2]) < 1e-9
    assert -math.pi <= got[2] < math.pi


def test_step_is_vectorised_and_composes():
    rng = np.random.default_rng(3)
    poses = rng.uniform(-5, 5, size=(50, 3))
    u = rng.uniform(-1, 1, 50)
    omega = rng.uniform(-2, 2, 50)
    omega[:5] = 0.0
    together = step(poses, u, omega, 0.4)
    for i in range(50):
        np.testing.assert_allclose(together[i], step(poses[i], u[i], omega[i], 0.4), atol=1e-14)
    halves = step(step(poses, u, omega, 0.2), u, omega, 0.2)
    np.testing.assert_allclose(halves[:, :2], together[:, :2], atol=1e-12)
    assert max(angle_diff(a, b) for a, b in zip(halves[:, 2], together[:, 2], strict=True)) < 1e-12


def test_tiny_omega_is_continuous_with_zero():
    pose = np.array([0.0, 0.0, 0.3])
    straight = step(pose, 1.0, 0.0, 2.0)
    np.testing.assert_allclose(straight, [2 * math.cos(0.3), 2 * math.sin(0.3), 0.3], atol=1e-15)
    for omega in (1e-300, 1e-15, -1e-12):
        np.testing.assert_allclose(step(pose, 1.0, omega, 2.0), straight, atol=1e-11)
    assert np.isfinite(step(pose, 1.0, 5e-324, 1.0)).all()


def test_step_rejects_bad_dt():
    with pytest.raises(ValueError):
        step([0, 0, 0], 1.0, 0.0, -0.1)
    with pytest.raises(ValueError):
        step([0, 0, 0], 1.0, 0.0, math.nan)


def test_wrap_angle():
    np.testing.assert_allclose(
        wrap_angle([math.pi, -math.pi, 3 * math.pi / 2, 0.1]), [-math.pi, -math.pi, -math.pi / 2, 0.1]
    )


def test_clamp_inputs_reports_clamps():
    u, omega, clamped = clamp_inputs([0.5, 1.5, -2.0, 0.7], [0.1, 0.0, 0.2, -4.0], umax=0.7, omega_max=1.0)
    np.testing.assert_array_equal(u, [0.5, 0.7, -0.7, 0.7])
    np.testing.assert_array_equal(omega, [0.1, 0.0, 0.2, -1.0])
    np.testing.assert_array_equal(clamped, [False, True, True, True])
    _, _, flag = clamp_inputs(0.7, -1.0, 0.7, 1.0)
    assert not flag
    with pytest.raises(ValueError, match="finite"):
        clamp_inputs([math.nan], [0.0], 1.0, 1.0)
    with pytest.raises(ValueError, match="finite"):
        clamp_inputs([0.0], [math.inf], 1.0, 1.0)


@pytest.mark.parametrize(
    "body", [CarBody.rectangle(0.5, 0.3), CarBody.circle(0.3), CarBody.rectangle(1.0, 0.3)]
)
@pytest.mark.parametrize("seed", range(8))
def test_spawn_poses_are_apart_in_right_lanes(body, seed):
    net = RoadNetwork.grid(3, 4, 3.0, (2.0, -1.0, 0.6))
    geometry = LaneGeometry(net, body.width)
    count = 16
    poses = spawn_poses(geometry, body, count, seed)
    assert poses.shape == (count, 3)
    assert colliding_pairs(poses, body) == []
    for pose, loc in zip(poses, geometry.locate_many(poses), strict=True):
        assert loc.on_road and loc.intersection is None and loc.side is not None and not loc.wrong_lane
        assert math.cos(pose[2] - net.segment_heading(loc.segment)) == pytest.approx(
            1.0 if loc.side == "right" else -1.0
        )
        # the whole body is in the car's lane, not across the centreline or in a square
        for corner in body.outline(pose, samples=16):
            corner_loc = geometry.locate(np.append(corner, pose[2]))
            assert corner_loc.segment == loc.segment and corner_loc.side == loc.side
    np.testing.assert_array_equal(poses, spawn_poses(geometry, body, count, seed))


def test_spawn_poses_refuse_when_lanes_are_full():
    body = CarBody.rectangle(0.5, 0.3)
    geometry = LaneGeometry(RoadNetwork.from_segments([[0, 0, 1, 0]], 3.0), body.width)
    assert len(spawn_poses(geometry, body, 4, 0)) == 4  # 1.8 m lane / 0.8 m pitch = 2 slots per lane
    with pytest.raises(ValueError, match="cannot place 5 cars"):
        spawn_poses(geometry, body, 5, 0)
    with pytest.raises(ValueError, match="does not fit"):
        spawn_poses(geometry, CarBody.circle(0.7), 1, 0)


@pytest.mark.skipif(not compiled.warm_up("unicycle_step"), reason="numba is not importable here: no compiled loop")
def test_the_compiled_step_is_numpys_bit_for_bit():
    """`step` of a state's cars with its compiled loop against numpy's path (the loop not loaded):
    random poses and inputs, turning in place, standing, zero and negative-zero rates, headings about
    +-pi, every coordinate to the bit."""
    rng = np.random.default_rng(5)
    n = 4000
    poses = np.column_stack([rng.uniform(-20, 20, (n, 2)), rng.choice([-math.pi, math.pi - 1e-12, 0.0, -0.0, 3.0], n)
                             + rng.choice([0.0, 1.0], n) * rng.uniform(-math.pi, math.pi, n)])
    u = rng.choice([0.0, -0.0, 0.5, -1.0], n) * rng.choice([1.0, 0.3], n)
    omega = rng.choice([0.0, -0.0, 1e-300, 2.0, -3.0], n) * rng.choice([1.0, 0.7], n)
    for dt in (0.05, 0.1, 0.0):
        got = step(poses, u, omega, dt)
        kernel = compiled._loaded.pop("unicycle_step")  # numpy's path while it is not loaded
        try:
            want = step(poses, u, omega, dt)
        finally:
            compiled._loaded["unicycle_step"] = kernel
        assert got.tobytes() == want.tobytes(), dt
