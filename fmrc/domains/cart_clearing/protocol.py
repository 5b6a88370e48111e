"""The wire protocol of factory cart clearing: every key, its kind and its message type.

Keys mirror ROS 2 conventions (``joint_states``, a ros2_control forward position
controller's ``arm_controller/commands``, std_srvs/Trigger services); the runner's own keys
are under ``cart_clearing_runner/``.  The partner plays the ``e-agent`` role.  This table is
the one place they are spelled; `fmrc schema` and docs/protocol.md are checked against it.
"""

from __future__ import annotations

from ...msgs import Clock, LabelStamped, ModeReply, ModeRequest, ProblemInstanceJSON, TrialSummary
from ..spec import ProtocolEntry
from .messages import (
    ArmGeometry,
    BinSignal,
    CartObjects,
    CartStatus,
    CellOccupancy,
    ClearanceInfraction,
    Empty,
    Float64MultiArray,
    JointState,
    MonitorReport,
    PartnerTake,
    SceneState,
    TriggerReply,
)

INSTANCE = "cart_clearing_runner/probleminstance_JSON"
MODE = "cart_clearing_runner/mode"
ORGANISER_MODE = "cart_clearing_runner/organiser/mode"
SUMMARY = "cart_clearing_runner/trial_summary"
CLOCK = "clock"
JOINT_STATES = "joint_states"
COMMANDS = "arm_controller/commands"
GRASP = "end_effector/grasp"
RELEASE = "end_effector/release"
READY = "cart_station/ready"
DONE = "cart_station/done"
OBJECTS = "cart_station/objects"
STATUS = "cart_station/status"
BIN_SIGNAL = "cart_station/bin_signal"
SCENE = "cart_clearing_runner/scene"
ARM_GEOMETRY = "cart_clearing_runner/arm_geometry"
CELLS = "partner/cells"
TAKE = "partner/take"
LABELS = "loutput"
INFRACTIONS = "cart_clearing_monitor/infractions"
REPORT = "cart_clearing_monitor/report"

EVERYONE = ("controller", "monitor", "e-agent")

PROTOCOL = (
    ProtocolEntry(INSTANCE, ProblemInstanceJSON, ("runner",), EVERYONE,
                  "the public instance (no carts), published before START; an empty problemjson ends the trial",
                  latched=True),
    ProtocolEntry(MODE, ModeRequest, ("controller",), ("runner",), "the controller's: READY=4 START=5",
                  reply=ModeReply, service=True),
    ProtocolEntry(ORGANISER_MODE, ModeRequest, ("organiser",), ("runner",),
                  "the organiser's: RESET=0 RESTART=1 READY=4 START=5", reply=ModeReply, service=True),
    ProtocolEntry(JOINT_STATES, JointState, ("runner",), EVERYONE, "the arm's joints after each step", latched=True),
    ProtocolEntry(COMMANDS, Float64MultiArray, ("controller",), ("runner",),
                  "joint position targets (rad), held until the next; outside the limits: clipped and recorded"),
    ProtocolEntry(GRASP, Empty, ("controller",), ("runner",), "request a grasp with the tool where it is",
                  reply=TriggerReply, service=True),
    ProtocolEntry(RELEASE, Empty, ("controller",), ("runner",), "release the held object (over a bin: deposit)",
                  reply=TriggerReply, service=True),
    ProtocolEntry(READY, Empty, ("controller",), ("runner",), "the robot is ready for a cart (variant on_ready)",
                  reply=TriggerReply, service=True),
    ProtocolEntry(DONE, Empty, ("controller",), ("runner",), "the robot is done with the cart at the station",
                  reply=TriggerReply, service=True),
    ProtocolEntry(OBJECTS, CartObjects, ("runner",), EVERYONE,
                  "perception: bounding polygons of the cart's objects, after a delay", latched=True),
    ProtocolEntry(STATUS, CartStatus, ("runner",), EVERYONE, "carts at, to and waiting for the station",
                  latched=True),
    ProtocolEntry(BIN_SIGNAL, BinSignal, ("runner",), ("controller", "monitor"),
                  "the bin of the object held, after a delay", latched=True),
    ProtocolEntry(SCENE, SceneState, ("runner",), ("monitor", "e-agent"),
                  "ground truth after each step: link poses, cart, objects, held object", latched=True),
    ProtocolEntry(ARM_GEOMETRY, ArmGeometry, ("runner",), EVERYONE,
                  "the arm's collision primitives per link, once per trial", latched=True),
    ProtocolEntry(CELLS, CellOccupancy, ("e-agent",), ("runner", "controller", "monitor"),
                  "the partner's occupied cells and body; in lockstep its answer to each state", latched=True),
    ProtocolEntry(TAKE, PartnerTake, ("e-agent",), ("runner",), "the helpful partner processes an object",
                  reply=TriggerReply, service=True),
    ProtocolEntry(LABELS, LabelStamped, ("monitor",), ("controller",),
                  "labels of the step (clearance, held object, occupied cells)", latched=True),
    ProtocolEntry(INFRACTIONS, ClearanceInfraction, ("monitor",), ("organiser",), "clearance infractions"),
    ProtocolEntry(REPORT, MonitorReport, ("monitor",), ("runner",), "the monitor's account of a trial, at its end"),
    ProtocolEntry(CLOCK, Clock, ("runner",), EVERYONE, "simulated time of the state that follows",
                  latched=True, lockstep_only=True),
    ProtocolEntry(SUMMARY, TrialSummary, ("runner",), ("organiser",), "a trial has been written to the results file"),
)
