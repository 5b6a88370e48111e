"""The wire protocol of Dubins traffic: every key, its kind and its message type.

Keys are the reference's ROS names (prefixed by the namespace, if any); `<car>`
stands for a car's name (`ego`, or an e-agent's name from the trials
configuration).  This table is the one place they are spelled, with who sends
each and who receives it; `fmrc schema` and docs/protocol.md are generated
from / checked against it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ...msgs import Clock, LabelStamped, ModeReply, ModeRequest, ProblemInstanceJSON, TrialSummary
from ..spec import ProtocolEntry
from .messages import EAgentCommands, Infraction, ModelStates, MonitorReport, Odometry, TrackedPoses, Twist

INSTANCE = "dubins_traffic_maestro/probleminstance_JSON"
MODE = "dubins_traffic_maestro/mode"
ORGANISER_MODE = "dubins_traffic_maestro/organiser/mode"
MODEL_STATES = "gazebo/model_states"
LABELS = "loutput"
CLOCK = "clock"
SUMMARY = "dubins_traffic_maestro/trial_summary"
INFRACTIONS = "dubins_traffic_monitor/infractions"
REPORT = "dubins_traffic_monitor/report"
TRACKED = "dubins_traffic_tracker/poses"
VELOCITY = "<car>/mobile_base/commands/velocity"
EAGENT_COMMANDS = "dubins_traffic_eagents/commands"  # the hosted e-agents' commands, one message a state
ODOM = "<car>/odom"
EGO_ODOM = "ego/odom"  # the one `<car>/odom` a competitor's controller may read: its own car's


def ground_truth_keys(cars: list[str]) -> list[str]:
    """The organiser-only keys of a trial with these cars (every odometry but the ego's, and
    every model state)."""
    return [MODEL_STATES] + [odom_key(c) for c in cars if odom_key(c) != EGO_ODOM]


def velocity_key(car: str) -> str:
    return VELOCITY.replace("<car>", car)


def odom_key(car: str) -> str:
    return ODOM.replace("<car>", car)


def follow_trials(bus: Any, on_instance: Callable[[ProblemInstanceJSON], None],
                  on_states: Callable[[ModelStates], None]) -> None:
    """Subscribe a helper node (monitor, tracker, e-agent) on `bus` (an ``fmrc.bus.Bus``) to the
    runner's instances (an empty one ends a trial) and to every state, handled in the order the
    runner sent them (a trial's first state never before its instance, its end never before its
    last state)."""
    bus.subscribe_in_order([(INSTANCE, ProblemInstanceJSON, on_instance), (MODEL_STATES, ModelStates, on_states)])


PROTOCOL = (
    ProtocolEntry(INSTANCE, ProblemInstanceJSON, ("runner",), ("controller", "monitor", "tracker", "e-agent"),
                  "problem instance, published before START; an empty problemjson ends the trial", latched=True),
    ProtocolEntry(MODE, ModeRequest, ("controller",), ("runner",),
                  "the controller's: READY=4 START=5 (RESET, RESTART refused)", reply=ModeReply, service=True,
                  ros_type="dynamaestro/srv/MMode"),
    ProtocolEntry(ORGANISER_MODE, ModeRequest, ("organiser",), ("runner",),
                  "the organiser's: RESET=0 RESTART=1 READY=4 START=5", reply=ModeReply, service=True),
    # sent by the controller for ego and by each e-agent's node for its own car
    ProtocolEntry(VELOCITY, Twist, ("controller", "e-agent"), ("runner",),
                  "a car's command: linear.x = u, angular.z = omega, held until the next"),
    # one message instead of one per e-agent: lockstep with many cars is bound by messages a state
    ProtocolEntry(EAGENT_COMMANDS, EAgentCommands, ("e-agent",), ("runner",),
                  "every hosted e-agent's command answering one state, each taken as if it had come on its "
                  "car's velocity key", organiser_only=True),
    ProtocolEntry(EGO_ODOM, Odometry, ("runner",), ("controller",),
                  "the ego car's true pose and velocity after each step: its controller's own odometry", latched=True),
    # ground truth: the ego's controller sees other cars only through the pose tracker
    ProtocolEntry(ODOM, Odometry, ("runner",), ("organiser",),
                  "an e-agent car's true pose and velocity after each step", latched=True, organiser_only=True),
    ProtocolEntry(MODEL_STATES, ModelStates, ("runner",), ("monitor", "tracker", "e-agent"),
                  "every car's pose and velocity after each step", latched=True, organiser_only=True),
    ProtocolEntry(LABELS, LabelStamped, ("monitor",), ("controller",),
                  "labels of every car (segment, intersection, lane, off-road)", latched=True),
    ProtocolEntry(INFRACTIONS, Infraction, ("monitor",), ("organiser",), "typed infraction records, as they happen"),
    ProtocolEntry(REPORT, MonitorReport, ("monitor",), ("runner",),
                  "the monitor's account of a trial, sent when it ends"),
    ProtocolEntry(TRACKED, TrackedPoses, ("tracker",), ("controller",),
                  "pose tracker: ego pose and the cars within the sensing radius"),
    ProtocolEntry(CLOCK, Clock, ("runner",), ("controller", "monitor", "tracker", "e-agent"),
                  "simulated time of the state that follows", latched=True, lockstep_only=True),
    ProtocolEntry(SUMMARY, TrialSummary, ("runner",), ("organiser",), "a trial has been written to the results file"),
)
