"""The bus shell of every trial runner: binds a pure core (``fmrc.events.RunnerCore``) to the
bus and to a clock.  A domain's node module subclasses it, adds its own subscriptions (which
hand their messages to ``answer`` or ``handle``) and overrides the hooks ``state_stamp`` and
``complete_record``.

Zenoh callbacks (inputs, mode requests, liveliness) and the main loop share one lock, so the
core sees one event at a time and messages leave in the order the core produced them.

- Real time: steps against absolute deadlines (``next_step_ns``), so lateness never drifts.
- Lockstep: the step is taken in the callback of the answer that makes the core
  ``ready_to_step``; the main thread only watches the step budget (seconds, as the CLI option),
  which runs from each state's publication (after its puts returned) and which nothing but that
  state's answers (or its expiry) ends: mode requests never touch it.  Time blocked in a
  publish (a frozen subscriber, a congested bus) is measured and recorded (``bus_blocked_s``,
  ``bus_blocked_puts``, ``bus_blocked_max_s``), never charged to the controller.  A trial whose
  controller leaves ``lost_after`` seconds of consecutive budgets unanswered is lost.
- The trial's controller is the START sender; when its liveliness token goes away the trial
  ends as ``controller_lost`` (after LOSS_GRACE_S).  A trial on offer waits at most
  ``start_timeout`` seconds for START; then the session ends with exit code EXIT_NO_START.
- Records are written on the main thread, without the lock (a Zenoh callback never waits
  for the file, nor for what ``complete_record`` waits for), then the trial's summary is
  published.
"""

from __future__ import annotations

import logging
import threading
import time

from .bus import BadMessage, Bus
from .bus.clock import RealClock
from .bus.session import NODES_PREFIX
from .events import IN_TRIAL, Event, Log, LogLimiter, Phase, Publish, RunnerCore, TrialDone
from .msgs import CONTROLLER_MODES, ORGANISER_MODES, Clock, Mode, ModeReply, ModeRequest, Time, TrialSummary
from .results import ResultsWriter

# a publish that takes longer than this was blocked (by a slow or stopped subscriber, or a
# congested bus; it takes microseconds): its time is recorded in the trial, never charged
BLOCKED_PUT_S = 0.02
# a trial whose controller left ends this long after (still "within about a second"): when the
# whole session is being stopped (`fmrc run` stops the controller first, and a controller's token
# goes before its interpreter has finished exiting), the runner's own stop comes within it and
# the trial is recorded as stopped, not as a lost controller
LOSS_GRACE_S = 1.0
EXIT_NO_START = 3  # the session ended because nobody started a trial within --start-timeout
POLL_S = 0.1  # the longest wait of the main loop: a pending loss and the stop flag are seen in time


