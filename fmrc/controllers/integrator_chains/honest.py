"""A controller that does the job honestly, and says what it does not know.

Decision: it declares "unrealizable" only with a proof it can state (the start
is outside Y or inside an obstacle, a goal has no point in Y, a goal's part in Y
lies inside one obstacle).  Without such a proof it does NOT know whether the
instance is realizable; it says so in its log and attempts it, because
attempting is the only way to reach goals (a policy may instead abstain:
``decide`` returns None and no decision is sent, as the reference controller
does when its oracle cannot tell).  It never guesses at random (the
reference's example said "realizable" with probability 0.75).

Motion: it drives the output to the centre of each goal in turn, cyclically,
with the linear law of the characteristic polynomial (s + a)^m per axis, the
pole a chosen at the start of each leg so that the input stays within U, and
every input pulled into U before it is sent.  It does not avoid obstacles:
that is the reference controller's job.
"""

from __future__ import annotations

import logging
import sys
from math import comb

import numpy as np
from scipy.optimize import linprog

from fmrc.domains.integrator_chains.client import ChainsClient
from fmrc.domains.integrator_chains.instance import ProblemInstance
from fmrc.domains.integrator_chains.polytope import Polytope
from fmrc.launch import controller_main

log = logging.getLogger("fmrc.controller.honest")

A_MAX = 2.0  # fastest pole (1/s): keeps a * period well below 1 at the rules' periods
PEAK = 3.0  # margin for the transient peak of |u| above a^m |e|


def unrealizability_proof(inst: ProblemInstance) -> str | None:
    """A reason the instance is certainly unrealizable, or None if none was found."""
    y0 = inst.Xinit[: inst.n]
    if inst.Y is not None and not inst.Y.contains(y0):
        return f"the initial output {y0.tolist()} is outside Y"
    for ob in inst.obstacles:
        if ob.poly.contains(y0):
            return f"the initial output lies in {ob.label}"
    for g in inst.goals:
        region = _intersect(g.poly, inst.Y)
        if not _feasible(region):
            return f"{g.label} has no point in Y"
        for ob in inst.obstacles:
            if _inside(region, ob.poly):
                return f"{g.label} (within Y) lies inside {ob.label}"
    return None


def _intersect(a: Polytope, b: Polytope | None) -> Polytope:
    return a if b is None else Polytope(np.vstack([a.H, b.H]), np.concatenate([a.K, b.K]))


def _feasible(p: Polytope) -> bool:
    res = linprog(np.zeros(p.dim), A_ub=p.H, b_ub=p.K, bounds=[(None, None)] * p.dim, method="highs")
    return res.status == 0


def _inside(p: Polytope, q: Polytope) -> bool:
    """p ⊆ q: every face of q holds at the maximum of its normal over p."""
    for h, k in zip(q.H, q.K):
        res = linprog(-h, A_ub=p.H, b_ub=p.K, bounds=[(None, None)] * p.dim, method="highs")
        if res.status != 0 or -res.fun > k + 1e-9:
            return False
    return True


def chebyshev_centre(p: Polytope) -> np.ndarray:
    """The centre of the largest ball inside p: a target well inside the goal."""
    norms = np.linalg.norm(p.H, axis=1)
    c = np.zeros(p.dim + 1)
    c[-1] = -1.0
    A = np.hstack([p.H, norms[:, None]])
    res = linprog(c, A_ub=A, b_ub=p.K, bounds=[(None, None)] * p.dim + [(0, None)], method="highs")
    return res.x[:-1] if res.status == 0 else np.zeros(p.dim)


class HonestPolicy:
    def __init__(self) -> None:
        self.inst: ProblemInstance | None = None

    def decide(self, inst: ProblemInstance) -> bool:
        self.inst = inst
        self.n, self.m = inst.n, inst.m
        proof = unrealizability_proof(inst)
        if proof is not None:
            log.info("declaring unrealizable: %s", proof)
            return False
        log.info("no proof of unrealizability found; realizability is UNKNOWN to this controller, "
                 "attempting the instance (%d goals, obstacles not avoided)", len(inst.goals))
        self.targets = [chebyshev_centre(_intersect(g.poly, inst.Y)) for g in inst.goals]
        bounds = inst.U.box_bounds() if inst.U is not None else None
        self.umax = float(np.min(np.abs(np.concatenate(bounds)))) if bounds is not None else 1.0
        self.coeffs = np.array([comb(self.m, i) for i in range(self.m)], dtype=float)
        self.goal = 0
        self._new_leg(inst.Xinit)
        return True

    def _new_leg(self, x: np.ndarray) -> None:
        X = x.reshape(self.m, self.n)
        err = float(np.max(np.abs(X[0] - self.targets[self.goal]))) + float(np.max(np.abs(X[1:]), initial=0.0))
        self.a = min(A_MAX, (self.umax / (PEAK * max(err, 1e-6))) ** (1.0 / self.m))

    def act(self, x: np.ndarray) -> np.ndarray:
        inst = self.inst
        if inst.goals[self.goal].poly.contains(x[: self.n]):
            self.goal = (self.goal + 1) % len(inst.goals)
            self._new_leg(x)
        X = x.reshape(self.m, self.n).copy()
        X[0] -= self.targets[self.goal]
        gains = self.coeffs * self.a ** (self.m - np.arange(self.m))
        u = -(gains @ X)
        return inst.U.pull_inside(u) if inst.U is not None else u


def main(argv: list[str] | None = None) -> int:
    return controller_main("controller", lambda bus, args: ChainsClient(bus, HonestPolicy()).run(args.trials),
                           description=__doc__.splitlines()[0], argv=argv)


if __name__ == "__main__":
    sys.exit(main())
