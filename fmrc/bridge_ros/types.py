"""Which ROS 2 type carries each fmrc message type, and how a message crosses between the two.

ONE table: a new domain adds rows here (or names a ``ros_type`` on its ProtocolEntry).  fmrc's
message types mirror their ROS types field for field (fmrc/msgs.py), so one generic pair of
converters serves every row, planned once per type from the ROS class's SLOT_TYPES (the per-message
work is the copying, not a look at each value's type); a message type without a ROS counterpart travels as its JSON text in
std_msgs/String.  Floats cross as IEEE doubles both ways (msgspec writes the shortest repr that
reads back exactly), stamps are copied field by field, an empty float64[] stays empty.  A topic's
messages cross as CDR bytes (cdr.py) where its ROS class has a checked CDR plan; the object
converters (objects.py) serve services and any class without one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import msgspec

from ..bus.codec import MAX_PAYLOAD_BYTES
from ..domains.cart_clearing.messages import Empty, Float64MultiArray, JointState, TriggerReply
from ..domains.dubins_traffic.messages import Odometry, Twist
from ..domains.integrator_chains.messages import Vector, VectorStamped
from ..domains.spec import ProtocolEntry
from ..msgs import Clock, Header, LabelStamped, ModeReply, ModeRequest, ProblemInstanceJSON, Time
from .cdr import Codec, codec
from .objects import from_ros_converter, import_ros_type, to_ros_converter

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
    (Empty, TriggerReply): "std_srvs/srv/Trigger",
}


def ros_type_name(entry: ProtocolEntry) -> str:
    """The ROS 2 type of an entry: its own ``ros_type``, else the table's, else JSON text."""
    if entry.ros_type is not None:
        return entry.ros_type
    if entry.service:  # a service has no JSON-text fallback: a request and a reply need a srv type
        try:
            return ROS_SERVICE_TYPES[entry.message, entry.reply]
        except KeyError:
            raise ValueError(f"{entry.key}: no ROS 2 service type for {entry.message.__name__} -> "
                             f"{entry.reply.__name__}; name one (ros_type) or add it to ROS_SERVICE_TYPES") from None
    return ROS_TYPES.get(entry.message, JSON_TEXT)


@dataclass(frozen=True)
class Crossing:
    """How one key's messages cross: the ROS class and the two directions as bytes <-> ROS, their
    converters planned when the crossing is made (the per-message work is only the copying).  With
    a CDR codec (``cdr``, cdr.py) a topic's messages cross as serialized bytes (``raw``: the bridge's
    subscription takes them so, its publisher sends them so), never as ROS message objects."""

    ros_name: str
    ros_cls: Any
    json_text: bool
    fmrc_type: type
    cdr: Codec | None = None

    @property
    def raw(self) -> bool:
        return self.cdr is not None

    def to_ros(self, payload: bytes, decoded: Any = None) -> Any:
        """A Zenoh payload (JSON) as what the ROS publisher sends (the CDR bytes, or a message);
        raises msgspec errors on a bad payload.  ``decoded``: the message the payload encodes, when
        at hand (a put of the runner's session the bridge is hosted on), not decoded again."""
        if self.json_text:
            return self.ros_cls(data=payload.decode("utf-8"))
        msg = decoded if type(decoded) is self.fmrc_type else msgspec.json.decode(payload, type=self.fmrc_type)
        if self.cdr is not None:
            return self.cdr.encode(msg)
        return to_ros_converter(self.fmrc_type, self.ros_cls)(msg)

    def from_ros(self, msg: Any) -> bytes:
        """A ROS message (CDR bytes when ``raw``) as the Zenoh payload, unjudged: the runner validates
        it as any other.  Raises CdrError on bytes that do not decode as the type."""
        return self._payload(msg)[0]

    def from_ros_decoded(self, msg: Any) -> tuple[bytes, Any]:
        """``from_ros``, and the fmrc message the payload decodes to when that is certain without
        decoding it (else None): a CDR message whose payload has no ``null`` (a NaN or an infinity
        is written as null, which the runner rejects), is within MAX_PAYLOAD_BYTES and converts to
        the fmrc type.  Such a payload passes codec.decode's structure check by construction (no key
        twice; nesting fixed by the ROS type), and msgspec converts its data to what decoding its
        JSON gives, floats bit for bit; anything else goes the whole way (Publisher.put_decoded)."""
        payload, data = self._payload(msg)
        if data is None or b"null" in payload or len(payload) > MAX_PAYLOAD_BYTES:
            return payload, None
        try:
            return payload, msgspec.convert(data, self.fmrc_type)
        except msgspec.ValidationError:
            return payload, None

    def _payload(self, msg: Any) -> tuple[bytes, dict[str, Any] | None]:
        """The Zenoh payload of a ROS message, and the CDR's decoded data it encodes (None for a JSON
        text or a message object)."""
        if self.cdr is None:
            return (msg.data.encode("utf-8") if self.json_text else
                    msgspec.json.encode(from_ros_converter(self.ros_cls)(msg))), None
        data = self.cdr.decode(msg)
        if self.json_text:
            return data["data"].encode("utf-8"), None
        return msgspec.json.encode(data), data


def crossing(entry: ProtocolEntry) -> Crossing:
    """How ``entry``'s messages cross (importing its ROS class, which needs rclpy's environment)."""
    name = ros_type_name(entry)
    ros_cls = import_ros_type(name)
    # services cross as objects (rclpy has no raw services); a JSON text is sent as a String object
    # (there is no fmrc Struct to encode) and read raw like any topic
    return Crossing(name, ros_cls, name == JSON_TEXT, entry.message, None if entry.service else codec(ros_cls))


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
