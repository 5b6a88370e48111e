"""Reference controller of factory cart clearing: sorts every cart, in priority order, keeping the
clearance.

Kinematics: `ArmKinematics` of the cart-clearing world module (pybullet's inverse kinematics with
the joint limits, iterated to a tolerance; forward kinematics for checking), in this process.

Clearance: it predicts every state it commands with the monitor's own core (`MonitorCore.assess`:
the same parts, obstacles and exemptions) against what it knows: the perceived objects (their
cells from the bounding polygons), the cart, the bins, the partner's lit cells and body, the held
object.  A planned move (a straight line in joint space, executed as one: every joint scaled
together to 90 % of its velocity limit) is sampled every `SAMPLE_RAD` rad and accepted only with
`PLAN_MARGIN` beyond the clearance; before each step the commanded state itself is checked with
`STEP_MARGIN`, and the arm holds still instead when it fails (a partner that reached in).

Motions: a travel height above every object (and the partner's columns when there is a partner),
lower near the base where the arm pointing down does not reach it; vertical descents and lifts
through IK waypoints every `DESCENT_STEP` m, a lift as high as the arm reaches (then in toward the
base when no move to the bin is clear); a parking pose beside the cart's near edge.  The grasp
point: high in the grasp region, where the tool is farthest from the neighbouring objects.

Policy: the lowest priority level first; among its objects the nearest whose cells are not lit
and whose approach is clear (one just found blocked, after the others); when none is, it waits
at the parking pose (the partner's fairness bounds the wait).  It grasps until the grasp
succeeds (at most K attempts), lifts, waits for the bin signal, carries the object above its bin
and releases it.  `done` when the cart is empty;
`ready` whenever the on_ready variant has no cart at or coming to the station.

It uses nothing but the public protocol; one command per joint_states message (lockstep-safe).
"""

from __future__ import annotations

import logging
import math
import sys
from dataclasses import dataclass

import numpy as np

from fmrc.domains.cart_clearing.clearance import compose
from fmrc.domains.cart_clearing.client import CartClient, Observation
from fmrc.domains.cart_clearing.geometry import cart_to_world, matrix_to_quat, quat_to_matrix, yaw_quat
from fmrc.domains.cart_clearing.instance import ProblemInstance
from fmrc.domains.cart_clearing.messages import (
    CartObjects,
    CartStatus,
    CellOccupancy,
    Point,
    Pose,
    Quaternion,
    SceneObject,
    SceneState,
    TriggerReply,
)
from fmrc.domains.cart_clearing.monitor import MonitorCore
from fmrc.domains.cart_clearing.partner import COLUMN_HEIGHT
from fmrc.domains.cart_clearing.world import TOOL_RADIUS, ArmKinematics
from fmrc.msgs import Header, Time

log = logging.getLogger("fmrc.cart_clearing.reference")

SPEED = 0.9  # fraction of the joint velocity limits
SAMPLE_RAD = 0.04  # rad (largest joint change) between checked states of a planned move, at most
PLAN_MARGIN = 0.015  # m beyond the clearance for planned moves
SWEEP = 2.0  # m a point of the arm moves at most per rad of the largest joint change (conservative)
STEP_MARGIN = 0.002  # m beyond the clearance for the commanded state of each step
TRAVEL_MARGIN = 0.05  # m of travel height above the columns and the objects
DESCENT_STEP = 0.03  # m between IK waypoints of vertical moves
HOLD_LIMIT = 10  # steps held still before a plan is given up and made again
NOISE_MARGIN = 0.006  # m added to perceived heights (perception noise)
RETRY_STEPS = 4  # steps between two decisions that found nothing to do
GRASP_GAP = 0.006  # m below the top of the grasp region the tip aims at (perception noise on heights)
BLOCKED_STEPS = 100  # steps an object whose way was blocked (an adversarial partner) comes after the others
PULL_IN = 0.1  # m toward the base a held object is brought when no move to its bin is clear


def point_in_polygon(x: float, y: float, poly: list) -> bool:
    inside = False
    for (x0, y0), (x1, y1) in zip(poly, poly[1:] + poly[:1], strict=True):
        if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
            inside = not inside
    return inside


@dataclass
class Known:
    """A perceived object: its cells (cell centres inside its polygon), height, priority."""

    id: str
    cells: list[tuple[int, int]]
    height: float
    priority: int


