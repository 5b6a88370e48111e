"""ROS 2 messages as CDR bytes without building ROS message objects (the bridge's per-step path).

rclpy turns every message it takes into a Python object through the generated class's constructor
(default sub-messages built and replaced, a setter per field) and every message it publishes back
into C; for a small VectorStamped that is most of what the bridge costs per step.  A subscription
with ``raw=True`` hands over the serialized bytes and ``publish(bytes)`` sends them as they are, so
the bridge reads and writes the CDR itself: plain CDR (XCDR1, the encapsulation rmw_fastrtps
writes: 4-byte header, then each primitive aligned to its size, strings and sequences with a
uint32 length), planned once per ROS class from its SLOT_TYPES like the object converters in
types.py.  Floats are copied as IEEE doubles, bit for bit.

``codec(ros_cls)`` checks its plan against rclpy's own serialization of a sample before it is used
and is None for a class it cannot carry (wide strings, octets, a different wire format): the
bridge then goes through message objects for that class, as before.
"""

from __future__ import annotations

import array
import functools
import logging
import struct
import sys
from collections.abc import Callable
from typing import Any

log = logging.getLogger("fmrc.bridge_ros")

CDR_LE, CDR_BE = b"\x00\x01\x00\x00", b"\x00\x00\x00\x00"  # encapsulation headers (plain CDR, XCDR1)
HEADER = 4
# ROS basic types -> struct / array code (size = alignment in plain CDR)
CODES = {"boolean": "?", "uint8": "B", "int8": "b", "uint16": "H", "int16": "h", "uint32": "I", "int32": "i",
         "uint64": "Q", "int64": "q", "float": "f", "double": "d"}
ARRAY_CODES = {"B", "b", "H", "h", "I", "i", "Q", "q", "f", "d"}  # element types array.array copies in bulk
U32 = struct.Struct("<I")
NATIVE_LE = sys.byteorder == "little"


class CdrError(ValueError):
    """A serialized message that does not match its type (truncated, a length past its end, bad UTF-8)."""


Encoder = Callable[[bytearray, Any], None]
Decoder = Callable[[memoryview, int, bool], tuple[Any, int]]


def _pad(buf: bytearray, size: int) -> None:
    misaligned = (len(buf) - HEADER) % size
    if misaligned:
        buf.extend(bytes(size - misaligned))


def _need(data: memoryview, off: int, size: int) -> None:
    if off + size > len(data):
        raise CdrError(f"truncated: {size} bytes wanted at {off} of {len(data)}")


U32_BE = struct.Struct(">I")


def _length(data: memoryview, off: int, big: bool) -> tuple[int, int]:
    off += -(off - HEADER) % 4
    if off + 4 > len(data):
        _need(data, off, 4)
    return (U32_BE if big else U32).unpack_from(data, off)[0], off + 4


# -- one field kind each: an encoder writing a value, a decoder reading one ----------------------
def _basic(code: str) -> tuple[Encoder, Decoder]:
    le, be = struct.Struct("<" + code), struct.Struct(">" + code)
    size = le.size

    def enc(buf: bytearray, value: Any) -> None:
        misaligned = (len(buf) - HEADER) % size  # _pad inlined, as _aligned in dec
        if misaligned:
            buf.extend(bytes(size - misaligned))
        buf.extend(le.pack(value))

    def dec(data: memoryview, off: int, big: bool) -> tuple[Any, int]:
        off += -(off - HEADER) % size  # _aligned and _need inlined: this runs per field of every message
        end = off + size
        if end > len(data):
            _need(data, off, size)
        return (be if big else le).unpack_from(data, off)[0], end
    return enc, dec


def _string() -> tuple[Encoder, Decoder]:
    def enc(buf: bytearray, value: str) -> None:
        raw = value.encode("utf-8")
        _pad(buf, 4)
        buf.extend(U32.pack(len(raw) + 1))
        buf.extend(raw)
        buf.append(0)

    def dec(data: memoryview, off: int, big: bool) -> tuple[str, int]:
        n, off = _length(data, off, big)
        _need(data, off, n)
        try:
            text = bytes(data[off:off + max(n - 1, 0)]).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise CdrError(f"a string that is not UTF-8: {exc}") from None
        return text, off + n
    return enc, dec


