"""The maestro node: MaestroCore on the shared runner shell (``fmrc.runner_shell``), plus this
domain's parts: one velocity subscription per car (e-agent cars are bound to their e-agent's
node by the core's ``owners``), the hosted e-agents' commands (one message a state, each command
handled exactly as if it had come on its car's key), and the monitor's report, which completes each record: when a
trial ends the node waits (bounded, on the main thread) for the monitor's report of it, so that
the record holds the labels and infractions (``monitor_missing`` says why when it is not there).

Optionally it plays the e-agents and the pose tracker itself and runs the monitor (``--eagents
maestro``, ``--tracker maestro``, ``--monitor maestro``, the defaults of ``fmrc run``; the monitor
speaks as its own node, so its labels, infractions and report look as the node's do, and it labels
each state after the e-agents have answered it), on the very messages it publishes: the
tracker's measurements of a state go out just before the state (on the tracker's key, as the
tracker node would send them), and every e-agent's command answering a state is computed as soon
as the state is out (while the ego's controller thinks) and handled as if it had come on its car's
key from the maestro itself.  Nothing a controller sees changes; what goes is a process, a
decoded reception and a wake-up per state each, which is what bounded lockstep with many cars.
"""

from __future__ import annotations

import logging
import threading
import time

import msgspec

from ...bus import BadMessage, Bus
from ...events import Event, Publish
from ...monitor_reports import MonitorReports
from ...msgs import Time
from ...results import ResultsWriter
from ...runner_shell import RunnerShell
from .eagents_node import EAgentHost
from .messages import EAgentCommands, ModelStates, MonitorReport, Twist
from .monitor_node import MonitorNode
from .protocol import (
    CLOCK,
    EAGENT_COMMANDS,
    EGO_ODOM,
    INSTANCE,
    MODE,
    MODEL_STATES,
    ORGANISER_MODE,
    REPORT,
    SUMMARY,
    TRACKED,
    ground_truth_keys,
    odom_key,
    velocity_key,
)
from .runner import MaestroCore
from .tracker import TrackerConfig, TrackerCore

log = logging.getLogger("fmrc.dubins_traffic.maestro")

MONITOR_NODE = "dubins_traffic_monitor"


