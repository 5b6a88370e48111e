"""The wire protocol of Dubins traffic: every key, its kind and its message type.

Keys are the reference's ROS names (prefixed by the namespace, if any); `<car>`
stands for a car's name (`ego`, or an e-agent's name from the trials
configuration).  This table is the one place they are spelled; `fmrc schema`
and docs/protocol.md are generated from / checked against it.
"""

from __future__ import annotations

from ...msgs import Clock, LabelStamped, ModeReply, ModeRequest, ProblemInstanceJSON, TrialSummary
from .messages import Infraction, ModelStates, MonitorReport, Odometry, TrackedPoses, Twist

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
ODOM = "<car>/odom"


def velocity_key(car: str) -> str:
    return VELOCITY.replace("<car>", car)


def odom_key(car: str) -> str:
    return ODOM.replace("<car>", car)


# (key, kind, message type, reply type or None, what it is)
PROTOCOL = [
    (INSTANCE, "topic, latched", ProblemInstanceJSON, None,
     "problem instance, published before START; an empty problemjson ends the trial"),
    (MODE, "service", ModeRequest, ModeReply, "the controller's: READY=4 START=5 (RESET, RESTART refused)"),
    (ORGANISER_MODE, "service", ModeRequest, ModeReply, "the organiser's: RESET=0 RESTART=1 READY=4 START=5"),
    (VELOCITY, "topic", Twist, None, "a car's command: linear.x = u, angular.z = omega, held until the next"),
    (ODOM, "topic, latched", Odometry, None, "a car's true pose and velocity after each step"),
    (MODEL_STATES, "topic, latched", ModelStates, None, "every car's pose and velocity after each step"),
    (LABELS, "topic, latched", LabelStamped, None, "labels of every car (segment, intersection, lane, off-road)"),
    (INFRACTIONS, "topic", Infraction, None, "typed infraction records, as they happen"),
    (REPORT, "topic", MonitorReport, None, "the monitor's account of a trial, sent when it ends"),
    (TRACKED, "topic", TrackedPoses, None, "pose tracker: ego pose and the cars within the sensing radius"),
    (CLOCK, "topic, latched (lockstep only)", Clock, None, "simulated time of the state that follows"),
    (SUMMARY, "topic", TrialSummary, None, "a trial has been written to the results file"),
]