def _numbers(code: str, fixed: int | None) -> tuple[Encoder, Decoder]:
    """A sequence (``fixed`` None: length first) or fixed-size array of numbers, copied in bulk."""
    size = struct.calcsize(code)

    def enc(buf: bytearray, values: Any) -> None:
        items = array.array(code, values)
        if fixed is not None and len(items) != fixed:
            raise CdrError(f"{len(items)} values for an array of {fixed}")
        if fixed is None:
            _pad(buf, 4)
            buf.extend(U32.pack(len(items)))
        if items:
            _pad(buf, size)
            if not NATIVE_LE:
                items.byteswap()
            buf.extend(items.tobytes())

    def dec(data: memoryview, off: int, big: bool) -> tuple[list, int]:
        if fixed is None:
            n, off = _length(data, off, big)
        else:
            n = fixed
        if not n:
            return [], off
        off += -(off - HEADER) % size
        end = off + n * size
        if end > len(data):
            _need(data, off, n * size)
        items = array.array(code)
        items.frombytes(data[off:end])
        if big == NATIVE_LE:
            items.byteswap()
        return items.tolist(), end
    return enc, dec


def _each(item: tuple[Encoder, Decoder], fixed: int | None) -> tuple[Encoder, Decoder]:
    """A sequence or fixed-size array of anything else (strings, messages, booleans)."""
    enc_item, dec_item = item

    def enc(buf: bytearray, values: Any) -> None:
        values = list(values)
        if fixed is not None and len(values) != fixed:
            raise CdrError(f"{len(values)} values for an array of {fixed}")
        if fixed is None:
            _pad(buf, 4)
            buf.extend(U32.pack(len(values)))
        for v in values:
            enc_item(buf, v)

    def dec(data: memoryview, off: int, big: bool) -> tuple[list, int]:
        if fixed is None:
            n, off = _length(data, off, big)
            if n > len(data) - off:  # every element takes at least a byte: a hostile length allocates nothing
                raise CdrError(f"a sequence of {n} in {len(data) - off} bytes")
        else:
            n = fixed
        out = []
        for _ in range(n):
            v, off = dec_item(data, off, big)
            out.append(v)
        return out, off
    return enc, dec


class Unsupported(Exception):
    """A field type this codec does not carry (the class then crosses as message objects)."""


def _field(slot: Any) -> tuple[Encoder, Decoder]:
    from rosidl_parser.definition import AbstractGenericString, AbstractSequence, AbstractString, Array, BasicType, NamespacedType

    if isinstance(slot, BasicType):
        if slot.typename not in CODES:
            raise Unsupported(slot.typename)
        return _basic(CODES[slot.typename])
    if isinstance(slot, AbstractString):
        return _string()
    if isinstance(slot, AbstractGenericString):  # wide strings
        raise Unsupported(type(slot).__name__)
    if isinstance(slot, NamespacedType):
        from .objects import import_ros_type

        plan = _plan(import_ros_type("/".join([*slot.namespaces, slot.name])))
        return plan.encode_into, plan.decode_from
    if isinstance(slot, (Array, AbstractSequence)):
        fixed = slot.size if isinstance(slot, Array) else None
        value = slot.value_type
        if isinstance(value, BasicType) and CODES.get(value.typename) in ARRAY_CODES:
            return _numbers(CODES[value.typename], fixed)
        return _each(_field(value), fixed)
    raise Unsupported(type(slot).__name__)


