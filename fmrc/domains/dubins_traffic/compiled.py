"""The compiled loops of `_kernels`, loaded on request: `warm_up(name, ...)` when a node starts
(numba's import, then its cache, or a compilation the first time: about a second, never at a trial's
first state), `loaded(name)` where a loop is used (None until then, or where numba is missing or
cannot compile here: the numpy path stays, with the same results, and the log says so once).  Each
loop is run once on example arguments as it loads, so that a failure shows here, not in a trial.
(The e-agents' policy kernel has its own loader, `policy_kernels`, which loads the standing-still
tracker's loop here with it.)"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import numpy as np

log = logging.getLogger("fmrc.dubins_traffic.compiled")

# name -> example arguments of its first call (the types of every real one: C-contiguous float64, ...)
_EXAMPLES: dict[str, Callable[[], tuple]] = {
    "locate": lambda: (np.zeros((1, 2)), *(np.ones(1) for _ in range(5)), 1.0, 1e-9, np.empty((1, 1)),
                       np.empty((1, 1)), np.empty(1, dtype=np.intp), np.empty(1, dtype=bool), np.empty(1, dtype=bool)),
    "unicycle_step": lambda: (np.zeros((1, 3)), np.zeros(1), np.zeros(1), 0.05, 1e-16, np.empty((1, 3))),
    "standing_update": lambda: (0.0, np.zeros((1, 2)), np.zeros(1), np.zeros((1, 2)), 1.5, np.empty(1, dtype=bool)),
}
_loaded: dict[str, Any] = {}
_failed: set[str] = set()


def warm_up(*names: str) -> bool:
    """Load the loops `names` now; whether all are there."""
    for name in names:
        if name in _loaded or name in _failed:
            continue
        try:
            from . import _kernels

            kernel = getattr(_kernels, name)
            kernel(*_EXAMPLES[name]())
            _loaded[name] = kernel
        except Exception as exc:  # no numba, or it cannot compile here: numpy's path stays
            _failed.add(name)
            log.warning("%s runs without its compiled loop (%s: %s): same results, slower", name,
                        type(exc).__name__, exc)
    return all(name in _loaded for name in names)


def loaded(name: str) -> Any:
    """The loop `name` if `warm_up` has loaded it, else None."""
    return _loaded.get(name)
