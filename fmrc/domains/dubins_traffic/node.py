"""The maestro node: binds MaestroCore to the bus and to a clock.

Zenoh callbacks (commands, mode requests, node departures) and the stepping
loop share one lock, so the core sees one event at a time and messages leave in
the order the core produced them.  In lockstep the step is taken in the
callback of the last car to answer; the main thread only watches the step
budget, which runs from each state's publication (after its puts returned)
and which nothing but that state's answers (or its expiry) ends: mode requests
never touch it, and time spent blocked in a publish (a frozen subscriber, a
congested bus) is measured and recorded (``bus_blocked_s``), not charged to
the controller.  The trial's controller (the START sender) is watched through
its liveliness token: when it goes, the trial ends as ``controller_lost``.
When a trial ends the node waits (bounded) for the monitor's report of it, so
that the record holds the labels and infractions, then appends it to the
results file (``monitor_missing`` says why when the report is not there).
"""

from __future__ import annotations

import logging
import threading
import time

import msgspec

from ...bus import BadMessage, Bus
from ...bus.clock import RealClock
from ...bus.session import NODES_PREFIX
from ...events import LogLimiter, Log, Publish
from ...msgs import Clock, Mode, ModeReply, ModeRequest, TrialSummary
from ...results import ResultsWriter
from .generator import EGO
from .maestro import MaestroCore, Phase, TrialDone
from .messages import MonitorReport, Twist
from .protocol import CLOCK, INSTANCE, MODE, MODEL_STATES, ORGANISER_MODE, REPORT, SUMMARY, odom_key, velocity_key

log = logging.getLogger("fmrc.dubins_traffic.maestro")

MONITOR_NODE = "dubins_traffic_monitor"
BLOCKED_PUT_S = 0.01  # a publish that takes longer than this was blocked by the bus (it takes microseconds)
EXIT_NO_START = 3  # the session ended because nobody started a trial within --start-timeout


