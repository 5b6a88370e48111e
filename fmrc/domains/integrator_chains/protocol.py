"""The wire protocol of integrator chains: every key, its kind and its message type.

Keys are the reference's ROS names (prefixed by the namespace, if any).  This
table is the one place they are spelled, with who sends each and who receives it;
`fmrc schema` and docs/protocol.md are generated from / checked against it.
"""

from __future__ import annotations

from ...msgs import Clock, LabelStamped, ModeReply, ModeRequest, ProblemInstanceJSON, TrialSummary
from ..spec import ProtocolEntry
from .lasso import LassoStamped, MinimumExecutionTime
from .messages import VectorStamped

INSTANCE = "dynamaestro/probleminstance_JSON"
STATE = "state"
INPUT = "input"
LABELS = "dynamaestro/loutput"
MODE = "dynamaestro/mode"
ORGANISER_MODE = "dynamaestro/organiser/mode"
CLOCK = "clock"
SUMMARY = "dynamaestro/trial_summary"
LASSO = "dynamaestro/lasso"
MIN_EXECUTION_TIME = "dynamaestro/min_execution_time"

PROTOCOL = (
    ProtocolEntry(INSTANCE, ProblemInstanceJSON, ("runner",), ("controller",),
                  "problem instance; its stamp is the trial start", latched=True),
    ProtocolEntry(STATE, VectorStamped, ("runner",), ("controller",),
                  "state after each step; empty point = trial ended", latched=True),
    ProtocolEntry(INPUT, VectorStamped, ("controller",), ("runner",),
                  "controller's input; empty first input = unrealizable"),
    ProtocolEntry(LABELS, LabelStamped, ("runner",), ("controller",),
                  "labels of the regions containing the output", latched=True),
    ProtocolEntry(MODE, ModeRequest, ("controller",), ("runner",), "the controller's: READY=4 START=5",
                  reply=ModeReply, service=True),
    ProtocolEntry(ORGANISER_MODE, ModeRequest, ("organiser",), ("runner",),
                  "the organiser's: RESET=0 RESTART=1 PAUSE=2 UNPAUSE=3 READY=4 START=5",
                  reply=ModeReply, service=True),
    ProtocolEntry(CLOCK, Clock, ("runner",), ("controller",), "simulated time of the state that follows",
                  latched=True, lockstep_only=True),
    ProtocolEntry(SUMMARY, TrialSummary, ("runner",), ("organiser",), "a trial has been written to the results file"),
    ProtocolEntry(LASSO, LassoStamped, ("controller",), ("runner",), "a lasso-form trajectory (section 9.2)"),
    ProtocolEntry(MIN_EXECUTION_TIME, MinimumExecutionTime, ("controller",), ("runner",),
                  "a declared minimum execution time (section 9.2)"),
)
