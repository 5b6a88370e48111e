"""The trial runner ("dynamaestro") as a pure state machine: no I/O, no clock.

Times are epoch nanoseconds handed in by the shell (``node.py`` on ``fmrc.runner_shell``); what the core
wants published comes back as ``Publish`` events, finished trials as
``TrialDone`` events.  The same core runs in a unit test, in one process, or as
its own node on the bus.

Phases: ``ready`` (instance drawn, waiting for START), ``waiting`` (instance and
initial state published, waiting for the decision), ``running``, ``paused``,
``finished``.  RESET and RESTART are instantaneous: both end the trial in
progress (recorded with its end reason) and go to ``ready``, RESET with a new
instance, RESTART with the same one.  A RESTART does not count toward
``number_trials``; every other ended trial does.

Who is who: the trial's controller is the sender of the START that began it
(None: an anonymous controller, whose inputs carry no identity); an input from
anyone else is recorded as ``foreign`` and never applied.  The decision answers
the instance: it must carry the instance's stamp, so that no answer sent for one
trial can become another's decision.  RESET, RESTART, PAUSE and UNPAUSE are the
organiser's (the node serves them on their own key only).
"""

from __future__ import annotations

import enum
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ...events import (
    IN_TRIAL,
    Event,
    Log,
    Phase,
    Publish,
    TrialDone,
    record_late_answer,
    record_rejection,
    tally,
    timing_stats,
)
from ...msgs import ORGANISER_MODES, Header, LabelStamped, Mode, ProblemInstanceJSON, Time
from ...results import Trajectory
from .dynamics import Chain
from .instance import NOISE_KEY, ProblemInstance, TrialsConfig, noise_of
from .labeler import Labeler
from .messages import Vector, VectorStamped
from .noise import TrialNoise, noise_seeds
from .protocol import INSTANCE, LABELS, MODE, ORGANISER_MODE, STATE

# a declared minimum execution time lengthens a trial to at most this (s) unless the trials
# configuration's max_execution_time says otherwise: a trial's length (and memory) stays bounded
DEFAULT_MAX_EXECUTION_TIME = 3600.0
# a lasso of more rows, or with a row longer than [t, u, x], is rejected (lasso_too_large)
MAX_LASSO_ROWS = 100_000
# no state coordinate may leave [-STATE_BOUND, STATE_BOUND]: an input that would take it there
# (or make it non-finite) is rejected (state_overflow) and zero input is held instead
STATE_BOUND = 1e12


class InputPolicy(str, enum.Enum):
    """What is done with an input outside U; it is recorded as a violation in every case."""

    APPLY = "apply"  # apply it as sent
    CLIP = "clip"  # apply the nearest point of U (per-axis clip for a box)
    ZERO = "zero"  # apply zero input instead


@dataclass
class TrialSource:
    """Where instances come from: drawn by the generator, or a given list (same trials for all)."""

    draw: Callable[[int], tuple[ProblemInstance, int, dict]]  # trial number -> (instance, duration s, extra record keys)


@dataclass
class _Trial:
    number: int
    instance: ProblemInstance
    duration: int
    extra: dict
    chain: Chain
    labeler: Labeler
    x: np.ndarray
    start_ns: int = 0
    decision_ns: int | None = None
    realizable: bool | None = None
    grid_origin_ns: int = 0  # nominal time of step k is grid_origin + k * period
    steps: int = 0
    last_state_ns: int = 0
    pending: np.ndarray | None = None
    rows: Trajectory = field(default_factory=Trajectory)
    rejected: list[dict] = field(default_factory=list)
    rejected_counts: Counter = field(default_factory=Counter)
    late_answers: int = 0  # answers to the trial before this one, come after its end (record_late_answer)
    violations: list[dict] = field(default_factory=list)
    violation_counts: Counter = field(default_factory=Counter)
    lateness_ns: list[int] = field(default_factory=list)
    pauses: list[list[list[int]]] = field(default_factory=list)
    paused_at: int | None = None
    budget_expired: int = 0
    last_wall_ns: int | None = None
    drawn_duration: int = 0
    declared_min_s: float | None = None
    lasso: dict | None = None
    controller: str | None = None  # the START sender (None: anonymous)
    first_start_ns: int | None = None  # the first START of this instance (kept across RESTARTs)
    restarts: int = 0  # earlier attempts of this instance that ended by RESTART
    noise: TrialNoise | None = None  # the instance's ξ and η streams (None: noiseless)
    disturbance: Trajectory = field(default_factory=Trajectory)  # ξ held over each step
    measured: Trajectory = field(default_factory=Trajectory)  # the published (measured) states

    @property
    def period_ns(self) -> int:
        return round(self.instance.period * 1e9)

    @property
    def end_ns(self) -> int:
        return self.start_ns + self.duration * 1_000_000_000

    def nominal_ns(self, k: int) -> int:
        return self.grid_origin_ns + k * self.period_ns


