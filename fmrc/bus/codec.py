"""JSON codec of messages: msgspec Structs in, bytes out, and back with validation."""

from __future__ import annotations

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
    """Encode a Struct (or plain data) as JSON.  msgspec writes NaN/inf as null, which every
    receiver's typed decode then rejects: a non-finite number never arrives as a number."""
    return _encoder.encode(msg)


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
