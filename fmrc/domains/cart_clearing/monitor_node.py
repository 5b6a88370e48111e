"""The clearance monitor's node (`fmrc node cart-clearing-monitor`): MonitorCore on the bus.

Per trial: the instance (its stamp names the trial), then the arm's geometry (latched, once per
trial), then a scene per step.  Each scene is judged with the partner's occupancy then in
force: the latest one stamped before the scene (the partner answers a state with the cells for
the period after it).  It publishes the step's labels on ``loutput``, every infraction as it
begins, and, when the runner ends the trial (an empty instance), the trial's report, once its
last scene is in (or `FINISH_WAIT` seconds later).  A message that does not fit (a scene with
the wrong number of link poses, a scene before any geometry) is counted, logged and skipped:
the report says how many.
"""

from __future__ import annotations

import argparse
import json
import logging
import threading
import time
from collections import Counter, deque
from typing import TYPE_CHECKING

from ...bus import BusConfig
from ...launch import NODE_EXIT_BOUND_S, StopFlag
from ...msgs import LabelStamped, ProblemInstanceJSON, Time
from .instance import ProblemInstance
from .messages import ArmGeometry, CellOccupancy, SceneState
from .monitor import MonitorCore
from .protocol import ARM_GEOMETRY, CELLS, INFRACTIONS, INSTANCE, LABELS, REPORT, SCENE

if TYPE_CHECKING:  # `fmrc` registers this node's command without joining the bus (nor importing zenoh)
    from ...bus import BadMessage, Bus

log = logging.getLogger("fmrc.cart_clearing.monitor")

NODE = "cart_clearing_monitor"
FINISH_WAIT = 2.0  # s to wait for a trial's last scene after its end was announced
KEPT_OCCUPANCIES = 64


def catch_up(bus: Bus, on_instance, on_geometry) -> None:
    """A node started after the runner: the latched instance, then the latched arm geometry."""
    inst = bus.get_latched(INSTANCE, ProblemInstanceJSON, timeout=1.0)
    if inst is not None:
        on_instance(inst)
        geometry = bus.get_latched(ARM_GEOMETRY, ArmGeometry, timeout=1.0)
        if geometry is not None:
            on_geometry(geometry)


class MonitorNode:
    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self._lock = threading.Lock()
        self._instance: ProblemInstance | None = None
        self._stamp: Time | None = None
        self._core: MonitorCore | None = None
        self._finishing: tuple[MonitorCore, Time, int, float, Counter] | None = None
        self._occupancy: deque[tuple[int, CellOccupancy]] = deque(maxlen=KEPT_OCCUPANCIES)
        self.bad: Counter = Counter()
        self.reports = 0
        self._labels = bus.publisher(LABELS, latched=True)
        self._infractions = bus.publisher(INFRACTIONS)
        self._report = bus.publisher(REPORT)
        # the runner's keys in the order it sent them: a trial's first scene never before its
        # instance, its end never before its last scene
        bus.subscribe_in_order([(INSTANCE, ProblemInstanceJSON, self.on_instance, self._on_bad),
                                (ARM_GEOMETRY, ArmGeometry, self.on_geometry, self._on_bad),
                                (SCENE, SceneState, self.on_scene, self._on_bad)])
        bus.subscribe(CELLS, CellOccupancy, self.on_cells, on_error=self._on_bad)

    def catch_up(self) -> None:
        """A monitor started after the runner reads its latched instance and geometry."""
        catch_up(self.bus, self.on_instance, self.on_geometry)

    def _on_bad(self, bad: BadMessage) -> None:
        with self._lock:
            self.bad[f"malformed {bad.key.rsplit('/', 1)[-1]}"] += 1
        log.warning("bad message on %s: %s", bad.key, bad.reason)

    def on_instance(self, msg: ProblemInstanceJSON) -> None:
        with self._lock:
            if not msg.problemjson:
                if self._core is not None and self._stamp is not None:
                    end_ns = msg.stamp.to_ns()
                    self._finishing = (self._core, self._stamp, end_ns, time.monotonic() + FINISH_WAIT, self.bad)
                    self._core, self._instance = None, None
                    last = self._finishing[0].last_ns
                    if last is not None and last >= end_ns:
                        self._finish()
                return
            if self._stamp is not None and msg.stamp == self._stamp and self._instance is not None:
                return  # a repeat (the latched copy read on start-up)
            if self._finishing is not None:
                self._finish()
            try:
                self._instance = ProblemInstance.from_json(json.loads(msg.problemjson))
            except (ValueError, TypeError) as exc:
                self.bad["bad instance"] += 1
                log.warning("instance refused: %s", exc)
                self._instance = None
                return
            self._stamp, self._core, self.bad = msg.stamp, None, Counter()
            self._occupancy.clear()

    def on_geometry(self, msg: ArmGeometry) -> None:
        with self._lock:
            if self._instance is None or msg.instance_stamp != self._stamp:
                return
            if self._core is None:
                self._core = MonitorCore(self._instance, msg)

    def on_cells(self, msg: CellOccupancy) -> None:
        with self._lock:
            self._occupancy.append((msg.header.stamp.to_ns(), msg))

    def _occupancy_for(self, stamp_ns: int) -> CellOccupancy | None:
        return next((occ for s, occ in reversed(self._occupancy) if s < stamp_ns), None)

    def on_scene(self, msg: SceneState) -> None:
        with self._lock:
            stamp_ns = msg.header.stamp.to_ns()
            late = self._finishing is not None and stamp_ns <= self._finishing[2]
            core = self._finishing[0] if late else self._core
            if core is None:
                if self._instance is not None:
                    self.bad["scene before the arm geometry"] += 1
                return
            if core.last_ns is not None and stamp_ns <= core.last_ns:
                return  # a repeat (latched)
            try:
                labels, new = core.observe(msg, self._occupancy_for(stamp_ns))
            except ValueError as exc:
                (self._finishing[4] if late else self.bad)["bad scene"] += 1
                log.warning("scene skipped: %s", exc)
                return
            self._labels.put(LabelStamped(msg.header, labels))
            for f in new:
                self._infractions.put(f)
            if late and stamp_ns >= self._finishing[2]:
                self._finish()

    def _finish(self) -> None:
        core, stamp, _, _, bad = self._finishing
        self._finishing = None
        report = core.report(stamp)
        if bad:
            report.summary["skipped_messages"] = dict(bad)
        self._report.put(report)
        self.reports += 1

    def tick(self) -> None:
        """Report a finishing trial whose last scene never came (called periodically)."""
        with self._lock:
            if self._finishing is not None and time.monotonic() > self._finishing[3]:
                log.warning("the last scene of a trial never arrived; reporting without it")
                self._finish()


def serve(args: argparse.Namespace, bus_config: BusConfig) -> int:
    """`fmrc node cart-clearing-monitor`: until a signal arrives."""
    from ...bus import Bus

    bus = Bus(bus_config, NODE)
    stop = StopFlag().install(exit_within=NODE_EXIT_BOUND_S)
    try:
        node = MonitorNode(bus)
        node.catch_up()
        log.info("monitor ready")
        while not stop.wait(0.2):
            node.tick()
    finally:
        bus.close()
    return 0
