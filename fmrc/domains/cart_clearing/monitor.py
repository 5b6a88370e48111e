"""The clearance monitor's pure core: per state, the least distance between the robot and every
obstacle, typed infraction records and the labels of the step.

The robot's parts: every link of ArmGeometry (the arm's links, ``mount``, ``tool``) and the
held object (``held:<id>``, one box per cell).  The obstacles: the cart's body (``cart``: a box
over the grid from the floor to the top surface, while a cart is at the station), every bin's
floor slab and walls (``bin:<id>``), every object on the cart (``object:<id>``), the columns
over the cells the partner lights (``column:<r>,<c>``, up to `partner.COLUMN_HEIGHT` above the
top) and the partner's body (``partner``).

What the robot may touch (exempt pairs):

- the tool and its grasp target: the object under the tool tip (its footprint holds the tip's
  x, y) while the tip is at most ``grasp.max_gap + clearance`` above its top: the corridor in
  which the tool comes down to the grasp region;
- a just-grasped object and what it lay among: the held object against the cart and the other
  objects while it is still in its lift corridor (its frame less than ``clearance`` from where it
  lay, horizontally, and turned less than 0.05 rad).

Infractions: one record per (part, obstacle) pair when its distance drops below the clearance
(``kind: clearance``), and one more if it then reaches contact (``kind: collision``); a pair
that gets clear again may be recorded again later.  Labels of a step: ``clear`` or
``clearance_violated``, ``held_<object>``, ``lit_<r>_<c>`` for every lit cell, ``present_<cart>``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ...msgs import Header, Time
from .clearance import Clearance, ClearanceScene, Pose, Primitive, box
from .geometry import quat_to_matrix, static_boxes, world_to_cart, yaw_quat
from .instance import ProblemInstance
from .messages import ArmGeometry, CellOccupancy, ClearanceInfraction, MonitorReport, SceneObject, SceneState
from .messages import Pose as PoseMsg
from .partner import COLUMN_HEIGHT
from .spec import prop

LIFT_TURN = 0.05  # rad: a held object turned more than this has left its lift corridor


def pose_of(p: PoseMsg) -> Pose:
    return ((p.position.x, p.position.y, p.position.z),
            (p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w))


def arm_parts(geometry: ArmGeometry) -> dict[str, list[Primitive]]:
    """The arm's links as clearance parts (their primitives in the link frames)."""
    return {link.name: [Primitive(s.type, tuple(s.size), *pose_of(s.origin)) for s in link.shapes]
            for link in geometry.links}


def object_boxes(cells: Iterable[tuple[int, int]], height: float, cell_size: float) -> list[Primitive]:
    """An object's geometry in its footprint frame: one box per cell."""
    s = cell_size
    return [box((s, s, height), ((r + 0.5) * s, (c + 0.5) * s, height / 2)) for r, c in cells]


def cart_pose(instance: ProblemInstance) -> Pose:
    g = instance.cart
    return tuple(g.origin), yaw_quat(g.yaw)


def static_obstacles(instance: ProblemInstance, cart_present: bool) -> dict[str, list[Primitive]]:
    """The cart body (``cart``) and each bin's slab and walls (``bin:<id>``), world frame."""
    out: dict[str, list[Primitive]] = {}
    for name, centre, size, q in static_boxes(instance, cart_present):
        key = "cart" if name == "cart" else "bin:" + name.rsplit(".", 1)[0]
        out.setdefault(key, []).append(box(tuple(size), tuple(centre), tuple(q)))
    return out


