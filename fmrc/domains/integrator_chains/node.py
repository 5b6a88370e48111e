"""The runner node: binds DynamaestroCore to the bus and to a clock.

Zenoh callbacks (inputs, mode requests, liveliness) and the stepping loop share
one lock, so the core sees one event at a time and messages leave in the order
the core produced them (instance before the initial state, state before its
labels).

Every wait is bounded: a trial ends by its hidden duration (through pauses
too), by the loss of its controller (its liveliness token goes away, or in
lockstep it lets the step budget expire for ``lost_after`` seconds in a row),
and the wait for START ends after ``start_timeout`` seconds.
"""

from __future__ import annotations

import logging
import threading
import time

from ...bus import BadMessage, Bus
from ...bus.clock import RealClock
from ...events import Log, LogLimiter, Publish
from ...msgs import CONTROLLER_MODES, ORGANISER_MODES, Clock, Mode, ModeReply, ModeRequest, TrialSummary
from ...results import ResultsWriter
from .lasso import LassoStamped, MinimumExecutionTime
from .messages import VectorStamped
from .protocol import (CLOCK, INPUT, INSTANCE, LABELS, LASSO, MIN_EXECUTION_TIME, MODE, ORGANISER_MODE, STATE,
                       SUMMARY)
from .runner import DynamaestroCore, Phase, Rejected, TrialDone

TRIAL_PHASES = (Phase.WAITING, Phase.RUNNING, Phase.PAUSED)

log = logging.getLogger("fmrc.dynamaestro")

# a publish that takes longer than this was blocked (by a slow or stopped subscriber, or a
# congested bus): its time is recorded in the trial, and never charged to the step budget
BLOCKED_PUT_NS = 20_000_000
# a trial whose controller left ends this long after (still "within about a second"): when the
# whole session is being stopped (`fmrc run` stops the controller first, and a controller's token
# goes before its interpreter has finished exiting), the runner's own stop comes within it and
# the trial is recorded as stopped, not as a lost controller
LOSS_GRACE_S = 1.0


