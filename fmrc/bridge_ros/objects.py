"""ROS 2 message objects <-> plain data: the converters planned once per ROS class from its
SLOT_TYPES, for services and any class without a CDR plan (cdr.py), and the import of a ROS class
by its name.  Imported by types.py and cdr.py (which checks its plans against rclpy with them)."""

from __future__ import annotations

import array
import functools
import importlib
import typing
from collections.abc import Callable
from typing import Any

import msgspec


def import_ros_type(name: str) -> Any:
    """``geometry_msgs/msg/Twist`` -> the class (import of the generated Python package)."""
    package, kind, type_name = name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), type_name)


# How one field crosses, decided once per (fmrc type, ROS class) from the ROS class's SLOT_TYPES:
MESSAGE, MESSAGES, ARRAY, VALUE = "message", "messages", "array", "value"
FieldPlan = tuple[str, str, Any]  # (name, kind, the nested ROS class of a message or of a sequence's elements)


@functools.cache
def field_plan(ros_cls: Any) -> tuple[FieldPlan, ...]:
    """Every field of a ROS message class and how it crosses: a nested message, a sequence of
    messages, an array of numbers (``array.array`` or numpy: ``tolist()``), or a plain value."""
    from rosidl_parser.definition import AbstractNestedType, NamespacedType

    sample = ros_cls()
    plan = []
    for name, slot in zip(ros_cls.get_fields_and_field_types(), ros_cls.SLOT_TYPES):
        if isinstance(slot, NamespacedType):
            plan.append((name, MESSAGE, type(getattr(sample, name))))
        elif isinstance(slot, AbstractNestedType) and isinstance(slot.value_type, NamespacedType):
            t = slot.value_type
            plan.append((name, MESSAGES, import_ros_type("/".join([*t.namespaces, t.name]))))
        elif hasattr(getattr(sample, name), "tolist"):
            plan.append((name, ARRAY, None))
        else:
            plan.append((name, VALUE, None))
    return tuple(plan)


@functools.cache
def to_ros_converter(fmrc_type: type, ros_cls: Any) -> Callable[[msgspec.Struct], Any]:
    """fmrc message -> ROS message, planned once: fields of the same names, recursively.  ROS
    fields fmrc does not carry (an Odometry's covariances, a Float64MultiArray's layout) keep
    their defaults; arrays of numbers are handed over as ``array.array`` (no per-element check)."""
    carried = set(fmrc_type.__struct_fields__)
    hints = typing.get_type_hints(fmrc_type)
    sample = ros_cls()
    steps: list[tuple[str, Callable[[Any], Any] | None]] = []
    for name, kind, sub_cls in field_plan(ros_cls):
        if name not in carried:
            continue
        if kind == MESSAGE:
            steps.append((name, to_ros_converter(hints[name], sub_cls)))
        elif kind == MESSAGES:
            steps.append((name, _each(to_ros_converter(typing.get_args(hints[name])[0], sub_cls))))
        elif kind == ARRAY and isinstance(getattr(sample, name), array.array):
            steps.append((name, functools.partial(array.array, getattr(sample, name).typecode)))
        else:
            steps.append((name, None))

    def convert(msg: msgspec.Struct) -> Any:
        out = ros_cls()
        for name, f in steps:
            value = getattr(msg, name)
            setattr(out, name, value if f is None else f(value))
        return out
    return convert


@functools.cache
def from_ros_converter(ros_cls: Any) -> Callable[[Any], dict[str, Any]]:
    """ROS message -> plain JSON-able data, every field, planned once per ROS class."""
    steps: list[tuple[str, Callable[[Any], Any] | None]] = []
    for name, kind, sub_cls in field_plan(ros_cls):
        if kind == MESSAGE:
            steps.append((name, from_ros_converter(sub_cls)))
        elif kind == MESSAGES:
            steps.append((name, _each(from_ros_converter(sub_cls))))
        elif kind == ARRAY:
            steps.append((name, _tolist))
        else:
            steps.append((name, None))

    def convert(msg: Any) -> dict[str, Any]:
        return {name: (getattr(msg, name) if f is None else f(getattr(msg, name))) for name, f in steps}
    return convert


def _tolist(value: Any) -> list:
    return value.tolist()


def _each(convert: Callable[[Any], Any]) -> Callable[[list], list]:
    return lambda values: [convert(v) for v in values]


def to_ros(msg: msgspec.Struct, ros_cls: Any) -> Any:
    """An fmrc message as a ROS message of ``ros_cls`` (see to_ros_converter)."""
    return to_ros_converter(type(msg), ros_cls)(msg)


def from_ros(msg: Any) -> dict[str, Any]:
    """A ROS message as plain JSON-able data (every field, recursively), for the receiver to judge."""
    return from_ros_converter(type(msg))(msg)


