"""The cart-clearing trial runner as a pure state machine: no I/O, no clock (times are handed in).

It drives a ``world.World`` (pybullet, kinematic arm) and returns ``Publish``/``Log``/``TrialDone``
events for its shell (``node.py`` on ``fmrc.runner_shell``), so the same core runs in a test,
a benchmark or a node.  docs/cart_clearing.md defines the rules; in short:

- A trial: the instance is drawn (or taken from ``--instances``), the world is reset, the public
  instance and the arm's collision geometry are published (phase ``ready``).  START publishes
  the initial state and play begins: every period the arm moves toward the held joint target
  within the limits, the carts come and go by the trial's arrival variant, and the state is
  published (``cart_station/status``, ``cart_station/objects``, ``cart_station/bin_signal`` when
  they change, then ``joint_states`` and ``cart_clearing_runner/scene``).  The trial ends at its
  time limit, or once every cart has left and none is to come (``all_carts``).
- Arrivals (simulated seconds from START): ``on_ready``: a cart comes ``travel_time`` after an
  accepted ready request (accepted when no cart is at or on its way to the station and carts
  remain); it leaves on done or ``dwell_time`` after it arrived.  ``on_done``: the first cart
  comes ``travel_time`` after START, each next one ``travel_time`` after the done of the one
  before; no dwell limit.  ``rate``: cart k appears at ``arrival.times[k]`` whatever the robot
  does: it heads for the station if that is free and nothing is on its way, else it waits in the
  queue (first come, first served) if fewer than ``queue_capacity`` wait, else it is turned away;
  the cart at the station leaves on done or after ``dwell_time``, and the queue's head then comes
  in (``travel_time``).  A cart that leaves takes its remaining objects with it (recorded).
- Perception: ``perception.delay`` after a cart arrived, the footprint polygons and heights of
  its objects (Gaussian noise ``perception.noise`` per vertex, drawn once per cart), again
  whenever an object leaves the cart; the truth is kept in the record and the scene.
- Grasp (a Trigger service): succeeds when the tool tip is in the grasp region of an object on
  the cart (x, y in one of its cells shrunk by ``grasp.inset``, ``min_gap`` <= tip - top <=
  ``max_gap``, tool within ``max_tilt`` of straight down), none of its cells is occupied by the
  partner, and the draw succeeds: a request fails with ``failure_probability``, but the K-th
  consecutive request in the region of the same object (K = ``max_attempts``) surely succeeds.
- The bin signal names the held object's bin ``bin_signal_delay`` after its grasp.  Release over
  a bin's opening deposits the object (right: the signalled bin, after the signal), anywhere else
  drops it (out of play); both are recorded.
- Commands: a joint target outside the position limits is clipped; one farther than a period at
  the velocity limit (or beyond the acceleration limit, if the instance sets one) is approached at
  the limit; each is recorded as a violation.  Malformed, non-finite, wrong-length, foreign,
  stale and early commands are rejected and recorded, never applied (an answer to the ended
  trial's last state is no fault and only counted: ``record_late_answer``).
- Lockstep: the step waits for the controller's command and, when the trial has a partner, for
  the partner's cell occupancy stamped with the latest state.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import msgspec
import numpy as np

from ...events import (
    Event,
    Log,
    OwedAnswers,
    Phase,
    Publish,
    SimulatedTrials,
    record_late_answer,
    record_rejection,
    restart_or_reset,
    tally,
    timing_stats,
)
from ...msgs import ORGANISER_MODES, Header, Mode, ProblemInstanceJSON, Time
from ...results import Trajectory
from .generator import draw_instance, trial_seed
from .geometry import bin_under, footprint_polygon, grasp_target, matrix_to_quat, quat_to_matrix, yaw_quat
from .instance import CartObject, ProblemInstance, TrialsConfig
from .messages import (
    BinSignal,
    CartObjects,
    CartStatus,
    CellOccupancy,
    Float64MultiArray,
    JointState,
    ObjectBox,
    Point,
    Pose,
    SceneObject,
    SceneState,
    TriggerReply,
    pose_msg,
)
from .protocol import ARM_GEOMETRY, BIN_SIGNAL, INSTANCE, JOINT_STATES, OBJECTS, ORGANISER_MODE, SCENE, STATUS
from .world import World

OFFERED_MODES = frozenset({Mode.RESET, Mode.RESTART, Mode.READY, Mode.START})
LATE_ANSWER_WINDOW_NS = 500_000_000  # commands this soon after a trial ended answer its last state: late answers
TIME_BASE = "simulated"


@dataclass
class _Trial:
    number: int
    seed: int
    instance: ProblemInstance
    instance_ns: int
    available_ns: int
    rng: np.random.Generator
    restarts: int = 0
    controller: str | None = None
    start_ns: int | None = None
    start_wall_ns: int | None = None
    last_stamp_ns: int | None = None
    steps: int = 0
    q: np.ndarray = field(default_factory=lambda: np.zeros(0))
    v: np.ndarray = field(default_factory=lambda: np.zeros(0))
    target: np.ndarray = field(default_factory=lambda: np.zeros(0))
    answered: bool = False
    partner_answered: bool = False
    commands: int = 0  # the controller's commands in play (lockstep: against the states published)
    rows: Trajectory = field(default_factory=Trajectory)
    rejected: list[dict] = field(default_factory=list)
    rejected_counts: Counter = field(default_factory=Counter)
    late_answers: int = 0  # answers to the trial before this one, come after its end (record_late_answer)
    violations: list[dict] = field(default_factory=list)
    violation_counts: Counter = field(default_factory=Counter)
    lateness_ns: list[int] = field(default_factory=list)
    budget_expired: int = 0
    first_wall_ns: int | None = None
    last_wall_ns: int | None = None
    events: list[dict] = field(default_factory=list)
    # carts
    next_cart: int = 0  # the next cart of the sequence (on_ready, on_done) / to appear (rate)
    station: int | None = None
    arrived_at: float = 0.0
    incoming: tuple[int, float] | None = None  # (cart, arrival time)
    queue: list[int] = field(default_factory=list)
    on_cart: dict[str, CartObject] = field(default_factory=dict)
    perceive_at: float | None = None
    noise: dict[str, np.ndarray] = field(default_factory=dict)
    carts: list[dict] = field(default_factory=list)
    # grasping
    held: CartObject | None = None
    cart_pose: Pose | None = None
    resting: dict[str, SceneObject] = field(default_factory=dict)  # scene messages of the objects on the cart
    held_rel: tuple[np.ndarray, np.ndarray] | None = None  # the object's frame in the tool tip's
    attempts: tuple[str, int] = ("", 0)  # consecutive grasp requests in the region of one object
    signal_due: tuple[str, str, float] | None = None
    signalled: dict[str, str] = field(default_factory=dict)
    occupied: frozenset = frozenset()
    occupied_rows: list = field(default_factory=list)  # [sec, nanosec, cells] per state: the period after it
    dirty: set[str] = field(default_factory=set)  # keys to publish with the next state

    @property
    def period_ns(self) -> int:
        return round(self.instance.period * 1e9)

    def tau(self) -> float:
        """Simulated seconds since START."""
        return self.steps * self.instance.period


class CartCore(SimulatedTrials):
    """The runner core (``fmrc.events.RunnerCore``) of cart clearing."""

    INSTANCE_KEY = INSTANCE

    def __init__(self, conf: TrialsConfig, seed: int, number_trials: int | None = None, clock: str = "realtime",
                 instances: list[ProblemInstance] | None = None, world: World | None = None,
                 partner_prefix: str | None = None) -> None:
        """``partner_prefix``: the sender-id prefix of the partner's node (None: any sender may be
        the partner); the partner's cells and takes from anyone else are rejected as foreign."""
        if clock not in ("realtime", "lockstep"):
            raise ValueError(f"clock must be realtime or lockstep, got {clock!r}")
        self.conf, self.seed, self.clock = conf, int(seed), clock
        self.instances = list(instances or [])
        self.number_trials = conf.number_trials if number_trials is None else number_trials
        self.world = world if world is not None else World()
        self.completed = 0
        self._drawn = 0
        self.phase = Phase.READY
        self.trial: _Trial | None = None
        self._last_end_wall_ns: int | None = None
        # lockstep: the answers the ended trial's controller still owes (its late ones are stale)
        self._owed = OwedAnswers()
        self._sim_floor_ns = 0
        self.partner_prefix = partner_prefix
        self.lower = self.upper = self.vmax = np.zeros(0)
        self._ee = None  # the end effector at the latest state (cached)
        self.names: list[str] = []

    # -- trials ------------------------------------------------------------------
    def begin(self, now_ns: int) -> list[Event]:
        if self.number_trials == 0:
            self.phase = Phase.FINISHED
            return []
        return self._new_trial(now_ns)

    def _new_trial(self, now_ns: int, same: _Trial | None = None) -> list[Event]:
        if same is None:
            number = self._drawn
            self._drawn += 1
            tseed = trial_seed(self.seed, number)
            inst = (self.instances[number % len(self.instances)] if self.instances
                    else draw_instance(self.conf, tseed))
        else:
            number, tseed, inst = same.number, same.seed, same.instance
        w = self.world
        w.reset(inst)
        self.names = w.joint_names()
        self.lower, self.upper, self.vmax = w.joint_limits()
        q = np.clip(np.array(w.home(), dtype=float), self.lower, self.upper)
        w.set_joints(q)
        self._ee = None
        self.trial = t = _Trial(number=number, seed=tseed, instance=inst, instance_ns=now_ns,
                                available_ns=now_ns if same is None else same.available_ns,
                                rng=np.random.default_rng([tseed, 7]), restarts=0 if same is None else same.restarts + 1,
                                q=q, v=np.zeros(len(q)), target=q.copy())
        t.carts = [{"id": c.id, "objects": {o.id: "not_arrived" for o in c.objects}} for c in inst.carts]
        self.phase = Phase.READY
        stamp = Time.from_ns(now_ns)
        return [
            Publish(INSTANCE, ProblemInstanceJSON(stamp, msgspec.json.encode(inst.public()).decode())),
            Publish(ARM_GEOMETRY, self.world.arm_geometry(stamp)),
            Log("info", f"trial {number} ready: {len(inst.carts)} carts on a {inst.cart.rows}x{inst.cart.cols} grid, "
                        f"arrival {inst.arrival.variant}, partner {inst.partner.strategy}, arm {inst.arm.model}"),
        ]

    # -- mode service -------------------------------------------------------------
    def handle_mode(self, mode: int, now_ns: int, sender: str | None = None,
                    offered: frozenset[Mode] = ORGANISER_MODES) -> tuple[bool, list[Event]]:
        value = mode
        mode, refused = Mode.parse(value, OFFERED_MODES & offered)
        if mode is None:
            if Mode.parse(value, OFFERED_MODES)[0] is not None:
                refused += f" on the controller's key; RESET and RESTART are served on {ORGANISER_MODE}"
            return False, [Log("warning", refused, kind="mode_refused")]
        p, t = self.phase, self.trial
        if mode is Mode.READY:
            return p is Phase.READY and t is not None, []
        if mode is Mode.START:
            if p is not Phase.READY or t is None:
                return False, [Log("warning", f"START refused in phase {p.value}", kind="start_refused")]
            t.controller, t.start_wall_ns = sender, now_ns
            t.start_ns = t.last_stamp_ns = max(now_ns, self._sim_floor_ns)
            self.phase = Phase.RUNNING
            self._logistics(t)
            t.rows.append(*Time.from_ns(t.start_ns).as_pair(), t.q)
            return True, [Log("info", f"trial {t.number} started by {sender or 'an anonymous controller'}")
                          ] + self._state_events(t)
        return restart_or_reset(self, mode, now_ns)

    # -- inputs ------------------------------------------------------------------
    def reject(self, source: str, now_ns: int, reason: str, detail: str, payload: bytes | None = None,
               sender: str | None = None) -> list[Event]:
        """Record a rejected input of `source` (commands, partner, a service) in the trial."""
        return record_rejection(self.trial, f"{source} input rejected ({reason}): {detail}", reason, {
            "time": Time.from_ns(self._sim_now(now_ns)).as_pair(), "wall_time": Time.from_ns(now_ns).as_pair(),
            "source": source, "reason": reason, "detail": detail, "sender": sender}, payload)

    def _not_playing(self, source: str, now_ns: int, sender: str | None, received_ns: int | None) -> list[Event] | None:
        """The rejection of an input that arrived outside a trial in progress (None: in play)."""
        p, t = self.phase, self.trial
        if p is Phase.FINISHED:
            return [Log("debug", f"{source} input ignored: the run has finished")]
        received = now_ns if received_ns is None else received_ns
        overtaken = received_ns is not None and p is Phase.RUNNING and received_ns < t.start_wall_ns
        if p is not Phase.RUNNING or overtaken:  # not an input of this trial (overtaken: by the START)
            if self._answers_ended_trial(sender, received, LATE_ANSWER_WINDOW_NS, source == "command"):
                return record_late_answer(t, f"{source} input answering the ended trial: not applied")
            if p is not Phase.RUNNING:
                return self.reject(source, now_ns, "before_start", "arrived before START", sender=sender)
            return self.reject(source, now_ns, "stale", "received before this trial's START", sender=sender)
        return None

    def _foreign(self, source: str, now_ns: int, sender: str | None) -> list[Event] | None:
        t = self.trial
        if sender == t.controller:
            return None
        return self.reject(source, now_ns, "foreign", f"the trial's controller is {t.controller or 'anonymous'}, "
                                                      f"not {sender or 'an anonymous sender'}", sender=sender)

    def handle_command(self, cmd: Float64MultiArray, now_ns: int, sender: str | None = None,
                       received_ns: int | None = None) -> list[Event]:
        bad = self._not_playing("command", now_ns, sender, received_ns) or self._foreign("command", now_ns, sender)
        if bad is not None:
            return bad
        t = self.trial
        t.commands += 1
        n = len(t.q)
        if len(cmd.data) != n:
            return self.reject("command", now_ns, "wrong_length", f"{len(cmd.data)} positions, the arm has {n} "
                               f"joints {self.names}", sender=sender)
        target = np.array(cmd.data, dtype=float)
        if not np.all(np.isfinite(target)):
            return self.reject("command", now_ns, "not_finite", f"{cmd.data} holds NaN or infinity", sender=sender)
        clipped = np.clip(target, self.lower, self.upper)
        sim_ns = self._sim_now(now_ns)
        if np.any(clipped != target):
            self._violation(t, sim_ns, "joint_position_limit", target, clipped, "URDF joint position limits")
        step = self.vmax * t.instance.period
        if np.any(np.abs(clipped - t.q) > step * (1 + 1e-9) + 1e-12):
            self._violation(t, sim_ns, "joint_velocity_limit", clipped, t.q + np.clip(clipped - t.q, -step, step),
                            f"|target - position| <= {t.instance.period} s x the velocity limits; approached at them")
        amax = t.instance.arm.max_acceleration
        if amax is not None:
            v_wanted = np.clip(clipped - t.q, -step, step) / t.instance.period
            if np.any(np.abs(v_wanted - t.v) > amax * t.instance.period * (1 + 1e-9) + 1e-12):
                self._violation(t, sim_ns, "joint_acceleration_limit", v_wanted, None,
                                f"|velocity change| <= {amax} rad/s^2 x period")
        t.target = clipped
        t.answered = True
        return []

    def _violation(self, t: _Trial, sim_ns: int, kind: str, value, applied, rule: str) -> None:
        tally(t.violations, t.violation_counts, kind, {
            "kind": kind, "time": Time.from_ns(sim_ns).as_pair(), "value": np.asarray(value).tolist(),
            "applied": None if applied is None else np.asarray(applied).tolist(), "rule": rule})

    def handle_occupancy(self, msg: CellOccupancy, now_ns: int, sender: str | None = None) -> list[Event]:
        """The partner's cells for the next period (its answer to the latest state)."""
        if self.phase is not Phase.RUNNING:
            return [Log("debug", "partner occupancy outside a trial in progress ignored")]
        t = self.trial
        if t.instance.partner.strategy == "none":
            return self.reject("partner", now_ns, "no_partner", "this trial has no partner", sender=sender)
        if not self._is_partner(sender):
            return self.reject("partner", now_ns, "foreign", f"only the partner's node ({self.partner_prefix}...) "
                               f"lights cells, not {sender or 'an anonymous sender'}", sender=sender)
        g = t.instance.cart
        cells = {tuple(c) for c in msg.cells}
        if any(not (0 <= r < g.rows and 0 <= c < g.cols) for r, c in cells):
            return self.reject("partner", now_ns, "out_of_grid", f"cells {sorted(cells)} outside the "
                               f"{g.rows}x{g.cols} grid", sender=sender)
        if self.clock == "lockstep" and msg.header.stamp.to_ns() != t.last_stamp_ns:
            return self.reject("partner", now_ns, "stale", f"stamped {msg.header.stamp.as_pair()}, the latest "
                               f"state is {Time.from_ns(t.last_stamp_ns).as_pair()}", sender=sender)
        cells = frozenset(cells)
        if cells != t.occupied:
            self._event(t, "occupancy", cells=sorted(map(list, cells)))
            t.occupied = cells
        t.partner_answered = True
        return []

    def handle_take(self, oid: str, now_ns: int, sender: str | None = None) -> tuple[TriggerReply, list[Event]]:
        """The helpful partner takes an object whose every cell it occupies, into its right bin."""
        if self.phase is not Phase.RUNNING:
            return TriggerReply(False, "no trial in progress"), []
        t = self.trial
        if not self._is_partner(sender):
            return TriggerReply(False, "only the partner takes objects"), self.reject(
                "partner", now_ns, "foreign", f"a take of {oid!r} by {sender or 'an anonymous sender'}", sender=sender)
        o = t.on_cart.get(oid)
        why = ("no partner in this trial" if t.instance.partner.strategy == "none"
               else f"{oid!r} is not on the cart at the station" if o is None
               else "the partner does not occupy every cell of it" if not {tuple(c) for c in o.cells} <= t.occupied
               else "")
        self._event(t, "partner_take", object=oid, accepted=not why, reason=why)
        if why:
            return TriggerReply(False, why), []
        self._leave_cart(t, oid, "taken_by_partner")
        return TriggerReply(True, ""), [Log("info", f"the partner took {oid}")]

    def _is_partner(self, sender: str | None) -> bool:
        return self.partner_prefix is None or (sender or "").startswith(self.partner_prefix)

    def handle_trigger(self, service: str, now_ns: int, sender: str | None = None) -> tuple[TriggerReply, list[Event]]:
        """grasp | release | ready | done, asked by the trial's controller."""
        bad = self._not_playing(service, now_ns, sender, None) or self._foreign(service, now_ns, sender)
        if bad is not None:
            return TriggerReply(False, f"{service} refused: no trial of yours in progress"), bad
        t = self.trial
        reply, detail = getattr(self, f"_{service}")(t)
        self._event(t, service, success=reply.success, message=reply.message, **detail)
        return reply, []

    def _ready(self, t: _Trial) -> tuple[TriggerReply, dict]:
        arr = t.instance.arrival
        if arr.variant != "on_ready":
            return TriggerReply(False, f"carts come by themselves in the {arr.variant} variant"), {}
        if t.station is not None or t.incoming is not None:
            return TriggerReply(False, "a cart is at or on its way to the station"), {}
        if t.next_cart >= len(t.instance.carts):
            return TriggerReply(False, "no cart is left"), {}
        self._send_in(t, t.next_cart)
        t.next_cart += 1
        return TriggerReply(True, f"{t.instance.carts[t.incoming[0]].id} arrives in {arr.travel_time:g} s"), {}

    def _done(self, t: _Trial) -> tuple[TriggerReply, dict]:
        if t.station is None:
            return TriggerReply(False, "no cart at the station"), {}
        cart = t.instance.carts[t.station]
        left = len(t.on_cart)
        self._cart_leaves(t, "done")
        if t.instance.arrival.variant == "on_done" and t.next_cart < len(t.instance.carts):
            self._send_in(t, t.next_cart)
            t.next_cart += 1
        return TriggerReply(True, f"{cart.id} leaves" + (f" with {left} objects on it" if left else "")), {}

    def _grasp(self, t: _Trial) -> tuple[TriggerReply, dict]:
        if t.held is not None:
            return TriggerReply(False, f"already holding {t.held.id}"), {"object": None, "reason": "holding"}
        g, gr = t.instance.cart, t.instance.grasp
        frames, tip, axis = self._end_effector()
        o, why = grasp_target(t.instance, list(t.on_cart.values()), tip, axis)
        detail: dict[str, Any] = {"object": None if o is None else o.id, "tip": tip.tolist()}
        if not why and {tuple(c) for c in o.cells} & t.occupied:
            why = "occupied"
        if why:
            text = {"outside_region": "the tool tip is not in the grasp region of an object of the cart",
                    "tilted": f"the tool is more than {gr.max_tilt} rad from straight down",
                    "occupied": f"{o.id if o else ''} is in cells the partner occupies"}[why]
            return TriggerReply(False, text), {**detail, "reason": why}
        n = t.attempts[1] + 1 if t.attempts[0] == o.id else 1
        detail["attempt"] = n
        if n < gr.max_attempts and t.rng.uniform() < gr.failure_probability:
            t.attempts = (o.id, n)
            return TriggerReply(False, f"grasp failed (attempt {n}; attempt {gr.max_attempts} surely succeeds)"), \
                {**detail, "reason": "failed"}
        t.attempts = ("", 0)
        r_tip = quat_to_matrix(frames[1][1])
        p_obj, r_obj = np.array(g.origin, dtype=float), quat_to_matrix(yaw_quat(g.yaw))
        t.held, t.held_rel = o, (r_tip.T @ (p_obj - tip), r_tip.T @ r_obj)
        del t.on_cart[o.id]
        self._outcome(t, o.id, "held")
        t.signal_due = (o.id, o.bin, t.tau() + t.instance.bin_signal_delay)
        t.dirty.add(OBJECTS)
        return TriggerReply(True, f"holding {o.id} (attempt {n})"), {**detail, "reason": ""}

    def _release(self, t: _Trial) -> tuple[TriggerReply, dict]:
        o = t.held
        if o is None:
            return TriggerReply(False, "nothing is held"), {"object": None}
        tip = self._end_effector()[1]
        where = bin_under(t.instance, tip)
        signalled = t.signalled.get(o.id)
        correct = where is not None and signalled is not None and where.id == signalled
        self.world.remove_object(o.id)
        self._outcome(t, o.id, ("right_bin" if correct else "before_signal" if signalled is None else "wrong_bin")
                      if where is not None else "dropped")
        t.held = t.held_rel = None
        if t.signal_due is not None and t.signal_due[0] == o.id:
            t.signal_due = None
        detail = {"object": o.id, "outcome": "deposit" if where else "drop", "bin": where.id if where else None,
                  "signalled": signalled, "correct": correct, "tip": tip.tolist()}
        if where is None:
            return TriggerReply(True, f"{o.id} dropped (not over a bin)"), detail
        return TriggerReply(True, f"{o.id} deposited in {where.id}" + ("" if correct else " (not its signalled bin)")), \
            detail

    # -- carts ---------------------------------------------------------------------
    def _send_in(self, t: _Trial, k: int) -> None:
        t.incoming = (k, t.tau() + t.instance.arrival.travel_time)
        self._event(t, "cart_incoming", cart=t.instance.carts[k].id, eta=t.incoming[1])
        t.dirty.add(STATUS)

    def _cart_leaves(self, t: _Trial, why: str) -> None:
        cart = t.instance.carts[t.station]
        remaining = sorted(t.on_cart)
        for oid in remaining:
            self._outcome(t, oid, "left_on_cart")
            self.world.remove_object(oid)
        self.world.unload_cart()
        t.carts[t.station].update(left=t.tau(), why=why)
        self._event(t, "cart_left", cart=cart.id, why=why, remaining=remaining)
        t.station, t.on_cart, t.perceive_at = None, {}, None
        t.dirty |= {STATUS, OBJECTS}
        if t.instance.arrival.variant == "rate" and t.queue and t.incoming is None:
            self._send_in(t, t.queue.pop(0))

    def _leave_cart(self, t: _Trial, oid: str, outcome: str) -> None:
        del t.on_cart[oid]
        self.world.remove_object(oid)
        self._outcome(t, oid, outcome)
        t.dirty.add(OBJECTS)

    def _outcome(self, t: _Trial, oid: str, outcome: str) -> None:
        for c in t.carts:
            if oid in c["objects"]:
                c["objects"][oid] = outcome

    def _close_carts(self, t: _Trial, why: str) -> None:
        if t.station is not None:
            self._cart_leaves(t, why)
        for k in ([t.incoming[0]] if t.incoming else []) + t.queue:
            t.carts[k].setdefault("why", "not_arrived_by_" + why)

    def _logistics(self, t: _Trial) -> None:
        """Arrivals, departures, perception and bin signals due at the current time."""
        tau, inst = t.tau(), t.instance
        arr = inst.arrival
        if arr.variant == "on_done" and t.steps == 0 and inst.carts:
            self._send_in(t, 0)
            t.next_cart = 1
        if arr.variant == "rate":
            while t.next_cart < len(inst.carts) and arr.times[t.next_cart] <= tau:
                k = t.next_cart
                t.next_cart += 1
                if t.station is None and t.incoming is None:
                    self._send_in(t, k)
                elif len(t.queue) < arr.queue_capacity:
                    t.queue.append(k)
                    self._event(t, "cart_queued", cart=inst.carts[k].id, queue=len(t.queue))
                else:
                    t.carts[k]["why"] = "turned_away"
                    for oid in t.carts[k]["objects"]:
                        t.carts[k]["objects"][oid] = "turned_away"
                    self._event(t, "cart_turned_away", cart=inst.carts[k].id)
                t.dirty.add(STATUS)
        if t.incoming is not None and t.incoming[1] <= tau + 1e-9:
            k = t.incoming[0]
            t.incoming, t.station, t.arrived_at = None, k, tau
            cart = inst.carts[k]
            t.on_cart = {o.id: o for o in cart.objects}
            for o in cart.objects:
                t.noise[o.id] = t.rng.normal(0, inst.perception.noise, size=4 * len(o.cells) + 5) \
                    if inst.perception.noise > 0 else np.zeros(4 * len(o.cells) + 5)
                self._outcome(t, o.id, "on_cart")
            self.world.load_cart(cart.objects)
            t.carts[k]["arrived"] = tau
            t.perceive_at = tau + inst.perception.delay
            self._event(t, "cart_arrived", cart=cart.id)
            t.dirty.add(STATUS)
        if t.station is not None:
            if t.perceive_at is not None and t.perceive_at <= tau + 1e-9:
                t.perceive_at = None
                self._event(t, "perception", cart=inst.carts[t.station].id)
                t.dirty.add(OBJECTS)
            if arr.dwell_time is not None and arr.variant != "on_done" and tau - t.arrived_at >= arr.dwell_time - 1e-9:
                self._cart_leaves(t, "dwell")
        if t.signal_due is not None and t.signal_due[2] <= tau + 1e-9:
            oid, b, _ = t.signal_due
            t.signal_due = None
            t.signalled[oid] = b
            self._event(t, "bin_signal", object=oid, bin=b)
            t.dirty.add(BIN_SIGNAL)

    def _finished_carts(self, t: _Trial) -> bool:
        """Every cart has come and gone (or been turned away) and nothing is held."""
        return (t.station is None and t.incoming is None and not t.queue and t.held is None
                and t.next_cart >= len(t.instance.carts))

    def _event(self, t: _Trial, kind: str, **data: Any) -> None:
        stamp = (t.start_ns or 0) + t.steps * t.period_ns
        t.events.append({"time": Time.from_ns(stamp).as_pair(), "t": round(t.tau(), 6), "kind": kind, **data})

    # -- time --------------------------------------------------------------------
    def _trial_period_ns(self, t: _Trial) -> int:
        return t.period_ns

    def _closing(self, t: _Trial) -> None:
        if t.start_ns is not None:
            self._close_carts(t, "trial_end")

    def _sim_now(self, now_ns: int) -> int:
        t = self.trial
        if self.clock == "realtime":
            return now_ns
        if t is None or t.start_ns is None:
            return max(now_ns, self._sim_floor_ns)
        return t.start_ns + t.steps * t.period_ns

    @property
    def ready_to_step(self) -> bool:
        t = self.trial
        return (self.phase is Phase.RUNNING and t.answered
                and (t.partner_answered or t.instance.partner.strategy == "none"))

    @property
    def controller_answered(self) -> bool:
        return self.phase is Phase.RUNNING and self.trial.answered

    def next_step_ns(self) -> int | None:
        if self.phase is not Phase.RUNNING:
            return None
        t = self.trial
        return t.start_ns + (t.steps + 1) * t.period_ns

    def wait_deadline_ns(self) -> None:
        return None

    def expire(self, now_ns: int) -> list[Event]:
        return []

    def step(self, actual_ns: int | None = None, wall_ns: int | None = None, budget_expired: bool = False) -> list[Event]:
        """Move the arm one period toward its target within the limits, carry the held object, run
        the carts, and publish the new state."""
        if self.phase is not Phase.RUNNING:
            return []
        t = self.trial
        dt = t.instance.period
        if t.instance.partner.strategy != "none":
            t.occupied_rows.append([*Time.from_ns(t.last_stamp_ns).as_pair(), sorted(map(list, t.occupied))])
        dq = np.clip(t.target - t.q, -self.vmax * dt, self.vmax * dt)
        amax = t.instance.arm.max_acceleration
        if amax is not None:
            dq = np.clip(dq / dt, t.v - amax * dt, t.v + amax * dt) * dt
        t.q = np.clip(t.q + dq, self.lower, self.upper)
        t.v = dq / dt
        self.world.set_joints(t.q)
        self._ee = None
        t.steps += 1
        stamp_ns = t.start_ns + t.steps * t.period_ns
        t.last_stamp_ns = stamp_ns
        t.answered = t.partner_answered = False
        if budget_expired:
            t.budget_expired += 1
        if actual_ns is not None:
            t.lateness_ns.append(actual_ns - stamp_ns)
        wall = actual_ns if actual_ns is not None else wall_ns
        if wall is not None:
            t.first_wall_ns = wall if t.first_wall_ns is None else t.first_wall_ns
            t.last_wall_ns = wall
        self._logistics(t)
        t.rows.append(*Time.from_ns(stamp_ns).as_pair(), t.q)
        events = self._state_events(t)
        if t.tau() >= t.instance.time_limit - 1e-9:
            events += self._end_trial(stamp_ns, "time_limit", wall_ns=wall)
        elif self._finished_carts(t):
            events += self._end_trial(stamp_ns, "all_carts", wall_ns=wall)
        return events

    # -- state -------------------------------------------------------------------
    def _end_effector(self):
        """The world's end_effector() at the latest state, computed once per state."""
        if self._ee is None:
            self._ee = self.world.end_effector()
        return self._ee

    def _held_pose(self, t: _Trial) -> tuple[np.ndarray, np.ndarray]:
        frames, tip, _ = self._end_effector()
        r_tip = quat_to_matrix(frames[1][1])
        p_rel, r_rel = t.held_rel
        return tip + r_tip @ p_rel, matrix_to_quat(r_tip @ r_rel)

    def _state_events(self, t: _Trial) -> list[Event]:
        inst = t.instance
        header = Header(Time.from_ns(t.last_stamp_ns), "world")
        events: list[Event] = []
        if STATUS in t.dirty:
            last = next((e for e in reversed(t.events) if e["kind"].startswith("cart_")), {})
            events.append(Publish(STATUS, CartStatus(
                header, inst.carts[t.station].id if t.station is not None else "",
                inst.carts[t.incoming[0]].id if t.incoming else "", [inst.carts[k].id for k in t.queue],
                last.get("kind", "none").removeprefix("cart_"), last.get("cart", ""), len(last.get("remaining", [])))))
        if OBJECTS in t.dirty and t.perceive_at is None:
            events.append(Publish(OBJECTS, self._perception(t, header)))
        if BIN_SIGNAL in t.dirty:
            oid = next(reversed(t.signalled))
            events.append(Publish(BIN_SIGNAL, BinSignal(header, oid, t.signalled[oid])))
        t.dirty = set() if t.perceive_at is None else t.dirty & {OBJECTS}
        events.append(Publish(JOINT_STATES, JointState(header, list(self.names), t.q.tolist(), t.v.tolist())))
        events.append(Publish(SCENE, self._scene(t, header)))
        return events

    def _perception(self, t: _Trial, header: Header) -> CartObjects:
        if t.station is None:
            return CartObjects(header, "", [])
        s = t.instance.cart.cell_size
        boxes = []
        for o in t.on_cart.values():
            poly = footprint_polygon(o.cells, s)
            noise = t.noise[o.id]
            boxes.append(ObjectBox(o.id, o.priority, [(x + float(noise[2 * i]), y + float(noise[2 * i + 1]))
                                                      for i, (x, y) in enumerate(poly)],
                                   o.height + float(noise[-1])))
        return CartObjects(header, t.instance.carts[t.station].id, boxes)

    def _scene(self, t: _Trial, header: Header) -> SceneState:
        w, g = self.world, t.instance.cart
        pos, orn = w.link_frames()
        frames, tip, _ = self._end_effector()
        links = [pose_msg(p, q) for p, q in zip(pos, orn, strict=True)] + [pose_msg(p, q) for p, q in frames]
        if t.station is not None and t.cart_pose is None:
            t.cart_pose = pose_msg(g.origin, yaw_quat(g.yaw))  # the same for every cart of the trial
        cart_pose = t.cart_pose if t.station is not None else None
        objects = [self._resting(t, o, cart_pose) for o in t.on_cart.values()]
        held = ""
        if t.held is not None:
            p, q = self._held_pose(t)
            w.move_object(t.held.id, p, q)
            objects.append(SceneObject(t.held.id, [tuple(c) for c in t.held.cells], t.held.height,
                                       pose_msg(p, q), "held"))
            held = t.held.id
        cart = t.instance.carts[t.station].id if t.station is not None else ""
        return SceneState(header, links, cart, cart_pose, objects, held, Point(*map(float, tip)))

    @staticmethod
    def _resting(t: _Trial, o: CartObject, cart_pose: Pose) -> SceneObject:
        """The scene message of an object on the cart, built once (frozen: the monitor compares it cheaply)."""
        msg = t.resting.get(o.id)
        if msg is None:
            msg = t.resting[o.id] = SceneObject(o.id, [tuple(c) for c in o.cells], o.height, cart_pose, "on_cart")
        return msg

    # -- record ------------------------------------------------------------------
    def _record(self, t: _Trial, reason: str) -> dict:
        rec: dict[str, Any] = {
            "instance_time": Time.from_ns(t.instance_ns).as_pair(),
            "problem_instance": t.instance.to_dict(),
            "seed": self.seed,
            "trial_seed": t.seed,
            "instance_number": t.number,
            "clock": self.clock,
            "period": t.instance.period,
            "joint_names": list(self.names),
            "trajectory_columns": ["sec", "nanosec"] + [f"q.{n}" for n in self.names],
        }
        if t.start_ns is not None:
            rec.update(start_time=Time.from_ns(t.start_ns).as_pair(),
                       start_request_time=Time.from_ns(t.start_wall_ns).as_pair(),
                       time_to_begin_s=(t.start_wall_ns - t.available_ns) / 1e9,
                       controller=t.controller, trajectory=t.rows, events=t.events, carts=t.carts,
                       occupied=t.occupied_rows)
        if t.restarts:
            rec["restarts"] = t.restarts
            rec["instance_available_time"] = Time.from_ns(t.available_ns).as_pair()
        rec.update(end_reason=reason, time_base=TIME_BASE, steps=t.steps, rejected_inputs=t.rejected,
                   rejected_input_counts=dict(t.rejected_counts), late_answers=t.late_answers, violations=t.violations,
                   violation_counts=dict(t.violation_counts))
        if self.clock == "lockstep":
            rec["step_budget_expired"] = t.budget_expired
            if t.first_wall_ns is not None and t.last_wall_ns > t.first_wall_ns:
                rec["lockstep_steps_per_s"] = (t.steps - 1) / ((t.last_wall_ns - t.first_wall_ns) / 1e9)
        if t.lateness_ns:
            rec["step_timing"] = timing_stats(t.lateness_ns, t.period_ns)
        return rec

