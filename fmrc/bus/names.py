"""ROS names <-> Zenoh key expressions.

The reference used ROS 1 topic names; fmrc mirrors them one to one:
``/dynamaestro/state`` is the key ``dynamaestro/state``, and a namespace ``team1``
puts it under ``team1/dynamaestro/state`` so that several trials can share a bus.
"""

from __future__ import annotations

ROUTER_NODE = "fmrc_router"  # the node name of `fmrc router` (launch looks for it; not a key of any domain)

_FORBIDDEN = set("*$?#")


class NameError_(ValueError):
    """A ROS name or namespace that cannot be a Zenoh key expression."""


def _chunks(name: str, what: str) -> list[str]:
    stripped = name.strip("/")
    if not stripped:
        return []
    chunks = stripped.split("/")
    for chunk in chunks:
        if not chunk:
            raise NameError_(f"{what} {name!r} has an empty path element ('//')")
        bad = _FORBIDDEN.intersection(chunk)
        if bad:
            raise NameError_(f"{what} {name!r} contains {''.join(sorted(bad))!r}, reserved in key expressions")
        if any(c.isspace() for c in chunk):
            raise NameError_(f"{what} {name!r} contains white space")
    return chunks


def ros_to_key(name: str, namespace: str = "") -> str:
    """``/dynamaestro/state`` in namespace ``team1`` -> ``team1/dynamaestro/state``."""
    chunks = _chunks(namespace, "namespace") + _chunks(name, "ROS name")
    if not _chunks(name, "ROS name"):
        raise NameError_(f"ROS name {name!r} is empty")
    return "/".join(chunks)


def key_to_ros(key: str, namespace: str = "") -> str:
    """Inverse of :func:`ros_to_key`: ``team1/dynamaestro/state`` -> ``/dynamaestro/state``."""
    ns = _chunks(namespace, "namespace")
    chunks = _chunks(key, "key expression")
    if chunks[: len(ns)] != ns:
        raise NameError_(f"key {key!r} is not in namespace {namespace!r}")
    return "/" + "/".join(chunks[len(ns):])
