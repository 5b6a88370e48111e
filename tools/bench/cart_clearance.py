"""Benchmark: the clearance monitor's query cost per step (target < 2 ms), against a baseline
in the same run.

Scenes: a generated instance with a full 5 x 4 cart (20 objects of one cell, so every object
is an obstacle), the arm (its 7 links, base, mount, tool) at random IK poses over the cart and
the bins, a held object every other step, and two lit cells with the partner's body.  Measured
per step: the monitor core's whole `observe` (scene sync, exemptions, the pruned fcl query,
records, labels) and the pruned query alone, against the baseline: every part-obstacle pair
computed by fcl (`exhaustive=True`, the naive all-pairs way).  Both give the same minimum
distance on every scene (checked).  Times are this thread's CPU time (`time.thread_time`), so that
a loaded machine (other processes on the cores) does not inflate them; the ratio to the baseline
is the robust figure.  The forward kinematics that make the scenes (pybullet) are
not timed.

    PYTHONPATH=. python tools/bench/cart_clearance.py [--steps 400] [--seed 1]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from fmrc.domains.cart_clearing.generator import draw_instance  # noqa: E402
from fmrc.domains.cart_clearing.geometry import cart_to_world, yaw_quat  # noqa: E402
from fmrc.domains.cart_clearing.instance import TrialsConfig  # noqa: E402
from fmrc.domains.cart_clearing.messages import (  # noqa: E402
    CellOccupancy,
    PartnerShape,
    Point,
    Pose,
    Quaternion,
    SceneObject,
    SceneState,
)
from fmrc.domains.cart_clearing.monitor import MonitorCore, pose_of  # noqa: E402
from fmrc.domains.cart_clearing.partner import PartnerCore  # noqa: E402
from fmrc.domains.cart_clearing.world import ArmKinematics  # noqa: E402
from fmrc.msgs import Header, Time  # noqa: E402


def scenes(steps: int, seed: int):
    conf = TrialsConfig.from_json({"rows_bounds": [5, 5], "cols_bounds": [4, 4], "fill_bounds": [1, 1],
                                   "object_cells_bounds": [1, 1], "carts_bounds": [1, 1]})
    inst = draw_instance(conf, seed)
    kin = ArmKinematics(inst)
    rng = np.random.default_rng(seed)
    g, s = inst.cart, inst.cart.cell_size
    cart_pose = Pose(Point(*map(float, g.origin)), Quaternion(*yaw_quat(g.yaw)))
    objects = inst.carts[0].objects
    partner = PartnerCore("random", g.rows, g.cols, s, 5.0, seed)
    lit = [(g.rows - 1, 0), (g.rows - 1, 1)]
    partner.hand = partner.hand_goal(lit)
    body = []
    for prim in partner.body():
        from fmrc.domains.cart_clearing.clearance import compose
        from fmrc.domains.cart_clearing.geometry import matrix_to_quat

        p, R = compose(pose_of(cart_pose), (prim.position, prim.orientation))
        body.append(PartnerShape(prim.kind, list(prim.size), Pose(Point(*map(float, p)),
                                                                   Quaternion(*map(float, matrix_to_quat(R))))))
    out, q = [], kin.home
    while len(out) < steps:
        if rng.random() < 0.7:
            target = cart_to_world(g, np.array([rng.uniform(0, g.rows * s), rng.uniform(0, g.cols * s),
                                                rng.uniform(0.05, 0.3)]))
        else:
            b = inst.bins[int(rng.integers(len(inst.bins)))]
            target = np.array([*b.position, b.height + rng.uniform(0.05, 0.3)])
        sol = kin.ik(target, rest=q, tolerance=5e-3)
        if sol is None:
            continue
        q = np.array(sol)
        links = [Pose(Point(*p), Quaternion(*o)) for p, o in kin.link_poses(q)]
        tip = kin.tool_tip(q)
        k = len(out)
        on_cart = [SceneObject(o.id, [tuple(c) for c in o.cells], o.height, cart_pose, "on_cart") for o in objects]
        held = ""
        if k % 2:  # a held object under the tip
            o = on_cart.pop(int(rng.integers(len(on_cart))))
            held = o.id
            on_cart.append(SceneObject(o.id, o.cells, o.height, Pose(Point(*map(float, tip - [0.02, 0.02, o.height + 0.01])),
                                                                     cart_pose.orientation), "held"))
        stamp = Time(100 + k // 20, (k % 20) * 50_000_000)
        state = SceneState(Header(stamp, "world"), links, inst.carts[0].id, cart_pose, on_cart, held, Point(*map(float, tip)))
        occ = CellOccupancy(Header(stamp, "world"), inst.carts[0].id, lit, body)
        out.append((state, occ))
    geometry = kin.geometry()
    kin.close()
    return inst, geometry, out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    inst, geometry, states = scenes(args.steps, args.seed)
    core = MonitorCore(inst, geometry)
    parts = len(geometry.links) + 1
    observe, pruned, full, queries = [], [], [], []
    for state, occ in states:
        t0 = time.thread_time()
        core.observe(state, occ)
        observe.append(time.thread_time() - t0)
        # the query alone, pruned and exhaustive, on the scene the monitor just synchronised
        poses = {n: pose_of(p) for n, p in zip(core.links, state.link_poses, strict=True)}
        held = next((o for o in state.objects if o.state == "held"), None)
        if held is not None:
            poses[f"held:{held.id}"] = pose_of(held.pose)
        exempt = core._exempt(state, held)
        t0 = time.thread_time()
        a = core.scene.query(poses, inst.clearance, exempt)
        pruned.append(time.thread_time() - t0)
        t0 = time.thread_time()
        b = core.scene.query(poses, inst.clearance, exempt, exhaustive=True)
        full.append(time.thread_time() - t0)
        queries.append((a.exact_queries, b.exact_queries))
        if abs(a.distance - b.distance) > 1e-12 or a.near != b.near:
            print(f"MISMATCH at {state.header.stamp}: {a.distance} vs {b.distance}")
            return 1
    obstacles = len(core.scene.obstacles)

    def ms(v):
        return f"median {statistics.median(v) * 1e3:.3f} ms, p95 {np.percentile(v, 95) * 1e3:.3f} ms, " \
               f"max {max(v) * 1e3:.3f} ms"

    print(f"{len(states)} scenes: {parts} parts (links, mount, tool, held object), about {obstacles} obstacles "
          f"(cart, bins, {len(inst.carts[0].objects)} objects, 2 lit columns, the partner)")
    print(f"monitor observe (whole step):   {ms(observe)}")
    print(f"pruned query:                   {ms(pruned)}; exact pair queries: "
          f"median {statistics.median([x for x, _ in queries]):.0f}")
    print(f"baseline (every pair exactly):  {ms(full)}; exact pair queries: "
          f"median {statistics.median([y for _, y in queries]):.0f}")
    print(f"speed-up of the pruned query over the baseline: {statistics.median(full) / statistics.median(pruned):.1f}x; "
          f"target: observe < 2 ms per step -> {'met' if statistics.median(observe) < 2e-3 else 'NOT met'} "
          f"(p95 {'met' if np.percentile(observe, 95) < 2e-3 else 'not met'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
