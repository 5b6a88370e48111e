"""The runner node: DynamaestroCore on the shared runner shell (``fmrc.runner_shell``), plus
this domain's subscriptions: the controller's inputs and its section 9.2 declarations (lasso,
minimum execution time)."""

from __future__ import annotations

import logging

import msgspec

from ...bus import BadMessage, Bus
from ...events import Publish
from ...msgs import Time
from ...results import ResultsWriter
from ...runner_shell import RunnerShell
from .lasso import LassoStamped, MinimumExecutionTime
from .messages import VectorStamped
from .protocol import CLOCK, INPUT, INSTANCE, LABELS, LASSO, MIN_EXECUTION_TIME, MODE, ORGANISER_MODE, STATE, SUMMARY
from .runner import DynamaestroCore

log = logging.getLogger("fmrc.dynamaestro")


class DynamaestroNode(RunnerShell):
    def __init__(self, bus: Bus, core: DynamaestroCore, writer: ResultsWriter, step_budget: float = 0.2,
                 lost_after: float | None = 10.0, start_timeout: float | None = None):
        super().__init__(bus, core, writer, log, latched=[STATE, INSTANCE, LABELS],
                         keys=dict(mode=MODE, organiser_mode=ORGANISER_MODE, clock=CLOCK, summary=SUMMARY),
                         step_budget=step_budget, lost_after=lost_after, start_timeout=start_timeout)
        # per step, /clock and the labels are often heard by nobody (a ROS controller through the hosted
        # bridge takes neither unless it asks): held as the latched value then, not encoded and put
        self.unheard_kept = frozenset({CLOCK, LABELS})
        # inline_local: an input of the ROS 2 bridge hosted on this session (`--ros2`) is answered on
        # the bridge's thread that received it, no thread handoff per step (inputs over Zenoh as before)
        bus.subscribe(INPUT, VectorStamped, lambda msg, sender: self.answer(
            lambda now: core.handle_input(msg, now, sender)), on_error=self._on_bad_input, with_sender=True,
            inline_local=True)
        bus.subscribe(LASSO, LassoStamped, lambda msg: self.handle(
            lambda now: core.handle_lasso(msgspec.to_builtins(msg.lasso), now)), on_error=self._on_bad_declaration)
        bus.subscribe(MIN_EXECUTION_TIME, MinimumExecutionTime, lambda msg: self.handle(
            lambda now: core.handle_min_execution_time(msg.seconds, now)), on_error=self._on_bad_declaration)

    def state_stamp(self, ev: Publish) -> Time | None:
        return ev.msg.header.stamp if ev.name == STATE and ev.msg.v.point else None  # empty: the trial ended

    def _on_bad_input(self, bad: BadMessage) -> None:
        detail = bad.reason if bad.sender is None else f"{bad.reason} (from {bad.sender})"
        self.handle(lambda now: self.core.reject(now, "malformed", detail, bad.payload))

    def _on_bad_declaration(self, bad: BadMessage) -> None:
        self.handle(lambda now: self.core.reject(now, "malformed_declaration", bad.reason, bad.payload))
