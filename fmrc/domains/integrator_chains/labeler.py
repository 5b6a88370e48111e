"""Labels of the output: which goal and obstacle regions (closed sets) contain y."""

from __future__ import annotations

import numpy as np

from .instance import ProblemInstance
from .polytope import TOLERANCE


class Labeler:
    def __init__(self, instance: ProblemInstance):
        # `contains` compares with the unit rows: the tolerance is in output units, as in the checker
        self._regions = [(r.label, r.poly) for r in instance.goals + instance.obstacles]
        self._n = instance.n

    def labels(self, x: np.ndarray) -> list[str]:
        y = np.asarray(x)[: self._n].tolist()  # one conversion for every region's test
        return [label for label, poly in self._regions if poly.contains_values(y, TOLERANCE)]
