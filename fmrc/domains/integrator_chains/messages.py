"""Messages of the integrator-chains domain (the reference's VectorStamped)."""

from __future__ import annotations

import msgspec

from ...msgs import Header


class Vector(msgspec.Struct, frozen=True):
    point: list[float]


class VectorStamped(msgspec.Struct, frozen=True):
    """State or input. An empty ``point`` on ``state`` ends the trial; as the first
    ``input`` of a trial it declares the instance unrealizable."""

    header: Header
    v: Vector