@dataclass
class MonitorCore:
    """Watches one trial; `observe` takes every state in order, with the partner's cells then lit."""

    instance: ProblemInstance
    geometry: ArmGeometry
    scene: ClearanceScene = field(init=False)
    steps: int = 0
    last_ns: int | None = None  # stamp of the last state observed
    min_distance: float | None = None
    closest: tuple[str, str] | None = None
    infractions: list[ClearanceInfraction] = field(default_factory=list)
    label_log: list[list[Any]] = field(default_factory=list)
    _pairs: dict[tuple[str, str], str] = field(default_factory=dict)
    _objects: dict[str, SceneObject] = field(default_factory=dict)  # as last synchronised
    _shapes: dict[tuple, list[Primitive]] = field(default_factory=dict)
    _columns: frozenset = frozenset()
    _held: str = ""
    _cart: str = ""
    _labels: list[str] | None = None
    _exempted: bool = False
    _body: tuple = ()
    part_min: dict[str, float] = field(default_factory=dict)
    exempt_steps: int = 0

    def __post_init__(self) -> None:
        self.links = [link.name for link in self.geometry.links]
        self.scene = ClearanceScene(arm_parts(self.geometry))
        for name, prims in static_obstacles(self.instance, cart_present=False).items():
            self.scene.set_obstacle(name, prims)

    def assess(self, state: SceneState, occupancy: CellOccupancy | None = None, threshold: float | None = None
               ) -> tuple[Clearance, frozenset]:
        """The clearance of a state (pairs nearer than `threshold`, default the instance's clearance)
        and the lit cells, recording nothing: what a controller predicts a move with."""
        if len(state.link_poses) != len(self.links):
            raise ValueError(f"the scene has {len(state.link_poses)} link poses, the arm geometry {len(self.links)} links")
        self._sync_cart(state)
        self._sync_objects(state)
        lit = frozenset(tuple(c) for c in occupancy.cells) if occupancy is not None and occupancy.cart == state.cart \
            else frozenset()
        self._sync_columns(lit)
        body = tuple(occupancy.body) if occupancy is not None else ()
        if body != self._body:  # a new fcl object only when the partner moved
            self._body = body
            if body:
                self.scene.set_obstacle("partner", [Primitive(b.type, tuple(b.size), *pose_of(b.pose)) for b in body])
            else:
                self.scene.remove_obstacle("partner")
        poses = {name: pose_of(p) for name, p in zip(self.links, state.link_poses, strict=True)}
        held = next((o for o in state.objects if o.state == "held"), None)
        if held is not None and self._held:
            poses[f"held:{held.id}"] = pose_of(held.pose)
        exempt = self._exempt(state, held)
        self._exempted = bool(exempt)
        threshold = self.instance.clearance if threshold is None else threshold
        return self.scene.query(poses, threshold, exempt), lit

    def observe(self, state: SceneState, occupancy: CellOccupancy | None = None
                ) -> tuple[list[str], list[ClearanceInfraction]]:
        """Labels of the state and the infractions that begin at it."""
        inst = self.instance
        result, lit = self.assess(state, occupancy)
        self.exempt_steps += self._exempted
        self.steps += 1
        stamp = state.header.stamp
        self.last_ns = stamp.to_ns()
        if result.part is not None and (self.min_distance is None or result.distance < self.min_distance):
            self.min_distance, self.closest = result.distance, (result.part, result.obstacle)
        for (part, _), d in result.near.items():
            self.part_min[part] = min(self.part_min.get(part, math.inf), d)
        new = []
        for pair, d in sorted(result.near.items()):
            kind = "collision" if d <= 0.0 else "clearance"
            before = self._pairs.get(pair)
            if before is None or (before == "clearance" and kind == "collision"):
                f = ClearanceInfraction(Header(stamp, "world"), kind, pair[0], pair[1], d, inst.clearance)
                self.infractions.append(f)
                new.append(f)
            self._pairs[pair] = "collision" if kind == "collision" or before == "collision" else "clearance"
        for pair in [p for p in self._pairs if p not in result.near]:
            del self._pairs[pair]
        labels = ["clear" if not result.near else "clearance_violated"]
        if state.held:
            labels.append(f"held_{prop(state.held)}")
        labels += [f"lit_{r}_{c}" for r, c in sorted(lit)]
        if state.cart:
            labels.append(f"present_{prop(state.cart)}")
        if labels != self._labels:
            self._labels = labels
            self.label_log.append([stamp.sec, stamp.nanosec, labels])
        return labels, new

    def _sync_cart(self, state: SceneState) -> None:
        if state.cart != self._cart:
            self._cart = state.cart
            if state.cart:
                self.scene.set_obstacle("cart", static_obstacles(self.instance, cart_present=True)["cart"])
            else:
                self.scene.remove_obstacle("cart")

    def _sync_objects(self, state: SceneState) -> None:
        on_cart = {o.id: o for o in state.objects if o.state == "on_cart"}
        for oid in [k for k in self._objects if k not in on_cart]:
            self.scene.remove_obstacle(f"object:{oid}")
            del self._objects[oid]
        for oid, o in on_cart.items():
            last = self._objects.get(oid)
            if last == o:
                continue  # the same message fields: nothing moved (most objects, most steps)
            if last is None or last.cells != o.cells or last.height != o.height:
                self.scene.set_obstacle(f"object:{oid}", self._boxes(o), pose_of(o.pose))
            else:
                self.scene.move_obstacle(f"object:{oid}", pose_of(o.pose))
            self._objects[oid] = o
        held = state.held
        if held != self._held:
            if self._held:
                self.scene.remove_part(f"held:{self._held}")
            h = next((o for o in state.objects if o.id == held), None) if held else None
            if h is not None:
                self.scene.set_part(f"held:{held}", self._boxes(h))
            self._held = held if h is not None else ""

    def _boxes(self, o: SceneObject) -> list[Primitive]:
        """The object's boxes, built once per shape (an object goes from the cart to the tool and back)."""
        key = (o.id, tuple(map(tuple, o.cells)), o.height)
        if key not in self._shapes:
            self._shapes[key] = object_boxes(o.cells, o.height, self.instance.cart.cell_size)
        return self._shapes[key]

    def _sync_columns(self, lit: frozenset) -> None:
        if lit == self._columns:
            return
        s = self.instance.cart.cell_size
        for r, c in self._columns - lit:
            self.scene.remove_obstacle(f"column:{r},{c}")
        for r, c in lit - self._columns:
            self.scene.set_obstacle(f"column:{r},{c}", [box((s, s, COLUMN_HEIGHT),
                                                            ((r + 0.5) * s, (c + 0.5) * s, COLUMN_HEIGHT / 2))],
                                    cart_pose(self.instance))
        self._columns = lit

    def _exempt(self, state: SceneState, held: SceneObject | None) -> list[tuple[str, str]]:
        inst = self.instance
        out = []
        tip = world_to_cart(inst.cart, (state.tool_tip.x, state.tool_tip.y, state.tool_tip.z))
        s = inst.cart.cell_size
        cell = (math.floor(tip[0] / s), math.floor(tip[1] / s))
        for o in state.objects:
            if o.state == "on_cart" and tip[2] - o.height <= inst.grasp.max_gap + inst.clearance \
                    and cell in {tuple(c) for c in o.cells}:  # the cheap test first: the tip is mostly high
                out.append(("tool", f"object:{o.id}"))
        if held is not None and state.cart_pose is not None and self._in_lift_corridor(held, state.cart_pose):
            name = f"held:{held.id}"
            out.append((name, "cart"))
            out += [(name, f"object:{o.id}") for o in state.objects if o.state == "on_cart"]
        return out

    def _in_lift_corridor(self, held: SceneObject, lay: PoseMsg) -> bool:
        (p, q), (p0, q0) = pose_of(held.pose), pose_of(lay)
        shift = math.hypot(p[0] - p0[0], p[1] - p0[1])
        turn = quat_to_matrix(q0).T @ quat_to_matrix(q)
        angle = math.acos(max(-1.0, min(1.0, (np.trace(turn) - 1) / 2)))
        return shift < self.instance.clearance and angle < LIFT_TURN

    def summary(self) -> dict[str, Any]:
        kinds = {k: sum(1 for f in self.infractions if f.kind == k) for k in ("clearance", "collision")}
        return {"infractions": kinds, "closest": list(self.closest) if self.closest else None,
                "part_min_below_clearance": self.part_min, "exempt_steps": self.exempt_steps,
                "clearance": self.instance.clearance}

    def report(self, instance_stamp: Time) -> MonitorReport:
        return MonitorReport(instance_stamp, self.steps, self.min_distance, self.summary(), list(self.infractions),
                             self.label_log)
