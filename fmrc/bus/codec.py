"""JSON codec of messages: msgspec Structs in, bytes out, and back with validation.

Every payload a node receives is checked before it is decoded (docs/protocol.md, "Limits"):
at most MAX_PAYLOAD_BYTES bytes, arrays and objects nested at most MAX_DEPTH deep, and no
object with the same key twice (msgspec would keep the last value silently).
"""

from __future__ import annotations

import re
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
_plain_encoder = msgspec.json.Encoder()  # of untyped trees (check_structure)


MAX_PAYLOAD_BYTES = 8 * 1024 * 1024
MAX_DEPTH = 32

_STRING = re.compile(rb'"[^"\\]*(?:\\.[^"\\]*)*"')
_NOT_BRACKETS = bytes(b for b in range(256) if b not in b"[]{}")
_DEPTH_STEPS = bytes(1 if b in b"[{" else 255 for b in range(256))  # 255 is -1 as int8
_NOT_SKELETON = bytes(b for b in range(256) if b not in b'[]{}:,"')


class _Skeletons:
    """A bounded set of skeletons, (max_depth, structure, strings), each at most as long as its text:
    the texts' sizes are summed, and the set is emptied when they would pass `limit` bytes (a sender
    of ever new shapes only costs the full check each time)."""

    def __init__(self, limit: int) -> None:
        self.limit, self.size, self._kept = limit, 0, set[tuple[int, bytes, bytes]]()

    def __contains__(self, skeleton: tuple[int, bytes, bytes]) -> bool:
        return skeleton in self._kept

    def __len__(self) -> int:
        return len(self._kept)

    def add(self, skeleton: tuple[int, bytes, bytes], text_size: int) -> None:
        if self.size + text_size > self.limit:
            self.clear()
        self._kept.add(skeleton)
        self.size += text_size

    def clear(self) -> None:
        self._kept, self.size = set(), 0


# The skeletons of the texts without escapes that passed `check_structure`.  A skeleton is the text
# outside strings reduced to its brackets, colons, commas and a quote for each string, with every
# string in order: it fixes the nesting and which strings are keys of which object, so every valid
# text of a skeleton has the verdict of the first (numbers, literals and blanks do not bear on it; a
# text that differs elsewhere is not JSON and its typed decode is refused).  A text that failed, or
# whose untyped decode failed, is never kept: it is checked in full each time.
_passed = _Skeletons(16 << 20)


class DecodeError(ValueError):
    """A payload that is not valid JSON of the expected message type."""


def check_size(size: int, limit: int = MAX_PAYLOAD_BYTES) -> None:
    """Raise DecodeError when a payload of ``size`` bytes is over the limit (checked before
    the payload is even copied out of Zenoh's buffer)."""
    if size > limit:
        raise DecodeError(f"payload of {size} bytes is over the limit of {limit} bytes")


def _outside_strings(data: bytes) -> bytes:
    """The JSON text ``data`` with every string literal taken out."""
    if b"\\" in data:
        return _STRING.sub(b"", data)
    return b"".join(data.split(b'"')[::2])  # no escapes: every quote opens or closes a string


def check_structure(data: bytes, max_depth: int = MAX_DEPTH) -> None:
    """Refuse nesting deeper than ``max_depth`` and duplicate keys (msgspec keeps the last value
    of a repeated key silently).  The text outside strings tells the nesting and the number of
    keys (one colon each).  When no key name occurs twice in the whole text, no object can hold one
    twice; otherwise the same count on an untyped decode written out again tells how many distinct
    keys there were (all of it in C: a Python walk of the tree cost more than the decode).  That
    second check costs several decodes, and most messages repeat key names (every pose's ``x``), so
    the skeletons that passed are kept (`_passed`): the next state of the same cars is checked by
    one lookup."""
    if b"\\" in data:
        outside = _STRING.sub(b"", data)
        if _check_depth(outside, max_depth) and _distinct_keys(data) not in (outside.count(b":"), None):
            raise DecodeError("a JSON object has the same key twice")
        return
    # no escapes: every quote opens or closes a string, so the pieces between quotes alternate
    parts = data.split(b'"')
    outside = b'"'.join(parts[::2])  # the text outside strings, a quote where each string was
    skeleton = (max_depth, outside.translate(None, _NOT_SKELETON), b'"'.join(parts[1::2]))
    if skeleton in _passed:
        return
    keys = _check_depth(outside, max_depth)
    if keys:
        # a key is a string followed by a colon; names each used once cannot repeat in any object
        names = [parts[i] for i in range(1, len(parts) - 1, 2) if parts[i + 1].lstrip()[:1] == b":"]
        if len(names) != keys or len(set(names)) != keys:
            distinct = _distinct_keys(data)
            if distinct is None:
                return  # not JSON: the typed decode says what is wrong with it (and nothing is kept)
            if distinct != keys:
                raise DecodeError("a JSON object has the same key twice")
    _passed.add(skeleton, len(data))


def _check_depth(outside: bytes, max_depth: int) -> int:
    """Refuse nesting deeper than ``max_depth`` in ``outside`` (a text outside its strings); the
    number of keys (colons)."""
    brackets = outside.translate(None, _NOT_BRACKETS)
    if len(brackets) > 2 * max_depth:  # fewer brackets cannot nest deeper
        steps = np.frombuffer(brackets.translate(_DEPTH_STEPS), np.int8)  # +1 an opening, -1 a closing
        depth = steps.cumsum(dtype=np.int64).max()
        if depth > max_depth:
            raise DecodeError(f"JSON nested deeper than {max_depth} levels")
    return outside.count(b":")


def _distinct_keys(data: bytes) -> int | None:
    """Keys of the untyped decode of ``data``, counted in msgspec's canonical text (None: not
    valid JSON, which the typed decode then says)."""
    try:
        canonical = _plain_encoder.encode(msgspec.json.decode(data))
    except (msgspec.DecodeError, msgspec.EncodeError, RecursionError, OverflowError):
        return None
    # msgspec's own text without a backslash has no quote inside a string, and only a key's
    # closing quote is followed by a colon: one count, no copy of the text without its strings
    return canonical.count(b'":') if b"\\" not in canonical else _outside_strings(canonical).count(b":")


def encode(msg: Any) -> bytes:
    """Encode a Struct (or plain data) as JSON.  msgspec writes NaN/inf as null, which every
    receiver's typed decode then rejects: a non-finite number never arrives as a number."""
    return _encoder.encode(msg)


def decode(data: bytes | bytearray | memoryview | str, type_: type[T]) -> T:
    """Check the limits, decode and validate; raise :class:`DecodeError` with a readable reason."""
    if isinstance(data, str):
        data = data.encode()
    data = bytes(data)
    check_size(len(data))
    check_structure(data)
    dec = _decoders.get(type_)
    if dec is None:
        dec = _decoders[type_] = msgspec.json.Decoder(type_)
    try:
        return dec.decode(data)
    except msgspec.ValidationError as exc:
        raise DecodeError(f"invalid {type_.__name__}: {exc}") from None
    except msgspec.DecodeError as exc:
        raise DecodeError(f"malformed JSON: {exc}") from None
    except RecursionError:  # deep nesting on an already deep stack
        raise DecodeError("JSON nested too deep") from None


def schema(type_: type) -> dict:
    """JSON Schema of a message type, generated from its Struct."""
    return msgspec.json.schema(type_)
