"""A minimal scripted cart-clearing controller for the tests and the benchmark: it really picks
and places, through the public protocol only (no clearance planning: that is the reference
controller's).

Policy: objects by priority level (then id) from the perception key; for each, joint-space
moves (rate-limited to 90 % of the velocity limits) above it, down into the grasp region,
grasp until it succeeds, up, wait for the bin signal, above the signalled bin, release; then
done when the cart is empty; ready whenever the on_ready variant has no cart coming.

Run as a process: ``python tests/cart_clearing/scripted.py --connect EP [--trials N]``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

if __package__ in (None, ""):  # run as a script: the repository's fmrc
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from fmrc.domains.cart_clearing.client import CartClient, Observation  # noqa: E402
from fmrc.domains.cart_clearing.instance import ProblemInstance  # noqa: E402
from fmrc.domains.cart_clearing.messages import (  # noqa: E402
    CartObjects,
    CartStatus,
    TriggerReply,
)
from fmrc.domains.cart_clearing.world import World  # noqa: E402

LIFT = 0.10  # m above an object's top (or a bin's rim) to travel at
GRASP_GAP = 0.012  # m: where the tip goes for a grasp (inside the region [min_gap, max_gap])


def point_in_polygon(x: float, y: float, poly: list) -> bool:
    inside = False
    for (x0, y0), (x1, y1) in zip(poly, poly[1:] + poly[:1], strict=True):
        if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
            inside = not inside
    return inside


class Picker:
    """Pure policy: (joint positions, latest messages) -> (joint target, service to call or None)."""

    def __init__(self, inst: ProblemInstance) -> None:
        self.inst = inst
        self.world = World()
        self.world.reset(inst)
        _, _, self.vmax = self.world.joint_limits()
        self.objects: CartObjects | None = None
        self.status: CartStatus | None = None
        self.signals: dict[str, str] = {}
        self.finished: set[str] = set()  # objects dealt with
        self.goal: np.ndarray | None = None
        self.stage = "idle"
        self.current: tuple[str, np.ndarray, float] | None = None  # (object, grasp point, top)
        self.asked_ready = False
        self.grasps = 0

    def close(self) -> None:
        self.world.close()

    def _grasp_point(self, box) -> np.ndarray:
        """The centre of a cell inside the (noisy) polygon, in the world frame."""
        s, g = self.inst.cart.cell_size, self.inst.cart
        centres = [((r + 0.5) * s, (c + 0.5) * s) for r in range(g.rows) for c in range(g.cols)
                   if point_in_polygon((r + 0.5) * s, (c + 0.5) * s, box.polygon)]
        x, y = centres[0] if centres else np.mean(box.polygon, axis=0)
        return self.world.cart_to_world(np.array([x, y, box.height]))

    def _move(self, q: np.ndarray) -> np.ndarray:
        step = 0.9 * self.vmax * self.inst.period
        return q + np.clip(self.goal - q, -step, step)

    def _at_goal(self, q: np.ndarray) -> bool:
        return self.goal is not None and bool(np.all(np.abs(self.goal - q) < 1e-4))

    def act(self, q: np.ndarray) -> tuple[np.ndarray, str | None]:
        """The next joint target and the service to call after this step (None: none)."""
        q = np.asarray(q, dtype=float)
        if self.goal is None:
            self.goal = q.copy()
        service = None
        if self.stage == "idle":
            service = self._choose(q)
        elif self._at_goal(q):
            service = self._arrived(q)
        return self._move(q), service

    def _choose(self, q: np.ndarray) -> str | None:
        st, objs = self.status, self.objects
        at_station = st.at_station if st is not None else ""
        if not at_station:
            if self.inst.arrival.variant == "on_ready" and not self.asked_ready and (st is None or not st.incoming):
                self.asked_ready = True
                return "ready"
            return None
        self.asked_ready = False
        if objs is None or objs.cart != at_station:
            return None  # not perceived yet
        todo = [b for b in objs.objects if b.id not in self.finished]
        if not todo:
            return "done"
        box = min(todo, key=lambda b: (b.priority, b.id))
        point = self._grasp_point(box)
        self.current = (box.id, point, box.height)
        self.goal = self.world.ik(point + [0, 0, LIFT], rest=q)
        self.stage = "above"
        return None

    def _arrived(self, q: np.ndarray) -> str | None:
        oid, point, _ = self.current
        if self.stage == "above":
            self.goal, self.stage = self.world.ik(point + [0, 0, GRASP_GAP], rest=q), "down"
        elif self.stage == "down":
            self.grasps += 1
            return "grasp"
        elif self.stage == "lift":
            if oid in self.signals:
                b = next(b for b in self.inst.bins if b.id == self.signals[oid])
                self.goal = self.world.ik(np.array([*b.position, b.height + LIFT]), rest=q)
                self.stage = "to_bin"
        elif self.stage == "to_bin":
            return "release"
        return None

    def observe(self, obs: Observation) -> None:
        if obs.objects is not None:
            self.objects = obs.objects
        if obs.status is not None:
            self.status = obs.status
        self.signals.update(obs.bins())

    def replied(self, service: str, reply: TriggerReply, q: np.ndarray) -> None:
        if service == "grasp" and reply.success:
            self.goal, self.stage = self.world.ik(self.current[1] + [0, 0, LIFT], rest=q), "lift"
        elif service == "grasp" and "grasp region" in reply.message:  # the object is gone (the partner took it)
            self.finished.add(self.current[0])
            self.stage = "idle"
        elif service == "release":
            self.finished.add(self.current[0])
            self.stage = "idle"
        elif service == "done":
            self.finished.clear()


def play(bus, trials: int | None) -> int:
    """Play trials on the bus with the SDK's client: one command per joint_states message."""
    return CartClient(bus, Picker).run(trials)


def main() -> int:
    from fmrc.launch import controller_main

    return controller_main("cart_scripted_controller", lambda bus, args: play(bus, args.trials),
                           description="scripted cart-clearing test controller")


if __name__ == "__main__":
    sys.exit(main())
