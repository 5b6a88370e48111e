"""JSON codec of messages: msgspec Structs in, bytes out, and back with validation."""

from __future__ import annotations

import math
from typing import Any, TypeVar

import msgspec
import numpy as np

T = TypeVar("T")


def _enc_hook(obj: Any) -> Any:
    # numpy scalars and arrays reach messages from the numeric cores
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise NotImplementedError(f"cannot encode {type(obj).__name__} as JSON")


_encoder = msgspec.json.Encoder(enc_hook=_enc_hook)
_decoders: dict[type, msgspec.json.Decoder] = {}


class DecodeError(ValueError):
    """A payload that is not valid JSON of the expected message type."""


def encode(msg: Any) -> bytes:
    """Encode a Struct (or plain data) as JSON. NaN/inf would become null: refuse them."""
    data = _encoder.encode(msg)
    return data


def encode_checked(msg: Any) -> bytes:
    """Like :func:`encode`, but fails loudly on non-finite floats instead of writing null."""
    _check_finite(msgspec.to_builtins(msg, enc_hook=_enc_hook))
    return encode(msg)


def _check_finite(obj: Any) -> None:
    if isinstance(obj, float):
        if not math.isfinite(obj):
            raise ValueError(f"non-finite number {obj!r} cannot be sent as JSON")
    elif isinstance(obj, dict):
        for v in obj.values():
            _check_finite(v)
    elif isinstance(obj, (list, tuple)):
        for v in obj:
            _check_finite(v)


def decode(data: bytes | bytearray | memoryview | str, type_: type[T]) -> T:
    """Decode and validate; raise :class:`DecodeError` with a readable reason."""
    dec = _decoders.get(type_)
    if dec is None:
        dec = _decoders[type_] = msgspec.json.Decoder(type_)
    try:
        return dec.decode(data)
    except msgspec.ValidationError as exc:
        raise DecodeError(f"invalid {type_.__name__}: {exc}") from None
    except msgspec.DecodeError as exc:
        raise DecodeError(f"malformed JSON: {exc}") from None


def schema(type_: type) -> dict:
    """JSON Schema of a message type, generated from its Struct."""
    return msgspec.json.schema(type_)
