"""Labels of the output: which goal and obstacle regions (closed sets) contain y."""

from __future__ import annotations

import numpy as np

from .instance import ProblemInstance
from .polytope import TOLERANCE


class Labeler:
    def __init__(self, instance: ProblemInstance):
        # unit rows: the tolerance is in output units, as in the checker (polytope.py)
        self._regions = [(r.label, r.poly.Hn, r.poly.Kn) for r in instance.goals + instance.obstacles]
        self._n = instance.n

    def labels(self, x: np.ndarray) -> list[str]:
        y = np.asarray(x)[: self._n]
        return [label for label, H, K in self._regions if np.all(H @ y <= K + TOLERANCE)]