class MaestroNode(RunnerShell):
    def __init__(self, bus: Bus, core: MaestroCore, writer: ResultsWriter, cars: list[str],
                 step_budget: float = 0.2, monitor_wait: float = 10.0, lost_after: float = 10.0,
                 start_timeout: float = 600.0, eagents_here: bool = False,
                 tracker: TrackerConfig | None = None, monitor_here: bool = False) -> None:
        """``eagents_here``: play every e-agent of each trial in this process (their cars' owners
        must then be ``runner.IN_PROCESS``: no command off the bus drives them); ``tracker``: run
        the pose tracker here; ``monitor_here``: run the monitor here (`MonitorNode` speaking as
        the monitor's node, on the very messages this node publishes, after the e-agents)."""
        super().__init__(bus, core, writer, log, latched=[INSTANCE, MODEL_STATES, *map(odom_key, cars)],
                         keys=dict(mode=MODE, organiser_mode=ORGANISER_MODE, clock=CLOCK, summary=SUMMARY),
                         step_budget=step_budget, lost_after=lost_after, start_timeout=start_timeout)
        self.reports = MonitorReports(bus.key(MONITOR_NODE) + "/", monitor_wait)
        # the ground truth (the state, the e-agents' odometry) is organiser-only and, with the e-agents,
        # tracker and monitor in this process, read by nobody, nor is the clock by fmrc's controllers:
        # encoded and put only while a subscriber matches (the latched value stays the newest; the
        # ego's odometry is always put), as the integrator chains' runner does with its clock
        self.unheard_kept = frozenset([*ground_truth_keys(cars), CLOCK])
        for car in cars:
            # stamped and handled as they come off the link, on Zenoh's network thread: a command put
            # before its sender's START is stale, and the answer that completes a state steps the
            # trial without a thread handoff (the step's one wait, a blocked publish, is bounded)
            bus.subscribe(velocity_key(car), Twist,
                          lambda msg, sender, arrival, c=car: self._on_velocity(c, msg, sender, arrival),
                          on_error=lambda bad, c=car: self._on_bad_velocity(c, bad), with_sender=True,
                          arrival_clock=self.clock.now_ns, on_network_thread=True)
        bus.subscribe(EAGENT_COMMANDS, EAgentCommands, self._on_eagent_commands,
                      on_error=lambda bad: self._on_bad_velocity(EAGENT_COMMANDS, bad), with_sender=True,
                      arrival_clock=self.clock.now_ns, on_network_thread=True)
        bus.subscribe(REPORT, MonitorReport, self.reports.on_report)
        bus.watch_nodes(self.reports.on_node)
        self._eagents_here, self._tracker_config = eagents_here, tracker
        self._eagents: EAgentHost | None = None
        self._tracker: TrackerCore | None = None
        # the hosted monitor: its own identity and liveliness token, so its report and labels look
        # as the monitor node's do, and the record waits for its report as for the node's
        self._monitor = MonitorNode(bus, bus.speaker(MONITOR_NODE), watch_states=eagents_here and tracker is not None
                                    ) if monitor_here else None
        if self._monitor is not None:  # a trial whose last state was not stamped at its end: reported after a wait
            threading.Thread(target=self._tick_monitor, args=(self._monitor,), name="monitor-tick", daemon=True).start()
        if tracker is not None:
            # put just before the ego's odometry (`dispatch`), whose publication carries it along
            self._pubs[TRACKED] = bus.publisher(TRACKED, express=False)

    def dispatch(self, events: list[Event]) -> None:
        out: list[Event] = []
        # a state's messages leave in this order: the tracker's measurements, then (the clock and) the
        # ego's odometry, which is what its controller answers, then the state and the other odometry
        ego_odom = next((ev for ev in events if isinstance(ev, Publish) and ev.name == EGO_ODOM), None)
        if ego_odom is not None and not any(isinstance(ev, Publish) and ev.name == MODEL_STATES for ev in events):
            ego_odom = None  # (only a state's own odometry is moved before it)
        for ev in events:
            if isinstance(ev, Publish) and ev.name == INSTANCE and self._tracker_config is not None:
                problemjson = ev.msg.problemjson
                self._tracker = TrackerCore.for_trial(problemjson, self._tracker_config) if problemjson else None
            elif isinstance(ev, Publish) and ev.name == MODEL_STATES:
                if self._tracker is not None:
                    out += [Publish(TRACKED, m) for m in self._tracker.observe_states(ev.msg)]
                if ego_odom is not None:
                    out.append(ego_odom)
            elif ev is ego_odom:
                continue
            out.append(ev)
        super().dispatch(out)
        if self._eagents_here:  # then the e-agents, once the state is out
            for ev in events:
                if isinstance(ev, Publish) and ev.name == INSTANCE:
                    self._eagents = EAgentHost(ev.msg.problemjson) if ev.msg.problemjson else None
                elif isinstance(ev, Publish) and ev.name == MODEL_STATES and self._eagents is not None:
                    self._answer_for_eagents(ev.msg)
        if self._monitor is not None:  # and the monitor, in the order the messages went out
            for ev in events:
                if isinstance(ev, Publish) and ev.name in (INSTANCE, MODEL_STATES):
                    self._to_monitor(self._monitor, ev)

    def _to_monitor(self, monitor: MonitorNode, ev: Publish) -> None:
        """Hand the hosted monitor an instance or a state; a fault of the monitor is logged (rate
        limited) and costs what it would have made of that message, never the trial."""
        try:
            if ev.name == INSTANCE:
                monitor._on_instance(ev.msg)
            else:
                monitor._on_states(ev.msg)
        except Exception:
            text = self._limiter.admit("hosted_monitor", "the hosted monitor failed on a message")
            if text is not None:
                log.exception(text)

    def _tick_monitor(self, monitor: MonitorNode) -> None:
        while not self.bus.closed:
            monitor.tick()
            time.sleep(0.2)

    def _answer_for_eagents(self, msg: ModelStates) -> None:
        """The hosted e-agents' commands answering `msg`, handled as if they had come on their cars'
        keys from this node (called under the shell's lock, right after `msg` went out)."""
        names, commands = self._eagents.planar(msg) if self._eagents is not None else ([], [])
        sender, now = self.bus.sender_id, self.clock.now_ns()
        super().dispatch(self.core.handle_planar(names, commands, now, sender, now, in_process=True))

    def state_stamp(self, ev: Publish) -> Time | None:
        return ev.msg.header.stamp if ev.name == EGO_ODOM else None  # (a state's first message, `dispatch`)

    def _on_velocity(self, car: str, msg: Twist, sender: str | None, arrival: int) -> None:
        self.answer(lambda now: self.core.handle_velocity(car, msg, now, sender, arrival))

    def _on_eagent_commands(self, msg: EAgentCommands, sender: str | None, received: int) -> None:
        if len(msg.name) != len(msg.twist):
            detail = f"{len(msg.name)} names but {len(msg.twist)} twists on {EAGENT_COMMANDS}"
            self.handle(lambda now: self.core.reject(EAGENT_COMMANDS, now, "malformed", detail, sender=sender))
            return
        # one answer: the step waits until every command of the message has been handled
        self.answer(lambda now: [ev for car, cmd in zip(msg.name, msg.twist, strict=True)
                                 for ev in self.core.handle_velocity(car, cmd, now, sender, received)])

    def _on_bad_velocity(self, car: str, bad: BadMessage) -> None:
        self.handle(lambda now: self.core.reject(car, now, "malformed", bad.reason, bad.payload, sender=bad.sender))

    def complete_record(self, record: dict) -> None:
        report, missing = None, None
        if "start_time" in record:
            report, missing = self.reports.wait(tuple(record["instance_time"]))
            if report is None:
                log.warning("trial %d: no monitor report: %s", record["instance_number"], missing)
                record["monitor_missing"] = missing
        record["monitor"] = msgspec.to_builtins(report) if report is not None else None
