"""Messages of the Dubins-traffic domain, with the field names of the ROS 2 messages they mirror.

geometry_msgs/Twist, Pose, Point, Quaternion; nav_msgs/Odometry (covariances
left out: the simulator is exact); gazebo_msgs/ModelStates (plus a header,
which Gazebo's lacks, so that lockstep answers can be matched to a state).
Fields default to 0 like ROS 2 fields do, but a Twist must name both `linear`
and `angular`: a payload without them is a malformed command, not "stop".
"""

from __future__ import annotations

import math
from typing import Annotated, Any

import msgspec
import numpy as np

from ...msgs import Header, Time

MAX_BATCH = 1000  # commands in one EAgentCommands (far more cars than any trial has)


class Vector3(msgspec.Struct, frozen=True):
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0


class Twist(msgspec.Struct, frozen=True):
    """A velocity command: linear.x = u (m/s), angular.z = omega (rad/s); the rest must be 0."""

    linear: Vector3
    angular: Vector3


class Point(msgspec.Struct, frozen=True):
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0


class Quaternion(msgspec.Struct, frozen=True):
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    w: float = 1.0


class Pose(msgspec.Struct, frozen=True):
    position: Point
    orientation: Quaternion

    @classmethod
    def planar(cls, x: float, y: float, theta: float) -> Pose:
        return cls(Point(float(x), float(y), 0.0), Quaternion(0.0, 0.0, math.sin(theta / 2), math.cos(theta / 2)))

    def xytheta(self) -> tuple[float, float, float]:
        q = self.orientation
        theta = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
        return (self.position.x, self.position.y, theta)


class PoseWithCovariance(msgspec.Struct, frozen=True):
    pose: Pose


class TwistWithCovariance(msgspec.Struct, frozen=True):
    twist: Twist


class Odometry(msgspec.Struct, frozen=True):
    """One car's true pose and velocity after a step (nav_msgs/Odometry)."""

    header: Header
    child_frame_id: str
    pose: PoseWithCovariance
    twist: TwistWithCovariance


class ModelStates(msgspec.Struct, frozen=True):
    """Every car's pose and velocity (gazebo_msgs/ModelStates, stamped).

    `last` (fmrc's, not gazebo's) marks the state a trial ends with: nobody answers it, so that no
    answer to it can be taken, however late it comes, as an answer to the next trial's first state."""

    header: Header
    name: list[str]
    pose: list[Pose]
    twist: list[Twist]
    last: bool = False

    def rows(self) -> list[tuple[float, float, float]]:
        """Every car's (x, y, theta) as a receiver decodes them (`Pose.xytheta`), the list of the
        latest state asked kept: the maestro's tracker and e-agents read each state in turn."""
        global _rows_of
        kept = _rows_of
        if kept is not None and kept[0] is self:
            return kept[1]
        rows = [p.xytheta() for p in self.pose]
        _rows_of = (self, rows)
        return rows


# `ModelStates.rows` of the latest state asked (a reference to it, so that its id is not reused)
_rows_of: tuple[ModelStates, list[tuple[float, float, float]]] | None = None


class EAgentCommands(msgspec.Struct, frozen=True):
    """The commands of every e-agent one node hosts, answering the state stamped `header.stamp`:
    `twist[i]` is car `name[i]`'s, taken as if it had come on that car's velocity key."""

    header: Header
    # bounded: the maestro handles a whole message under its lock, one command after another
    name: Annotated[list[str], msgspec.Meta(max_length=MAX_BATCH)]
    twist: Annotated[list[Twist], msgspec.Meta(max_length=MAX_BATCH)]


class TrackedPoses(msgspec.Struct, frozen=True):
    """What the pose tracker lets the ego controller know: its own pose and the cars
    within the sensing radius, as measured at `header.stamp` (published later by the latency)."""

    header: Header
    name: list[str]
    pose: list[Pose]


class Infraction(msgspec.Struct, frozen=True):
    """A typed infraction record: kind, time, position and the cars involved (the first is the offender)."""

    header: Header
    kind: str  # collision | lane_departure | wrong_lane | off_road | all_way_stop
    cars: list[str]
    position: Point
    detail: str = ""


class MonitorReport(msgspec.Struct, frozen=True):
    """The monitor's account of one trial, sent when the trial ends; `instance_stamp`
    names the trial (the stamp of its problem instance)."""

    instance_stamp: Time
    steps: int
    summary: dict[str, Any]
    infractions: list[Infraction]
    labels: list[list[Any]]  # [sec, nanosec, [labels...]] each time the label set changes
    # subscribers seen on organiser-only keys during the trial (see monitor_node); live only
    ground_truth_subscribers: list[dict[str, Any]] = []


def twist(u: float, omega: float) -> Twist:
    return Twist(Vector3(float(u), 0.0, 0.0), Vector3(0.0, 0.0, float(omega)))


def pose_msgs(poses: Any) -> list[Pose]:
    # rows as plain floats: the same values as numpy's scalars (the same IEEE operations), at a
    # fraction of the cost (every car, every state)
    return [Pose.planar(x, y, t) for x, y, t in np.asarray(poses, dtype=float).reshape(-1, 3).tolist()]
