"""The e-agents' look-ahead and "don't block the box", compiled (numba): `eagents.act_all`'s heavy part.

What `act_all` asks of numpy at every state, for every e-agent: the free distance along its path
ahead (`paths.LaneDriver.free_ahead`), the same with the tight clearance of a car that squeezes
past, and the speed limit of `paths.BoxRule.limit` for a car about to enter a square.  In Python
each is a few dozen numpy calls on arrays of about ten cars, whose per-call cost was most of a
lockstep step with ten e-agents.  Here one call computes all three for every e-agent, from the
same numbers in the same order: the points of a path are `LaneDriver._ahead_parts`' (the same
bisections of the same sample grids), a point is in the way when ``hypot(dx, dy) < clearance``
(numpy's and numba's hypot are the C library's), path distances are ``travelled + grid - start``
as there.  The only values computed otherwise are the Chebyshev distances and headings of
`BoxRule.limit` (numpy may fuse a multiply-add there), which are only ever compared with
thresholds; the commands are checked bit for bit against the recordings
(``tests/dubins_traffic/test_eagents_commands.py`` and the kernel-against-numpy test).

Without numba (`kernel()` None) `act_all` keeps its numpy path.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from . import compiled

_kernel: Any = None
_failed = False

log = logging.getLogger("fmrc.dubins_traffic.eagent")


def kernel() -> Any:
    """`decide`, loaded and run once on first use (numba's import, then its cache, or a compilation the
    first time), or None where numba is missing or its code cannot run here."""
    global _kernel, _failed
    if _kernel is None and not _failed:
        try:
            from ._policy_kernels_compiled import decide

            # a first call with the types of every real one (C-contiguous float64, int64 route
            # counts, booleans): numba compiles at the first call, so a failure shows here, not
            # in a trial
            decide(np.zeros((1, 19)), np.zeros((2, 3)), np.zeros(2, dtype=bool), np.zeros(2), np.zeros((1, 1, 4)),
                   np.zeros(1, dtype=np.int64), np.zeros(1), np.zeros((1, 2)), np.zeros((1, 2)), np.zeros(12),
                   np.empty((1, 3)))
            _kernel = decide
            compiled.warm_up("standing_update")  # the e-agents' standing-still tracker's, with it
        except Exception as exc:  # no numba, or it cannot compile here: the numpy path stays
            _failed = True
            log.warning("the e-agents' policies run without their compiled part (%s: %s): same commands, slower",
                        type(exc).__name__, exc)
    return _kernel


def warm_up() -> bool:
    """`kernel()` now (about 0.5 s, or 2 s the first time on a machine), not at a trial's first state,
    where it would stall a lockstep trial for that long; called by the nodes that play e-agents when
    they start.  Whether the compiled kernel is there."""
    return kernel() is not None


class RoutePack:
    """Every agent's route as the kernel reads it: per agent and arc (first sample, samples, arc
    length, is a lane) in `arcs`; the samples (`LaneDriver._samples`, spacing 0.1) of every arc any
    route has had, each arc once, stacked in `grid`, `xy`, `normal` (a network has a few hundred
    arcs: the store stops growing early in a trial).  An agent's row is rebuilt only when its route
    changed (`LaneDriver.route_version`)."""

    SPACING = 0.1

    def __init__(self) -> None:
        self._drivers: list[Any] = []
        self._versions: list[int] = []
        self._where: dict[Any, tuple[int, int]] = {}  # arc (by value: equal arcs, equal samples) -> (first, count)
        self._stored = 0  # samples in the store
        # the store's buffers, grown by doubling (`grid`, `xy`, `normal` are views of their first
        # `_stored` rows): an arc joins it with one copy of its samples, not a copy of the whole store
        self._buffers = (np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2)))
        self.arcs = np.zeros((0, 0, 4))
        self.n_arcs = np.zeros(0, dtype=np.int64)
        self.grid = np.zeros(0)
        self.xy = np.zeros((0, 2))
        self.normal = np.zeros((0, 2))
        self._constants: tuple[list[Any], tuple[str, ...], tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None

    def constants(self, agents: list[Any], names: list[str], build: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``build(agents, names)`` (the kernel's rows with what does not move filled in, the cars' name
        ranks, the frame), kept while the agents and the state's cars stay the same; the rows a fresh
        copy each time (the caller fills them in)."""
        kept = self._constants
        key = tuple(names)
        if kept is None or kept[1] != key or len(kept[0]) != len(agents) or any(
                a is not b for a, b in zip(agents, kept[0], strict=True)):
            kept = self._constants = (list(agents), key, build(agents, names))
        rows, rank, frame = kept[2]
        return rows.copy(), rank, frame

    def update(self, drivers: list[Any]) -> None:
        versions = [d.route_version for d in drivers]
        same_drivers = len(drivers) == len(self._drivers) and all(
            a is b for a, b in zip(drivers, self._drivers, strict=True))
        if same_drivers and versions == self._versions:
            return
        width = max(len(d.arcs) for d in drivers) if drivers else 0
        if not same_drivers or width > self.arcs.shape[1]:
            self.arcs = np.zeros((len(drivers), max(width, 6), 4))
            changed = range(len(drivers))
        else:
            changed = [i for i, (v, w) in enumerate(zip(versions, self._versions, strict=True)) if v != w]
        grown = False
        for i in changed:
            d = drivers[i]
            self.arcs[i] = 0.0
            for j, (arc, lane) in enumerate(d.arcs):
                at = self._where.get(arc)
                if at is None:
                    at = self._where[arc] = self._store(*d._samples(arc, self.SPACING))
                    grown = True
                self.arcs[i, j] = (at[0], at[1], arc.length, 1.0 if lane else 0.0)
        if grown:
            n = self._stored
            self.grid, self.xy, self.normal = (buffer[:n] for buffer in self._buffers)
        self.n_arcs = np.array([len(d.arcs) for d in drivers], dtype=np.int64)
        self._drivers, self._versions = list(drivers), versions

    def _store(self, grid: np.ndarray, _grid_list: list[float], xy: np.ndarray, normal: np.ndarray) -> tuple[int, int]:
        """Append an arc's samples to the store; (its first row, its count)."""
        first, count = self._stored, len(grid)
        grids, xys, normals = self._buffers
        if first + count > len(grids):
            capacity = max(2 * len(grids), first + count, 1024)
            grown = np.zeros(capacity), np.zeros((capacity, 2)), np.zeros((capacity, 2))
            for old, new in zip(self._buffers, grown, strict=True):
                new[:first] = old[:first]
            grids, xys, normals = self._buffers = grown
        grids[first:first + count], xys[first:first + count], normals[first:first + count] = grid, xy, normal
        self._stored = first + count
        return first, count
