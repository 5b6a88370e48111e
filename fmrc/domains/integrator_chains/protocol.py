"""The wire protocol of integrator chains: every key, its kind and its message type.

Keys are the reference's ROS names (prefixed by the namespace, if any).  This
table is the one place they are spelled; `fmrc schema` and docs/protocol.md
are generated from / checked against it.
"""

from __future__ import annotations

from ...msgs import Clock, LabelStamped, ModeReply, ModeRequest, ProblemInstanceJSON, TrialSummary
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

# (key, kind, message type, reply type or None, what it is)
PROTOCOL = [
    (INSTANCE, "topic, latched", ProblemInstanceJSON, None, "problem instance; its stamp is the trial start"),
    (STATE, "topic, latched", VectorStamped, None, "state after each step; empty point = trial ended"),
    (INPUT, "topic", VectorStamped, None, "controller's input; empty first input = unrealizable"),
    (LABELS, "topic, latched", LabelStamped, None, "labels of the regions containing the output"),
    (MODE, "service", ModeRequest, ModeReply, "the controller's: READY=4 START=5"),
    (ORGANISER_MODE, "service", ModeRequest, ModeReply,
     "the organiser's: RESET=0 RESTART=1 PAUSE=2 UNPAUSE=3 READY=4 START=5"),
    (CLOCK, "topic, latched (lockstep only)", Clock, None, "simulated time of the state that follows"),
    (SUMMARY, "topic", TrialSummary, None, "a trial has been written to the results file"),
    (LASSO, "topic (controller -> runner)", LassoStamped, None, "a lasso-form trajectory (section 9.2)"),
    (MIN_EXECUTION_TIME, "topic (controller -> runner)", MinimumExecutionTime, None,
     "a declared minimum execution time (section 9.2)"),
]
