"""The cart-clearing runner node: CartCore on the shared runner shell (``fmrc.runner_shell``), plus
this domain's parts: the joint command topic, the grasp/release/ready/done Trigger services,
the partner's cell occupancy and take service, and the clearance monitor's report, which
completes each record (waited for, bounded, while a monitor is on the bus, as in Dubins traffic).
"""

from __future__ import annotations

import logging

import msgspec

from ...bus import BadMessage, Bus
from ...events import Publish
from ...monitor_reports import MonitorReports
from ...msgs import Time
from ...results import ResultsWriter
from ...runner_shell import RunnerShell
from .messages import CellOccupancy, Empty, Float64MultiArray, MonitorReport, PartnerTake, TriggerReply
from .protocol import (
    ARM_GEOMETRY,
    BIN_SIGNAL,
    CELLS,
    CLOCK,
    COMMANDS,
    DONE,
    GRASP,
    INSTANCE,
    JOINT_STATES,
    MODE,
    OBJECTS,
    ORGANISER_MODE,
    READY,
    RELEASE,
    REPORT,
    SCENE,
    STATUS,
    SUMMARY,
    TAKE,
)
from .runner import CartCore

log = logging.getLogger("fmrc.cart_clearing.runner")

RUNNER_NODE = "cart_clearing_runner"
MONITOR_NODE = "cart_clearing_monitor"
TRIGGERS = {GRASP: "grasp", RELEASE: "release", READY: "ready", DONE: "done"}


class CartNode(RunnerShell):
    def __init__(self, bus: Bus, core: CartCore, writer: ResultsWriter, step_budget: float = 0.2,
                 monitor_wait: float = 10.0, lost_after: float = 10.0, start_timeout: float = 600.0) -> None:
        super().__init__(bus, core, writer, log,
                         latched=[INSTANCE, ARM_GEOMETRY, JOINT_STATES, SCENE, OBJECTS, STATUS, BIN_SIGNAL],
                         keys=dict(mode=MODE, organiser_mode=ORGANISER_MODE, clock=CLOCK, summary=SUMMARY),
                         step_budget=step_budget, lost_after=lost_after, start_timeout=start_timeout)
        self.reports = MonitorReports(bus.key(MONITOR_NODE) + "/", monitor_wait)
        # stamped as they come off the link: a command put before its sender's START is stale,
        # however late the subscriber's thread gets to it
        bus.subscribe(COMMANDS, Float64MultiArray, self._on_command, on_error=self._on_bad("command"),
                      with_sender=True, arrival_clock=self.clock.now_ns)
        bus.subscribe(CELLS, CellOccupancy, self._on_cells, on_error=self._on_bad("partner"), with_sender=True)
        for key, service in TRIGGERS.items():
            bus.serve(key, Empty, lambda req, sender, s=service: self._trigger(s, sender),
                      on_error=self._on_bad(service), with_sender=True)
        bus.serve(TAKE, PartnerTake, self._take, on_error=self._on_bad("partner"), with_sender=True)
        bus.subscribe(REPORT, MonitorReport, self.reports.on_report)
        bus.watch_nodes(self.reports.on_node)

    def state_stamp(self, ev: Publish) -> Time | None:
        return ev.msg.header.stamp if ev.name == JOINT_STATES else None

    def _on_command(self, msg: Float64MultiArray, sender: str | None, arrival: int) -> None:
        self.answer(lambda now: self.core.handle_command(msg, now, sender, arrival))

    def _on_cells(self, msg: CellOccupancy, sender: str | None) -> None:
        self.answer(lambda now: self.core.handle_occupancy(msg, now, sender))

    def _on_bad(self, source: str):
        def on_error(bad: BadMessage) -> None:
            self.handle(lambda now: self.core.reject(source, now, "malformed", bad.reason, bad.payload,
                                                     sender=bad.sender))
        return on_error

    def _service(self, call) -> TriggerReply:
        """A service answered under the shell's lock (the core sees one event at a time)."""
        box: list[TriggerReply] = []

        def run(now: int) -> list:
            reply, events = call(now)
            box.append(reply)
            return events

        self.handle(run)
        return box[0]

    def _trigger(self, service: str, sender: str | None) -> TriggerReply:
        return self._service(lambda now: self.core.handle_trigger(service, now, sender))

    def _take(self, req: PartnerTake, sender: str | None) -> TriggerReply:
        return self._service(lambda now: self.core.handle_take(req.object, now, sender))

    # -- the monitor's report ----------------------------------------------------------
    def complete_record(self, record: dict) -> None:
        report, missing = None, None
        if "start_time" in record:
            report, missing = self.reports.wait(tuple(record["instance_time"]))
            if report is None:
                record["monitor_missing"] = missing
        record["monitor"] = msgspec.to_builtins(report) if report is not None else None