class MaestroNode:
    def __init__(self, bus: Bus, core: MaestroCore, writer: ResultsWriter, cars: list[str],
                 step_budget: float = 0.2, monitor_wait: float = 10.0, lost_after: float = 10.0,
                 start_timeout: float = 600.0) -> None:
        self.bus, self.core, self.writer = bus, core, writer
        self.step_budget = step_budget
        self.monitor_wait = monitor_wait
        self.lost_after = lost_after  # lockstep: seconds of consecutive expired budgets without ego's answer
        self.start_timeout = start_timeout  # seconds a trial on offer waits for START (0: for ever)
        self.exit_code = 0
        self.clock = RealClock()
        self.stop_event = threading.Event()
        self._lockstep = core.clock == "lockstep"
        self._budget_from = time.monotonic()  # when the latest state's publication returned
        self._ego_silent = 0  # lockstep: consecutive steps taken on the budget without ego's answer
        self._offered: object | None = None  # the trial on offer (phase ready) and since when
        self._offered_since = time.monotonic()
        self._blocked = [0.0, 0, 0.0]  # this trial's time blocked in publishes, their count, the longest
        self._limiter = LogLimiter()
        self._cv = threading.Condition(threading.RLock())
        self._reports: dict[tuple[int, int], MonitorReport] = {}
        self._report_cv = threading.Condition()  # also guards _alive
        self._alive: set[str] = set()
        self._departed: set[str] = set()  # nodes seen leaving (a START they sent may still arrive)
        self._done: list[TrialDone] = []
        self._pubs = {
            INSTANCE: bus.publisher(INSTANCE, latched=True),
            MODEL_STATES: bus.publisher(MODEL_STATES, latched=True),
            SUMMARY: bus.publisher(SUMMARY),
        }
        if self._lockstep:
            self._pubs[CLOCK] = bus.publisher(CLOCK, latched=True)
        for car in cars:
            self._pubs[odom_key(car)] = bus.publisher(odom_key(car), latched=True)
            bus.subscribe(velocity_key(car), Twist, lambda msg, sender, c=car: self._on_velocity(c, msg, sender),
                          on_error=lambda bad, c=car: self._on_bad_velocity(c, bad), with_sender=True)
        bus.subscribe(REPORT, MonitorReport, self._on_report)
        bad_mode = lambda bad: self._log("warning", f"bad mode request from {bad.sender}: {bad.reason}",  # noqa: E731
                                         "bad_mode")
        bus.serve(MODE, ModeRequest, lambda req, sender: self._on_mode(req, sender, organiser=False),
                  on_error=bad_mode, with_sender=True)
        bus.serve(ORGANISER_MODE, ModeRequest, lambda req, sender: self._on_mode(req, sender, organiser=True),
                  on_error=bad_mode, with_sender=True)
        bus.watch_nodes(self._on_node)

    # -- callbacks (Zenoh threads) ----------------------------------------------
    def _on_velocity(self, car: str, msg: Twist, sender: str | None) -> None:
        received = self.clock.now_ns()  # before waiting for the lock: a command the START overtook is stale
        with self._cv:
            self._dispatch(self.core.handle_velocity(car, msg, self.clock.now_ns(), sender, received))
            if self._lockstep and self.core.all_answered:
                self._lockstep_now(budget_expired=False)

    def _on_bad_velocity(self, car: str, bad: BadMessage) -> None:
        with self._cv:
            self._dispatch(self.core.reject(car, self.clock.now_ns(), "malformed", bad.reason, bad.payload,
                                            sender=bad.sender))

    def _on_mode(self, req: ModeRequest, sender: str | None, organiser: bool) -> ModeReply:
        with self._cv:
            ok, events = self.core.handle_mode(req.mode, self.clock.now_ns(), sender, organiser)
            self._dispatch(events)
            if ok and req.mode == Mode.START and sender is not None and sender in self._departed:
                # its token went away while its START was on the way: lost before it began
                self._dispatch(self.core.controller_lost(self.clock.now_ns(), "it left the bus before its START"))
            self._cv.notify_all()
        return ModeReply(ok)

    def _on_report(self, report: MonitorReport) -> None:
        with self._report_cv:
            self._reports[(report.instance_stamp.sec, report.instance_stamp.nanosec)] = report
            while len(self._reports) > 100:  # reports of trials written without them (given up on)
                self._reports.pop(next(iter(self._reports)))
            self._report_cv.notify_all()

    def _on_node(self, node: str, alive: bool) -> None:
        with self._report_cv:
            (self._alive.add if alive else self._alive.discard)(node)
            self._report_cv.notify_all()
        if alive:
            return
        with self._cv:
            if len(self._departed) > 10_000:
                self._departed.clear()
            self._departed.add(node)
            t = self.core.trial
            if self.core.phase is Phase.RUNNING and t.controller is not None and t.controller == node:
                self._dispatch(self.core.controller_lost(
                    self.clock.now_ns(), f"its liveliness token {NODES_PREFIX}/{node} went away"))
                self._cv.notify_all()

    # -- events -------------------------------------------------------------------
    def _log(self, level: str, text: str, kind: str = "") -> None:
        line = self._limiter.admit(kind, text) if kind else text
        if line is not None:
            getattr(log, level)(line)

    def _dispatch(self, events: list) -> None:
        state = False
        for ev in events:
            if isinstance(ev, Publish):
                began = time.monotonic()
                if ev.name == MODEL_STATES:
                    state = True
                    if CLOCK in self._pubs:
                        self._pubs[CLOCK].put(Clock(ev.msg.header.stamp))
                self._pubs[ev.name].put(ev.msg)
                took = time.monotonic() - began
                if took > BLOCKED_PUT_S:
                    b = self._blocked
                    b[0], b[1], b[2] = b[0] + took, b[1] + 1, max(b[2], took)
            elif isinstance(ev, TrialDone):
                b = self._blocked
                ev.record.update(bus_blocked_s=b[0], bus_blocked_puts=b[1], bus_blocked_max_s=b[2])
                self._blocked = [0.0, 0, 0.0]
                self._ego_silent = 0
                # written by the main thread: waiting for the monitor must not block a Zenoh callback
                self._done.append(ev)
                self._cv.notify_all()
            elif isinstance(ev, Log):
                self._log(ev.level, ev.text, getattr(ev, "kind", ""))
        if state:  # the step budget runs from the moment the state is out
            self._budget_from = time.monotonic()

    def _write(self, done: TrialDone) -> None:
        record = done.record
        key = (done.instance_stamp.sec, done.instance_stamp.nanosec)
        report, missing = None, None
        if "start_time" in record:
            report, missing = self._wait_report(key)
            if report is None:
                log.warning("trial %d: no monitor report: %s", record["instance_number"], missing)
                record["monitor_missing"] = missing
        record["monitor"] = msgspec.to_builtins(report) if report is not None else None
        self.writer.append(record)
        self._pubs[SUMMARY].put(TrialSummary(trial=self.writer.count - 1, number_trials=self.core.number_trials,
                                             end_reason=record["end_reason"], results_file=str(self.writer.path)))

    def _wait_report(self, key: tuple[int, int]) -> tuple[MonitorReport | None, str | None]:
        """The monitor's report of a trial, waited for while the monitor is on the bus (at most
        --monitor-wait seconds), or None and why it is missing."""
        prefix = self.bus.key(MONITOR_NODE) + "/"
        deadline = time.monotonic() + self.monitor_wait
        with self._report_cv:
            while key not in self._reports:
                if not any(n.startswith(prefix) for n in self._alive):
                    return None, "no monitor on the bus when the trial was written"
                left = deadline - time.monotonic()
                if left <= 0:
                    return None, f"the monitor sent no report within {self.monitor_wait:g} s (--monitor-wait)"
                self._report_cv.wait(min(left, 0.5))
            return self._reports.pop(key), None

    # -- main loop -----------------------------------------------------------------
    def run(self) -> None:
        """Serve trials until the last one is recorded or `stop_event` is set."""
        with self._cv:
            self._dispatch(self.core.begin(self.clock.now_ns()))
            while not self.stop_event.is_set() and self.core.phase is not Phase.FINISHED:
                if self._done:
                    self._flush()
                    continue
                if self.core.phase is Phase.RUNNING:
                    if self._lockstep:
                        remaining = self._budget_from + self.step_budget - time.monotonic()
                        if remaining <= 0:
                            self._lockstep_now(budget_expired=True)
                        else:
                            self._cv.wait(remaining)
                    else:
                        self._realtime_step()
                else:
                    self._wait_for_start()
            if self.core.phase is not Phase.FINISHED:
                self._dispatch(self.core.stop(self.clock.now_ns()))
            self._flush()

    def _wait_for_start(self) -> None:
        if self.core.trial is not self._offered:
            self._offered, self._offered_since = self.core.trial, time.monotonic()
        if self.start_timeout and time.monotonic() - self._offered_since >= self.start_timeout:
            self.exit_code = EXIT_NO_START
            self._dispatch(self.core.give_up(
                self.clock.now_ns(), "no_start",
                f"no controller sent START within {self.start_timeout:g} s of the instance (--start-timeout)"))
            return
        self._cv.wait(0.1)

    def _flush(self) -> None:
        """Write the finished trials, without the lock so that play goes on meanwhile."""
        while self._done:
            done = self._done.pop(0)
            self._cv.release()
            try:
                self._write(done)
            finally:
                self._cv.acquire()

    def _realtime_step(self) -> None:
        target = self.core.next_step_ns()
        woke = self.clock.sleep_until_released(self._cv, target)
        if self.core.next_step_ns() == target:
            self._dispatch(self.core.step(actual_ns=woke))

    def _lockstep_now(self, budget_expired: bool) -> None:
        ego_silent = budget_expired and EGO not in self.core.trial.answered
        self._ego_silent = self._ego_silent + 1 if ego_silent else 0
        silent = self._ego_silent
        self._dispatch(self.core.step(wall_ns=self.clock.now_ns(), budget_expired=budget_expired))
        if self.lost_after and silent * self.step_budget >= self.lost_after and self.core.phase is Phase.RUNNING:
            self._dispatch(self.core.controller_lost(
                self.clock.now_ns(), f"no command for {EGO} after {silent} consecutive states "
                                     f"({silent * self.step_budget:g} s of expired step budgets, --lost-after)"))
