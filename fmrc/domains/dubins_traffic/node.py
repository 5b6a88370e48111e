"""The maestro node: binds MaestroCore to the bus and to a clock.

Zenoh callbacks (commands, mode requests) and the stepping loop share one lock,
so the core sees one event at a time and messages leave in the order the core
produced them.  In lockstep the step is taken in the callback of the last car
to answer; the main thread only watches the step budget.  When a trial ends the
node waits (bounded) for the monitor's report of it, so that the record holds
the labels and infractions, then appends it to the results file.
"""

from __future__ import annotations

import logging
import threading
import time

import msgspec

from ...bus import BadMessage, Bus
from ...bus.clock import RealClock
from ...msgs import Clock, ModeReply, ModeRequest, TrialSummary
from ...results import ResultsWriter
from ...events import Log, Publish
from .maestro import MaestroCore, Phase, TrialDone
from .messages import MonitorReport, Twist
from .protocol import CLOCK, INSTANCE, MODE, MODEL_STATES, REPORT, SUMMARY, odom_key, velocity_key

log = logging.getLogger("fmrc.dubins_traffic.maestro")

MONITOR_NODE = "dubins_traffic_monitor"


class MaestroNode:
    def __init__(self, bus: Bus, core: MaestroCore, writer: ResultsWriter, cars: list[str],
                 step_budget: float = 0.2, monitor_wait: float = 5.0) -> None:
        self.bus, self.core, self.writer = bus, core, writer
        self.step_budget = step_budget
        self.monitor_wait = monitor_wait
        self.clock = RealClock()
        self.stop_event = threading.Event()
        self._lockstep = core.clock == "lockstep"
        self._last_step = time.monotonic()
        self._cv = threading.Condition(threading.RLock())
        self._reports: dict[tuple[int, int], MonitorReport] = {}
        self._report_cv = threading.Condition()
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
            bus.subscribe(velocity_key(car), Twist, lambda msg, c=car: self._on_velocity(c, msg),
                          on_error=lambda bad, c=car: self._on_bad_velocity(c, bad))
        bus.subscribe(REPORT, MonitorReport, self._on_report)
        bus.serve(MODE, ModeRequest, self._on_mode, on_error=lambda bad: log.warning("bad mode request: %s", bad.reason))

    # -- callbacks (Zenoh threads) ----------------------------------------------
    def _on_velocity(self, car: str, msg: Twist) -> None:
        with self._cv:
            self._dispatch(self.core.handle_velocity(car, msg, self.clock.now_ns()))
            if self._lockstep and self.core.all_answered:
                self._lockstep_now(budget_expired=False)

    def _on_bad_velocity(self, car: str, bad: BadMessage) -> None:
        with self._cv:
            self._dispatch(self.core.reject(car, self.clock.now_ns(), "malformed", bad.reason, bad.payload))

    def _on_mode(self, req: ModeRequest) -> ModeReply:
        with self._cv:
            ok, events = self.core.handle_mode(req.mode, self.clock.now_ns())
            self._last_step = time.monotonic()
            self._dispatch(events)
            self._cv.notify_all()
        return ModeReply(ok)

    def _on_report(self, report: MonitorReport) -> None:
        with self._report_cv:
            self._reports[(report.instance_stamp.sec, report.instance_stamp.nanosec)] = report
            self._report_cv.notify_all()

    # -- events -------------------------------------------------------------------
    def _dispatch(self, events: list) -> None:
        for ev in events:
            if isinstance(ev, Publish):
                if ev.name == MODEL_STATES and CLOCK in self._pubs:
                    self._pubs[CLOCK].put(Clock(ev.msg.header.stamp))
                self._pubs[ev.name].put(ev.msg)
            elif isinstance(ev, TrialDone):
                # written by the main thread: waiting for the monitor must not block a Zenoh callback
                self._done.append(ev)
                self._cv.notify_all()
            elif isinstance(ev, Log):
                getattr(log, ev.level)(ev.text)

    def _write(self, done: TrialDone) -> None:
        record = done.record
        key = (done.instance_stamp.sec, done.instance_stamp.nanosec)
        report = None
        if "start_time" in record and self._monitor_alive():
            deadline = time.monotonic() + self.monitor_wait
            with self._report_cv:
                while key not in self._reports and time.monotonic() < deadline:
                    self._report_cv.wait(deadline - time.monotonic())
                report = self._reports.pop(key, None)
            if report is None:
                log.warning("no monitor report for trial %d within %.1f s", record["instance_number"],
                            self.monitor_wait)
        record["monitor"] = msgspec.to_builtins(report) if report is not None else None
        self.writer.append(record)
        self._pubs[SUMMARY].put(TrialSummary(trial=self.writer.count - 1, number_trials=self.core.number_trials,
                                             end_reason=record["end_reason"], results_file=str(self.writer.path)))

    def _monitor_alive(self) -> bool:
        try:
            return any(n.startswith(self.bus.key(MONITOR_NODE) + "/") for n in self.bus.alive_nodes(0.3))
        except Exception:
            return False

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
                        remaining = self._last_step + self.step_budget - time.monotonic()
                        if remaining <= 0:
                            self._lockstep_now(budget_expired=True)
                        else:
                            self._cv.wait(remaining)
                    else:
                        self._realtime_step()
                else:
                    self._cv.wait(0.1)
            if self.core.phase is not Phase.FINISHED:
                self._dispatch(self.core.stop(self.clock.now_ns()))
            self._flush()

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
        self._last_step = time.monotonic()
        self._dispatch(self.core.step(wall_ns=self.clock.now_ns(), budget_expired=budget_expired))