class RunnerShell:
    def __init__(self, bus: Bus, core: RunnerCore, writer: ResultsWriter, log: logging.Logger, *,
                 latched: list[str], keys: dict[str, str], step_budget: float = 0.2,
                 lost_after: float | None = 10.0, start_timeout: float | None = None) -> None:
        """``latched``: the keys the core publishes on; ``keys``: the domain's ``mode``,
        ``organiser_mode``, ``clock`` and ``summary`` keys.  ``lost_after`` / ``start_timeout``
        None or 0: never."""
        self.bus, self.core, self.writer, self.log = bus, core, writer, log
        self.step_budget = step_budget
        self.lost_after = lost_after
        self.start_timeout = start_timeout
        self.exit_code = 0
        self.clock = RealClock()
        self.stop_event = threading.Event()  # serve_runner_node puts a StopFlag here
        self._lockstep = core.clock == "lockstep"
        self._cv = threading.Condition(threading.RLock())
        self._limiter = LogLimiter()
        self._budget_from = time.monotonic()  # lockstep: when the latest state's publication returned
        self._silent = 0  # lockstep: consecutive budgets expired without the controller's answer
        self._blocked = [0.0, 0, 0.0]  # this trial's time blocked in publishes, their count, the longest
        self._done: list[TrialDone] = []  # to be written by the main thread
        self._alive: set[str] = set()
        self._departed: set[str] = set()  # nodes seen leaving (a START they sent may still arrive)
        self._loss: tuple[float, str, object] | None = None  # (when, node, trial) of a pending loss
        self._summary, self._clock_key = keys["summary"], keys["clock"]
        self._pubs = {name: bus.publisher(name, latched=True) for name in latched}
        # keys published only while a subscriber matches (``Publisher.put_if_heard``; set by a domain)
        self.unheard_kept: frozenset[str] = frozenset()
        self._pubs[self._summary] = bus.publisher(self._summary)
        if self._lockstep:
            # put just before each state, whose publication (express) carries it along
            self._pubs[self._clock_key] = bus.publisher(self._clock_key, latched=True, express=False)
        bus.serve(keys["mode"], ModeRequest, lambda req, sender: self._mode(req, sender, CONTROLLER_MODES),
                  on_error=self._on_bad_mode, with_sender=True)
        bus.serve(keys["organiser_mode"], ModeRequest, lambda req, sender: self._mode(req, sender, ORGANISER_MODES),
                  on_error=self._on_bad_mode, with_sender=True)
        bus.watch_nodes(self._on_node)

    # -- hooks of a domain -------------------------------------------------------
    def state_stamp(self, ev: Publish) -> Time | None:
        """The stamp of ``ev`` when it publishes a state (the clock follows it; its publication
        starts the step budget), else None."""
        return None

    def complete_record(self, record: dict) -> None:
        """Complete a finished trial's record before it is written (main thread, no lock held)."""

    # -- for a domain's callbacks (Zenoh threads) ------------------------------
    def handle(self, handle) -> None:
        """``handle(now_ns)`` calls the core and returns its events: carried out under the lock."""
        with self._cv:
            self.dispatch(handle(self.clock.now_ns()))
            self._cv.notify_all()

    def answer(self, handle) -> None:
        """An answer to a state (an input): in lockstep the step is taken right here once the core
        is ready (handing over to the main thread would cost a thread wake-up per step)."""
        with self._cv:
            self.dispatch(handle(self.clock.now_ns()))
            if self._lockstep and self.core.ready_to_step:
                self._lockstep_now(budget_expired=False)
            else:
                self._cv.notify_all()

    def _on_bad_mode(self, bad: BadMessage) -> None:
        self._log(Log("warning", f"bad request on {bad.key} from {bad.sender}: {bad.reason}", kind="bad_mode_request"))

    def _mode(self, req: ModeRequest, sender: str | None, offered: frozenset) -> ModeReply:
        """The controller's key offers READY and START, the organiser's every mode.  Nothing here
        touches the step budget (but UNPAUSE: a paused trial had none running)."""
        with self._cv:
            ok, events = self.core.handle_mode(req.mode, self.clock.now_ns(), sender, offered)
            self.dispatch(events)
            if ok and req.mode == Mode.START and sender is not None:
                if sender in self._departed:  # its token went away while its START was on the way
                    self.dispatch(self.core.controller_lost(self.clock.now_ns(), "it left the bus before its START"))
                elif sender not in self._alive:
                    self._log(Log("warning", f"the trial's controller {sender} has no liveliness token "
                                             f"({NODES_PREFIX}/{sender}): its loss can only be seen in lockstep"))
            if ok and req.mode == Mode.UNPAUSE:
                self._budget_from, self._silent = time.monotonic(), 0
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
            if len(self._departed) > 10_000:
                self._departed.clear()
            self._departed.add(node)
            t = self.core.trial
            if t is not None and t.controller == node and self.core.phase in IN_TRIAL:
                self._loss = (time.monotonic() + LOSS_GRACE_S, node, t)
                self._cv.notify_all()

    def _check_loss(self) -> None:
        if self._loss is None or time.monotonic() < self._loss[0]:
            return
        _, node, trial = self._loss
        self._loss = None
        if trial is self.core.trial:  # still the trial that controller played
            self.dispatch(self.core.controller_lost(
                self.clock.now_ns(), f"its liveliness token {NODES_PREFIX}/{node} went away"))

    # -- events ------------------------------------------------------------------
    def dispatch(self, events: list[Event]) -> None:
        state = False
        for ev in events:
            if isinstance(ev, Publish):
                stamp = self.state_stamp(ev)
                if stamp is not None:
                    state = True
                    if self._lockstep:
                        self._put(self._clock_key, Clock(stamp))
                self._put(ev.name, ev.msg)
            elif isinstance(ev, TrialDone):
                b = self._blocked
                ev.record.update(bus_blocked_s=b[0], bus_blocked_puts=b[1], bus_blocked_max_s=b[2])
                self._blocked, self._silent = [0.0, 0, 0.0], 0
                self._done.append(ev)
                self._cv.notify_all()
            elif isinstance(ev, Log):
                self._log(ev)
        if state:  # the step budget runs from the moment the state is out
            self._budget_from = time.monotonic()

    def _put(self, name: str, msg) -> None:
        began = time.monotonic()
        if name in self.unheard_kept:
            self._pubs[name].put_if_heard(msg)
        else:
            self._pubs[name].put(msg)
        took = time.monotonic() - began
        if took > BLOCKED_PUT_S:
            b = self._blocked
            b[0], b[1], b[2] = b[0] + took, b[1] + 1, max(b[2], took)
            self._log(Log("warning", f"publishing on {name} was blocked for {took:.3f} s (a slow or stopped "
                                     f"subscriber?); recorded as bus_blocked_s", kind="bus_blocked"))

    def _log(self, ev: Log) -> None:
        text = self._limiter.admit(ev.kind, ev.text) if ev.kind else ev.text
        if text is not None:
            getattr(self.log, ev.level)(text)

    def _flush(self) -> None:
        """Write the finished trials, without the lock so that play goes on meanwhile."""
        while self._done:
            record = self._done.pop(0).record
            self._cv.release()
            try:
                self.complete_record(record)
                self.writer.append(record)
                self._pubs[self._summary].put(TrialSummary(
                    trial=self.writer.count - 1, number_trials=self.core.number_trials,
                    end_reason=record["end_reason"], results_file=str(self.writer.path)))
            finally:
                self._cv.acquire()

    # -- main loop -----------------------------------------------------------------
    def run(self) -> None:
        """Serve trials until the last one is recorded, ``stop_event`` is set or no START came
        within ``start_timeout``."""
        offered, offered_since = None, time.monotonic()
        with self._cv:
            self.dispatch(self.core.begin(self.clock.now_ns()))
            while not self.stop_event.is_set() and self.core.phase is not Phase.FINISHED:
                if self._done:
                    self._flush()
                    continue
                self._check_loss()
                phase = self.core.phase
                if phase is Phase.RUNNING:
                    self._lockstep_wait() if self._lockstep else self._realtime_step()
                elif phase in IN_TRIAL:  # waiting for a decision, or paused: the trial ends anyway
                    deadline = self.core.wait_deadline_ns()
                    remaining = POLL_S if deadline is None else (deadline - self.clock.now_ns()) / 1e9
                    if remaining <= 0:
                        self.dispatch(self.core.expire(self.clock.now_ns()))
                    else:
                        self._cv.wait(min(remaining, POLL_S))
                else:  # ready: nothing happens until a START arrives, for at most start_timeout
                    if self.core.trial is not offered:
                        offered, offered_since = self.core.trial, time.monotonic()
                    if self.start_timeout and time.monotonic() - offered_since >= self.start_timeout:
                        self.exit_code = EXIT_NO_START
                        self.dispatch(self.core.give_up(self.clock.now_ns(), f"no controller sent START within "
                                                        f"{self.start_timeout:g} s of the instance (--start-timeout)"))
                    else:
                        self._cv.wait(POLL_S)
            if self.core.phase is not Phase.FINISHED:
                self.dispatch(self.core.stop(self.clock.now_ns()))
            self._flush()

    def _realtime_step(self) -> None:
        target = self.core.next_step_ns()
        assert target is not None, "a running core has a next step"  # called under the lock, in phase running
        woke = self.clock.sleep_until_released(self._cv, target)
        if self.core.next_step_ns() == target:  # not paused/restarted while asleep
            self.dispatch(self.core.step(actual_ns=woke))

    def _lockstep_wait(self) -> None:
        """Inputs step the simulation from the input callback; here only the budget runs out."""
        remaining = self._budget_from + self.step_budget - time.monotonic()
        if remaining > 0:
            self._cv.wait(min(remaining, POLL_S))
        else:
            self._lockstep_now(budget_expired=True)

    def _lockstep_now(self, budget_expired: bool) -> None:
        silent = self._silent + 1 if budget_expired and not self.core.controller_answered else 0
        trial = self.core.trial
        self.dispatch(self.core.step(budget_expired=budget_expired, wall_ns=self.clock.now_ns()))
        if self.core.trial is not trial:  # that step ended the trial
            return
        self._silent = silent
        if self.lost_after and silent * self.step_budget >= self.lost_after:
            self.dispatch(self.core.controller_lost(
                self.clock.now_ns(), f"no answer to {silent} consecutive states ({silent * self.step_budget:g} s "
                                     f"of expired step budgets, --lost-after)"))
