"""The reference controller: decides realizability by proof, then flies a verified plan.

Decision rule
-------------
The decision is the oracle's (``oracle.decide``), never a guess:

* Unrealizable (a checkable reason) -> declare unrealizable.
* Realizable (a re-checked witness polyline) -> plan the motion, verify its
  first rows with the exact checker, and declare realizable.  If the plan
  cannot be verified, ABSTAIN (below).
* Unknown -> ABSTAIN: send no decision at all and let the trial end by its
  duration.  Under the rules a wrong answer scores below no answer and a
  violation below not trying; without a witness an attempt may violate, and
  without a proof "unrealizable" may be wrong, so no answer is the only choice
  that can never score below no answer.  (On the default configuration the
  oracle is exact, so this only happens off the defaults, e.g. form (8) when
  the oracle cannot tell whether a deadline is reachable.)

Planning
--------
The witness is a polyline in free space: y0, then a closed loop through every
goal.  Each straight segment a -> b is flown rest to rest along the segment:
the input is (b - a)·v(t) with v the m-th derivative of the B-spline profile
(m pieces of width w, w a whole number of periods, so the zero-order hold is
exact; see the oracle's docstring for why the output then never leaves the
segment).  The profile uses the fraction ``speed`` (default 0.9) of U along
the segment's direction, exactly for any H-polytope U containing 0 in its
interior, leaving headroom for corrections.  For form (8) the witness is
already in earliest-deadline order;
for form (7) consecutive moves overlap in time at each waypoint where the cut
corner's bounding box is free, the summed inputs stay in 0.9·U and no goal
visit is lost (``blended``), so the flight does not stop at every waypoint.
For m <= 2 the profile is the time-optimal bang-bang one (it equals the
B-spline's; for m = 3 bang-bang is optional, ``BANG_BANG_3``, off: it saturates
U throughout and leaves no headroom for resynchronisation).  For form (8) the planner
checks the planned first lap
against the deadlines (counting the time already spent deciding) and flies at
full speed if 0.9 would miss one.

Verification before commitment
------------------------------
Rows (state, input) are generated ahead of the state received and checked by
the exact continuous-time checker (``check_motion``: obstacles between
samples, Y, U) in chunks, always before they are applied.  A chunk that fails
sends the controller, when it gets there, into recovery (below) instead.

Resynchronisation
-----------------
Every received state is compared with the planned one.  They are normally
bit-identical (the runner steps the same exact ZOH map with the same inputs).
When they differ (an input arrived late, so the runner applied zero input, or
applied a stale one):

1. the state may lie on the plan already (a rest point, or m = 1 lagging one
   step): continue from that row;
2. otherwise rejoin the plan L steps ahead with the minimum-norm correction
   per axis (deadbeat: the chain is controllable in m steps), trying growing L
   until the corrected inputs are in U and the corrected motion passes the
   exact checker;
3. otherwise brake to rest with a brake the exact checker accepts (a braking
   LP inside a free box around the output, then minimum-norm brakes; if none
   is safe, the least violating one), ask the oracle for a new witness from the rest point and fly that.

Modules
-------
``decide.py`` the verdict (the oracle's; abstaining), ``plan.py`` the route and the input
profiles, ``fly.py`` the verified flight and resynchronisation, ``recover.py`` braking and
replanning, ``policy.py`` the ``ReferencePolicy`` that ``ChainsClient`` drives, ``__main__.py``
the process (``python -m fmrc.controllers.integrator_chains.reference``).
"""

from .plan import SPEED
from .policy import ReferencePolicy

__all__ = ["SPEED", "ReferencePolicy"]
