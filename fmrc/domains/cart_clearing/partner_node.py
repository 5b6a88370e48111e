"""The partner's node (`fmrc node cart-clearing-partner`): PartnerCore on the bus, its own process.

Per trial it reads the public instance (the strategy and its fairness bound; strategy ``none``:
it stays silent), the arm's geometry, the perception (the objects' priorities) and every scene
(the true cells of the objects, the arm's link poses, the tool tip).  It answers each scene with
a CellOccupancy stamped like it: the cells it lights for the next period and its body (torso,
forearm, hand) as world-frame shapes.  The helpful partner hands an object over with the
``partner/take`` service.  Before it lights cells it checks, with the clearance geometry, that
no arm part (nor the held object) is within ``clearance + ARM_MARGIN`` plus what the arm can
cover in a period (``ARM_SPEED`` x period) of their columns or of its forearm reaching for them.  Scenes are handled on a
worker thread, newest first (in lockstep the runner waits for each answer, so none is skipped).
"""

from __future__ import annotations

import argparse
import json
import logging
import threading
import zlib
from typing import TYPE_CHECKING

import numpy as np

from ...bus import BusConfig, BusError
from ...launch import NODE_EXIT_BOUND_S, StopFlag
from ...msgs import Header, ProblemInstanceJSON
from .clearance import ClearanceScene, compose
from .geometry import matrix_to_quat, world_to_cart
from .instance import ProblemInstance
from .messages import (
    ArmGeometry,
    CartObjects,
    CellOccupancy,
    PartnerShape,
    PartnerTake,
    Point,
    Pose,
    Quaternion,
    SceneState,
    TriggerReply,
)
from .monitor import arm_parts, cart_pose, object_boxes, pose_of
from .monitor_node import catch_up
from .partner import ObjectView, PartnerCore
from .protocol import ARM_GEOMETRY, CELLS, INSTANCE, OBJECTS, SCENE, TAKE

if TYPE_CHECKING:  # `fmrc` registers this node's command without joining the bus (nor importing zenoh)
    from ...bus import Bus

log = logging.getLogger("fmrc.cart_clearing.partner")

NODE = "cart_clearing_partner"
ARM_MARGIN = 0.03  # m beyond the clearance and the arm's next step: how close the partner reaches in
ARM_SPEED = 2.0  # m/s: what a point of the arm may cover at most (the arms' joint limits), per period


def partner_seed(msg: ProblemInstanceJSON) -> int:
    """Reproducible per instance: the same instance (same stamp and text) plays the same partner."""
    return zlib.crc32(f"{msg.stamp.sec}.{msg.stamp.nanosec}:{msg.problemjson}".encode())


class PartnerAgent:
    """One trial's partner without the bus: each scene (and the perceived priorities) ->
    (the CellOccupancy answering it, the object to take now or None).  The node and the
    in-process benchmark play it alike."""

    def __init__(self, inst: ProblemInstance, seed: int, geometry: ArmGeometry | None = None) -> None:
        p, g = inst.partner, inst.cart
        self.inst = inst
        self.core = PartnerCore(p.strategy, g.rows, g.cols, g.cell_size, p.max_occupation, seed)
        self.arm: ClearanceScene | None = None
        self.links: list[str] = []
        self._t0: float | None = None
        self._last_tip: np.ndarray | None = None
        if geometry is not None:
            self.set_geometry(geometry)

    def set_geometry(self, geometry: ArmGeometry) -> None:
        self.arm = ClearanceScene(arm_parts(geometry))
        self.links = [link.name for link in geometry.links]

    def answer(self, scene: SceneState, priorities: dict[str, int]) -> tuple[CellOccupancy, str | None]:
        inst, core, arm = self.inst, self.core, self.arm
        if self._t0 is None:
            self._t0 = scene.header.stamp.to_seconds()
        t = scene.header.stamp.to_seconds() - self._t0
        # the helpful partner works only on perceived objects (it needs their priorities)
        objects = {o.id: ObjectView(tuple(map(tuple, o.cells)), priorities.get(o.id, 0))
                   for o in scene.objects if o.state == "on_cart"
                   and (core.strategy != "helpful" or o.id in priorities)}
        tip = world_to_cart(inst.cart, (scene.tool_tip.x, scene.tool_tip.y, scene.tool_tip.z))
        held = priorities.get(scene.held) if scene.held else None
        # the arm moves on before the lit cells reach it (its next state is not known when the
        # partner answers this one): keep away by what it can cover in a period, or twice what the
        # tool did in the last one if that is more
        moved = 0.0 if self._last_tip is None else float(np.linalg.norm(tip - self._last_tip))
        self._last_tip = tip
        margin = inst.clearance + ARM_MARGIN + max(2 * moved, ARM_SPEED * inst.period)

        def arm_clear_of(cells) -> bool:
            """No arm part near the columns of `cells` nor near the forearm reaching for them."""
            if arm is None or len(scene.link_poses) != len(self.links):
                return False  # without the arm's geometry it does not reach in
            frame = cart_pose(inst)
            added = {f"column:{r},{c}": [core.column((r, c))] for r, c in cells}
            added["reach"] = core.reach(cells)
            for name, prims in added.items():
                arm.set_obstacle(name, prims, frame)
            held = next((o for o in scene.objects if o.state == "held"), None)
            if held is not None:  # what the arm carries is kept away from too
                arm.set_part("held", object_boxes(held.cells, held.height, inst.cart.cell_size))
            try:
                poses = {n: pose_of(p) for n, p in zip(self.links, scene.link_poses, strict=True)}
                if held is not None:
                    poses["held"] = pose_of(held.pose)
                return not arm.query(poses, margin).near
            finally:
                for name in added:
                    arm.remove_obstacle(name)
                arm.remove_part("held")

        decision = core.step(t, scene.cart, objects if scene.cart else {}, tip, held, inst.period, arm_clear_of)
        return CellOccupancy(Header(scene.header.stamp, "world"), scene.cart, sorted(decision.cells),
                             self.body()), decision.take

    def body(self) -> list[PartnerShape]:
        out = []
        frame = cart_pose(self.inst)
        for prim in self.core.body():
            p, R = compose(frame, (prim.position, prim.orientation))
            q = matrix_to_quat(R)
            out.append(PartnerShape(prim.kind, list(prim.size), Pose(Point(*map(float, p)), Quaternion(*map(float, q)))))
        return out


