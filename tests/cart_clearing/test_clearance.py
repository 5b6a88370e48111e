"""Clearance distances on hand-made poses against independent computations: closed forms for
spheres and boxes, and a bounded least-squares solve (scipy) for two oriented boxes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from fmrc.domains.cart_clearing.clearance import ClearanceScene, box, capsule, cylinder, sphere
from fmrc.domains.cart_clearing.geometry import quat_to_matrix

UP = (0.0, 0.0, 0.0, 1.0)


def _yaw(angle: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(angle / 2), math.cos(angle / 2))


def _box_box_reference(sa, ta, qa, sb, tb, qb) -> float:
    """min |p - q| over p in box a, q in box b: a convex bounded problem in the boxes' own coordinates."""
    Ra, Rb = quat_to_matrix(qa), quat_to_matrix(qb)
    ta, tb = np.asarray(ta, float), np.asarray(tb, float)

    def residual(x):
        return ta + Ra @ x[:3] - tb - Rb @ x[3:]

    def f(x):
        r = residual(x)
        return r @ r, np.concatenate([2 * Ra.T @ r, -2 * Rb.T @ r])

    half = np.concatenate([sa, sb]) / 2
    best = math.inf
    for start in (np.zeros(6), half * 0.5):
        res = minimize(f, start, jac=True, method="L-BFGS-B", bounds=[(-h, h) for h in half],
                       options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 500})
        best = min(best, math.sqrt(max(0.0, res.fun)))
    return best


def _point_box(p, size, t, q) -> float:
    local = quat_to_matrix(q).T @ (np.asarray(p, float) - np.asarray(t, float))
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
    for k in range(36):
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
    assert checked >= 18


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
    for _ in range(8):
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


# -- the monitor core on hand-made scenes -------------------------------------------------
def _monitor_setup():
    from fmrc.domains.cart_clearing.messages import ArmGeometry, LinkGeometry, Point, Pose, Quaternion, Shape
    from fmrc.domains.cart_clearing.monitor import MonitorCore
    from fmrc.msgs import Time

    from .records import instance

    inst = instance()  # cart origin (0.36, -0.16, 0.25), cells of 8 cm, clearance 2 cm, bins at y = +-0.5
    origin = Pose(Point(0, 0, 0), Quaternion(0, 0, 0, 1))
    geometry = ArmGeometry(Time(1, 0), "kuka_iiwa", [
        LinkGeometry("link_1", [Shape("box", [0.1, 0.1, 0.3], origin)]),
        LinkGeometry("mount", [Shape("cylinder", [0.05, 0.02], origin)]),
        LinkGeometry("tool", [Shape("cylinder", [0.015, 0.06], origin)]),
    ])
    return inst, MonitorCore(inst, geometry)


def _state(k, tip, objects=(), held="", cart="cart_0"):
    from fmrc.domains.cart_clearing.messages import Point, Pose, Quaternion, SceneState
    from fmrc.msgs import Header, Time

    x, y, z = tip
    up = Quaternion(0, 0, 0, 1)
    links = [Pose(Point(0, 0, 0.15), up), Pose(Point(x, y, z + 0.07), up), Pose(Point(x, y, z + 0.03), up)]
    cart_pose = Pose(Point(0.36, -0.16, 0.25), up) if cart else None
    return SceneState(Header(Time(100, k * 50_000_000), "world"), links, cart, cart_pose, list(objects), held,
                      Point(x, y, z))


def _object(oid, cells, height, pose=None, state="on_cart"):
    from fmrc.domains.cart_clearing.messages import Point, Pose, Quaternion, SceneObject

    pose = pose or Pose(Point(0.36, -0.16, 0.25), Quaternion(0, 0, 0, 1))
    return SceneObject(oid, cells, height, pose, state)


def test_monitor_tool_over_its_target_is_exempt_and_neighbours_are_not():
    inst, core = _monitor_setup()
    # object a on cell (0, 0) (world x 0.36..0.44, y -0.16..-0.08), 5 cm high; object b, 15 cm, on (1, 0)
    objs = [_object("a", [(0, 0)], 0.05), _object("b", [(1, 0)], 0.15)]
    above_a = (0.40, -0.12, 0.25 + 0.05 + 0.01)  # the tip 1 cm over a's top, 4 cm from b's side
    labels, new = core.observe(_state(0, above_a, objs), None)
    # tool-a exempt (grasp corridor); b is 4 cm - 1.5 cm (tool radius) = 2.5 cm from the tool: clear;
    # the mount (radius 5 cm) at 6..8 cm over a's top, below b's top: 4 cm - 5 cm < 0 -> contact with b
    assert [(f.link, f.obstacle, f.kind) for f in new] == [("mount", "object:b", "collision")]
    assert labels[0] == "clearance_violated" and "present_cart_0" in labels
    # the same contact at the next step is not recorded again
    _, new = core.observe(_state(1, above_a, objs), None)
    assert new == []
    assert core.min_distance == 0.0 and core.summary()["exempt_steps"] == 2