class DynamaestroNode:
    def __init__(self, bus: Bus, core: DynamaestroCore, writer: ResultsWriter, step_budget: float = 0.2,
                 lost_after: float | None = 10.0, start_timeout: float | None = None):
        self.bus, self.core, self.writer = bus, core, writer
        self.step_budget_ns = round(step_budget * 1e9)
        self.lost_after = lost_after  # lockstep: seconds of expired budgets in a row = controller lost
        self.start_timeout = start_timeout  # seconds in ready without a START: the session ends
        self.start_timed_out = False
        self.clock = RealClock()
        self.stop_event = threading.Event()
        self._lockstep = core.clock == "lockstep"
        self._last_step = time.monotonic()  # lockstep: when the latest state was published (budget start)
        self._last_answer = time.monotonic()  # lockstep: when the controller last answered a state
        self._cv = threading.Condition(threading.RLock())
        self._limiter = LogLimiter()
        self._alive: set[str] = set()
        self._loss: tuple[float, str, int] | None = None  # (when, node, trial epoch) of a pending loss
        self._pubs = {
            STATE: bus.publisher(STATE, latched=True),
            INSTANCE: bus.publisher(INSTANCE, latched=True),
            LABELS: bus.publisher(LABELS, latched=True),
            SUMMARY: bus.publisher(SUMMARY),
        }
        if self._lockstep:
            self._pubs[CLOCK] = bus.publisher(CLOCK, latched=True)
        bus.watch_nodes(self._on_node)
        bus.subscribe(INPUT, VectorStamped, self._on_input, on_error=self._on_bad_input, with_sender=True)
        bus.serve(MODE, ModeRequest, self._on_mode, on_error=self._on_bad_mode, with_sender=True)
        bus.serve(ORGANISER_MODE, ModeRequest, self._on_organiser_mode, on_error=self._on_bad_mode,
                  with_sender=True)
        bus.subscribe(LASSO, LassoStamped, self._on_lasso, on_error=self._on_bad_declaration)
        bus.subscribe(MIN_EXECUTION_TIME, MinimumExecutionTime, self._on_min_time,
                      on_error=self._on_bad_declaration)

    # -- callbacks (Zenoh threads) ---------------------------------------
    def _on_input(self, msg: VectorStamped, sender: str | None) -> None:
        with self._cv:
            self._dispatch(self.core.handle_input(msg, self.clock.now_ns(), sender))
            if self._lockstep and self.core.has_pending_input:
                # step right here: handing over to the main thread would cost a thread wake-up per
                # step; the main thread only watches the step budget and needs no notification
                self._last_answer = time.monotonic()
                self._lockstep_now(budget_expired=False)
            else:
                self._cv.notify_all()

    def _on_bad_input(self, bad: BadMessage) -> None:
        with self._cv:
            detail = bad.reason if bad.sender is None else f"{bad.reason} (from {bad.sender})"
            self._dispatch(self.core.reject(self.clock.now_ns(), "malformed", detail, bad.payload))

    def _on_lasso(self, msg: LassoStamped) -> None:
        import msgspec

        with self._cv:
            self._dispatch(self.core.handle_lasso(msgspec.to_builtins(msg.lasso), self.clock.now_ns()))

    def _on_min_time(self, msg: MinimumExecutionTime) -> None:
        with self._cv:
            self._dispatch(self.core.handle_min_execution_time(msg.seconds, self.clock.now_ns()))

    def _on_bad_declaration(self, bad: BadMessage) -> None:
        with self._cv:
            self._dispatch(self.core.reject(self.clock.now_ns(), "malformed_declaration", bad.reason, bad.payload))

    def _on_bad_mode(self, bad: BadMessage) -> None:
        self._log(Rejected("warning", f"bad request on {bad.key} from {bad.sender}: {bad.reason}",
                           kind="bad_mode_request"))

    def _on_mode(self, req: ModeRequest, sender: str | None) -> ModeReply:
        """The controller's key: READY and START only.  Nothing here touches the step budget."""
        return self._mode(req, sender, CONTROLLER_MODES)

    def _on_organiser_mode(self, req: ModeRequest, sender: str | None) -> ModeReply:
        return self._mode(req, sender, ORGANISER_MODES)

    def _mode(self, req: ModeRequest, sender: str | None, offered: frozenset) -> ModeReply:
        with self._cv:
            ok, events = self.core.handle_mode(req.mode, self.clock.now_ns(), sender, offered)
            if ok and req.mode == Mode.START and sender is not None and sender not in self._alive:
                events.append(Log("warning", f"the trial's controller {sender} has no liveliness token "
                                             f"(fmrc/nodes/{sender}): its loss can only be seen in lockstep"))
            if ok and req.mode == Mode.UNPAUSE:  # the organiser's; a paused trial had no budget running
                self._last_step = self._last_answer = time.monotonic()
            self._dispatch(events)
            self._cv.notify_all()
        return ModeReply(ok)

    def _on_node(self, node: str, alive: bool) -> None:
        with self._cv:
            if alive:
                self._alive.add(node)
                if self._loss is not None and self._loss[1] == node:  # back (a flapping link)
                    self._loss = None
                return
            self._alive.discard(node)
            t = self.core.trial
            if t is not None and t.controller == node and self.core.phase in TRIAL_PHASES:
                self._loss = (time.monotonic() + LOSS_GRACE_S, node, self.core.epoch)
                self._cv.notify_all()

    def _check_loss(self) -> None:
        if self._loss is None or time.monotonic() < self._loss[0]:
            return
        _, node, epoch = self._loss
        self._loss = None
        if epoch == self.core.epoch:  # still the trial that controller played
            self._dispatch(self.core.controller_lost(self.clock.now_ns(), f"{node} left the bus"))

    # -- events --------------------------------------------------------------
    def _dispatch(self, events: list) -> None:
        for ev in events:
            if isinstance(ev, Publish):
                if ev.name == STATE and CLOCK in self._pubs and ev.msg.v.point:
                    self._put(CLOCK, Clock(ev.msg.header.stamp))
                self._put(ev.name, ev.msg)
            elif isinstance(ev, TrialDone):
                self.writer.append(ev.record)
                self._put(SUMMARY, TrialSummary(
                    trial=self.writer.count - 1, number_trials=self.core.number_trials,
                    end_reason=ev.record["end_reason"], results_file=str(self.writer.path)))
            elif isinstance(ev, Log):
                self._log(ev)

    def _put(self, name: str, msg) -> None:
        began = time.monotonic_ns()
        self._pubs[name].put(msg)
        took = time.monotonic_ns() - began
        if took > BLOCKED_PUT_NS:
            self.core.note_bus_blocked(took)
            self._log(Rejected("warning", f"publishing on {name} was blocked for {took / 1e9:.3f} s (a slow or "
                                          f"stopped subscriber?); recorded as bus_blocked_s", kind="bus_blocked"))

    def _log(self, ev: Log) -> None:
        text = ev.text
        if isinstance(ev, Rejected) and ev.kind:
            text = self._limiter.admit(ev.kind, ev.text)
            if text is None:
                return
        getattr(log, ev.level)(text)

    # -- main loop -----------------------------------------------------------
    def run(self) -> None:
        """Serve trials until the last one is recorded, ``stop_event`` is set or no START came
        within ``start_timeout``."""
        epoch, ready_since = None, time.monotonic()
        with self._cv:
            while not self.stop_event.is_set() and self.core.phase is not Phase.FINISHED:
                self._check_loss()
                phase = self.core.phase
                if phase is Phase.RUNNING:
                    if self._lockstep:
                        self._lockstep_step()
                    else:
                        self._realtime_step()
                elif phase in (Phase.WAITING, Phase.PAUSED):
                    remaining = (self.core.wait_deadline_ns() - self.clock.now_ns()) / 1e9
                    if remaining <= 0:
                        self._dispatch(self.core.expire(self.clock.now_ns()))
                    else:
                        self._cv.wait(min(remaining, 0.1))
                else:  # ready: nothing happens until a START arrives, for at most start_timeout
                    if self.core.epoch != epoch:
                        epoch, ready_since = self.core.epoch, time.monotonic()
                    if self.start_timeout is not None and time.monotonic() - ready_since > self.start_timeout:
                        self.start_timed_out = True
                        left = "" if self.core.number_trials is None else \
                            f" of {self.core.number_trials}"
                        log.error("no START within %g s (--start-timeout): ending the session after %d%s trials",
                                  self.start_timeout, self.core.completed, left)
                        break
                    self._cv.wait(0.1)
            if self.core.phase is not Phase.FINISHED:
                self._dispatch(self.core.stop(self.clock.now_ns()))

    def _realtime_step(self) -> None:
        target = self.core.next_step_ns()
        woke = self.clock.sleep_until_released(self._cv, target)
        if self.core.next_step_ns() == target:  # not paused/restarted while asleep
            self._dispatch(self.core.step(actual_ns=woke))

    def _lockstep_now(self, budget_expired: bool) -> None:
        self._dispatch(self.core.step(budget_expired=budget_expired, wall_ns=self.clock.now_ns()))
        # the budget of the new state runs from its publication: time blocked in put() is not the
        # controller's
        self._last_step = time.monotonic()

    def _lockstep_step(self) -> None:
        """Inputs step the simulation from the input callback; here only the budget runs out."""
        remaining = self._last_step + self.step_budget_ns / 1e9 - time.monotonic()
        if remaining > 0:
            self._cv.wait(min(remaining, 0.1))  # short waits: a pending controller loss is seen in time
        elif self.lost_after is not None and time.monotonic() - self._last_answer >= self.lost_after:
            self._dispatch(self.core.controller_lost(
                self.clock.now_ns(), f"no answer to any state for {self.lost_after:g} s (--lost-after)"))
        else:
            self._lockstep_now(budget_expired=True)