class DynamaestroCore:
    def __init__(
        self,
        source: TrialSource,
        number_trials: int | None,
        clock: str = "realtime",
        input_policy: InputPolicy = InputPolicy.APPLY,
        max_execution_time: float | None = None,
    ):
        if clock not in ("realtime", "lockstep"):
            raise ValueError(f"clock must be realtime or lockstep, got {clock!r}")
        self.source = source
        self.number_trials = number_trials
        self.clock = clock
        self.input_policy = InputPolicy(input_policy)
        # cap on declared minimum execution times
        self.max_execution_time = DEFAULT_MAX_EXECUTION_TIME if max_execution_time is None else max_execution_time
        self.completed = 0  # trials that count toward number_trials
        self._drawn = 0
        self.phase = Phase.READY
        self.trial: _Trial | None = None
        self._last_end_ns: int | None = None
        self._late_window_ns = 0
        # stamps of ended trials that a late answer may still carry: (first stamp, grid origin,
        # period, last stamp).  In lockstep simulated time runs ahead of wall time, so an earlier
        # trial's stamps can lie after a later trial's start: "stale" is decided by these grids.
        self._past_grids: list[tuple[int, int, int, int]] = []
        # (controller, stamp) of the answer an ended trial's controller still owes: its last state's.
        # The controller sends it before asking the next START, but the runner takes the two on
        # different threads, so that START may be handled first: the answer is then a late answer
        # (events.record_late_answer), not a stale input of the next trial (it is one answer, once)
        self._owed_answer: tuple[str | None, int] | None = None
        if number_trials == 0:
            self.phase = Phase.FINISHED
        else:
            self._new_trial()

    def _current(self) -> _Trial:
        """The trial on offer or in play (every phase but FINISHED has one)."""
        if self.trial is None:
            raise RuntimeError(f"no trial in phase {self.phase.value}")
        return self.trial

    # -- trials ------------------------------------------------------------
    def _new_trial(self, same: _Trial | None = None) -> None:
        if same is not None:
            inst, duration, extra, number = same.instance, same.drawn_duration, same.extra, same.number
        else:
            number = self._drawn
            inst, duration, extra = self.source.draw(number)
            self._drawn += 1
        self.trial = t = _Trial(
            number=number, instance=inst, duration=duration, extra=extra,
            chain=Chain(inst.n, inst.m, inst.period), labeler=Labeler(inst), x=inst.Xinit.copy(),
            drawn_duration=duration,
        )
        if same is not None:
            t.first_start_ns = same.first_start_ns
            t.restarts = same.restarts + 1
        noise = noise_of(inst)
        if noise is not None:  # a RESTART replays the same noise streams (the same recorded seeds)
            seeds = extra.setdefault("noise_seeds", noise_seeds(0, number))
            t.noise = TrialNoise(noise, inst.n, inst.m, seeds)
        self.phase = Phase.READY

    def begin(self, now_ns: int) -> list[Event]:
        """The first trial was drawn at construction: nothing to publish before START."""
        return []

    def _state_events(self, stamp_ns: int, x: np.ndarray) -> list[Event]:
        """Publish the state (with η when the instance has sensor noise) and its labels: the
        controller sees only the measurement; the true state is recorded in ``trajectory``."""
        header = Header(Time.from_ns(stamp_ns))
        t = self._current()
        if t.noise is not None:
            x = x + t.noise.sensor(x)
            stamp = header.stamp
            t.measured.append(stamp.sec, stamp.nanosec, x)
        return [
            Publish(STATE, VectorStamped(header, Vector(x.tolist()))),
            Publish(LABELS, LabelStamped(header, t.labeler.labels(x))),
        ]

    def _end_trial(self, now_ns: int, reason: str) -> list[Event]:
        t = self._current()
        events: list[Event] = [Publish(STATE, VectorStamped(Header(Time.from_ns(now_ns)), Vector([])))]
        if t.paused_at is not None:
            t.pauses.append([Time.from_ns(t.paused_at).as_pair(), Time.from_ns(now_ns).as_pair()])
        events.append(TrialDone(self._record(t, reason)))
        events.append(Log("info", f"trial {t.number} ended: {reason}"))
        if reason != "restart":
            self.completed += 1
        self._last_end_ns = now_ns
        self._past_grids.append((t.start_ns, t.grid_origin_ns if t.steps else t.start_ns, t.period_ns,
                                 max(t.last_state_ns, t.start_ns)))
        self._late_window_ns = max(2 * t.period_ns, 200_000_000)
        self._owed_answer = (t.controller, t.last_state_ns) if t.steps else None
        if self.number_trials is not None and self.completed >= self.number_trials:
            self.phase = Phase.FINISHED
            self.trial = None
        else:
            self._new_trial(same=t if reason == "restart" else None)
        return events

    def controller_lost(self, now_ns: int, why: str) -> list[Event]:
        """The trial's controller is gone (its liveliness token left, or it let the lockstep
        budget expire for too long): end the trial in progress and go on."""
        if self.phase not in IN_TRIAL:
            return []
        return [Log("warning", f"trial {self._current().number}: controller lost ({why})")] + \
            self._end_trial(now_ns, "controller_lost")

    def give_up(self, now_ns: int, detail: str) -> list[Event]:
        """Nobody started the trial on offer in time: end the run (an unstarted trial has no record)."""
        left = "" if self.number_trials is None else f" of {self.number_trials}"
        self.phase, self.trial = Phase.FINISHED, None
        return [Log("error", f"{detail}: ending the session after {self.completed}{left} trials")]

    def stop(self, now_ns: int) -> list[Event]:
        """The run is being stopped: record the trial in progress, if one was started."""
        if self.phase in IN_TRIAL:
            events = self._end_trial(now_ns, "stopped")
        else:
            events = []
        self.phase = Phase.FINISHED
        return events

    # -- mode service -----------------------------------------------------
    def handle_mode(self, mode: int, now_ns: int, sender: str | None = None,
                    offered: frozenset[Mode] = ORGANISER_MODES) -> tuple[bool, list[Event]]:
        """A mode request from ``sender``; ``offered`` is what the key it came on serves
        (CONTROLLER_MODES on the controller's key, every mode on the organiser's)."""
        parsed, refused = Mode.parse(mode)
        if parsed is not None and parsed not in offered:
            return False, [Log("warning", f"{parsed.name} refused on {MODE}: it is an organiser command, "
                                               f"served on {ORGANISER_MODE}", kind="mode_not_offered")]
        if parsed is None:
            return False, [Log("warning", refused, kind="bad_mode")]
        mode = parsed
        p = self.phase
        if mode is Mode.READY:
            return p is Phase.READY, []
        if mode is Mode.START:
            if p is not Phase.READY:
                return False, [Log("warning", f"START refused in phase {p.value}", kind="start_refused")]
            # a grid whose last stamp precedes now cannot be confused with this trial's stamps
            self._past_grids = [g for g in self._past_grids if g[3] >= now_ns]
            while self._is_past_stamp(now_ns):  # the instance's stamp is one no earlier state had
                now_ns += 1
            t = self._current()
            t.start_ns = now_ns
            if t.first_start_ns is None:
                t.first_start_ns = now_ns
            t.controller = sender
            self.phase = Phase.WAITING
            stamp = Time.from_ns(now_ns)
            events: list[Event] = [Publish(INSTANCE, ProblemInstanceJSON(stamp, t.instance.dumps()))]
            who = f"controller {sender}" if sender else "an anonymous controller"
            return True, events + self._state_events(now_ns, t.x) + [
                Log("info", f"trial {t.number} started by {who}: n={t.instance.n} m={t.instance.m} "
                            f"{len(t.instance.goals)} goals, {len(t.instance.obstacles)} obstacles")]
        if mode is Mode.PAUSE:
            if p is not Phase.RUNNING:
                return False, []
            t = self._current()
            self.phase, t.paused_at = Phase.PAUSED, now_ns
            return True, [Log("info", f"trial {t.number} paused")]
        if mode is Mode.UNPAUSE:
            if p is not Phase.PAUSED:
                return False, []
            t = self._current()
            assert t.paused_at is not None  # PAUSE set it
            t.pauses.append([Time.from_ns(t.paused_at).as_pair(), Time.from_ns(now_ns).as_pair()])
            t.paused_at = None
            # the next step is one period from now: no burst of catch-up steps
            t.grid_origin_ns = now_ns - t.steps * t.period_ns
            self.phase = Phase.RUNNING
            return True, [Log("info", f"trial {t.number} unpaused")]
        if mode is Mode.RESTART:
            if p not in IN_TRIAL:
                return False, []
            return True, self._end_trial(now_ns, "restart")
        # RESET
        if p is Phase.FINISHED:
            return False, []
        if p is Phase.READY:  # the instance was never shown: draw another
            self._new_trial()
            return True, [Log("info", "reset: a new instance was drawn")]
        return True, self._end_trial(now_ns, "reset")

    # -- inputs ------------------------------------------------------------
    def reject(self, now_ns: int, reason: str, detail: str, payload: bytes | None = None) -> list[Event]:
        """Record a rejected input in the trial it belongs to (the next one between trials)."""
        return record_rejection(self.trial, f"input rejected ({reason}): {detail}", reason,
                                {"time": Time.from_ns(now_ns).as_pair(), "reason": reason, "detail": detail},
                                payload, kind=reason)

    def handle_input(self, msg: VectorStamped, now_ns: int, sender: str | None = None) -> list[Event]:
        p = self.phase
        if p is Phase.FINISHED:
            return [Log("warning", "input ignored: the run has finished", kind="finished")]
        stamp = msg.header.stamp.to_ns()
        if self._owed_answer is not None and self._owed_answer == (sender, stamp):
            self._owed_answer = None
            return record_late_answer(self.trial, f"input stamped {stamp} answers the last state of the ended trial: "
                                                  "not applied")
        if p is Phase.READY:
            if self._last_end_ns is not None and now_ns - self._last_end_ns < self._late_window_ns:
                # the answer to the last state of the trial that just ended: nothing to apply it to
                return record_late_answer(self.trial, "an input right after the end of the previous trial (an answer "
                                                      "to its last state): not applied")
            return self.reject(now_ns, "before_start", "an input arrived before START")
        t = self._current()
        if sender != t.controller:
            return self.reject(now_ns, "foreign", f"from {sender or 'a sender without identity'}, not from the "
                                                  f"trial's controller ({t.controller or 'anonymous'})")
        if p is Phase.PAUSED:
            return self.reject(now_ns, "paused", "an input arrived while paused")
        point = msg.v.point
        if stamp and (stamp < t.start_ns or self._is_past_stamp(stamp)):
            return self.reject(now_ns, "stale", f"input stamped {stamp} answers a state of an earlier trial "
                                                f"(this one started at {t.start_ns})")
        if p is Phase.WAITING:
            if stamp != t.start_ns:
                return self.reject(now_ns, "decision_stamp", f"the decision must carry the instance's stamp "
                                                             f"({t.start_ns}), got {stamp}; not a decision")
            if not point:
                t.decision_ns, t.realizable = now_ns, False
                return [Log("info", f"trial {t.number}: controller declared unrealizable")] + \
                    self._end_trial(now_ns, "unrealizable")
            u = self._valid_input(point, now_ns)
            if u is None:
                return self.reject(now_ns, *self._last_problem)
            t.decision_ns, t.realizable = now_ns, True
            origin = now_ns
            while any(period == t.period_ns and (origin - o) % period == 0 for _, o, period, _ in self._past_grids):
                origin += 1  # no state of this trial may carry the stamp of an earlier trial's state
            t.grid_origin_ns = origin
            t.last_state_ns = origin
            self.phase = Phase.RUNNING
            t.pending = u
            return [Log("info", f"trial {t.number}: controller declared realizable after "
                                f"{(now_ns - t.start_ns) / 1e9:.3f} s")]
        # RUNNING
        if not point:
            return self.reject(now_ns, "empty_after_decision",
                               "an empty input after the decision is not a decision; ignored")
        if stamp > t.last_state_ns:
            return self.reject(now_ns, "future_stamp", f"input stamped {stamp} answers no state published "
                                                       f"yet (the latest is {t.last_state_ns})")
        if self.clock == "lockstep" and stamp and stamp < t.last_state_ns:
            return self.reject(now_ns, "late", f"input stamped {stamp} answers a state older than "
                                               f"the latest ({t.last_state_ns})")
        u = self._valid_input(point, now_ns)
        if u is None:
            return self.reject(now_ns, *self._last_problem)
        t.pending = u
        return []

    def _is_past_stamp(self, stamp: int) -> bool:
        """Is ``stamp`` the stamp of an instance or state of an earlier (ended) trial?"""
        return any(first <= stamp <= last and (stamp == first or (stamp >= origin and (stamp - origin) % period == 0))
                   for first, origin, period, last in self._past_grids)

    def _valid_input(self, point: list[float], now_ns: int) -> np.ndarray | None:
        n = self._current().instance.n
        if len(point) != n:
            self._last_problem = ("wrong_length", f"expected {n} numbers (the output dimension), got {len(point)}")
            return None
        if not all(map(math.isfinite, point)):
            self._last_problem = ("not_finite", f"input {point} holds NaN or infinity")
            return None
        return np.asarray(point, dtype=float)

    # -- section 9.2: proofs of liveness ------------------------------------
    def handle_min_execution_time(self, seconds: float, now_ns: int) -> list[Event]:
        """A declared minimum execution time lengthens the trial (up to the organiser's cap)."""
        from .lasso import required_duration

        if self.phase not in IN_TRIAL:
            return self.reject(now_ns, "min_execution_time_outside_trial",
                               "a minimum execution time was declared outside a trial")
        t = self._current()
        if not (isinstance(seconds, (int, float)) and math.isfinite(seconds) and seconds > 0):
            return self.reject(now_ns, "bad_min_execution_time", f"{seconds!r} is not a positive number of seconds")
        t.declared_min_s = float(seconds)
        t.duration = required_duration(t.drawn_duration, seconds, self.max_execution_time)
        return [Log("info", f"trial {t.number}: minimum execution time {seconds} s declared; "
                            f"the trial lasts {t.duration} s")]

    def handle_lasso(self, lasso: dict, now_ns: int) -> list[Event]:
        """Keep the submitted lasso with the trial; `fmrc stat` and the checker verify it."""
        if self.phase not in IN_TRIAL:
            return self.reject(now_ns, "lasso_outside_trial", "a lasso was submitted outside a trial")
        t = self._current()
        inst = t.instance
        rows = [*lasso.get("prefix", []), *lasso.get("loop", [])]
        width = 1 + inst.n + inst.n * inst.m
        if len(rows) > MAX_LASSO_ROWS or any(len(r) > width for r in rows):
            return self.reject(now_ns, "lasso_too_large", f"{len(rows)} rows (at most {MAX_LASSO_ROWS} of at "
                                                          f"most {width} numbers); not kept")
        t.lasso = {"time": Time.from_ns(now_ns).as_pair(), **lasso}
        return [Log("info", f"trial {t.number}: lasso received ({len(lasso.get('prefix', []))} prefix "
                            f"rows, {len(lasso.get('loop', []))} loop rows)")]

    @property
    def has_pending_input(self) -> bool:
        return self.trial is not None and self.trial.pending is not None

    ready_to_step = controller_answered = has_pending_input  # lockstep: the one answer is in

    # -- time ----------------------------------------------------------------
    def next_step_ns(self) -> int | None:
        """Nominal time of the next step while running, else None."""
        if self.phase is not Phase.RUNNING:
            return None
        t = self._current()
        return t.nominal_ns(t.steps + 1)

    def wait_deadline_ns(self) -> int | None:
        """While waiting for a decision or paused, the time at which the trial ends (the hidden
        duration runs through pauses)."""
        return self._current().end_ns if self.phase in (Phase.WAITING, Phase.PAUSED) else None

    def expire(self, now_ns: int) -> list[Event]:
        """Called when ``wait_deadline_ns`` has passed: no decision, or paused to the end."""
        if self.phase not in (Phase.WAITING, Phase.PAUSED):
            return []
        t = self._current()
        if now_ns < t.end_ns:
            return []
        if self.phase is Phase.PAUSED:
            return [Log("warning", f"trial {t.number}: the duration ran out while paused")] + \
                self._end_trial(now_ns, "duration")
        return [Log("warning", f"trial {t.number}: no decision within the trial duration")] + \
            self._end_trial(now_ns, "no_decision")

    def step(self, actual_ns: int | None = None, budget_expired: bool = False,
             wall_ns: int | None = None) -> list[Event]:
        """Apply the held input over one period and publish the new state.

        ``actual_ns`` is the wall time the step happened (real-time clock), used
        for timing statistics; stamps are the nominal step times in both clocks.
        ``wall_ns`` (lockstep) is the wall time of the step, for the stepping rate.
        """
        if self.phase is not Phase.RUNNING:
            return []
        t = self._current()
        k = t.steps + 1
        stamp_ns = t.nominal_ns(k)
        n = t.instance.n
        u = t.pending if t.pending is not None else np.zeros(n)
        t.pending = None
        if budget_expired:
            t.budget_expired += 1
        events: list[Event] = []
        U = t.instance.U
        outside = U is not None and not U.contains(u)
        applied = u
        if outside and U is not None:
            applied = {InputPolicy.APPLY: u, InputPolicy.CLIP: U.pull_inside(u),
                       InputPolicy.ZERO: np.zeros(n)}[self.input_policy]
        # the plant is driven by u + ξ, ξ held over the period like u (exact ZOH: dynamics.py)
        xi = t.noise.process(applied) if t.noise is not None and t.noise.has_process else None
        with np.errstate(over="ignore", invalid="ignore"):
            x_next = t.chain.step(t.x, applied if xi is None else applied + xi)
        if not _within(x_next, STATE_BOUND):
            events += self.reject(stamp_ns, "state_overflow", f"input {applied.tolist()} would take the state "
                                                              f"beyond ±{STATE_BOUND:g}; zero input held instead")
            applied = np.zeros(n)
            x_next = t.chain.step(t.x, applied if xi is None else applied + xi)
        if outside:
            events += self._violation(t, stamp_ns, "input_outside_U", u, applied)
        u = applied if xi is None else applied + xi  # the trajectory records what drove the plant
        t.x = x_next
        t.steps = k
        t.last_state_ns = stamp_ns
        stamp = Time.from_ns(stamp_ns)
        t.rows.append(stamp.sec, stamp.nanosec, np.concatenate([u, t.x]))
        if xi is not None:
            t.disturbance.append(stamp.sec, stamp.nanosec, xi)
        if actual_ns is not None:
            t.lateness_ns.append(actual_ns - stamp_ns)
        t.last_wall_ns = actual_ns if actual_ns is not None else wall_ns
        events += self._state_events(stamp_ns, t.x)
        if t.nominal_ns(k + 1) > t.end_ns:
            events += self._end_trial(stamp_ns, "duration")
        return events

    def _violation(self, t: _Trial, stamp_ns: int, kind: str, value: np.ndarray, applied: np.ndarray) -> list[Event]:
        if tally(t.violations, t.violation_counts, kind, {
                "kind": kind, "time": Time.from_ns(stamp_ns).as_pair(), "value": value.tolist(),
                "applied": applied.tolist(), "policy": self.input_policy.value}) == 1:
            return [Log("warning", f"trial {t.number}: input {value.tolist()} outside U "
                                   f"({self.input_policy.value}); recorded as a violation")]
        return []

    # -- record ------------------------------------------------------------
    def _record(self, t: _Trial, reason: str) -> dict:
        rec: dict[str, Any] = {
            "duration": t.duration,
            "start_time": Time.from_ns(t.start_ns).as_pair(),
            "problem_instance": t.instance.to_json(),
        }
        # decision times count from the first moment the instance was shown (a RESTART keeps it)
        rec["first_start_time"] = Time.from_ns(t.first_start_ns if t.first_start_ns is not None
                                               else t.start_ns).as_pair()
        if t.decision_ns is not None:
            rec["decision_time"] = Time.from_ns(t.decision_ns).as_pair()
            rec["realizable"] = t.realizable
            if t.realizable:
                rec["trajectory"] = t.rows
                if t.noise is not None:
                    if t.noise.has_process:
                        rec["process_noise"] = t.disturbance
                    rec["measured"] = t.measured
        rec.update(t.extra)
        rec["instance_number"] = t.number
        rec["clock"] = self.clock
        rec["end_reason"] = reason
        if t.restarts:
            rec["restarts"] = t.restarts
        rec["controller"] = t.controller
        rec["input_policy"] = self.input_policy.value
        rec["steps"] = t.steps
        rec["rejected_inputs"] = t.rejected
        rec["rejected_input_counts"] = dict(t.rejected_counts)
        rec["late_answers"] = t.late_answers
        rec["violations"] = t.violations
        rec["violation_counts"] = dict(t.violation_counts)
        if t.pauses:
            rec["pauses"] = t.pauses
        if t.declared_min_s is not None:
            rec["declared_min_execution_time"] = t.declared_min_s
            rec["drawn_duration"] = t.drawn_duration
        if t.lasso is not None:
            rec["lasso"] = t.lasso
        if self.clock == "lockstep":
            rec["step_budget_expired"] = t.budget_expired
        if t.lateness_ns:
            rec["step_timing"] = timing_stats(t.lateness_ns, t.period_ns)
        if t.last_wall_ns is not None and t.decision_ns is not None and t.steps:
            wall = (t.last_wall_ns - t.decision_ns) / 1e9
            rec["stepping_wall_time_s"] = wall
            if self.clock == "lockstep" and wall > 0:
                rec["lockstep_steps_per_s"] = t.steps / wall
        return rec