class PartnerNode:
    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._instance: ProblemInstance | None = None
        self._stamp = None
        self._agent: PartnerAgent | None = None
        self._priorities: dict[str, int] = {}
        self._pending: SceneState | None = None
        self._closed = False
        self.answers = 0
        self.takes: list[tuple[str, bool]] = []
        self._pub = bus.publisher(CELLS, latched=True)
        bus.subscribe(INSTANCE, ProblemInstanceJSON, self.on_instance)
        bus.subscribe(ARM_GEOMETRY, ArmGeometry, self.on_geometry)
        bus.subscribe(OBJECTS, CartObjects, self.on_objects)
        bus.subscribe(SCENE, SceneState, self.on_scene)
        self._worker = threading.Thread(target=self._work, name="partner", daemon=True)
        self._worker.start()

    def catch_up(self) -> None:
        catch_up(self.bus, self.on_instance, self.on_geometry)

    def close(self) -> None:
        with self._wake:
            self._closed = True
            self._wake.notify_all()
        self._worker.join(timeout=2.0)

    # -- inputs ----------------------------------------------------------------------
    def on_instance(self, msg: ProblemInstanceJSON) -> None:
        with self._lock:
            if not msg.problemjson:
                self._instance = self._agent = None
                self._pending = None
                return
            if msg.stamp == self._stamp and self._instance is not None:
                return
            try:
                inst = ProblemInstance.from_json(json.loads(msg.problemjson))
            except (ValueError, TypeError) as exc:
                log.warning("instance refused: %s", exc)
                return
            self._instance, self._stamp, self._priorities = inst, msg.stamp, {}
            self._agent = None if inst.partner.strategy == "none" else PartnerAgent(inst, partner_seed(msg))
            if self._agent is not None:
                log.info("partner %s for the trial of %s", inst.partner.strategy, msg.stamp.as_pair())

    def on_geometry(self, msg: ArmGeometry) -> None:
        with self._lock:
            if self._agent is not None and msg.instance_stamp == self._stamp:
                self._agent.set_geometry(msg)

    def on_objects(self, msg: CartObjects) -> None:
        with self._lock:
            self._priorities.update({o.id: o.priority for o in msg.objects})

    def on_scene(self, msg: SceneState) -> None:
        with self._wake:
            if self._agent is None:
                return
            self._pending = msg
            self._wake.notify_all()

    # -- the worker --------------------------------------------------------------------
    def _work(self) -> None:
        while True:
            with self._wake:
                while self._pending is None and not self._closed:
                    self._wake.wait(0.5)
                if self._closed:
                    return
                scene, self._pending = self._pending, None
                agent, priorities = self._agent, dict(self._priorities)
            if agent is None:
                continue
            try:
                occupancy, take = agent.answer(scene, priorities)
                if take is not None:
                    self._take(take)
                self._pub.put(occupancy)
                self.answers += 1
            except Exception:  # a bug here must not silence the partner for the rest of the session
                log.exception("partner step failed at %s", scene.header.stamp.as_pair())
                self._pub.put(CellOccupancy(scene.header, scene.cart, [], []))

    def _take(self, oid: str) -> None:
        try:
            reply = self.bus.call(TAKE, PartnerTake(oid), TriggerReply, timeout=2.0)
            self.takes.append((oid, reply.success))
            if not reply.success:
                log.info("take %s refused: %s", oid, reply.message)
        except BusError as exc:
            self.takes.append((oid, False))
            log.warning("take %s: %s", oid, exc)


def serve(args: argparse.Namespace, bus_config: BusConfig) -> int:
    """`fmrc node cart-clearing-partner`: until a signal arrives."""
    from ...bus import Bus

    bus = Bus(bus_config, NODE)
    stop = StopFlag().install(exit_within=NODE_EXIT_BOUND_S)
    node = None
    try:
        node = PartnerNode(bus)
        node.catch_up()
        log.info("partner ready")
        stop.wait()
    finally:
        if node is not None:
            node.close()
        bus.close()
    return 0
