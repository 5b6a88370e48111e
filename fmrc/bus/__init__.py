"""The bus: the only part of fmrc that imports zenoh."""

from .codec import DecodeError, decode, encode, schema
from .config import DEFAULT_ENDPOINT, BusConfig, BusError, free_tcp_endpoint, wait_for_endpoint
from .names import key_to_ros, ros_to_key
from .session import BadMessage, Bus, Publisher, SubscriberWatch

__all__ = [
    "DEFAULT_ENDPOINT", "BadMessage", "Bus", "BusConfig", "BusError", "DecodeError", "Publisher", "SubscriberWatch",
    "decode", "encode", "free_tcp_endpoint", "key_to_ros", "ros_to_key", "schema", "wait_for_endpoint",
]
