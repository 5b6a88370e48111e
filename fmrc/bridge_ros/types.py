"""Which ROS 2 type carries each fmrc message type, and how a message crosses between the two.

ONE table: a new domain adds rows here (or names a ``ros_type`` on its ProtocolEntry).  fmrc's
message types mirror their ROS types field for field (fmrc/msgs.py), so one generic pair of
converters serves every row; a message type without a ROS counterpart travels as its JSON text in
std_msgs/String.  Floats cross as IEEE doubles both ways (msgspec writes the shortest repr that
reads back exactly), stamps are copied field by field, an empty float64[] stays empty.
"""

from __future__ import annotations

import array
import importlib
from dataclasses import dataclass
from typing import Any

import msgspec

from ..domains.cart_clearing.messages import Float64MultiArray, JointState
from ..domains.dubins_traffic.messages import Odometry, Twist
from ..domains.integrator_chains.messages import Vector, VectorStamped
from ..domains.spec import ProtocolEntry
from ..msgs import Clock, Header, LabelStamped, ModeReply, ModeRequest, ProblemInstanceJSON, Time

JSON_TEXT = "std_msgs/msg/String"  # what carries a message type that has no ROS type of its own

# fmrc message type -> ROS 2 type ("package/msg/Type"); services name their srv type on the entry
ROS_TYPES: dict[type, str] = {
    Time: "builtin_interfaces/msg/Time",
    Header: "std_msgs/msg/Header",
    Vector: "dynamaestro/msg/Vector",
    VectorStamped: "dynamaestro/msg/VectorStamped",
    LabelStamped: "dynamaestro/msg/LabelStamped",
    ProblemInstanceJSON: "dynamaestro/msg/ProblemInstanceJSON",
    Clock: "rosgraph_msgs/msg/Clock",
    Twist: "geometry_msgs/msg/Twist",
    Odometry: "nav_msgs/msg/Odometry",
    JointState: "sensor_msgs/msg/JointState",
    Float64MultiArray: "std_msgs/msg/Float64MultiArray",  # its layout left empty, as forward controllers expect
}
# a service's ROS type when its entry names none (ModeRequest: DMMode unless the entry says MMode)
ROS_SERVICE_TYPES: dict[tuple[type, type], str] = {
    (ModeRequest, ModeReply): "dynamaestro/srv/DMMode",
}


def ros_type_name(entry: ProtocolEntry) -> str:
    """The ROS 2 type of an entry: its own ``ros_type``, else the table's, else JSON text."""
    if entry.ros_type is not None:
        return entry.ros_type
    if entry.service:
        return ROS_SERVICE_TYPES.get((entry.message, entry.reply), JSON_TEXT)
    return ROS_TYPES.get(entry.message, JSON_TEXT)


def import_ros_type(name: str) -> Any:
    """``geometry_msgs/msg/Twist`` -> the class (import of the generated Python package)."""
    package, kind, type_name = name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), type_name)


def to_ros(msg: msgspec.Struct, ros_cls: Any) -> Any:
    """An fmrc message as a ROS message of ``ros_cls``: fields of the same names, recursively.
    ROS fields fmrc does not carry (an Odometry's covariances) keep their defaults."""
    out = ros_cls()
    for name in msg.__struct_fields__:
        value = getattr(msg, name)
        if isinstance(value, msgspec.Struct):
            setattr(out, name, to_ros(value, type(getattr(out, name))))
        elif isinstance(value, list) and isinstance(getattr(out, name), array.array):
            setattr(out, name, array.array(getattr(out, name).typecode, value))
        else:
            setattr(out, name, value)
    return out


def from_ros(msg: Any) -> Any:
    """A ROS message as plain JSON-able data (every field, recursively), for the receiver to judge."""
    if hasattr(msg, "get_fields_and_field_types"):
        return {name: from_ros(getattr(msg, name)) for name in msg.get_fields_and_field_types()}
    if isinstance(msg, array.array):
        return msg.tolist()
    if isinstance(msg, (list, tuple)):
        return [from_ros(v) for v in msg]
    if hasattr(msg, "tolist"):  # numpy arrays of fixed-size fields
        return msg.tolist()
    return msg


@dataclass(frozen=True)
class Crossing:
    """How one key's messages cross: the ROS class and the two directions as bytes <-> ROS."""

    ros_name: str
    ros_cls: Any
    json_text: bool

    def to_ros(self, payload: bytes, fmrc_type: type) -> Any:
        """A Zenoh payload (JSON) as a ROS message; raises msgspec errors on a bad payload."""
        if self.json_text:
            return self.ros_cls(data=payload.decode("utf-8"))
        return to_ros(msgspec.json.decode(payload, type=fmrc_type), self.ros_cls)

    def from_ros(self, msg: Any) -> bytes:
        """A ROS message as the Zenoh payload, unjudged: the runner validates it as any other."""
        if self.json_text:
            return msg.data.encode("utf-8")
        return msgspec.json.encode(from_ros(msg))


def crossing(entry: ProtocolEntry) -> Crossing:
    name = ros_type_name(entry)
    return Crossing(name, import_ros_type(name), name == JSON_TEXT)


def ros_table(protocol: tuple[ProtocolEntry, ...]) -> str:
    """The Markdown table of what `fmrc bridge ros2` makes of a protocol (docs/protocol.md): every
    key a controller sends or receives, its ROS 2 name, type, direction and QoS."""
    lines = ["| key | ROS 2 name | ROS 2 type | bridge | QoS |", "|---|---|---|---|---|"]
    for e in protocol:
        if "controller" not in e.senders and "controller" not in e.receivers:
            continue
        name = ros_type_name(e)
        kind = "service" if e.service else ("transient local, reliable" if e.latched else "volatile, reliable")
        direction = "ROS → Zenoh" if "controller" in e.senders else "Zenoh → ROS"
        if e.service:
            direction = "ROS client → runner" if "controller" in e.senders else "runner → ROS server"
        shown = name + (" (the JSON text)" if name == JSON_TEXT else "")
        lines.append(f"| `{e.key}` | `/{e.key}` | `{shown}` | {direction} | {kind} |")
    return "\n".join(lines) + "\n"