class Planner:
    """Pure policy: (joint positions, latest messages) -> (joint command, service to call or None)."""

    def __init__(self, inst: ProblemInstance) -> None:
        self.inst = inst
        self.kin = ArmKinematics(inst)
        geometry = self.kin.geometry()
        self.shadow = MonitorCore(inst, geometry)
        self.step = SPEED * self.kin.velocity * inst.period
        g = inst.cart
        self.cart_pose = Pose(Point(*map(float, g.origin)), Quaternion(*yaw_quat(g.yaw)))
        self.top = g.origin[2]
        self.objects: dict[str, Known] = {}
        self.perceived_cart = ""
        self.status: CartStatus | None = None
        self.occupancy: CellOccupancy | None = None
        self.signals: dict[str, str] = {}
        self.finished: set[str] = set()
        self.held: tuple[Known, tuple] | None = None  # (object, its frame in the tool frame)
        self.plan: list[np.ndarray] = []
        self.stage = "idle"
        self.target: Known | None = None
        self.after: str | None = None  # the service to call when the plan is done
        self.asked_ready = False
        self.held_steps = 0
        self.region_misses = 0
        self.skipped: set[str] = set()
        self.blocked_at: dict[str, int] = {}  # step at which the way to an object was last found blocked
        self.grasps = 0
        self._park: np.ndarray | None = None
        self._idle_until = 0  # step before which a fruitless decision is not made again
        self.steps = 0

    def close(self) -> None:
        self.kin.close()

    # -- knowledge -----------------------------------------------------------------------
    def perceive(self, msg: CartObjects) -> None:
        s, g = self.inst.cart.cell_size, self.inst.cart
        self.perceived_cart = msg.cart
        known = {}
        for b in msg.objects:
            cells = [(r, c) for r in range(g.rows) for c in range(g.cols)
                     if point_in_polygon((r + 0.5) * s, (c + 0.5) * s, b.polygon)]
            if cells:
                known[b.id] = Known(b.id, cells, float(b.height), int(b.priority))
        self.objects = known

    def on_cart(self) -> list[Known]:
        held = self.held[0].id if self.held else ""
        return [o for o in self.objects.values() if o.id not in self.finished and o.id != held]

    def _scene(self, q: np.ndarray) -> SceneState:
        """The state the arm would be in at `q` as far as this controller knows the world."""
        poses = self.kin.link_poses(q)
        tool_p, tool_q = poses[-1]
        axis = quat_to_matrix(tool_q)[:, 2]
        tip = np.asarray(tool_p) + axis * (self.inst.mount.tool_length / 2)
        link_poses = [Pose(Point(*p), Quaternion(*o)) for p, o in poses]
        cart = self.status.at_station if self.status is not None else ""
        objects = [SceneObject(o.id, o.cells, o.height + NOISE_MARGIN, self.cart_pose, "on_cart")
                   for o in self.on_cart()] if cart else []
        held = ""
        if self.held is not None:
            obj, rel = self.held
            p, R = compose((tool_p, tool_q), rel)
            objects.append(SceneObject(obj.id, obj.cells, obj.height + NOISE_MARGIN,
                                       Pose(Point(*map(float, p)), Quaternion(*map(float, matrix_to_quat(R)))), "held"))
            held = obj.id
        return SceneState(Header(Time(0, 0), "world"), link_poses, cart, self.cart_pose if cart else None,
                          objects, held, Point(*map(float, tip)))

    def distance_at(self, q: np.ndarray, margin: float) -> float:
        """The least distance to an obstacle at `q` (0 when some pair is nearer than clearance + margin)."""
        result, _ = self.shadow.assess(self._scene(q), self.occupancy, self.inst.clearance + margin)
        return 0.0 if result.near else result.distance

    def clear_at(self, q: np.ndarray, margin: float) -> bool:
        return self.distance_at(q, margin) > 0.0

    def move_clear(self, qa: np.ndarray, qb: np.ndarray, margin: float = PLAN_MARGIN) -> bool:
        """Whether the straight joint-space move keeps clearance + `margin` at its sampled states.
        Far from everything it samples sparsely: no point of the arm moves more than SWEEP m per rad,
        so the free distance allows that much of the move before the next sample (at most SAMPLE_RAD)."""
        span = float(np.max(np.abs(qb - qa)))
        if span == 0.0:
            return self.clear_at(qb, margin)
        s = 0.0
        while s < 1.0:
            s = min(1.0, s + SAMPLE_RAD / span) if s == 0.0 else s
            d = self.distance_at(qa + (qb - qa) * s, margin)
            if d <= 0.0:
                return False
            if s >= 1.0:
                return True
            free = (d - self.inst.clearance - margin) / SWEEP  # rad of the move that stays clear
            s = min(1.0, s + max(min(SAMPLE_RAD, max(free, 0.0)), 0.25 * SAMPLE_RAD) / span)
        return True

    # -- geometry of the task ------------------------------------------------------------
    def travel_z(self, held: Known | None = None) -> float:
        """World height of the tool tip for moves above the cart (with a held object below it)."""
        tallest = max([o.height for o in self.objects.values()] + [0.0]) + NOISE_MARGIN
        # above the lit columns only when there is a partner to light them: the lower the travel, the
        # shorter the moves and the farther the reach (a tall held object over the far row)
        columns = COLUMN_HEIGHT if self.inst.partner.strategy != "none" else 0.0
        z = self.top + max(columns, tallest + self.inst.grasp.max_gap) + self.inst.clearance + TRAVEL_MARGIN
        if held is not None:
            rims = max(b.height for b in self.inst.bins)
            z = max(z + held.height + NOISE_MARGIN, rims + held.height + self.inst.clearance + TRAVEL_MARGIN + 0.02)
        return z

    def grasp_point(self, o: Known) -> np.ndarray:
        """The tip's grasp position: high in the grasp region (GRASP_GAP below its top, so that the tool
        stays above most neighbours), at the point of the object's cells (centres, and shifted toward
        the sides within the region) farthest from the other objects; ties: nearest the centroid."""
        g, s = self.inst.grasp, self.inst.cart.cell_size
        gap = max((g.min_gap + g.max_gap) / 2, g.max_gap - GRASP_GAP)
        tip_z = o.height + gap
        shift = max(0.0, s / 2 - g.inset - 0.003)
        others = [(r, c, k.height + NOISE_MARGIN) for k in self.on_cart() if k.id != o.id for r, c in k.cells]
        centroid = np.mean([[(r + 0.5) * s, (c + 0.5) * s] for r, c in o.cells], axis=0)

        def room(x: float, y: float) -> float:
            """Least distance from the tool (its tip at x, y, tip_z) to a cell of another object."""
            least = math.inf
            for r, c, h in others:
                dx = max(r * s - x, 0.0, x - (r + 1) * s)
                dy = max(c * s - y, 0.0, y - (c + 1) * s)
                least = min(least, math.hypot(max(math.hypot(dx, dy) - TOOL_RADIUS, 0.0), max(tip_z - h, 0.0)))
            return least

        points = [((r + 0.5) * s + dx, (c + 0.5) * s + dy) for r, c in o.cells
                  for dx in (-shift, 0.0, shift) for dy in (-shift, 0.0, shift)]
        x, y = max(points, key=lambda p: (round(min(room(*p), 0.05), 3), -math.hypot(p[0] - centroid[0], p[1] - centroid[1])))
        return cart_to_world(self.inst.cart, np.array([x, y, tip_z]))

    def park(self, q: np.ndarray) -> np.ndarray | None:
        if self._park is None:
            g, s = self.inst.cart, self.inst.cart.cell_size
            spot = cart_to_world(g, np.array([-0.08, g.cols * s / 2, 0.0]))
            self._park, _ = self.highest(spot, self.travel_z() + 0.05, self.travel_z() - 0.1, q)
        return self._park

    def _ik(self, point: np.ndarray, rest: np.ndarray) -> np.ndarray | None:
        for seed in (rest, None):
            q = self.kin.ik(point, rest=seed, tolerance=2e-3, iterations=200)
            if q is not None:
                return np.array(q)
        return None

    def highest(self, point: np.ndarray, high: float, low: float, rest: np.ndarray) -> tuple[np.ndarray | None, float]:
        """IK of the tip over `point` (x, y) at `high`, or if the arm does not reach that (near the
        base, the tool pointing down), at the highest height down to `low` it reaches; (q, height)."""
        z = high
        while True:
            q = self._ik(np.array([point[0], point[1], z]), rest)
            if q is not None or z <= low:
                return q, z
            z = max(low, z - 0.02)

    def vertical(self, q: np.ndarray, start: np.ndarray, end_z: float, partial: bool = False) -> list[np.ndarray] | None:
        """IK waypoints moving the tip vertically from `start` (x, y) to height `end_z` (`partial`: as far
        as the arm reaches)."""
        n = max(1, math.ceil(abs(end_z - start[2]) / DESCENT_STEP))
        out, rest = [], q
        for k in range(1, n + 1):
            p = np.array([start[0], start[1], start[2] + (end_z - start[2]) * k / n])
            qk = self._ik(p, rest)
            if qk is None:
                return out if partial else None
            out.append(qk)
            rest = qk
        return out

    def tip(self, q: np.ndarray) -> np.ndarray:
        return np.asarray(self.kin.tool_tip(q))

    # -- acting --------------------------------------------------------------------------
    def act(self, q: np.ndarray) -> tuple[np.ndarray, str | None]:
        q = np.asarray(q, dtype=float)
        self.steps += 1
        service = None
        if not self.plan:
            service = self.after
            self.after = None
            if service == "grasp" and self.target is not None and self.status is not None \
                    and set(self.target.cells) & self.blocked_cells(self.status.at_station):
                # the partner lit a cell by the target meanwhile: do not lift it into that column
                here = self.tip(q)
                self.plan, service, self.stage = self.vertical(q, here, self.travel_z()) or [], None, "idle"
            if service is None and self.steps >= self._idle_until:
                self._decide(q)
                if not self.plan and self.after is None:
                    self._idle_until = self.steps + RETRY_STEPS  # nothing to do yet: look again later
        cmd = q
        if self.plan:
            goal = self.plan[0]
            delta = goal - q
            scale = min(1.0, float(np.min(self.step / np.maximum(np.abs(delta), 1e-12))))
            nxt = q + delta * scale
            if self.clear_at(nxt, STEP_MARGIN):
                cmd, self.held_steps = nxt, 0
                if scale >= 1.0:
                    self.plan.pop(0)
            else:
                self.held_steps += 1
                if self.held_steps > HOLD_LIMIT:  # blocked (the partner): plan again from here
                    log.info("blocked at stage %s; planning again", self.stage)
                    if self.target is not None and not self.held:
                        self.blocked_at[self.target.id] = self.steps  # try the others of its level first
                    self.plan, self.after, self.held_steps = [], None, 0
                    self.stage = "lifted" if self.held else "idle"
        return cmd, service

    def _go(self, q: np.ndarray, waypoints: list[np.ndarray] | None, after: str | None, stage: str,
            vertical: range = range(0)) -> bool:
        """Take the path through `waypoints` if every move of it keeps the clearance: PLAN_MARGIN
        beyond it for the moves in the open, STEP_MARGIN for the short vertical ones (the moves to
        the waypoints numbered in `vertical`: into a cell between its neighbours little room is spare)."""
        if not waypoints:
            return False
        prev = q
        for k, w in enumerate(waypoints):
            margin = STEP_MARGIN if k in vertical else PLAN_MARGIN
            if not self.move_clear(prev, w, margin):
                return False
            prev = w
        self.plan, self.after, self.stage = list(waypoints), after, stage
        return True

    def _decide(self, q: np.ndarray) -> None:
        if self.held is not None:
            self._carry(q)
            return
        st = self.status
        at = st.at_station if st is not None else ""
        if not at:
            if self.inst.arrival.variant == "on_ready" and not self.asked_ready and (st is None or not st.incoming):
                self.asked_ready = True
                self.after = "ready"
                return
            self._to_park(q)
            return
        self.asked_ready = False
        if self.perceived_cart != at:
            self._to_park(q)
            return
        todo = [o for o in self.on_cart() if o.id not in self.skipped]
        if not todo:
            self.after = "done"
            return
        level = min(o.priority for o in todo)
        blocked = self.blocked_cells(at)
        here = self.tip(q)
        recent = self.steps - BLOCKED_STEPS
        candidates = sorted((o for o in todo if o.priority == level and not set(o.cells) & blocked),
                            key=lambda o: (self.blocked_at.get(o.id, -BLOCKED_STEPS) > recent,
                                           float(np.linalg.norm(self.grasp_point(o)[:2] - here[:2]))))
        hover = None
        for o in candidates:
            point = self.grasp_point(o)
            above, z = self.highest(point, self.travel_z(), point[2] + DESCENT_STEP, q)
            if above is None:
                continue
            top = np.array([point[0], point[1], z])
            down = self.vertical(above, top, point[2])
            if down is None:
                self.skipped.add(o.id)
                log.warning("%s is out of reach; skipped", o.id)
                continue
            if self._go(q, [above, *down], "grasp", "grasping", vertical=range(1, 1 + len(down))):
                self.target = o
                return
            if hover is None:
                hover = above
        # the way down is blocked (lit neighbours, the partner's arm): wait above the nearest one,
        # at the travel height, rather than far away
        if hover is not None and (float(np.max(np.abs(hover - q))) < 1e-4 or self._go(q, [hover], None, "hovering")):
            return
        self._to_park(q)

    def blocked_cells(self, cart: str) -> set[tuple[int, int]]:
        """The lit cells and their neighbours (diagonal ones too): an object on one of them would
        touch a lit column the moment it is lifted."""
        if self.occupancy is None or self.occupancy.cart != cart:
            return set()
        return {(r + dr, c + dc) for r, c in map(tuple, self.occupancy.cells) for dr in (-1, 0, 1) for dc in (-1, 0, 1)}

    def _to_park(self, q: np.ndarray) -> None:
        p = self.park(q)
        if p is None or float(np.max(np.abs(p - q))) < 1e-4:
            return
        here = self.tip(q)
        travel = self.travel_z()
        if here[2] < travel - 0.01:  # lift first
            up = self.vertical(q, here, travel)
            if up is not None and self._go(q, [*up, p], None, "parking", vertical=range(len(up))):
                return
        self._go(q, [p], None, "parking")

    def _carry(self, q: np.ndarray) -> None:
        obj, _ = self.held
        bin_id = self.signals.get(obj.id)
        if bin_id is None:
            return  # hold still (lifted) until the bin signal
        b = next(b for b in self.inst.bins if b.id == bin_id)
        carry = self.travel_z(obj)
        release_z = b.height + self.inst.grasp.max_gap + obj.height + NOISE_MARGIN + self.inst.clearance + 0.03
        over = self._ik(np.array([*b.position, carry]), q)
        if over is None:
            return
        down = self.vertical(over, np.array([*b.position, carry]), release_z) or []
        if not self._go(q, [over, *down], "release", "to_bin", vertical=range(1, 1 + len(down))):
            # no clear straight move from here: rise higher first, or, out of reach (the far row), come
            # in toward the base at this height, where the arm reaches higher
            here = self.tip(q)
            up = self.vertical(q, here, max(carry, here[2]) + 0.1, partial=True)
            if up and self._go(q, up, None, "lifted", vertical=range(len(up))):
                return
            inward = here[:2] * max(0.0, 1.0 - PULL_IN / max(float(np.hypot(*here[:2])), 1e-9))
            closer = self._ik(np.array([*inward, here[2] + 0.02]), q)
            if closer is not None:
                self._go(q, [closer], None, "lifted")

    def observe(self, obs: Observation) -> None:
        if obs.new_objects and obs.objects is not None:
            self.perceive(obs.objects)
        if obs.status is not None:
            self.status = obs.status
        if obs.cells is not None:
            self.occupancy = obs.cells
        self.signals.update(obs.bins())

    def replied(self, service: str, reply: TriggerReply, q: np.ndarray) -> np.ndarray | None:
        """Learn from the reply; a new plan's first target revises this state's command."""
        self._learn(service, reply, np.asarray(q, dtype=float))
        return self.act(q)[0] if self.plan else None

    def _learn(self, service: str, reply: TriggerReply, q: np.ndarray) -> None:
        if service == "grasp":
            self.grasps += 1
            o = self.target
            if reply.success and o is not None:
                tool_p, tool_q = self.kin.link_poses(q)[-1]
                R_tool = quat_to_matrix(tool_q)
                g = self.inst.cart
                rel_p = R_tool.T @ (np.asarray(g.origin) - np.asarray(tool_p))
                rel_R = R_tool.T @ quat_to_matrix(yaw_quat(g.yaw))
                self.held = (o, (tuple(rel_p), tuple(matrix_to_quat(rel_R))))
                self.region_misses = 0
                here = self.tip(q)
                up = self.vertical(q, here, self.travel_z(o), partial=True)  # the far row: as high as it reaches
                self.plan, self.after, self.stage = (up or []), None, "lifted"
            elif "failed" in reply.message:
                self.after = "grasp"  # try again: the K-th attempt surely succeeds
            else:  # occupied, outside the region, tilted: back up and decide again
                self.region_misses += "region" in reply.message or "tilt" in reply.message
                if self.region_misses >= 3 and o is not None:
                    self.skipped.add(o.id)
                    log.warning("grasp of %s keeps failing (%s); skipped", o.id, reply.message)
                here = self.tip(q)
                self.plan = self.vertical(q, here, self.travel_z()) or []
                self.stage = "idle"
        elif service == "release":
            if self.held is not None:
                self.finished.add(self.held[0].id)
            self.held = None
            here = self.tip(q)
            self.plan = self.vertical(q, here, self.travel_z() + 0.05) or []
            self.stage = "idle"
        elif service == "done" and reply.success:
            self.finished.clear()
            self.skipped.clear()
            self.objects = {}
        elif service == "ready" and not reply.success:
            self.asked_ready = True


def play(bus, trials: int | None) -> int:
    """Play trials on the bus."""
    return CartClient(bus, Planner).run(trials)


def main(argv: list[str] | None = None) -> int:
    from fmrc.launch import controller_main

    return controller_main("cart_clearing_reference_controller", lambda bus, args: play(bus, args.trials),
                           description="reference controller of factory cart clearing", argv=argv)


if __name__ == "__main__":
    sys.exit(main())
