"""The runner node: binds DynamaestroCore to the bus and to a clock.

Zenoh callbacks (inputs, mode requests) and the stepping loop share one lock,
so the core sees one event at a time and messages leave in the order the core
produced them (instance before the initial state, state before its labels).
"""

from __future__ import annotations

import logging
import threading
import time

from ...bus import BadMessage, Bus
from ...bus.clock import RealClock
from ...msgs import Clock, ModeReply, ModeRequest, TrialSummary
from ...results import ResultsWriter
from .messages import VectorStamped
from .lasso import LassoStamped, MinimumExecutionTime
from .protocol import CLOCK, INPUT, INSTANCE, LABELS, LASSO, MIN_EXECUTION_TIME, MODE, STATE, SUMMARY
from ...events import Log, Publish
from .runner import DynamaestroCore, Phase, TrialDone

log = logging.getLogger("fmrc.dynamaestro")


class DynamaestroNode:
    def __init__(self, bus: Bus, core: DynamaestroCore, writer: ResultsWriter, step_budget: float = 0.2):
        self.bus, self.core, self.writer = bus, core, writer
        self.step_budget_ns = round(step_budget * 1e9)
        self.clock = RealClock()
        self.stop_event = threading.Event()
        self._lockstep = core.clock == "lockstep"
        self._last_step = time.monotonic()  # lockstep: the main thread times the step budget from it
        self._cv = threading.Condition(threading.RLock())
        self._pubs = {
            STATE: bus.publisher(STATE, latched=True),
            INSTANCE: bus.publisher(INSTANCE, latched=True),
            LABELS: bus.publisher(LABELS, latched=True),
            SUMMARY: bus.publisher(SUMMARY),
        }
        if self._lockstep:
            self._pubs[CLOCK] = bus.publisher(CLOCK, latched=True)
        bus.subscribe(INPUT, VectorStamped, self._on_input, on_error=self._on_bad_input)
        bus.serve(MODE, ModeRequest, self._on_mode, on_error=self._on_bad_mode)
        bus.subscribe(LASSO, LassoStamped, self._on_lasso, on_error=self._on_bad_declaration)
        bus.subscribe(MIN_EXECUTION_TIME, MinimumExecutionTime, self._on_min_time,
                      on_error=self._on_bad_declaration)

    # -- callbacks (Zenoh threads) ---------------------------------------
    def _on_input(self, msg: VectorStamped) -> None:
        with self._cv:
            self._dispatch(self.core.handle_input(msg, self.clock.now_ns()))
            if self._lockstep and self.core.has_pending_input:
                # step right here: handing over to the main thread would cost a thread wake-up per
                # step; the main thread only watches the step budget and needs no notification
                self._lockstep_now(budget_expired=False)
            else:
                self._cv.notify_all()

    def _on_bad_input(self, bad: BadMessage) -> None:
        with self._cv:
            self._dispatch(self.core.reject(self.clock.now_ns(), "malformed", bad.reason, bad.payload))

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
        log.warning("bad request on %s: %s", MODE, bad.reason)

    def _on_mode(self, req: ModeRequest) -> ModeReply:
        with self._cv:
            ok, events = self.core.handle_mode(req.mode, self.clock.now_ns())
            self._last_step = time.monotonic()  # a mode change (e.g. UNPAUSE) restarts the step budget
            self._dispatch(events)
            self._cv.notify_all()
        return ModeReply(ok)

    # -- events --------------------------------------------------------------
    def _dispatch(self, events: list) -> None:
        for ev in events:
            if isinstance(ev, Publish):
                if ev.name == STATE and CLOCK in self._pubs and ev.msg.v.point:
                    self._pubs[CLOCK].put(Clock(ev.msg.header.stamp))
                self._pubs[ev.name].put(ev.msg)
            elif isinstance(ev, TrialDone):
                self.writer.append(ev.record)
                self._pubs[SUMMARY].put(TrialSummary(
                    trial=self.writer.count - 1, number_trials=self.core.number_trials,
                    end_reason=ev.record["end_reason"], results_file=str(self.writer.path)))
            elif isinstance(ev, Log):
                getattr(log, ev.level)(ev.text)

    # -- main loop -----------------------------------------------------------
    def run(self) -> None:
        """Serve trials until the last one is recorded or ``stop_event`` is set."""
        with self._cv:
            while not self.stop_event.is_set() and self.core.phase is not Phase.FINISHED:
                phase = self.core.phase
                if phase is Phase.RUNNING:
                    if self._lockstep:
                        self._lockstep_step()
                    else:
                        self._realtime_step()
                elif phase is Phase.WAITING:
                    deadline = self.core.wait_deadline_ns()
                    remaining = (deadline - self.clock.now_ns()) / 1e9
                    if remaining <= 0:
                        self._dispatch(self.core.expire(self.clock.now_ns()))
                    else:
                        self._cv.wait(min(remaining, 0.1))
                else:  # ready or paused: nothing happens until a request arrives
                    self._cv.wait(0.1)
            if self.core.phase is not Phase.FINISHED:
                self._dispatch(self.core.stop(self.clock.now_ns()))

    def _realtime_step(self) -> None:
        target = self.core.next_step_ns()
        woke = self.clock.sleep_until_released(self._cv, target)
        if self.core.next_step_ns() == target:  # not paused/restarted while asleep
            self._dispatch(self.core.step(actual_ns=woke))

    def _lockstep_now(self, budget_expired: bool) -> None:
        self._last_step = time.monotonic()
        self._dispatch(self.core.step(budget_expired=budget_expired, wall_ns=self.clock.now_ns()))

    def _lockstep_step(self) -> None:
        """Inputs step the simulation from the input callback; here only the budget runs out."""
        remaining = self._last_step + self.step_budget_ns / 1e9 - time.monotonic()
        if remaining <= 0:
            self._lockstep_now(budget_expired=True)
        else:
            self._cv.wait(remaining)
