"""The cart-clearing scenario as an LTL contract (assumptions -> guarantees), in SPIN syntax.

Atomic propositions (object, cart and bin ids with every character outside [A-Za-z0-9_]
turned into ``_``):

- ``lit_R_C``: the partner occupies cell (R, C) (the light under it is on).
- ``grasp_O``: a grasp is requested with the tool in the grasp region of object O.
- ``held_O``: the arm holds O.  ``binned_O``: O is in its signalled bin (put there by the arm,
  or by the partner).  ``wrong_O``: O was released into a bin other than its signalled one,
  or before the signal.  ``dropped_O``: O was released over no bin.
- ``present_K``: cart K is at the station; ``cleared_K``: every object of cart K is binned.
- ``ready`` / ``done``: the robot said it is ready for a cart / done with the one there;
  ``more``: carts remain to come; ``present``: some cart is at the station; ``arrives``: a cart
  arrives at the station.
- ``clear``: every arm part is at least the instance's clearance from every obstacle.

Assumptions (the environment's part):

- partner fairness, per cell: ``[]<> !lit_R_C`` (bounded: no stretch exceeds ``partner.max_occupation``);
- grasps eventually succeed, per object: ``([]<> grasp_O) -> <> held_O`` (bounded: K attempts);
- arrivals, by variant: on_ready ``[] ((ready && more && !present) -> <> present)``; on_done
  ``[] (done -> <> !present) && [] ((!present && more) -> <> present)``; rate ``[] (more -> <> arrives)``.

Guarantees (the robot's part):

- clearance always: ``[] clear``;
- priority order, per pair O, P of one cart with level(O) < level(P): ``(!held_P W binned_O)``
  (weak until: P may stay on the cart);
- right bins, per object: ``[] !wrong_O && [] !dropped_O``;
- every cart eventually done, per cart: ``[] (present_K -> <> cleared_K)``.

`checker.py` decides each of them over a recorded trial.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from .instance import ProblemInstance


@dataclass(frozen=True)
class Clause:
    """One conjunct of the contract: its kind (e.g. ``priority``), its subject, its formula."""

    kind: str
    subject: str
    formula: str


@dataclass(frozen=True)
class Contract:
    assumptions: tuple[Clause, ...]
    guarantees: tuple[Clause, ...]


ASSUMPTIONS = ("partner_fairness", "grasp_success", "arrivals")
GUARANTEES = ("clearance", "priority", "right_bin", "cart_done")


def prop(name: str) -> str:
    """An id as a SPIN identifier."""
    return re.sub(r"[^A-Za-z0-9_]", "_", name)


def contract(instance: ProblemInstance) -> Contract:
    """The contract of one instance (its carts, their objects, its grid, its arrival variant)."""
    g = instance.cart
    assumptions: list[Clause] = []
    if instance.partner.strategy != "none":
        assumptions += [Clause("partner_fairness", f"{r},{c}", f"[]<> !lit_{r}_{c}")
                        for r in range(g.rows) for c in range(g.cols)]
    objects = [o for cart in instance.carts for o in cart.objects]
    assumptions += [Clause("grasp_success", o.id, f"(([]<> grasp_{prop(o.id)}) -> (<> held_{prop(o.id)}))")
                    for o in objects]
    variant = instance.arrival.variant
    arrival = {"on_ready": "[] ((ready && more && !present) -> <> present)",
               "on_done": "[] (done -> <> !present) && [] ((!present && more) -> <> present)",
               "rate": "[] (more -> <> arrives)"}[variant]
    assumptions.append(Clause("arrivals", variant, arrival))
    guarantees = [Clause("clearance", "arm", "[] clear")]
    for cart in instance.carts:
        for o in cart.objects:
            for p in cart.objects:
                if o.priority < p.priority:
                    guarantees.append(Clause("priority", f"{o.id}<{p.id}",
                                             f"(!held_{prop(p.id)} W binned_{prop(o.id)})"))
    for o in objects:
        guarantees.append(Clause("right_bin", o.id, f"[] !wrong_{prop(o.id)} && [] !dropped_{prop(o.id)}"))
    for cart in instance.carts:
        guarantees.append(Clause("cart_done", cart.id, f"[] (present_{prop(cart.id)} -> <> cleared_{prop(cart.id)})"))
    return Contract(tuple(assumptions), tuple(guarantees))


def to_formula(instance: ProblemInstance) -> str:
    """The SPIN LTL text of the contract: ``(A_1 && ... ) -> (G_1 && ...)``."""
    c = contract(instance)
    a = " && ".join(f"({x.formula})" for x in c.assumptions) or "true"
    g = " && ".join(f"({x.formula})" for x in c.guarantees) or "true"
    return f"({a}) -> ({g})"