class Plan:
    """One ROS class: its fields in order, each with how it is written and read."""

    def __init__(self, ros_cls: Any) -> None:
        self.ros_cls = ros_cls
        self.names = tuple(ros_cls.get_fields_and_field_types())
        self.fields = [_field(slot) for slot in ros_cls.SLOT_TYPES]
        default = ros_cls()  # what a field the sender does not carry is written as
        # per message only the copying: each field's name and coder, and its default, looked up once
        self.encoders = tuple((name, enc, getattr(default, name)) for name, (enc, _) in zip(self.names, self.fields))
        self.decoders = tuple((name, dec) for name, (_, dec) in zip(self.names, self.fields))

    def encode_into(self, buf: bytearray, msg: Any) -> None:
        for name, enc, default in self.encoders:
            enc(buf, getattr(msg, name, default))

    def decode_from(self, data: memoryview, off: int, big: bool) -> tuple[dict[str, Any], int]:
        out = {}
        for name, dec in self.decoders:
            out[name], off = dec(data, off, big)
        return out, off


@functools.cache
def _plan(ros_cls: Any) -> Plan:
    return Plan(ros_cls)


class Codec:
    """A ROS class as CDR: ``encode`` any object with its field names (an fmrc message; a field it
    lacks is the ROS default), ``decode`` to plain JSON-able data (every field, recursively)."""

    def __init__(self, ros_cls: Any) -> None:
        self.plan = _plan(ros_cls)

    def encode(self, msg: Any) -> bytes:
        buf = bytearray(CDR_LE if NATIVE_LE else CDR_BE)
        self.plan.encode_into(buf, msg)
        return bytes(buf)

    def decode(self, data: bytes) -> dict[str, Any]:
        view = memoryview(data)
        if len(view) < HEADER or view[0] != 0 or view[1] not in (0, 1):
            raise CdrError(f"not plain CDR: encapsulation {bytes(view[:HEADER]).hex()}")
        try:
            out, _ = self.plan.decode_from(view, HEADER, view[1] == 0)
        except struct.error as exc:
            raise CdrError(str(exc)) from None
        return out


@functools.cache
def codec(ros_cls: Any) -> Codec | None:
    """The CDR codec of ``ros_cls``, or None when it cannot carry the class or disagrees with rclpy's
    serialization of a sample (its fields filled with values of every width)."""
    from rclpy.serialization import deserialize_message, serialize_message

    from .objects import from_ros

    try:
        c = Codec(ros_cls)
        sample = _sample(ros_cls)
        ours, theirs = c.decode(serialize_message(sample)), from_ros(sample)
        back = from_ros(deserialize_message(c.encode(sample), ros_cls))
    except Unsupported as exc:
        log.info("%s crosses as message objects (no CDR plan for %s)", ros_cls.__name__, exc)
        return None
    except Exception as exc:
        log.warning("%s crosses as message objects: its CDR plan failed its check (%s)", ros_cls.__name__, exc)
        return None
    if ours != theirs or back != theirs:
        log.warning("%s crosses as message objects: its CDR plan disagrees with rclpy's serialization",
                    ros_cls.__name__)
        return None
    return c


def _sample(ros_cls: Any, depth: int = 0) -> Any:
    """A message of ``ros_cls`` whose every field differs from its default (alignment shows)."""
    from rosidl_parser.definition import AbstractGenericString, AbstractSequence, Array, BasicType, NamespacedType

    from .objects import import_ros_type

    def value(slot: Any, i: int) -> Any:
        if isinstance(slot, BasicType):
            code = CODES[slot.typename]
            return True if code == "?" else (-1.5 - i if code in "fd" else 1 + i)
        if isinstance(slot, AbstractGenericString):
            return "é" * (i % 3 + 1)
        if isinstance(slot, NamespacedType):
            return _sample(import_ros_type("/".join([*slot.namespaces, slot.name])), depth + 1)
        if isinstance(slot, Array):
            return [value(slot.value_type, i + k) for k in range(slot.size)]
        if isinstance(slot, AbstractSequence):
            n = 2 if depth < 2 else 1
            if getattr(slot, "maximum_size", n) < n:
                n = slot.maximum_size
            return [value(slot.value_type, i + k) for k in range(n)]
        raise Unsupported(type(slot).__name__)

    msg = ros_cls()
    for i, (name, slot) in enumerate(zip(ros_cls.get_fields_and_field_types(), ros_cls.SLOT_TYPES)):
        setattr(msg, name, value(slot, i))
    return msg
