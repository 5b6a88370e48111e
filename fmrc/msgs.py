"""Message types shared by every domain.

Field names are those of the ROS 2 messages they mirror (`builtin_interfaces/Time`
is ``{"sec", "nanosec"}``), so the ROS 2 bridge maps them one to one.  Each type
is defined once here; its JSON Schema is generated from it (`fmrc schema`).
"""

from __future__ import annotations

import enum
import time as _time

import msgspec


class Time(msgspec.Struct, frozen=True):
    """A point in time: seconds and nanoseconds (builtin_interfaces/Time)."""

    sec: int
    nanosec: int

    @classmethod
    def from_ns(cls, ns: int) -> Time:
        return cls(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    @classmethod
    def from_seconds(cls, t: float) -> Time:
        return cls.from_ns(round(t * 1e9))

    @classmethod
    def now(cls) -> Time:
        return cls.from_ns(_time.time_ns())

    def to_ns(self) -> int:
        return self.sec * 1_000_000_000 + self.nanosec

    def to_seconds(self) -> float:
        return self.sec + self.nanosec * 1e-9

    def as_pair(self) -> list[int]:
        """The reference results files write times as ``[sec, nsec]``."""
        return [self.sec, self.nanosec]


ZERO_TIME = Time(0, 0)


class Header(msgspec.Struct, frozen=True):
    """std_msgs/Header."""

    stamp: Time
    frame_id: str = "map"


class LabelStamped(msgspec.Struct, frozen=True):
    """Labels of the regions that contain the output, stamped like the state they label."""

    header: Header
    label: list[str]


class ProblemInstanceJSON(msgspec.Struct, frozen=True):
    """A problem instance as a JSON string; its stamp is the start of the trial."""

    stamp: Time
    problemjson: str


class Mode(enum.IntEnum):
    """Requests of the runners' mode services: the reference's DMMode (integrator chains);
    its MMode (Dubins traffic) offers RESET, RESTART, READY and START only."""

    RESET = 0
    RESTART = 1
    PAUSE = 2
    UNPAUSE = 3
    READY = 4
    START = 5

    @classmethod
    def parse(cls, value: object, offered: frozenset[Mode] | None = None) -> tuple[Mode | None, str]:
        """(the mode, "") or (None, why it is refused) for a request's value."""
        offered = offered if offered is not None else frozenset(cls)
        try:
            mode = cls(value)
        except ValueError:
            mode = None
        if mode is None or mode not in offered:
            names = ", ".join(f"{m.name}={m.value}" for m in cls if m in offered)
            return None, f"mode request {value!r} is not one of {names}"
        return mode, ""


# Who may ask for what.  A controller plays trials (READY, START); ending, repeating or
# pausing a trial is the organiser's (RESET, RESTART, PAUSE, UNPAUSE), on a key of its own
# (`<runner>/organiser/mode`) that access control can protect: no sequence of a controller's
# requests can then raise its score.
CONTROLLER_MODES = frozenset({Mode.READY, Mode.START})
ORGANISER_MODES = frozenset(Mode)


class ModeRequest(msgspec.Struct, frozen=True):
    """Request of the runner's mode service (DMMode / MMode in the reference)."""

    mode: int


class ModeReply(msgspec.Struct, frozen=True):
    result: bool


class Clock(msgspec.Struct, frozen=True):
    """Simulated time in lockstep mode (rosgraph_msgs/Clock)."""

    clock: Time


class TrialSummary(msgspec.Struct, frozen=True):
    """What a runner announces when a trial has been written to the results file."""

    trial: int
    number_trials: int | None
    end_reason: str
    results_file: str