def test_monitor_columns_partner_body_and_bins():
    from fmrc.domains.cart_clearing.messages import CellOccupancy, PartnerShape, Point, Pose, Quaternion
    from fmrc.msgs import Header, Time

    inst, core = _monitor_setup()
    up = Quaternion(0, 0, 0, 1)
    tip = (0.40, -0.12 + 0.08 * 2, 0.25 + 0.20)  # over cell (0, 2), 20 cm over the top: columns reach 15 cm
    occ = CellOccupancy(Header(Time(100, 0), "world"), "cart_0", [(0, 2)], [])
    labels, new = core.observe(_state(0, tip), occ)
    assert "lit_0_2" in labels and new == []  # the tip's 5 cm above the column (its 3 cm tool reach: 2 cm)
    low = (tip[0], tip[1], 0.25 + 0.16)
    _, new = core.observe(_state(1, low), occ)
    assert {(f.link, f.obstacle) for f in new} == {("tool", "column:0,2")}
    body = CellOccupancy(Header(Time(100, 0), "world"), "cart_0", [],
                         [PartnerShape("sphere", [0.05], Pose(Point(0.40, 0.04 + 0.075, 0.25 + 0.14), up))])
    _, new = core.observe(_state(2, low), body)
    # the hand is 6 cm beside the tool's axis and 2 cm below its tip: 1.3 cm from it; the mount is 3.4 cm away
    assert {(f.link, f.obstacle) for f in new} == {("tool", "partner")}
    assert new[0].distance == pytest.approx(math.hypot(0.06, 0.02) - 0.05, abs=1e-6)
    # over bin_a (centre (0, 0.5), walls 20 cm high): the tool tip 1 cm over its wall's top
    _, new = core.observe(_state(3, (0.0, 0.5 - 0.095, 0.21), cart=""), None)
    assert {(f.link, f.obstacle) for f in new} == {("tool", "bin:bin_a")}
    report = core.report(Time(100, 0))
    assert report.steps == 4 and len(report.infractions) == 3 and report.labels


def test_monitor_held_object_lifting_and_carrying():
    from fmrc.domains.cart_clearing.messages import Point, Pose, Quaternion

    inst, core = _monitor_setup()
    neighbour = _object("b", [(0, 1)], 0.05)
    up = Quaternion(0, 0, 0, 1)
    # a (cell (0, 0), 5 cm) just grasped: it still touches the cart and b, in its lift corridor: exempt
    lifted = Pose(Point(0.36, -0.16, 0.25 + 0.001), up)
    held = _object("a", [(0, 0)], 0.05, lifted, "held")
    _, new = core.observe(_state(0, (0.40, -0.12, 0.25 + 0.051), [neighbour, held], held="a"), None)
    assert new == []
    # carried sideways 3 cm at the same height: out of the corridor, touching b
    moved = Pose(Point(0.36, -0.16 + 0.03, 0.25 + 0.001), up)
    held = _object("a", [(0, 0)], 0.05, moved, "held")
    _, new = core.observe(_state(1, (0.40, -0.09, 0.25 + 0.051), [neighbour, held], held="a"), None)
    assert ("held:a", "object:b") in {(f.link, f.obstacle) for f in new}
    assert any(f.link == "held:a" and f.obstacle == "cart" for f in new)


