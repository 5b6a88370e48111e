"""What the pure cores of the trial runners share, and hand to their shell (``fmrc.runner_shell``).

A core never does I/O: it returns ``Publish`` (a message for a key), ``Log`` and
``TrialDone`` events, and the shell that hosts it carries them out in order.
``RunnerCore`` is what the shell needs of a core; this module imports no zenoh,
so offline work (scoring, replays, benchmarks) can drive a core without a bus.
"""

from __future__ import annotations

import enum
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from .msgs import Mode, ProblemInstanceJSON, Time

# at most this many rejected inputs / violations are kept in full per trial; all are counted
MAX_LOGGED = 1000


class Phase(str, enum.Enum):
    """A trial runner's phases (a domain without pauses or decisions uses a subset)."""

    READY = "ready"  # a trial is drawn; waiting for START
    WAITING = "waiting"  # started; waiting for the controller's decision
    RUNNING = "running"
    PAUSED = "paused"
    FINISHED = "finished"


IN_TRIAL = frozenset({Phase.WAITING, Phase.RUNNING, Phase.PAUSED})  # a trial was started and has not ended


@dataclass
class Publish:
    name: str  # ROS name of the key, resolved in the node's namespace by the bus
    msg: Any


@dataclass
class Log:
    level: str  # "debug" | "info" | "warning" | "error"
    text: str
    # a line that can repeat at a controller's rate (a rejection, a refused request) has a kind:
    # the shell logs at most one line per kind per second (LogLimiter)
    kind: str = ""


@dataclass
class TrialDone:
    """A trial ended: its record, to be completed (a domain's hook) and appended to the results."""

    record: dict


Event = Publish | Log | TrialDone


def tally(entries: list[dict], counts: Counter, kind: str, entry: dict, payload: bytes | None = None) -> int:
    """Count one rejected input or violation of ``kind`` and keep it in full while fewer than
    MAX_LOGGED are kept (with the start of a malformed ``payload``); the count of its kind."""
    counts[kind] += 1
    if len(entries) < MAX_LOGGED:
        if payload is not None:
            entry["payload"] = payload[:512].decode("utf-8", "replace")
        entries.append(entry)
    return counts[kind]


class RejectingTrial(Protocol):
    rejected: list[dict]
    rejected_counts: Counter


def record_rejection(trial: RejectingTrial | None, text: str, reason: str, entry: dict,
                     payload: bytes | None = None, kind: str | None = None) -> list[Event]:
    """Count a rejected input (``entry``, its record) in ``trial`` (None: between trials, when no
    trial is left to record it in) and return the warning that says so (``text``), rate-limited
    by ``kind`` (default ``rejected:<reason>``)."""
    kind = f"rejected:{reason}" if kind is None else kind
    if trial is None:
        return [Log("warning", text + " [no trial left to record it in]", kind=kind)]
    tally(trial.rejected, trial.rejected_counts, reason, entry, payload)
    return [Log("warning", text, kind=kind)]


class LateAnsweredTrial(Protocol):
    late_answers: int


def record_late_answer(trial: LateAnsweredTrial | None, text: str) -> list[Event]:
    """An input that answers the ended trial, come after its end (every domain; who tells them apart:
    ``SimulatedTrials._answers_ended_trial``, integrator chains by stamp): never applied, counted in
    the trial being offered or played as its record's ``late_answers``, not among its rejected
    inputs.  An honest controller answers the last state after its trial ended, or sees the end
    first and does not, as timing has it: a record's rejections must not depend on that."""
    if trial is not None:
        trial.late_answers += 1
    return [Log("debug", text, kind="late_answer")]


class TrialEnding(Protocol):
    """A runner core whose organiser may RESTART and RESET its trials."""

    phase: Phase
    trial: Any

    def _end_trial(self, now_ns: int, reason: str) -> list[Event]: ...

    def _new_trial(self, now_ns: int) -> list[Event]: ...


class OwedAnswers:
    """Lockstep, from a trial's end: how many of its states (published minus its controller's
    commands) the controller has yet to answer.  That many of its next commands are answers to the
    ended trial, however late they come (a controller that fell a state behind on a loaded machine
    answers two after the end): never applied, counted as late answers (``record_late_answer``)."""

    def __init__(self) -> None:
        self._controller: str | None = None
        self._left = 0

    def owe(self, controller: str | None, unanswered: int) -> None:
        """At a trial's end (``controller`` None: nothing is owed, e.g. in real time)."""
        self._controller, self._left = controller, max(0, unanswered) if controller is not None else 0

    def take(self, sender: str | None) -> bool:
        """Whether a command of ``sender`` between trials is one of the owed answers (then counted)."""
        if sender is None or sender != self._controller or self._left == 0:
            return False
        self._left -= 1
        return True


