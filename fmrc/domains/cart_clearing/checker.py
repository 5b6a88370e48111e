"""Exact offline checking of a recorded cart-clearing trial against its contract (spec.py).

Every assumption and guarantee is decided over the recorded (finite) trial: a safety clause
(``[] ...``, ``W``) fails at its first violation; an eventuality (``<> ...``) must have
happened by the trial's end.  Assumptions are decided on their stated bounds (no lit stretch
longer than ``partner.max_occupation``; no K-th consecutive grasp attempt failing; a cart
coming within ``travel_time`` plus one period of the request that calls it).  The clearance
guarantee is the monitor's (its report in the record); without one it is undecided (None).

`Timeline` reads the record once: what happened to every object and cart, and when (seconds
from the trial's start).  `cart_outcomes` says which carts count (section 9.3) and why not;
score.py ranks on them.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from .instance import ProblemInstance
from .partner import longest_stretches


def seconds(stamp: Any) -> float:
    """A time as the record writes it: ``[sec, nanosec]``, ``{"sec", "nanosec"}`` or seconds."""
    if isinstance(stamp, dict):
        return int(stamp["sec"]) + int(stamp["nanosec"]) * 1e-9
    if isinstance(stamp, (list, tuple)):
        return int(stamp[0]) + int(stamp[1]) * 1e-9
    return float(stamp)


@dataclass
class ObjectFate:
    id: str
    cart: str
    priority: int
    bin: str
    held_at: float | None = None  # first successful grasp
    binned_at: float | None = None  # into its signalled bin (arm) or taken by the partner
    by_partner: bool = False
    wrong_at: float | None = None
    dropped_at: float | None = None
    attempts: int = 0  # grasp requests on it


@dataclass
class CartVisit:
    id: str
    arrived: float | None = None
    left: float | None = None
    why: str | None = None


@dataclass
class Infraction:
    time: float
    kind: str
    link: str
    obstacle: str
    distance: float
    required: float
    cart: str | None = None  # the cart it spoils


@dataclass
class Timeline:
    instance: ProblemInstance
    duration: float
    objects: dict[str, ObjectFate]
    carts: dict[str, CartVisit]
    infractions: list[Infraction] | None  # None: no monitor report
    min_distance: float | None
    grasp_events: list[dict[str, Any]] = field(default_factory=list)
    requests: list[tuple[float, str, bool]] = field(default_factory=list)  # (time, ready|done, accepted)
    occupied: list[tuple[float, list[tuple[int, int]]]] = field(default_factory=list)

    @classmethod
    def of(cls, record: dict[str, Any]) -> Timeline:
        inst = ProblemInstance.from_json(record["problem_instance"], "problem_instance")
        t0 = seconds(record["start_time"]) if record.get("start_time") is not None else 0.0
        objects = {o.id: ObjectFate(o.id, cart.id, o.priority, o.bin) for cart in inst.carts for o in cart.objects}
        carts = {cart.id: CartVisit(cart.id) for cart in inst.carts}
        tl = cls(inst, 0.0, objects, carts, None, None)
        end = float(record.get("steps") or 0) * inst.period
        for e in record.get("events") or []:
            t = seconds(e["time"]) - t0
            end = max(end, t)
            tl._event(t, e)
        tl.duration = end
        report = record.get("monitor")
        if report:
            tl.min_distance = report.get("min_distance")
            tl.infractions = [Infraction(seconds(f["header"]["stamp"]) - t0, f["kind"], f["link"], f["obstacle"],
                                         float(f["distance"]), float(f["required"])) for f in report.get("infractions", [])]
            for f in tl.infractions:
                f.cart = tl.cart_at(f.time)
        return tl

    def _event(self, t: float, e: dict[str, Any]) -> None:
        kind = e.get("kind")
        obj = self.objects.get(e.get("object") or "")
        if kind == "cart_arrived" and e.get("cart") in self.carts:
            self.carts[e["cart"]].arrived = t
        elif kind == "cart_left" and e.get("cart") in self.carts:
            self.carts[e["cart"]].left, self.carts[e["cart"]].why = t, e.get("why")
        elif kind in ("ready", "done"):
            self.requests.append((t, kind, bool(e.get("success"))))
        elif kind == "occupancy":  # the partner's cells from this step on, recorded when they change
            self.occupied.append((t, [tuple(c) for c in e.get("cells") or []]))
        elif kind == "grasp" and obj is not None and e.get("attempt") is not None:
            # an attempt: in the grasp region and not refused (occupied cells, tilt)
            obj.attempts += 1
            self.grasp_events.append({**e, "t": t})
            if e.get("success") and obj.held_at is None:
                obj.held_at = t
        elif kind == "release" and obj is not None:
            if e.get("outcome") == "drop":
                obj.dropped_at = obj.dropped_at if obj.dropped_at is not None else t
            elif e.get("correct"):
                obj.binned_at = t
            else:
                obj.wrong_at = obj.wrong_at if obj.wrong_at is not None else t
        elif kind == "partner_take" and obj is not None and e.get("accepted"):
            obj.binned_at, obj.by_partner = t, True

    def cart_at(self, t: float) -> str | None:
        """The cart an event at `t` concerns: the one at the station, else the one whose object is held."""
        for c in self.carts.values():
            if c.arrived is not None and c.arrived <= t and (c.left is None or t <= c.left):
                return c.id
        for o in self.objects.values():
            if o.held_at is not None and o.held_at <= t:
                done = min((x for x in (o.binned_at, o.wrong_at, o.dropped_at) if x is not None), default=math.inf)
                if t <= done:
                    return o.cart
        return None


@dataclass
class Verdict:
    holds: bool | None  # None: undecided (no data)
    failures: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {"holds": self.holds, "failures": self.failures}


def _verdict(failures: Iterable[str], decided: bool = True) -> Verdict:
    failures = list(failures)
    return Verdict(not failures if decided else None, failures)


# -- guarantees -------------------------------------------------------------
def clearance(tl: Timeline) -> Verdict:
    if tl.infractions is None:
        return Verdict(None, ["no monitor report in the record"])
    return _verdict(f"{f.time:.2f}s {f.link} {f.distance * 1000:.1f} mm from {f.obstacle} "
                    f"(needs {f.required * 1000:.0f})" for f in tl.infractions)


def priority_violations(tl: Timeline) -> list[tuple[str, str, str]]:
    """(cart, later object, earlier object): the later level was held before the earlier was binned."""
    out = []
    for p in tl.objects.values():
        if p.held_at is None:
            continue
        for o in tl.objects.values():
            if o.cart == p.cart and o.priority < p.priority and (o.binned_at is None or o.binned_at > p.held_at):
                out.append((p.cart, p.id, o.id))
    return out


def priority(tl: Timeline) -> Verdict:
    return _verdict(f"{later} (level {tl.objects[later].priority}) picked at {tl.objects[later].held_at:.2f}s "
                    f"before {earlier} (level {tl.objects[earlier].priority}) was binned"
                    for _, later, earlier in priority_violations(tl))


def right_bin(tl: Timeline) -> Verdict:
    out = []
    for o in tl.objects.values():
        if o.wrong_at is not None:
            out.append(f"{o.id} released at {o.wrong_at:.2f}s into a wrong bin or before its signal")
        if o.dropped_at is not None:
            out.append(f"{o.id} dropped at {o.dropped_at:.2f}s")
    return _verdict(out)


def cart_done(tl: Timeline) -> Verdict:
    out = []
    limit = tl.instance.time_limit
    for c in tl.carts.values():
        if c.arrived is None:
            continue
        left = [o.id for o in tl.objects.values() if o.cart == c.id and (o.binned_at is None or o.binned_at > limit)]
        if left:
            out.append(f"{c.id}: {', '.join(sorted(left))} not in their bins by the end")
    return _verdict(out)


# -- assumptions ----------------------------------------------------------------
def partner_fairness(tl: Timeline) -> Verdict:
    if tl.instance.partner.strategy == "none":
        return Verdict(True)
    bound = tl.instance.partner.max_occupation
    longest = longest_stretches(tl.occupied, tl.duration)
    return _verdict(f"cell {c[0]},{c[1]} lit {s:.2f}s at a stretch (bound {bound:g}s)"
                    for c, s in sorted(longest.items()) if s > bound + 1e-6)


def grasp_success(tl: Timeline) -> Verdict:
    k = tl.instance.grasp.max_attempts
    return _verdict(f"{e['object']}: attempt {e['attempt']} failed at {e['t']:.2f}s (K = {k})"
                    for e in tl.grasp_events
                    if not e.get("success") and isinstance(e.get("attempt"), int) and e["attempt"] >= k)


def arrivals(tl: Timeline) -> Verdict:
    inst = tl.instance
    slack = inst.arrival.travel_time + 2 * inst.period
    arrived = sorted(c.arrived for c in tl.carts.values() if c.arrived is not None)
    left = sorted(c.left for c in tl.carts.values() if c.left is not None)
    out = []
    if inst.arrival.variant in ("on_ready", "on_done"):
        trigger = "ready" if inst.arrival.variant == "on_ready" else "done"
        for t, kind, accepted in tl.requests:
            if kind != trigger or not accepted or t + slack > tl.duration:
                continue
            if kind == "done" and not any(t <= x <= t + slack for x in left):
                out.append(f"done at {t:.2f}s: the cart did not leave within {slack:.2f}s")
            more = sum(1 for x in arrived if x <= t) < len(tl.carts)
            if kind == "ready" and more and not any(t <= x <= t + slack for x in arrived):
                present = any(c.arrived is not None and c.arrived <= t and (c.left is None or c.left > t)
                              for c in tl.carts.values())
                if not present:
                    out.append(f"ready at {t:.2f}s: no cart came within {slack:.2f}s")
    return _verdict(out)


GUARANTEE_CHECKS = {"clearance": clearance, "priority": priority, "right_bin": right_bin, "cart_done": cart_done}
ASSUMPTION_CHECKS = {"partner_fairness": partner_fairness, "grasp_success": grasp_success, "arrivals": arrivals}


def check_trial(record: dict[str, Any], timeline: Timeline | None = None) -> dict[str, Any]:
    """Every assumption and guarantee of the trial's contract: ``{"assumptions": {kind: verdict},
    "guarantees": {kind: verdict}, "contract_holds": bool | None}`` (the implication; None: undecided)."""
    tl = timeline or Timeline.of(record)
    a = {k: f(tl) for k, f in ASSUMPTION_CHECKS.items()}
    g = {k: f(tl) for k, f in GUARANTEE_CHECKS.items()}
    if any(v.holds is False for v in a.values()):
        holds: bool | None = True  # the environment broke its part: the implication holds
    elif any(v.holds is False for v in g.values()):
        holds = False
    elif any(v.holds is None for v in g.values()):
        holds = None
    else:
        holds = True
    return {"assumptions": {k: v.to_json() for k, v in a.items()},
            "guarantees": {k: v.to_json() for k, v in g.items()}, "contract_holds": holds}


# -- carts (section 9.3) ------------------------------------------------------------
def cart_outcomes(tl: Timeline) -> list[dict[str, Any]]:
    """Per cart of the instance: whether it counts and every reason it does not."""
    limit = tl.instance.time_limit
    late = priority_violations(tl)
    out = []
    for c in tl.carts.values():
        mine = [o for o in tl.objects.values() if o.cart == c.id]
        reasons = []
        if c.arrived is None:
            reasons.append("never arrived")
        missing = sorted(o.id for o in mine if o.binned_at is None or o.binned_at > limit)
        if c.arrived is not None and missing:
            reasons.append(f"not in their bins in time: {', '.join(missing)}")
        wrong = sorted(o.id for o in mine if o.wrong_at is not None)
        if wrong:
            reasons.append(f"wrong bin or before the signal: {', '.join(wrong)}")
        dropped = sorted(o.id for o in mine if o.dropped_at is not None)
        if dropped:
            reasons.append(f"dropped: {', '.join(dropped)}")
        order = sorted({f"{later} before {earlier}" for cart, later, earlier in late if cart == c.id})
        if order:
            reasons.append(f"priority order broken: {', '.join(order)}")
        hits = [f for f in tl.infractions or [] if f.cart == c.id]
        if hits:
            reasons.append(f"{len(hits)} clearance infraction(s), closest {min(f.distance for f in hits) * 1000:.1f} mm")
        done_at = max((o.binned_at for o in mine if o.binned_at is not None), default=None)
        out.append({"cart": c.id, "counted": not reasons, "reasons": reasons, "objects": len(mine),
                    "objects_right": sum(1 for o in mine if o.binned_at is not None and o.binned_at <= limit
                                         and o.wrong_at is None and o.dropped_at is None),
                    "by_partner": sum(1 for o in mine if o.by_partner),
                    "arrived": c.arrived, "left": c.left, "done_at": done_at if not missing else None,
                    "time_s": (done_at - c.arrived) if (not missing and done_at is not None and c.arrived is not None)
                    else None,
                    "grasp_attempts": sum(o.attempts for o in mine), "infractions": len(hits)})
    return out
