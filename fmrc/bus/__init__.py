"""The bus: the only part of fmrc that imports zenoh.

Configuration (BusConfig, endpoints, the codec) needs no zenoh, so that offline commands (`fmrc
score`, `stat`, `plot`, `schema`, `report`) never load it; the session types are imported on
first use of ``Bus``, ``Publisher`` or ``BadMessage``."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from .codec import DecodeError, decode, encode, schema
from .config import DEFAULT_ENDPOINT, BusConfig, BusError, free_tcp_endpoint, wait_for_endpoint
from .names import key_to_ros, ros_to_key

if TYPE_CHECKING:
    from .session import BadMessage, Bus, Publisher, Speaker, SubscriberWatch

_SESSION_NAMES = ("BadMessage", "Bus", "Publisher", "Speaker", "SubscriberWatch")

__all__ = [
    "DEFAULT_ENDPOINT", "BadMessage", "Bus", "BusConfig", "BusError", "DecodeError", "Publisher", "Speaker", "SubscriberWatch",
    "decode", "encode", "free_tcp_endpoint", "key_to_ros", "ros_to_key", "schema", "wait_for_endpoint",
]


def __getattr__(name: str) -> Any:
    if name in _SESSION_NAMES:
        from . import session

        return getattr(session, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