class SimulatedTrials:
    """How a trial ends in the cores that simulate their world step by step (Dubins traffic, cart
    clearing): the empty instance, stamped with the trial's last state so that a listener knows
    which state closed it even when the two arrive out of order; the record; the owed answers
    (lockstep); the next trial, or the end of the run.  ``controller_lost``, ``give_up`` and
    ``stop`` (``RunnerCore``) are built on it.  A core sets the attributes below and provides
    ``_record``, ``_new_trial``, ``_sim_now`` and ``_trial_period_ns``."""

    INSTANCE_KEY: str  # the domain's instance key
    phase: Phase
    trial: Any  # with number, steps, start_ns, last_stamp_ns, controller
    completed: int
    number_trials: int | None
    clock: str
    _owed: OwedAnswers
    _last_end_wall_ns: int | None
    _ended_senders: frozenset[str | None] = frozenset()  # who drove a car of the ended trial
    _sim_floor_ns: int

    def _record(self, t: Any, reason: str) -> dict:
        raise NotImplementedError  # the trial's record, as the results file holds it

    def _new_trial(self, now_ns: int, same: Any = None) -> list[Event]:
        raise NotImplementedError  # offer the next trial (``same``: the restarted one, offered again)

    def _sim_now(self, wall_ns: int) -> int:
        raise NotImplementedError  # the simulated time at wall time ``wall_ns``

    def _trial_period_ns(self, t: Any) -> int:
        raise NotImplementedError

    def _controller_commands(self, t: Any) -> int:
        """The trial's controller's commands in play (lockstep: one per state published)."""
        return t.commands

    def _closing(self, t: Any) -> None:
        """Just before the trial's end is published (the record is made after it)."""

    def _senders(self, t: Any) -> set[str | None]:
        """Who drove the trial's cars (its controller; a domain adds its e-agents' nodes): only their
        inputs can be answers to it."""
        return {t.controller}

    def _answers_ended_trial(self, sender: str | None, received_ns: int, window_ns: int,
                             from_controller: bool) -> bool:
        """Whether an input that came between a trial's end and the next START (or was received
        before that START was handled) answers the ended trial: one its controller owed (lockstep,
        ``OwedAnswers``; ``from_controller``: an input on the controller's own key) or one of a
        sender that drove a car of it (`_senders`) that arrived within ``window_ns`` wall time of the
        end (typically every car's answer to the last state, in real time); anyone else's input is
        judged as any other between trials.  Such an input is never applied and is counted in the
        next trial's ``late_answers`` (``record_late_answer``): an honest controller's answer to the
        last state is no ``stale`` or ``before_start`` input (integrator chains, whose inputs carry
        stamps, tells the owed answer by its stamp; the rule is the same)."""
        if from_controller and self._owed.take(sender):
            return True
        return (self._last_end_wall_ns is not None and received_ns - self._last_end_wall_ns < window_ns
                and sender in self._ended_senders)

    def _end_trial(self, now_ns: int, reason: str, wall_ns: int | None = None,
                   extra: dict | None = None) -> list[Event]:
        """End the trial at (simulated) ``now_ns``; the next instance is stamped with wall time."""
        t = self.trial
        assert t is not None, "a trial ends only once it exists"
        wall = now_ns if wall_ns is None else wall_ns
        end_stamp = t.last_stamp_ns if t.last_stamp_ns is not None else now_ns
        self._sim_floor_ns = max(self._sim_floor_ns, end_stamp + self._trial_period_ns(t))
        self._closing(t)
        events: list[Event] = [
            Publish(self.INSTANCE_KEY, ProblemInstanceJSON(Time.from_ns(end_stamp), "")),
            TrialDone({**self._record(t, reason), **(extra or {})}),
            Log("info", f"trial {t.number} ended: {reason} after {t.steps} steps"),
        ]
        if reason != "restart":
            self.completed += 1
        self._last_end_wall_ns = wall
        self._ended_senders = frozenset(self._senders(t))
        self._owed.owe(t.controller if self.clock == "lockstep" and t.start_ns is not None else None,
                       t.steps + 1 - self._controller_commands(t))
        if self.number_trials is not None and self.completed >= self.number_trials:
            self.phase, self.trial = Phase.FINISHED, None
            return events
        return events + self._new_trial(wall, same=t if reason == "restart" else None)

    def controller_lost(self, wall_ns: int, detail: str) -> list[Event]:
        """The trial's controller is gone (its liveliness token left, or it let the step budget
        expire for too long): end the trial in progress as ``controller_lost`` and go on."""
        if self.phase is not Phase.RUNNING:
            return []
        t = self.trial
        return [Log("warning", f"trial {t.number}: controller lost ({detail})")] + self._end_trial(
            self._sim_now(wall_ns), "controller_lost", wall_ns=wall_ns, extra={"controller_lost": detail})

    def give_up(self, wall_ns: int, detail: str) -> list[Event]:
        """Nobody started the trial on offer in time: record it (never started, ``no_start``) and
        finish the run."""
        events: list[Event] = []
        if self.phase is Phase.READY and self.trial is not None:
            t = self.trial
            events = [Log("error", f"trial {t.number}: {detail}; ending the session"),
                      TrialDone({**self._record(t, "no_start"), "detail": detail})]
        self.phase, self.trial = Phase.FINISHED, None
        return events

    def stop(self, now_ns: int) -> list[Event]:
        """The run is being stopped: record the trial in progress, if it was started."""
        events = self._end_trial(now_ns, "stopped") if self.phase is Phase.RUNNING else []
        self.phase, self.trial = Phase.FINISHED, None
        return events