def test_monitor_node_over_the_bus_reports_and_survives_bad_input(bus_factory):
    """The monitor node on a real Zenoh session: a trial's instance, geometry and scenes in, a
    malformed scene and one with the wrong number of link poses counted and skipped, the
    infraction streamed, the report sent when the runner ends the trial."""
    import json as _json
    import threading
    import time as _time

    from fmrc.domains.cart_clearing import protocol as P
    from fmrc.domains.cart_clearing.messages import ClearanceInfraction, MonitorReport
    from fmrc.domains.cart_clearing.monitor_node import MonitorNode
    from fmrc.msgs import LabelStamped, ProblemInstanceJSON, Time

    inst, core = _monitor_setup()
    node = MonitorNode(bus_factory("cart_clearing_monitor"))
    runner = bus_factory("cart_clearing_runner")
    got: dict[str, list] = {"report": [], "infraction": [], "labels": []}
    lock = threading.Lock()

    def keep(name):
        def on(msg):
            with lock:
                got[name].append(msg)
        return on

    runner.subscribe(P.REPORT, MonitorReport, keep("report"))
    runner.subscribe(P.INFRACTIONS, ClearanceInfraction, keep("infraction"))
    runner.subscribe(P.LABELS, LabelStamped, keep("labels"))
    pubs = {k: runner.publisher(k) for k in (P.INSTANCE, P.ARM_GEOMETRY, P.SCENE)}
    _time.sleep(1.0)  # let the subscriptions meet
    stamp = Time(100, 0)
    pubs[P.INSTANCE].put(ProblemInstanceJSON(stamp, _json.dumps(inst.public().to_dict())))
    _time.sleep(0.3)
    import msgspec

    pubs[P.ARM_GEOMETRY].put(msgspec.structs.replace(core.geometry, instance_stamp=stamp))
    _time.sleep(0.3)
    objs = [_object("a", [(0, 0)], 0.05), _object("b", [(1, 0)], 0.15)]
    pubs[P.SCENE].put(_state(0, (0.40, -0.12, 0.31), objs))  # the mount touches b (see above)
    pubs[P.SCENE].put_bytes(b'{"header": 3}')
    bad = _state(1, (0.40, -0.12, 0.31), objs)
    pubs[P.SCENE].put(type(bad)(bad.header, bad.link_poses[:2], bad.cart, bad.cart_pose, bad.objects, bad.held,
                                bad.tool_tip))
    last = _state(2, (0.40, -0.12, 0.45), objs)
    pubs[P.SCENE].put(last)
    _time.sleep(0.5)
    pubs[P.INSTANCE].put(ProblemInstanceJSON(last.header.stamp, ""))
    deadline = _time.monotonic() + 10
    while _time.monotonic() < deadline and not got["report"]:
        node.tick()
        _time.sleep(0.1)
    with lock:
        assert len(got["report"]) == 1, "no report"
        report = got["report"][0]
        assert report.instance_stamp == stamp and report.steps == 2
        assert [(f.link, f.obstacle) for f in report.infractions] == [("mount", "object:b")]
        assert report.summary["skipped_messages"] == {"malformed scene": 1, "bad scene": 1}
        assert [(f.link, f.obstacle) for f in got["infraction"]] == [("mount", "object:b")]
        assert got["labels"] and got["labels"][0].label[0] == "clearance_violated"


def test_parts_placed_together_match_each_part_alone_and_bodies_come_back_unchanged():
    """The query places every part in one batch (a quadratic form of each quaternion): each part alone
    in its own scene (one part, one primitive placed by itself) gives the same distances; a quaternion
    of any length is the same rotation; an obstacle removed and set again is the same body."""
    rng = np.random.default_rng(5)
    scene, poses = _scene(rng)
    together = scene.query(poses, 0.3, exhaustive=True).near
    parts = {f"link_{i}": [capsule(0.05, 0.2), sphere(0.06, (0, 0, 0.15))] for i in range(6)}
    parts["mount"] = [cylinder(0.08, 0.02)]
    parts["held"] = [box((0.1, 0.2, 0.05)), box((0.1, 0.1, 0.05), (0.1, 0.05, 0))]
    alone = {}
    for name, prims in parts.items():
        one = ClearanceScene({name: prims})
        for obstacle in scene.obstacles:
            body = scene._obstacles[obstacle]
            one.set_obstacle(obstacle, body.primitives, (body.pose[0], body.pose[1]))
        alone.update(one.query({name: poses[name]}, 0.3, exhaustive=True).near)
    assert together == pytest.approx(alone, abs=1e-12) and together
    scaled = {n: (p, tuple(3.7 * np.asarray(q))) for n, (p, q) in poses.items()}
    assert scene.query(scaled, 0.3, exhaustive=True).near == pytest.approx(together, abs=1e-9)
    body = scene._obstacles["object_3"]
    scene.remove_obstacle("object_3")
    assert all(o != "object_3" for _, o in scene.query(poses, 0.3).near)
    scene.set_obstacle("object_3", body.primitives, (body.pose[0], body.pose[1]))
    assert scene._obstacles["object_3"] is body
    assert scene.query(poses, 0.3, exhaustive=True).near == pytest.approx(together, abs=1e-12)
    with pytest.raises(ValueError, match="quaternion"):
        scene.query({**poses, "mount": (poses["mount"][0], (0.0, 0.0, 0.0, 0.0))})
