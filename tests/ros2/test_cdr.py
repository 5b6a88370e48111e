"""The bridge's CDR codec (fmrc/bridge_ros/cdr.py) against rclpy's own serialization, in the ROS 2 Python."""

from __future__ import annotations

import subprocess

from ..conftest import REPO
from .conftest import ROS_PYTHON

CHECK = r"""
import math, struct
from rclpy.serialization import deserialize_message, serialize_message
from fmrc.bridge_ros.cdr import CdrError, codec
from fmrc.bridge_ros.types import ROS_TYPES, JSON_TEXT, import_ros_type
from fmrc.domains.integrator_chains.messages import Vector, VectorStamped
from fmrc.msgs import Header, Time

# every ROS type the bridge carries passes the codec's check against rclpy (None would mean objects)
for name in [*ROS_TYPES.values(), JSON_TEXT]:
    assert codec(import_ros_type(name)) is not None, name

RVS = import_ros_type("dynamaestro/msg/VectorStamped")
c = codec(RVS)
bits = lambda xs: [struct.pack("<d", x) for x in xs]
odd = [math.nan, -0.0, math.inf, -math.inf, 5e-324, 0.1 + 0.2, -1.7976931348623157e308]
fmrc_msg = VectorStamped(Header(Time(sec=2**31 - 1, nanosec=999_999_999), frame_id="map é"), Vector(odd))
ros = deserialize_message(c.encode(fmrc_msg), RVS)  # what a ROS node receives from the bridge
assert (ros.header.stamp.sec, ros.header.stamp.nanosec, ros.header.frame_id) == (2**31 - 1, 999_999_999, "map é")
assert bits(ros.v.point) == bits(odd)  # bit for bit, NaN included
back = c.decode(serialize_message(ros))  # what the bridge reads of a ROS node's message
assert bits(back["v"]["point"]) == bits(odd)
assert back["header"] == {"stamp": {"sec": 2**31 - 1, "nanosec": 999_999_999}, "frame_id": "map é"}
empty = VectorStamped(Header(Time(sec=1, nanosec=2)), Vector([]))
assert list(deserialize_message(c.encode(empty), RVS).v.point) == []  # an empty point stays empty
assert c.decode(serialize_message(RVS()))["v"]["point"] == []

# a big-endian writer is read as well
raw = bytearray(serialize_message(ros))
be = b"\x00\x00\x00\x00" + struct.pack(">iI", 7, 8) + struct.pack(">I", 1) + b"\x00" + b"\x00" * 3 \
    + struct.pack(">I", 2) + b"\x00" * 4 + struct.pack(">dd", 1.5, -2.5)
assert c.decode(bytes(be)) == {"header": {"stamp": {"sec": 7, "nanosec": 8}, "frame_id": ""},
                               "v": {"point": [1.5, -2.5]}}

# what no ROS publisher of the type writes is refused with CdrError, never anything else
bad = [b"", b"\x00\x01", bytes(raw[:-3]), b"\x00\x01\x00\x00" + struct.pack("<iII", 1, 2, 10**9),
       b"\x00\x01\x00\x00" + struct.pack("<iII", 1, 2, 2) + b"\xff\x00" + b"\x00" * 2 + struct.pack("<I", 0),
       b"\x00\x07\x00\x00" + bytes(raw[4:])]
for data in bad:
    try:
        c.decode(data)
    except CdrError:
        pass
    else:
        raise AssertionError(f"accepted {data!r}")
LS = import_ros_type("dynamaestro/msg/LabelStamped")
huge = b"\x00\x01\x00\x00" + struct.pack("<iII", 1, 2, 1) + b"\x00" * 4 + struct.pack("<I", 2**31)
try:
    codec(LS).decode(huge)  # a sequence of 2**31 strings in 4 bytes: refused before anything is allocated
except CdrError:
    pass
else:
    raise AssertionError("a huge sequence length was accepted")
print("ok")
"""


def test_the_cdr_codec_agrees_with_rclpy_bit_for_bit_and_refuses_bytes_no_publisher_writes(ros_env):
    out = subprocess.run([str(ROS_PYTHON), "-c", CHECK], capture_output=True, text=True, timeout=60, cwd=REPO)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-3000:]