def restart_or_reset(core: TrialEnding, asked: Mode, now_ns: int) -> tuple[bool, list[Event]]:
    """The organiser's RESTART and RESET, alike in every domain: RESTART ends the trial in play as
    ``restart`` (its instance is offered again); RESET draws a new instance, ending the trial in
    play as ``reset`` (before START: the instance on offer is replaced)."""
    p = core.phase
    if asked is Mode.RESTART:
        return (True, core._end_trial(now_ns, "restart")) if p is Phase.RUNNING else (False, [])
    if p is Phase.FINISHED or core.trial is None:
        return False, []
    if p is Phase.READY:
        core.trial = None
        return True, [Log("info", "reset: a new instance was drawn")] + core._new_trial(now_ns)
    return True, core._end_trial(now_ns, "reset")


class TrialLike(Protocol):
    controller: str | None  # the sender of the START that began the trial (None: anonymous)


class RunnerCore(Protocol):
    """What ``fmrc.runner_shell.RunnerShell`` drives: a pure state machine that is handed
    times (epoch ns) and returns events.  Both runner cores satisfy it."""

    phase: Phase
    clock: str  # "realtime" | "lockstep"
    number_trials: int | None
    completed: int  # trials that count toward number_trials

    @property
    def trial(self) -> TrialLike | None: ...  # the trial on offer or in progress (a new object per attempt)

    def begin(self, now_ns: int) -> list[Event]: ...  # the first trial is offered
    def handle_mode(self, mode: int, now_ns: int, sender: str | None,
                    offered: frozenset[Mode]) -> tuple[bool, list[Event]]: ...
    def next_step_ns(self) -> int | None: ...  # real time: the nominal time of the next step (running)

    @property
    def ready_to_step(self) -> bool: ...  # lockstep: every answer to the latest state is in

    @property
    def controller_answered(self) -> bool: ...  # lockstep: the controller answered the latest state

    def step(self, actual_ns: int | None = None, budget_expired: bool = False,
             wall_ns: int | None = None) -> list[Event]: ...
    def wait_deadline_ns(self) -> int | None: ...  # waiting or paused: when the trial ends anyway
    def expire(self, now_ns: int) -> list[Event]: ...  # that deadline has passed
    def controller_lost(self, now_ns: int, why: str) -> list[Event]: ...
    def give_up(self, now_ns: int, detail: str) -> list[Event]: ...  # no START in time: finish
    def stop(self, now_ns: int) -> list[Event]: ...


def timing_stats(lateness_ns: list[int], period_ns: int) -> dict:
    """|actual - nominal| step-time percentiles (ms) and the drift of the last step."""
    err = np.abs(np.asarray(lateness_ns, dtype=float)) / 1e6
    return {
        "steps": len(lateness_ns),
        "abs_error_ms_p50": float(np.percentile(err, 50)),
        "abs_error_ms_p99": float(np.percentile(err, 99)),
        "abs_error_ms_max": float(err.max()),
        "worst_step": int(err.argmax()) + 1,  # 1-based step number of the max, to find its cause
        "drift_ms": lateness_ns[-1] / 1e6,
        "period_ms": period_ns / 1e6,
    }


class LogLimiter:
    """At most one log line per kind per ``interval_s``: a controller that sends thousands of bad
    messages must not flood the log.  The lines held back are counted, and the next line of
    the same kind says how many there were.  (Nothing is lost for the record: every rejection
    is still counted and recorded by the core; only the log is thinned.)"""

    def __init__(self, interval_s: float = 1.0, clock: Callable[[], float] = time.monotonic):
        self.interval_s, self._clock = interval_s, clock
        self._last: dict[str, float] = {}
        self._held: dict[str, int] = {}

    def admit(self, kind: str, text: str) -> str | None:
        """The line to log now (with the count of lines held back since the last one), or None."""
        now = self._clock()
        last = self._last.get(kind)
        if last is not None and now - last < self.interval_s:
            self._held[kind] = self._held.get(kind, 0) + 1
            return None
        self._last[kind] = now
        held = self._held.pop(kind, 0)
        if held and last is not None:  # something was held back only after a first line
            return f"{text} (and {held} more like it in the last {now - last:.1f} s)"
        return text