def _within(x: np.ndarray, bound: float) -> bool:
    """Every entry finite and within ±bound (NaN fails both comparisons); plain floats for the
    small states of the rules, where numpy's cost per call outweighs its loop."""
    if x.size > 64:
        return bool(np.all(np.isfinite(x)) and np.max(np.abs(x), initial=0.0) <= bound)
    return all(-bound <= v <= bound for v in x.tolist())


def generated_source(conf: TrialsConfig, seed: int) -> TrialSource:
    """Instances drawn by the generator from (trials configuration, seed, trial number).

    Optional trials-configuration keys: ``unrealizable_ratio`` (and
    ``hard_realizable_fraction``) draw instances of KNOWN realizability, hard
    unrealizable constructions included, recorded as ``known_realizable`` and
    ``known_kind``; ``spec_forms`` / ``deadline_bounds`` / ... give form (8)
    deadlines (see spec.py).  The spec is drawn from its own stream, so adding
    deadlines does not change the instances of a seed.  ``process_noise`` / ``sensor_noise`` draw
    the instance's ``noise`` key from a fourth stream, and the seeds of the trial's noise streams
    are recorded (``noise_seeds``).
    """
    from dataclasses import replace

    from .generator import draw_duration, draw_noise, generate_instance, trial_rng
    from .hardcases import generate_known
    from .spec import SpecConfig, draw_spec, with_spec

    spec_conf = SpecConfig.from_trialconf(conf)
    ratio = conf.unrealizable_ratio  # range-checked by TrialsConfig
    hard_fraction = conf.hard_realizable_fraction

    def draw(k: int) -> tuple[ProblemInstance, int, dict]:
        rng = trial_rng(seed, k)
        extra: dict[str, Any] = {"seed": seed}
        if ratio is None:
            inst = generate_instance(conf, rng)
        else:
            known = generate_known(conf, rng, unrealizable_ratio=ratio, hard_realizable_fraction=hard_fraction)
            inst = known.instance
            extra.update(known_realizable=known.realizable, known_kind=known.kind)
        spec_rng = np.random.default_rng(np.random.SeedSequence([seed, k, 1]))
        spec = draw_spec(spec_conf, inst, spec_rng)
        inst = with_spec(inst, spec)
        noise = draw_noise(conf, inst.n, inst.m, np.random.default_rng(np.random.SeedSequence([seed, k, 4])))
        if noise is not None:
            inst = replace(inst, extra={**inst.extra, NOISE_KEY: noise})
            extra["noise_seeds"] = noise_seeds(seed, k)
        if ratio is not None and (spec.form == 8 or noise_of(inst) is not None):
            # the construction's answer is for form (7) without noise; deadlines and noise can only
            # make it harder: the (robust) oracle says what is known
            from .oracle import Realizable, Unrealizable, decide

            answer = decide(inst, spec)
            if isinstance(answer, (Realizable, Unrealizable)):
                extra["known_realizable"] = isinstance(answer, Realizable)
            else:
                del extra["known_realizable"]
        return inst, draw_duration(conf, rng), extra

    return TrialSource(draw)


def listed_source(instances: list[ProblemInstance], conf: TrialsConfig, seed: int) -> TrialSource:
    """The given instances in order (section 9.3: the same trials for every team);
    durations still come from the trials configuration and the seed."""
    from .generator import draw_duration, trial_rng

    def draw(k: int) -> tuple[ProblemInstance, int, dict]:
        inst = instances[k % len(instances)]
        extra: dict[str, Any] = {"seed": seed}
        if noise_of(inst) is not None:
            extra["noise_seeds"] = noise_seeds(seed, k)
        return inst, draw_duration(conf, trial_rng(seed, k)), extra

    return TrialSource(draw)
