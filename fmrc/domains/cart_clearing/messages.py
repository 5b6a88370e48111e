"""Messages of factory cart clearing, with the field names of the ROS 2 messages they mirror.

sensor_msgs/JointState, std_msgs/Float64MultiArray (the command of a ros2_control forward
position controller: only ``data``), std_srvs/Trigger (an empty request, ``success`` and
``message``), geometry_msgs/Pose.  The cart-specific ones (CartObjects, BinSignal, CartStatus,
CellOccupancy, SceneState, ArmGeometry, ClearanceInfraction, MonitorReport) are fmrc's.
Poses are geometry_msgs/Pose: position x, y, z (m), orientation as a quaternion x, y, z, w.
"""

from __future__ import annotations

from typing import Any, Literal

import msgspec

from ...msgs import Header, Time
from ..dubins_traffic.messages import Point, Pose, Quaternion  # geometry_msgs, defined once

__all__ = [
    "ArmGeometry", "BinSignal", "CartObjects", "CartStatus", "CellOccupancy", "ClearanceInfraction", "Empty",
    "Float64MultiArray", "JointState", "LinkGeometry", "MonitorReport", "ObjectBox", "PartnerShape",
    "PartnerTake", "Point", "Pose", "Quaternion", "SceneObject", "SceneState", "Shape", "TriggerReply",
]


class JointState(msgspec.Struct, frozen=True):
    """The arm's joints after each step (sensor_msgs/JointState); ``effort`` is left empty."""

    header: Header
    name: list[str]
    position: list[float]
    velocity: list[float]
    effort: list[float] = []


class Float64MultiArray(msgspec.Struct, frozen=True):
    """A joint position command (rad), one entry per joint in joint_states' order, held until
    the next (std_msgs/Float64MultiArray without its layout)."""

    data: list[float]


class Empty(msgspec.Struct, frozen=True):
    """The request of a std_srvs/Trigger service."""


class TriggerReply(msgspec.Struct, frozen=True):
    """std_srvs/Trigger's response: whether it was done, and why not."""

    success: bool
    message: str = ""


class ObjectBox(msgspec.Struct, frozen=True):
    """One perceived object: its footprint polygon (cart frame, m, counter-clockwise) and height."""

    id: str
    priority: int
    polygon: list[tuple[float, float]]
    height: float


class CartObjects(msgspec.Struct, frozen=True):
    """Perception: the objects on the cart at the station, ``perception.delay`` after it
    arrived and again whenever an object leaves it; an empty ``cart`` says no cart is there.
    ``origin``/``yaw`` place the cart frame in the world (they are the instance's)."""

    header: Header
    cart: str
    objects: list[ObjectBox]


class BinSignal(msgspec.Struct, frozen=True):
    """The bin for the object held, ``bin_signal_delay`` after its grasp."""

    header: Header
    object: str
    bin: str


class CartStatus(msgspec.Struct, frozen=True):
    """Where the carts are, whenever it changes: the one at the station (empty: none), whether
    one is on its way in, the carts waiting, and the last event."""

    header: Header
    at_station: str
    incoming: str
    queue: list[str]
    event: str  # arrived | left | done | turned_away | incoming | none
    cart: str  # the cart the event is about
    remaining: int = 0  # objects left on `cart` when it left


class Shape(msgspec.Struct, frozen=True):
    """A collision primitive in a link's frame: box ``size`` = [x, y, z] full extents; sphere
    ``size`` = [r]; cylinder and capsule ``size`` = [radius, length] along the primitive's z."""

    type: Literal["box", "sphere", "cylinder", "capsule"]
    size: list[float]
    origin: Pose


class LinkGeometry(msgspec.Struct, frozen=True):
    name: str
    shapes: list[Shape]


class ArmGeometry(msgspec.Struct, frozen=True):
    """The collision geometry of the arm, read once from pybullet per trial: every link's
    primitives (in the link frame), the mount and tool as links named ``mount`` and ``tool``.
    ``links`` is in the order of SceneState.link_poses."""

    instance_stamp: Time
    arm: str
    links: list[LinkGeometry]


class SceneObject(msgspec.Struct, frozen=True):
    """An object's true geometry: its cells (on the cart) and its pose (its footprint's frame:
    the cart frame, moved with the tool while it is held)."""

    id: str
    cells: list[tuple[int, int]]
    height: float
    pose: Pose
    state: str  # on_cart | held


class SceneState(msgspec.Struct, frozen=True):
    """Ground truth after each step, for the monitor and the partner: every link's pose (the
    world frame, in ArmGeometry's order), the cart at the station and its objects, the held one."""

    header: Header
    link_poses: list[Pose]
    cart: str
    cart_pose: Pose | None
    objects: list[SceneObject]
    held: str
    tool_tip: Point


class PartnerShape(msgspec.Struct, frozen=True):
    """A part of the partner's body in the world frame (Shape's types and sizes)."""

    type: Literal["box", "sphere", "cylinder", "capsule"]
    size: list[float]
    pose: Pose


class CellOccupancy(msgspec.Struct, frozen=True):
    """The partner's answer to a state (same stamp): the cells it occupies (the light under the
    cell) and its body, for the next period.  Occupied cells and the column above them are
    unavailable: a grasp on an object with an occupied cell is refused."""

    header: Header
    cart: str
    cells: list[tuple[int, int]]
    body: list[PartnerShape]


class PartnerTake(msgspec.Struct, frozen=True):
    """The helpful partner processes an object itself (all its cells occupied by the partner)."""

    object: str


class ClearanceInfraction(msgspec.Struct, frozen=True):
    """A typed clearance record: the step, which arm part, which obstacle, how close."""

    header: Header
    kind: str  # clearance | collision
    link: str
    obstacle: str
    distance: float
    required: float


class MonitorReport(msgspec.Struct, frozen=True):
    """The clearance monitor's account of a trial, sent when it ends (its instance's stamp names it)."""

    instance_stamp: Time
    steps: int
    min_distance: float | None
    summary: dict[str, Any]
    infractions: list[ClearanceInfraction]
    labels: list[list[Any]]  # [sec, nanosec, [labels...]] each time the label set changes


def pose_msg(p, q) -> Pose:
    """A Pose of a position (x, y, z) and a quaternion (x, y, z, w)."""
    return Pose(Point(*map(float, p)), Quaternion(*map(float, q)))
